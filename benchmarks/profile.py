"""Where a benchmark program's device time goes: per-kernel totals from a `jax.profiler` trace.

``python -m benchmarks.profile infer sata_lstm [--batch 8192]``, ``train sata_lstm`` (one B = 32 step)
or ``sweep`` (one epoch of the 32-member sweep of `benchmarks.sweep`), with the speed knobs of the
environment (`benchmarks.train.knob_overrides`). Prints, per call of the program: wall time, the
number of device kernels, their summed time ("busy"; ``busy / wall`` well below 1 is a launch-bound
program), and the kernels with the largest total time. The trace is read with
``jax.profiler.ProfileData`` (device planes ``/device:GPU:N``); on a CPU there are no device kernels
and the table is empty.
"""

from __future__ import annotations

import argparse
import collections
import glob
import json
import tempfile
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.common import jax_sync


def kernel_profile(fn: Callable[[], Any], calls: int = 5, top: int = 15) -> dict:
    """Device kernels of ``calls`` calls of ``fn`` (warmed up first), aggregated by kernel name.

    Returns:
      ``{"wall_s", "busy_s", "kernels"}`` per call and ``"top"``: ``[name, count per call, total s per
      call]`` for the ``top`` kernels by total time.
    """
    jax_sync(fn())
    jax_sync(fn())
    tot: dict[str, float] = collections.defaultdict(float)
    cnt: dict[str, int] = collections.defaultdict(int)
    with tempfile.TemporaryDirectory() as d:
        with jax.profiler.trace(d):
            t0 = time.perf_counter()
            for _ in range(calls):
                jax_sync(fn())
            wall = (time.perf_counter() - t0) / calls
        (path,) = glob.glob(f"{d}/**/*.xplane.pb", recursive=True)
        data = jax.profiler.ProfileData.from_file(path)
        for plane in data.planes:
            if not plane.name.startswith("/device:"):
                continue
            for line in plane.lines:
                # "XLA Ops" / "XLA Modules" lines repeat the stream's kernels as HLO ops and programs.
                if not line.name.startswith("Stream"):
                    continue
                for ev in line.events:
                    tot[ev.name] += ev.duration_ns * 1e-9
                    cnt[ev.name] += 1
    busy = sum(tot.values()) / calls
    order = sorted(tot, key=tot.get, reverse=True)[:top]
    return {
        "wall_s": wall,
        "busy_s": busy,
        "kernels": sum(cnt.values()) / calls,
        "top": [[k[:90], cnt[k] / calls, tot[k] / calls] for k in order],
    }


def _infer(name: str, batch: int) -> Callable[[], Any]:
    from benchmarks.infer import jax_predict
    from benchmarks.train import _models

    (model,) = _models((name,))
    params = model.init(jax.random.key(0))
    x = jnp.asarray(
        np.random.default_rng(0).standard_normal(
            (batch, model.config.window, model.config.num_features), dtype=np.float32
        )
    )
    predict = jax_predict(model)

    def call():
        return predict(params, x)

    call.hlo = lambda: predict.lower(params, x).compile().as_text()
    return call


def _train(name: str) -> Callable[[], Any]:
    from benchmarks.train import BATCH, _models, jax_train_step, optimizer

    (model,) = _models((name,))
    params = model.init(jax.random.key(0))
    c = model.config
    rng = np.random.default_rng(0)
    x = jnp.asarray(rng.standard_normal((BATCH, c.window, c.num_features), dtype=np.float32))
    n_out = len(model.loss_weights)
    y = jnp.asarray(rng.standard_normal((BATCH, n_out), dtype=np.float32))
    step = jax_train_step(model)
    state = {"p": params, "o": optimizer().init(params)}

    def call():
        state["p"], state["o"], loss = step(state["p"], state["o"], x, y)
        return loss

    return call


def _sweep() -> Callable[[], Any]:
    from benchmarks.sweep import _setup, sweep_epoch_fn

    ds, ends, nz, model, seeds, lrs, Hyper, Norm, *_ = _setup(32, 100, 64)
    return sweep_epoch_fn(ds, ends, nz, model, seeds, lrs, Hyper, Norm)[0]


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("program", choices=("infer", "train", "sweep"))
    ap.add_argument("model", nargs="?", default="sata_lstm")
    ap.add_argument("--batch", type=int, default=8192, help="infer: batch size")
    ap.add_argument("--calls", type=int, default=5)
    ap.add_argument("--json", default=None, help="also write the result here")
    ap.add_argument("--hlo", default=None, help="infer: write the compiled program's HLO text here")
    args = ap.parse_args(argv)
    fn = {"infer": lambda: _infer(args.model, args.batch), "train": lambda: _train(args.model), "sweep": _sweep}[
        args.program
    ]()
    out = {
        "program": args.program,
        "model": args.model,
        "device": str(jax.devices()[0].device_kind),
        **kernel_profile(fn, args.calls),
    }
    print(
        f"{args.program} {args.model}: wall {out['wall_s'] * 1e3:.3f} ms, busy {out['busy_s'] * 1e3:.3f} ms, "
        f"{out['kernels']:.0f} kernels per call"
    )
    for name, n, s in out["top"]:
        print(f"  {s * 1e3:9.3f} ms  {n:7.0f}x  {name}")
    if args.hlo and hasattr(fn, "hlo"):
        with open(args.hlo, "w") as f:
            f.write(fn.hlo())
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    main()
