"""Real-time streaming estimation: one sensor sample in, one force estimate out.

`Estimator` wraps a trained run (``jaxglove train``) for a control loop: it keeps the stream state
(`StreamState`: the last ``T`` samples of the run's input channels as a normalised ``[T, F]``
window, and for the recurrent models of `PIPELINED` the states of the ``T`` windows in flight,
`pipeline_advance`) on the device, and evaluates each new sample with one ahead-of-time compiled
call (``jax.jit(step).lower(...).compile()``, the parameters baked in). The pure pieces are
`make_stream`, `window_init`, `window_push` and `make_step` (the whole-window step); the closed-loop
controller (`jaxglove.control`) uses the last three inside its ``lax.scan``.

Warm-up (fewer than ``T`` samples so far): the window is padded by repeating the *first* sample
(the buffer is filled with it when it arrives), so the first estimate is the model's output on a
constant window and an estimate is returned from the very first sample on. From the ``T``-th sample
on the window holds exactly the last ``T`` samples and `Estimator.update` equals
`jaxglove.train.predict` on the same window (to float32 round-off, see ``tests/test_realtime.py``).

Deployment: `export` writes `make_stream`'s step, with the parameters and the normalisation baked
in, as a serialized `jax.export` artifact; `load_exported` runs it without importing the model or
training code (only jax, numpy and this module). File format (a zip archive, stored uncompressed):

* ``meta.json``: ``format`` (``"jaxglove-export"``), ``format_version`` (2), ``jaxglove_version``,
  ``jax_version``, ``model``, ``inputs`` (channel names in sample order), ``units``, ``targets``,
  ``window`` ``T``, ``state`` (``shape`` and ``dtype`` of each state array, in the step's argument
  order; the initial state is all zeros), ``normalizer`` (``x_mean``, ``x_std``, ``y_mean``,
  ``y_std``; informational: the artifact applies them itself), ``platforms``, ``rate_hz``,
  ``padding`` (``"repeat_first"``);
* ``step.jaxexport``: ``jax.export.Exported.serialize()`` of
  ``step(*state, sample [F] f32) -> (*state, y [Y] f32)``, with ``sample`` in physical units and
  ``y`` the estimates of ``targets`` in physical units; ``state[0]`` is the window ``[T, F]`` and
  ``state[1]`` the sample count ``[]`` int32. Format 1 (still loaded) had the state
  ``(window, count)`` only.

Latency (`measure_latency`, ``jaxglove latency``): wall time per `Estimator.update`, host sample in,
Python float out, on one CPU core. Pinning must happen before jax is imported: `pin_single_core` sets
the process affinity to one core (``os.sched_setaffinity``) and
``XLA_FLAGS=--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1`` (single-threaded
Eigen and XLA intra-op pools); the CLI runs the measurement in a fresh process when jax is already
loaded.

References:
  SATA-LSTM paper, section IV.C (computation time per estimate at T = 20, 40, 60 on a Titan RTX:
  9.8, 11.9, 15.9 ms); BT-LSTM paper, section IV.G (estimation at 125 Hz on a laptop).
"""

from __future__ import annotations

import contextlib
import json
import os
import time
import zipfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from jaxglove import __version__
from jaxglove.errors import JaxgloveError

EXPORT_FORMAT = "jaxglove-export"
EXPORT_FORMAT_VERSION = 2
SINGLE_THREAD_XLA_FLAGS = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
#: XLA options of `Estimator`'s compile: 512-bit vectors (the matrix-vector products of the
#: recurrences that run over the window are about 20 % faster on this AVX-512 Xeon, the step 5 %).
COMPILER_OPTIONS: dict = {"xla_cpu_prefer_vector_width": 512}
#: The SATA paper's reported time per estimate at T = 40 on a Titan RTX GPU (s), section IV.C.
PAPER_SATA_T40_S = 0.0119


