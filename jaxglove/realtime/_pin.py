"""Pinning a process to one CPU core with single-threaded XLA (before jax is imported), and the CPU's name.

This module imports the standard library only: `pin_single_core` must run before jax is imported.
"""

from __future__ import annotations

import contextlib
import os
import platform
import sys

from jaxglove.errors import JaxgloveError

SINGLE_THREAD_XLA_FLAGS = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"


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


def cpu_name() -> str:
    """The CPU's model name from /proc/cpuinfo (``platform.processor()`` elsewhere)."""
    name = platform.processor() or platform.machine()
    with contextlib.suppress(OSError):  # no /proc (not Linux): keep the platform's name
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    return name
