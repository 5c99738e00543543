"""``jaxglove latency``: time per streaming estimate of a run on one CPU core."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

_CHILD = "JAXGLOVE_LATENCY_CHILD"


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "latency",
        help="p50/p99 time per streaming estimate (jaxglove.realtime.Estimator.update) on one CPU core",
        description="Time Estimator.update (one sample in, one force estimate out, host to host) of a run "
        "directory, pinned to one CPU core with single-threaded XLA (os.sched_setaffinity and XLA_FLAGS="
        "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1, set before jax is imported; "
        "when jax is already loaded the measurement runs in a fresh process). Untrained runs (0-1 epochs) "
        "time the same as trained ones.",
    )
    p.add_argument("run_dir", metavar="RUN", help="run directory (jaxglove train)")
    p.add_argument("--window", type=int, default=None, metavar="T", help="window length T (default: the run's)")
    p.add_argument(
        "--unroll",
        type=int,
        default=0,
        metavar="K",
        help="lax.scan unroll of the recurrences that run over the window (default 0: fully unrolled; 1: as trained)",
    )
    p.add_argument("-n", "--samples", type=int, default=2000, help="timed estimates (default 2000)")
    p.add_argument("--warmup", type=int, default=200, help="untimed estimates first (default 200)")
    p.add_argument("--core", type=int, default=None, help="CPU core to pin to (default: the last allowed)")
    p.add_argument("--json", action="store_true", help='print {"p50_ms": ..., "p99_ms": ...} (and more keys)')
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from jaxglove.errors import JaxgloveError

    if "jax" in sys.modules and os.environ.get(_CHILD) != "1":
        # Flags and affinity must precede the jax import: measure in a fresh process.
        argv = [
            sys.executable,
            "-m",
            "jaxglove",
            "latency",
            args.run_dir,
            "--unroll",
            str(args.unroll),
            "-n",
            str(args.samples),
            "--warmup",
            str(args.warmup),
        ]
        if args.window is not None:
            argv += ["--window", str(args.window)]
        if args.core is not None:
            argv += ["--core", str(args.core)]
        if args.json:
            argv.append("--json")
        proc = subprocess.run(argv, env={**os.environ, _CHILD: "1"}, capture_output=True, text=True)
        sys.stdout.write(proc.stdout)
        if proc.returncode:
            msg = proc.stderr.strip().splitlines()
            raise JaxgloveError(msg[-1].removeprefix("jaxglove: error: ") if msg else "latency measurement failed")
        return 0
    from jaxglove import realtime

    core = realtime.pin_single_core(args.core) if "jax" not in sys.modules else None
    if args.samples < 1 or args.warmup < 0:
        raise JaxgloveError("--samples must be >= 1 and --warmup >= 0")
    est = realtime.Estimator(args.run_dir, unroll=args.unroll, window=args.window)
    lat = realtime.measure_latency(est, n=args.samples, warmup=args.warmup)
    res = {
        "p50_ms": lat.p50_ms,
        "p99_ms": lat.p99_ms,
        "mean_ms": lat.mean_ms,
        "n": lat.n,
        "model": est.model.name,
        "window": est.window,
        "unroll": getattr(est.model.config, "unroll", None),
        "compile_s": est.compile_s,
        "core": core,
        "cpu": realtime.cpu_name(),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
    }
    if args.json:
        print(json.dumps(res))
    else:
        print(
            f"{res['model']} T={res['window']}: p50 {lat.p50_ms:.3f} ms, p99 {lat.p99_ms:.3f} ms, mean "
            f"{lat.mean_ms:.3f} ms over {lat.n} estimates on core {core} ({res['cpu']})"
        )
    return 0