def pin_single_core(core: int | None = None) -> int:
    """Pins this process to one CPU core and makes XLA single-threaded. Call before importing jax.

    Sets ``os.sched_setaffinity(0, {core})`` (default: the last core this process may use) and
    appends `SINGLE_THREAD_XLA_FLAGS` to ``XLA_FLAGS``. Impure (process state, environment).

    Args:
      core: the CPU index to pin to.

    Returns:
      The core pinned to.

    Raises:
      JaxgloveError: jax is already imported (the flags would have no effect), or a core this
        process may not use.
    """
    import sys

    if "jax" in sys.modules:
        raise JaxgloveError("pin_single_core must run before jax is imported")
    allowed = sorted(os.sched_getaffinity(0))
    core = allowed[-1] if core is None else int(core)
    if core not in allowed:
        raise JaxgloveError(f"core {core} is not available to this process (allowed: {allowed})")
    os.sched_setaffinity(0, {core})
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_cpu_multi_thread_eigen" not in flags:
        os.environ["XLA_FLAGS"] = (flags + " " + SINGLE_THREAD_XLA_FLAGS).strip()
    return core


# ----------------------------------------------------------------------------------------------------
# Pure pieces: the window buffer and the estimator step


def window_init(window: int, num_features: int):
    """An empty window: ``(buffer [T, F] f32 zeros, count [] i32 0)``."""
    import jax.numpy as jnp

    return jnp.zeros((window, num_features), jnp.float32), jnp.zeros((), jnp.int32)


def window_push(buffer, count, xn):
    """Shifts one normalised sample into the window (oldest row out, newest last).

    The first sample (``count == 0``) fills the whole window, so that a window of fewer than ``T``
    real samples is padded by repeating the first one.

    Args:
      buffer: ``[T, F]`` normalised window, oldest first.
      count: ``[]`` int32 samples pushed so far (saturates at ``2**30``).
      xn: ``[F]`` the new normalised sample.

    Returns:
      ``(buffer, count)`` after the push.
    """
    import jax.numpy as jnp

    shifted = jnp.concatenate([buffer[1:], xn[None, :].astype(buffer.dtype)], axis=0)
    first = jnp.broadcast_to(xn.astype(buffer.dtype), buffer.shape)
    buffer = jnp.where(count == 0, first, shifted)
    return buffer, jnp.minimum(count + 1, 2**30)


def make_step(predict: Callable, normalizer) -> Callable:
    """The pure estimator step of a model and its training normalisation.

    Args:
      predict: ``predict(params, x [T, F]) -> y [Y]`` on a normalised window (`jaxglove.nn.Model`).
      normalizer: the run's `jaxglove.data.windows.Normalizer`.

    Returns:
      ``step(params, buffer [T, F], count [], sample [F]) -> (buffer, count, y [Y])``; ``sample``
      in physical units (the run's channel order), ``y`` in physical target units.
    """
    import jax.numpy as jnp

    x_mean = jnp.asarray(normalizer.x_mean, jnp.float32)
    x_std = jnp.asarray(normalizer.x_std, jnp.float32)
    y_mean = jnp.asarray(normalizer.y_mean, jnp.float32)
    y_std = jnp.asarray(normalizer.y_std, jnp.float32)

    def step(params, buffer, count, sample):
        xn = (jnp.asarray(sample, jnp.float32) - x_mean) / x_std
        buffer, count = window_push(buffer, count, xn)
        y = predict(params, buffer) * y_std + y_mean
        return buffer, count, y

    return step


# ----------------------------------------------------------------------------------------------------
# Streaming forward: the recurrent layers of consecutive windows in flight


class StreamState(NamedTuple):
    """State of `make_stream`'s step.

    Attributes:
      window: ``[T, F]`` the normalised window, oldest first (`window_push`).
      count: ``[]`` int32 samples pushed so far.
      pipe: per pipelined layer an `jaxglove.nn.LSTMState` of ``[T, H]`` arrays: row ``j`` is the
        state of the window that has consumed ``j`` of its ``T`` samples (row 0: the zero state of the
        window that starts with the next sample); ``()`` for a model without a pipelined form.
    """

    window: Any
    count: Any
    pipe: Any


