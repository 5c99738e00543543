"""`Estimator`: a trained run's streaming step, ahead-of-time compiled for one sample at a time."""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import jax
import numpy as np

from jaxglove.errors import JaxgloveError
from jaxglove.nn import get_model
from jaxglove.realtime._host import _Streaming
from jaxglove.realtime._stream import make_stream
from jaxglove.train import Run, load_run

#: XLA options of `Estimator`'s compile: 512-bit vectors (the matrix-vector products of the
#: recurrences that run over the window are about 20 % faster on this AVX-512 Xeon, the step 5 %).
COMPILER_OPTIONS: dict = {"xla_cpu_prefer_vector_width": 512}


def load_stream_run(run_dir: Any, which: str, unroll: int | None = None, window: int | None = None):
    """`jaxglove.train.load_run` (or a loaded `Run`) with the model's ``unroll`` / ``window`` replaced."""
    run = run_dir if isinstance(run_dir, Run) else load_run(run_dir, which=which)
    model, params, normalizer, config = run
    if not all(hasattr(l, "shape") for l in jax.tree.leaves(params)):
        raise JaxgloveError(f"model '{model.name}' has host-side parameters and cannot be streamed on device")
    changes = {}
    if window is not None:
        if not hasattr(model.config, "window") or int(window) < 1:
            raise JaxgloveError(f"model '{model.name}' has no window to change (or window {window} < 1)")
        changes["window"] = int(window)
    if unroll is not None and hasattr(model.config, "unroll"):
        changes["unroll"] = int(unroll) or changes.get("window", model.config.window)
    if changes:
        model = get_model(model.name, config=dataclasses.replace(model.config, **changes))
    return Run(model, params, normalizer, config)


class Estimator(_Streaming):
    """Streaming estimator of a trained run, ahead-of-time compiled for one sample at a time.

    The compiled step is `make_stream`'s with the parameters baked in as constants (XLA lays the
    weights out for the step once, at compile time); the stream state stays on the device and is
    donated to each call.

    Args:
      run_dir: a run directory of ``jaxglove train`` (or an already loaded `jaxglove.train.Run`).
      which: ``"best"`` or ``"latest"`` checkpoint.
      unroll: if given, the model's ``unroll`` (``lax.scan`` unroll factor of the recurrences that
        run over the window: SATA-LSTM's force LSTM, models without a pipelined form); 0: fully
        unrolled (``T``). More unrolling is faster on CPU and slower to compile (SATA-LSTM at
        T = 40: about 5 s at 8, 10-15 s at 40 on this CPU), numerically equal to round-off.
      window: if given, a window length ``T`` other than the run's (recurrent models accept any
        ``T``; for latency studies such as the SATA paper's T = 20, 40, 60).

    Attributes:
      inputs: the run's input channels, the order of a sample.
      targets: the run's target channels (the first is returned by `update`).
      window: ``T``.
      model, params, normalizer, config: the loaded run.
      stream: the pure `Stream` compiled here.
      compile_s: seconds the ahead-of-time compilation took.
      last: ``[Y]`` estimates of the last update (None before any).

    Raises:
      JaxgloveError: missing, foreign or corrupt run directory; a model that is not trainable by
        gradient (``lr``/``rf`` parameters are host objects).

    Examples:
      >>> est = Estimator("results/runs/sata_lstm")  # doctest: +SKIP
      >>> force = est.update([0.4, 0.5, 1.2, 0.01, 0.02, 0.0, 0.0])  # doctest: +SKIP
    """

    def __init__(self, run_dir: Any, which: str = "best", unroll: int | None = None, window: int | None = None):
        model, params, normalizer, config = load_stream_run(run_dir, which, unroll, window)
        self.model, self.params, self.normalizer, self.config = model, params, normalizer, config
        self.inputs = tuple(config.inputs)
        self.targets = tuple(model.targets)
        self.window = int(getattr(model.config, "window", 1) or 1)
        self.stream = make_stream(model, normalizer)
        state = self.stream.init(params)
        sample = jax.ShapeDtypeStruct((len(self.inputs),), np.float32)
        t0 = time.perf_counter()
        self._call = (
            jax.jit(lambda st, x: self.stream.step(params, st, x), donate_argnums=0)
            .lower(state, sample)
            .compile(compiler_options=COMPILER_OPTIONS or None)
        )
        self.compile_s = time.perf_counter() - t0
        self._zero_state = lambda: jax.device_put(self.stream.init(params))
        self.reset()
