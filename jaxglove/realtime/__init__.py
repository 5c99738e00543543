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
training code (only jax, numpy and ``realtime._artifact``, which documents the file format).

Latency (`measure_latency`, ``jaxglove latency``): wall time per `Estimator.update`, host sample in,
Python float out, on one CPU core. Pinning must happen before jax is imported: `pin_single_core` sets
the process affinity to one core (``os.sched_setaffinity``) and
``XLA_FLAGS=--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1`` (single-threaded
Eigen and XLA intra-op pools); the CLI runs the measurement in a fresh process when jax is already
loaded.

Modules: ``_pin`` (core pinning, standard library only), ``_window`` (window buffer, whole-window
step), ``_stream`` (streaming forms), ``_host`` and ``_estimator`` (`Estimator`), ``_artifact``
(`load_exported`), ``_export`` (`export`), ``_latency``. Only ``_pin`` and ``_latency`` are imported
with the package; the others (they import jax) on first use of one of their names, so that
`pin_single_core` can run before jax is imported.

References:
  SATA-LSTM paper, section IV.C (computation time per estimate at T = 20, 40, 60 on a Titan RTX:
  9.8, 11.9, 15.9 ms); BT-LSTM paper, section IV.G (estimation at 125 Hz on a laptop).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from jaxglove.realtime._latency import PAPER_SATA_T40_S as PAPER_SATA_T40_S
from jaxglove.realtime._latency import Latency as Latency
from jaxglove.realtime._latency import measure_latency as measure_latency
from jaxglove.realtime._pin import SINGLE_THREAD_XLA_FLAGS as SINGLE_THREAD_XLA_FLAGS
from jaxglove.realtime._pin import cpu_name as cpu_name
from jaxglove.realtime._pin import pin_single_core as pin_single_core

if TYPE_CHECKING:
    from jaxglove.realtime._artifact import EXPORT_FORMAT as EXPORT_FORMAT
    from jaxglove.realtime._artifact import EXPORT_FORMAT_VERSION as EXPORT_FORMAT_VERSION
    from jaxglove.realtime._artifact import ExportedEstimator as ExportedEstimator
    from jaxglove.realtime._artifact import load_exported as load_exported
    from jaxglove.realtime._estimator import COMPILER_OPTIONS as COMPILER_OPTIONS
    from jaxglove.realtime._estimator import Estimator as Estimator
    from jaxglove.realtime._estimator import load_stream_run as load_stream_run
    from jaxglove.realtime._export import export as export
    from jaxglove.realtime._stream import PIPELINED as PIPELINED
    from jaxglove.realtime._stream import Stream as Stream
    from jaxglove.realtime._stream import StreamState as StreamState
    from jaxglove.realtime._stream import make_stream as make_stream
    from jaxglove.realtime._stream import pipeline_advance as pipeline_advance
    from jaxglove.realtime._window import make_step as make_step
    from jaxglove.realtime._window import window_init as window_init
    from jaxglove.realtime._window import window_push as window_push

#: Names of the modules that import jax, loaded on first use (see the module docstring).
_LAZY = {
    "make_step": "_window",
    "window_init": "_window",
    "window_push": "_window",
    "PIPELINED": "_stream",
    "Stream": "_stream",
    "StreamState": "_stream",
    "make_stream": "_stream",
    "pipeline_advance": "_stream",
    "COMPILER_OPTIONS": "_estimator",
    "Estimator": "_estimator",
    "load_stream_run": "_estimator",
    "EXPORT_FORMAT": "_artifact",
    "EXPORT_FORMAT_VERSION": "_artifact",
    "ExportedEstimator": "_artifact",
    "load_exported": "_artifact",
    "export": "_export",
}


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)


__all__ = [
    "COMPILER_OPTIONS",
    "EXPORT_FORMAT",
    "EXPORT_FORMAT_VERSION",
    "PAPER_SATA_T40_S",
    "PIPELINED",
    "SINGLE_THREAD_XLA_FLAGS",
    "Estimator",
    "ExportedEstimator",
    "Latency",
    "Stream",
    "StreamState",
    "cpu_name",
    "export",
    "load_exported",
    "load_stream_run",
    "make_step",
    "make_stream",
    "measure_latency",
    "pin_single_core",
    "pipeline_advance",
    "window_init",
    "window_push",
]