def pipeline_advance(cell: Callable, layers: Sequence, states: Sequence, x, extras: Sequence | None = None):
    """Feeds one sample to the ``T`` windows in flight of a stacked recurrence.

    Every window of ``T`` samples runs its layers from the zero state (`jaxglove.nn.stacked_lstm`),
    so the window ending at sample ``k`` started at ``k - T + 1``; at sample ``k`` the windows
    ending at ``k .. k + T - 1`` have consumed ``T .. 1`` samples. Row ``j`` of each layer's state
    steps with ``x_k`` (one batched cell, ``[T, H] x [H, 4H]``: the weights are read once for all
    windows instead of once per time step); row ``T - 1`` has then consumed its ``T``-th sample and
    its top-layer output is the completed window's; the rows shift by one and a zero state enters
    row 0. Layer 1's input projection ``W_ih x_k`` is computed once for all rows. Each window sees
    exactly the cell updates of the whole-window forward, so the result equals it to float32
    round-off.

    Args:
      cell: ``cell(layer, state, x[, extra]) -> (state, h)`` of one unbatched step
        (`jaxglove.nn.lstm_cell`, `jaxglove.nn.bt_lstm_cell`).
      layers: the stacked layers' parameters, bottom first.
      states: per layer the in-flight `jaxglove.nn.LSTMState` (``[T, H]`` each).
      x: ``[F]`` the new sample (layer 1's input, shared by all rows).
      extras: per layer a ``[T]`` per-row extra cell input (the BT term), or None.

    Returns:
      ``(states, h)``: the states for the next sample and ``h [H]``, the top layer's last hidden
      state of the window that ends with ``x``.
    """
    import jax
    import jax.numpy as jnp

    new_states = []
    inp, axis = x, None
    for i, (layer, state) in enumerate(zip(layers, states)):
        args, axes = (layer, state, inp), (None, 0, axis)
        if extras is not None:
            args, axes = args + (extras[i],), axes + (0,)
        new, inp = jax.vmap(cell, in_axes=axes)(*args)
        new_states.append(new)
        axis = 0
    shifted = tuple(jax.tree.map(lambda a: jnp.concatenate([jnp.zeros_like(a[:1]), a[:-1]]), s) for s in new_states)
    return shifted, inp[-1]


def _pipe_lstm(cfg):
    from jaxglove.nn import dense, lstm_cell

    def forward(params, pipe, window):
        pipe, h = pipeline_advance(lstm_cell, params.lstm, pipe, window[-1])
        return pipe, dense(params.head, h)

    return (lambda params: params.lstm), forward


def _pipe_sata(cfg):
    import jax.numpy as jnp

    from jaxglove.nn import dense, lstm_cell, stiffness_aware_lstm, temporal_attention

    def forward(params, pipe, window):
        # The stiffness branch streams; the force LSTM reads s_hat of the whole window at every step,
        # so it runs over the window once s_hat is known (jaxglove.nn.sata_lstm).
        pipe, h = pipeline_advance(lstm_cell, params.stiffness.lstm, pipe, window[-1])
        s_hat = dense(params.stiffness.head, h)
        H_hat = stiffness_aware_lstm(params.force_lstm, window, s_hat, cfg.unroll, cfg.schedule)
        enhanced, _ = temporal_attention(params.attention, H_hat)
        return pipe, jnp.concatenate([dense(params.head, enhanced), s_hat])

    return (lambda params: params.stiffness.lstm), forward


def _pipe_bt(cfg):
    import jax.numpy as jnp

    from jaxglove.nn import bending_term, bt_lstm_cell, dense
    from jaxglove.nn.bt import rho

    def forward(params, pipe, window):
        # jaxglove.nn.bending_gradient per row: the window in row j takes its step j + 1, whose base
        # is (x_k - x_{k-1}) * (j + 1) / T, 0 at a window's first step.
        t, b = window.shape[0], cfg.bending_index
        steps = jnp.arange(1, t + 1, dtype=window.dtype)
        grad = jnp.where(steps == 1, 0.0, window[-1, b] - window[max(t - 2, 0), b])
        g = grad * steps / t
        bts = [bending_term(g, rho(layer), cfg.eps) for layer in params.layers]
        pipe, h = pipeline_advance(bt_lstm_cell, params.layers, pipe, window[-1], bts)
        return pipe, dense(params.head, h)

    return (lambda params: params.layers), forward


#: Models whose recurrent layers stream (`pipeline_advance`): name -> builder of
#: ``(layers(params), forward(params, pipe, window) -> (pipe, y))``.
PIPELINED = {"lstm": _pipe_lstm, "lstm_boa": _pipe_lstm, "sata_lstm": _pipe_sata, "bt_lstm": _pipe_bt}


class Stream(NamedTuple):
    """`make_stream`'s pure pair: ``init(params) -> StreamState`` and
    ``step(params, state, sample [F]) -> (state, y [Y])`` (``sample`` and ``y`` physical)."""

    init: Callable
    step: Callable


