"""Timing helpers shared by the benchmark suites: device names, synchronised medians, result rows.

Every suite times jaxglove and its peer in the same process, after warm-up, as the median of
repeats; ``ratio = peer_s / jaxglove_s`` (above 1: jaxglove is faster).
"""

from __future__ import annotations

import contextlib
import os
import statistics
import time
from collections.abc import Callable
from typing import Any

import jax

ROW_KEYS = ("name", "device", "jaxglove_s", "peer", "peer_s", "ratio")
_THREADS: list[int] = []  # set by `set_threads`; shown in `device_name`


def cpu_name() -> str:
    """``cpu: <model name> x<N> cores`` (the model name from `jaxglove.realtime.cpu_name`)."""
    from jaxglove.realtime import cpu_name as model_name

    n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return f"cpu: {model_name()} x{n} cores"


def device_name() -> str:
    """The device jax computes on by default: ``gpu: NVIDIA H100 80GB HBM3`` or `cpu_name`."""
    dev = jax.devices()[0]
    if dev.platform == "cpu":
        return cpu_name() + (f", {_THREADS[0]} thread(s)" if _THREADS else "")
    return f"{dev.platform}: {dev.device_kind}"


def torch_device() -> Any:
    """``torch.device("cuda")`` when CUDA is available, else cpu."""
    import torch

    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def torch_sync(device: Any = None) -> None:
    """Waits for queued CUDA work (no-op on cpu)."""
    import torch

    if torch.cuda.is_available() and (device is None or getattr(device, "type", "cuda") == "cuda"):
        torch.cuda.synchronize()


def jax_sync(x: Any) -> Any:
    """`jax.block_until_ready` on a pytree."""
    return jax.block_until_ready(x)


def median_time(
    fn: Callable[[], Any],
    sync: Callable[[Any], Any],
    repeats: int = 5,
    number: int = 1,
    warmup: int = 2,
    min_time: float = 0.0,
) -> float:
    """Median over ``repeats`` of the per-call wall time of ``fn`` (called ``number`` times per repeat).

    Args:
      fn: the work; its result is passed to ``sync`` before the clock stops.
      sync: blocks until the work is done (`jax_sync`, or ``lambda _: torch_sync()``).
      repeats: timed repeats; the median is returned.
      number: calls per repeat (for sub-millisecond work); only the last result is synchronised,
        the calls before it queue asynchronously as they would in a loop.
      warmup: untimed calls first (compilation, caches, cuDNN autotuning).
      min_time: raise ``number`` until one repeat takes at least this many seconds.

    Returns:
      Seconds per call.
    """
    for _ in range(warmup):
        sync(fn())
    number = _calibrate(fn, sync, min_time, number)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            out = fn()
        sync(out)
        times.append((time.perf_counter() - t0) / number)
    return statistics.median(times)


def _calibrate(fn: Callable[[], Any], sync: Callable[[Any], Any], min_time: float, number: int = 1) -> int:
    """Calls per repeat: ``number`` doubled until one repeat takes at least ``min_time`` seconds."""
    while min_time > 0:
        t0 = time.perf_counter()
        for _ in range(number):
            out = fn()
        sync(out)
        if time.perf_counter() - t0 >= min_time or number >= 1 << 20:
            break
        number *= 2
    return number


def paired_median(
    a: tuple[Callable[[], Any], Callable[[Any], Any]],
    b: tuple[Callable[[], Any], Callable[[Any], Any]],
    repeats: int = 5,
    warmup: int = 2,
    min_time: float = 0.0,
) -> tuple[float, float]:
    """Medians of two workloads timed in alternation (a, b, a, b, ...), seconds per call each.

    Alternating the repeats makes the ratio of the two robust to a machine whose load changes
    during the measurement (a shared CPU): both sides see the same conditions.

    Args:
      a, b: ``(fn, sync)`` pairs as in `median_time`.
      repeats: timed repeats of each.
      warmup: untimed calls of each first.
      min_time: each repeat calls its ``fn`` enough times to take at least this long.

    Returns:
      ``(seconds_a, seconds_b)``.
    """
    for fn, sync in (a, b):
        for _ in range(warmup):
            sync(fn())
    numbers = [_calibrate(fn, sync, min_time) for fn, sync in (a, b)]
    times: tuple[list[float], list[float]] = ([], [])
    for _ in range(repeats):
        for k, (fn, sync) in enumerate((a, b)):
            t0 = time.perf_counter()
            for _ in range(numbers[k]):
                out = fn()
            sync(out)
            times[k].append((time.perf_counter() - t0) / numbers[k])
    return statistics.median(times[0]), statistics.median(times[1])


def set_threads(n: int | None) -> None:
    """Limits both frameworks to ``n`` CPU threads (call before jax initialises its backend).

    jax: ``XLA_FLAGS=--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1`` for one
    thread (XLA CPU has no finer knob); torch: ``torch.set_num_threads(n)`` and
    ``set_num_interop_threads(1)``. ``None`` keeps each framework's default (all cores).
    """
    if n is None:
        return
    _THREADS[:] = [n]
    if n == 1:
        flags = os.environ.get("XLA_FLAGS", "")
        if "xla_cpu_multi_thread_eigen" not in flags:
            os.environ["XLA_FLAGS"] = (
                flags + " --xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
            ).strip()
    try:
        import torch

        torch.set_num_threads(n)
        with contextlib.suppress(RuntimeError):  # already set once in this process
            torch.set_num_interop_threads(1)
    except ImportError:
        return


def row(name: str, jaxglove_s: float, peer: str, peer_s: float | None, device: str | None = None, **extra) -> dict:
    """A result row; ``ratio = peer_s / jaxglove_s`` (None when the peer was not timed)."""
    ratio = None if peer_s is None or not jaxglove_s else peer_s / jaxglove_s
    r = {
        "name": name,
        "device": device or device_name(),
        "jaxglove_s": jaxglove_s,
        "peer": peer,
        "peer_s": peer_s,
        "ratio": ratio,
    }
    r.update(extra)
    return r


def fmt_s(s: float | None) -> str:
    """Seconds in a readable unit."""
    if s is None:
        return "-"
    if s < 1e-3:
        return f"{s * 1e6:.1f} us"
    if s < 1:
        return f"{s * 1e3:.2f} ms"
    return f"{s:.2f} s"


def markdown_table(rows: list[dict]) -> str:
    """The rows as a markdown table (name, jaxglove, peer, peer time, ratio, notes)."""
    lines = [
        "| name | device | jaxglove | peer | peer time | ratio (peer/jaxglove) | notes |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ratio = "-" if r.get("ratio") is None else f"{r['ratio']:.2f}x"
        lines.append(
            f"| {r['name']} | {r['device']} | {fmt_s(r['jaxglove_s'])} | {r['peer']} | "
            f"{fmt_s(r['peer_s'])} | {ratio} | {r.get('note', '')} |"
        )
    return "\n".join(lines)