def make_stream(model, normalizer) -> Stream:
    """The streaming estimator of a model: one sample in, its window's estimate out.

    For the models of `PIPELINED` (``lstm``, ``lstm_boa``, ``sata_lstm``, ``bt_lstm``) the state
    also holds the recurrent layers of the ``T`` windows in flight (`pipeline_advance`), so each
    sample costs one batched cell step per layer instead of ``T`` sequential ones (SATA-LSTM: the
    stiffness branch; its force LSTM depends on the window's ``s_hat`` and runs over the window).
    Other models evaluate ``model.predict`` on the window. Warm-up as `window_push` (the first
    sample fills the window): the first step also fills the in-flight states as if the first sample
    had been repeated (``T - 1`` advances, once). The output equals ``model.predict`` on
    `StreamState.window` to float32 round-off.

    Args:
      model: a `jaxglove.nn.Model` (its ``config.window`` is ``T``).
      normalizer: the run's `jaxglove.data.windows.Normalizer`.

    Returns:
      A `Stream`.
    """
    import jax
    import jax.numpy as jnp

    from jaxglove.nn import LSTMState

    cfg = model.config
    t = int(getattr(cfg, "window", 1) or 1)
    nf = int(cfg.num_features)
    x_mean, x_std, y_mean, y_std = (
        jnp.asarray(v, jnp.float32) for v in (normalizer.x_mean, normalizer.x_std, normalizer.y_mean, normalizer.y_std)
    )
    if model.name in PIPELINED:
        layers_of, forward = PIPELINED[model.name](cfg)
    else:
        layers_of, forward = (lambda params: ()), (lambda params, pipe, window: (pipe, model.predict(params, window)))

    def zeros(params):
        return tuple(
            LSTMState(*(jnp.zeros((t, l.w_hh.shape[1]), jnp.float32) for _ in "hc")) for l in layers_of(params)
        )

    def init(params) -> StreamState:
        window, count = window_init(t, nf)
        return StreamState(window, count, zeros(params))

    def step(params, state: StreamState, sample):
        xn = (jnp.asarray(sample, jnp.float32) - x_mean) / x_std
        window, count = window_push(state.window, state.count, xn)

        def fill():
            return jax.lax.fori_loop(0, t - 1, lambda _, p: forward(params, p, window)[0], zeros(params))

        pipe = jax.lax.cond(state.count == 0, fill, lambda: state.pipe)
        pipe, y = forward(params, pipe, window)
        return StreamState(window, count, pipe), y * y_std + y_mean

    return Stream(init, step)


# ----------------------------------------------------------------------------------------------------
# Host wrappers (impure: device buffers, compiled executables)


class _Streaming:
    """Shared host side of `Estimator` and `ExportedEstimator`: the stream state and `update`.

    Subclasses set ``inputs``, ``targets``, ``window``, ``_zero_state() -> state`` (device arrays;
    the count is ``state[1]``) and ``_call(state, sample) -> (state, y)``.
    """

    inputs: tuple[str, ...]
    targets: tuple[str, ...]
    window: int
    _call: Callable
    _zero_state: Callable

    def reset(self) -> None:
        """Forgets every sample (the next one fills the window again)."""
        self._state = self._zero_state()
        self.last = None

    @property
    def count(self) -> int:
        """Samples received since the last reset."""
        return int(self._state[1])

    def update_all(self, sample: Sequence[float] | np.ndarray) -> np.ndarray:
        """Pushes one sample and returns the estimates of every target ``[Y]`` (physical units)."""
        x = np.asarray(sample, np.float32)
        if x.shape != (len(self.inputs),):
            raise JaxgloveError(
                f"a sample must have {len(self.inputs)} values ({', '.join(self.inputs)}), got shape {x.shape}"
            )
        self._state, y = self._call(self._state, x)
        self.last = np.asarray(y)
        return self.last

    def update(self, sample: Sequence[float] | np.ndarray) -> float:
        """Pushes one sample (the run's input channels, physical units, in `inputs` order) and returns
        the estimate of the first target (the fingertip force, N). Before ``T`` samples the window
        is padded with the first sample (see the module docstring)."""
        return float(self.update_all(sample)[0])

    def run(self, samples: np.ndarray) -> np.ndarray:
        """`update_all` over the rows of ``samples [S, F]``; returns ``[S, Y]``."""
        return np.stack([self.update_all(s) for s in np.asarray(samples, np.float32)])


def _load_stream_run(run_dir: Any, which: str, unroll: int | None = None, window: int | None = None):
    """`jaxglove.train.load_run` (or a loaded `Run`) with the model's ``unroll`` / ``window`` replaced."""
    import dataclasses

    import jax

    from jaxglove.train import Run, load_run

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
        from jaxglove.nn import get_model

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
        import jax

        model, params, normalizer, config = _load_stream_run(run_dir, which, unroll, window)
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


# ----------------------------------------------------------------------------------------------------
# Export


def export(run_dir: Any, out: str | Path, which: str = "best", platforms: Sequence[str] | None = None) -> Path:
    """Writes a deployment artifact of a run: the streaming step as a serialized `jax.export`.

    The parameters and the normalisation are constants of the exported function, so the artifact
    alone estimates (see the module docstring for the file format). Impure (writes ``out``).

    Args:
      run_dir: run directory (or a loaded `jaxglove.train.Run`).
      out: file to write (a zip archive; conventionally ``*.jgx``).
      which: checkpoint, ``"best"`` or ``"latest"``.
      platforms: `jax.export` platforms (default: this one, e.g. ``("cpu",)``).

    Returns:
      The path written.

    Raises:
      JaxgloveError: unreadable run, or ``out`` cannot be written.
    """
    import jax
    from jax import export as jexport

    model, params, normalizer, config = _load_stream_run(run_dir, which)
    stream = make_stream(model, normalizer)
    leaves, treedef = jax.tree.flatten(stream.init(params))

    def step(*args):
        state, y = stream.step(params, jax.tree.unflatten(treedef, args[:-1]), args[-1])
        return (*jax.tree.leaves(state), y)

    specs = [jax.ShapeDtypeStruct(l.shape, l.dtype) for l in leaves]
    kw = {} if platforms is None else {"platforms": tuple(platforms)}
    exp = jexport.export(jax.jit(step), **kw)(*specs, jax.ShapeDtypeStruct((len(config.inputs),), np.float32))
    units = {}
    if not isinstance(run_dir, tuple):
        try:
            units = json.loads((Path(run_dir) / "run.json").read_text()).get("units", {})
        except (OSError, ValueError):
            units = {}
    rate = None
    if not isinstance(run_dir, tuple):
        try:
            rate = json.loads((Path(run_dir) / "run.json").read_text()).get("dataset", {}).get("rate_hz")
        except (OSError, ValueError):
            rate = None
    meta = {
        "format": EXPORT_FORMAT,
        "format_version": EXPORT_FORMAT_VERSION,
        "jaxglove_version": __version__,
        "jax_version": jax.__version__,
        "model": model.name,
        "inputs": list(config.inputs),
        "units": units,
        "targets": list(model.targets),
        "window": int(getattr(model.config, "window", 1) or 1),
        "state": [{"shape": list(l.shape), "dtype": str(l.dtype)} for l in leaves],
        "rate_hz": rate,
        "normalizer": normalizer.to_dict(),
        "platforms": list(exp.platforms),
        "padding": "repeat_first",
    }
    out = Path(out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(out.name + ".tmp")
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_STORED) as z:
            z.writestr("meta.json", json.dumps(meta, indent=1) + "\n")
            z.writestr("step.jaxexport", bytes(exp.serialize()))
        os.replace(tmp, out)
    except OSError as err:
        raise JaxgloveError(f"{out}: cannot write ({err.strerror or err})") from None
    return out


class ExportedEstimator(_Streaming):
    """A streaming estimator loaded from an `export` artifact (no model or training code).

    Same ``update`` / ``update_all`` / ``reset`` / ``run`` as `Estimator`.

    Attributes:
      meta: the artifact's ``meta.json``.
      inputs, targets, window: from ``meta``.
      exported: the deserialized `jax.export.Exported`.
    """

    def __init__(self, meta: dict, exported: Any):
        import jax
        import jax.numpy as jnp

        self.meta = meta
        self.inputs = tuple(meta["inputs"])
        self.targets = tuple(meta["targets"])
        self.window = int(meta["window"])
        self.exported = exported
        # format 1 streamed the window alone: state (window [T, F] f32, count [] i32)
        spec = meta.get("state") or [
            {"shape": [self.window, len(self.inputs)], "dtype": "float32"},
            {"shape": [], "dtype": "int32"},
        ]
        self._zero_state = lambda: tuple(jnp.zeros(v["shape"], v["dtype"]) for v in spec)
        fn = jax.jit(exported.call)

        def call(state, x):
            out = fn(*state, x)
            return tuple(out[:-1]), out[-1]

        self._call = call
        self.reset()


def load_exported(path: str | Path) -> ExportedEstimator:
    """Loads an artifact written by `export` (``jaxglove export``).

    Imports only jax, numpy and this module: neither `jaxglove.nn` nor `jaxglove.train`.

    Args:
      path: the artifact.

    Returns:
      An `ExportedEstimator`.

    Raises:
      JaxgloveError: missing file, not a jaxglove export, unsupported version, corrupt payload.
    """
    from jax import export as jexport

    path = Path(path)
    if not path.is_file():
        raise JaxgloveError(f"{path}: no such export file")
    try:
        with zipfile.ZipFile(path) as z:
            meta = json.loads(z.read("meta.json"))
            blob = z.read("step.jaxexport")
    except (zipfile.BadZipFile, KeyError, ValueError, OSError) as err:
        raise JaxgloveError(f"{path}: not a jaxglove export ({type(err).__name__})") from None
    if not isinstance(meta, dict) or meta.get("format") != EXPORT_FORMAT:
        raise JaxgloveError(f"{path}: not a jaxglove export (format tag missing)")
    if meta.get("format_version") not in (1, EXPORT_FORMAT_VERSION):
        raise JaxgloveError(f"{path}: export format version {meta.get('format_version')} is not supported")
    for key in ("inputs", "targets", "window"):
        if key not in meta:
            raise JaxgloveError(f"{path}: corrupt export (no '{key}' in meta.json)")
    try:
        exported = jexport.deserialize(bytearray(blob))
    except Exception as err:  # noqa: BLE001 - flatbuffer / version errors of many types
        raise JaxgloveError(f"{path}: corrupt or incompatible jax.export payload ({type(err).__name__})") from None
    return ExportedEstimator(meta, exported)


# ----------------------------------------------------------------------------------------------------
# Latency


class Latency(NamedTuple):
    """Per-estimate wall times (ms): median, 99th percentile, mean, and the number of calls."""

    p50_ms: float
    p99_ms: float
    mean_ms: float
    n: int


def measure_latency(est: _Streaming, n: int = 2000, warmup: int = 200, seed: int = 0) -> Latency:
    """Times `update` call by call: a host sample in, a Python float out (what a control loop pays).

    Samples are drawn around the run's normalisation mean (random; the time does not depend on the
    values). Impure (clock).

    Args:
      est: an `Estimator` or `ExportedEstimator`.
      n: timed calls.
      warmup: untimed calls first.
      seed: sample draws.

    Returns:
      `Latency`.
    """
    rng = np.random.default_rng(seed)
    f = len(est.inputs)
    norm = getattr(est, "normalizer", None)
    if norm is not None:
        mean, std = np.asarray(norm.x_mean), np.asarray(norm.x_std)
    else:
        nd = est.meta.get("normalizer", {})
        mean = np.asarray(nd.get("x_mean", np.zeros(f)), np.float32)
        std = np.asarray(nd.get("x_std", np.ones(f)), np.float32)
    xs = (mean + std * rng.standard_normal((n + warmup, f))).astype(np.float32)
    for x in xs[:warmup]:
        est.update(x)
    times = np.empty(n)
    clock = time.perf_counter
    for i, x in enumerate(xs[warmup:]):
        t0 = clock()
        est.update(x)
        times[i] = clock() - t0
    ms = times * 1e3
    return Latency(float(np.percentile(ms, 50)), float(np.percentile(ms, 99)), float(ms.mean()), int(n))


__all__ = [
    "COMPILER_OPTIONS",
    "EXPORT_FORMAT",
    "Estimator",
    "ExportedEstimator",
    "Latency",
    "PAPER_SATA_T40_S",
    "PIPELINED",
    "SINGLE_THREAD_XLA_FLAGS",
    "Stream",
    "StreamState",
    "export",
    "load_exported",
    "make_step",
    "make_stream",
    "measure_latency",
    "pin_single_core",
    "pipeline_advance",
    "window_init",
    "window_push",
]


def cpu_name() -> str:
    """The CPU's model name from /proc/cpuinfo (``platform.processor()`` elsewhere)."""
    import platform

    name = platform.processor() or platform.machine()
    with contextlib.suppress(OSError):  # no /proc (not Linux): keep the platform's name
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    return name
