"""Peak host memory of a training run on a dataset the size of the full SATA protocol.

``python -m benchmarks.memory [--model sata_lstm] [--epochs 1] [--stride 1] [--data DIR] [--json OUT]``

Without ``--data`` the dataset is synthetic arrays of the full SATA protocol's shape: 7 objects x
(80 train + 20 test + 20 repeat) trials + 2 daily objects x 20 trials = 880 trials of 520 samples
(5.2 s at 100 Hz), 7 inputs, 2 targets (force, stiffness) -- the sizes of
``jaxglove.data.protocols.sata`` in full mode. The run is the real `jaxglove.train.train` with a run
directory (orbax checkpoints included) and the model's paper config (``configs/<model>.toml``).

The peak resident set size comes from ``resource.getrusage(RUSAGE_SELF).ru_maxrss`` (the whole
process: Python, jax/XLA runtime and compiler, data, checkpoints); the RSS after importing jax and
before building the data is reported too. The number of training windows only changes ``[W]`` int32
index arrays (windows are gathered inside jit, never materialised), so ``--stride`` > 1 shortens the
run without changing the memory picture much; both are printed.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import tempfile
import time
from pathlib import Path

FULL_SATA = {"objects": 7, "train": 80, "test": 20, "repeat": 20, "daily_objects": 2, "daily": 20, "length": 520}


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _current_rss_mb() -> float:
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * resource.getpagesize() / 2**20
    except OSError:
        return float("nan")


def full_sata_like(seed: int = 0):
    """Synthetic `Dataset` with the full SATA protocol's shape (see the module docstring)."""
    import numpy as np

    from jaxglove.data.dataset import Dataset, Trial

    s = FULL_SATA
    plan = []
    for o in range(s["objects"]):
        plan += (
            [(f"O{o + 1}", "train")] * s["train"]
            + [(f"O{o + 1}", "test")] * s["test"]
            + [(f"O{o + 1}", "repeat")] * s["repeat"]
        )
    for d in range(s["daily_objects"]):
        plan += [(f"D{d + 1}", "daily")] * s["daily"]
    n = len(plan) * s["length"]
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 7)).astype(np.float32)
    force = (np.tanh(x[:, 0]) + 0.3 * x[:, 1] ** 2).astype(np.float32)
    stiff = np.repeat(rng.uniform(500, 2000, len(plan)), s["length"]).astype(np.float32)
    y = np.stack([force, stiff], 1)
    offsets = np.arange(len(plan) + 1, dtype=np.int64) * s["length"]
    time_ = np.tile(np.arange(s["length"]) / 100.0, len(plan))
    names = ("ext_tension_middle", "ext_tension_index", "flex_tension", "encoder", "current", "d_encoder", "d_current")
    return Dataset(
        "sata",
        100.0,
        names,
        ("force", "stiffness"),
        {"force": "N", "stiffness": "N/m"},
        x,
        y,
        time_,
        offsets,
        tuple(Trial(o, sp, {}) for o, sp in plan),
        {"source": "synthetic-full-sata-shape"},
    )


def run(model: str = "sata_lstm", epochs: int = 1, stride: int = 1, data: str | None = None, seed: int = 0) -> dict:
    """Trains ``model`` for ``epochs`` on full-SATA-sized data; returns the memory figures (MB)."""
    import jax  # noqa: F401 - count the runtime in the baseline

    from jaxglove.config import CONFIG_DIR
    from jaxglove.train import train
    from jaxglove.train.config import load_config, to_dict

    base = _rss_mb()
    if data:
        from jaxglove.data import load

        ds = load(data)
    else:
        ds = full_sata_like(seed)
    after_data = _rss_mb()
    cfg = load_config(CONFIG_DIR / f"{model}.toml", [f"epochs={epochs}", f"stride={stride}"])
    opts = {k: v for k, v in to_dict(cfg).items() if k not in ("model", "epochs", "protocol")}
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        res = train(ds, model=cfg.model, epochs=cfg.epochs, protocol=cfg.protocol, run_dir=Path(tmp) / "run", **opts)
    wall = time.perf_counter() - t0
    from jaxglove.data import windows

    n_windows = len(windows.window_ends(ds.offsets, res.train_ids, int(cfg.model.get("window", 1)), stride))
    return {
        "model": model,
        "samples": int(ds.x.shape[0]),
        "trials": ds.num_trials,
        "train_windows": int(n_windows),
        "epochs": epochs,
        "stride": stride,
        "rss_after_import_mb": round(base, 1),
        "rss_after_data_mb": round(after_data, 1),
        "peak_rss_mb": round(_rss_mb(), 1),
        "rss_now_mb": round(_current_rss_mb(), 1),
        "train_wall_s": round(wall, 1),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", default="sata_lstm")
    p.add_argument("--epochs", type=int, default=1)
    p.add_argument("--stride", type=int, default=1)
    p.add_argument("--data", default=None, help="a dataset directory instead of the synthetic full-size one")
    p.add_argument("--json", default=None, metavar="OUT")
    args = p.parse_args(argv)
    row = run(args.model, args.epochs, args.stride, args.data)
    print(json.dumps(row, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps(row, indent=1) + "\n")
    ok = row["peak_rss_mb"] < 2048
    print(f"peak RSS {row['peak_rss_mb']:.0f} MB ({'under' if ok else 'OVER'} 2 GB)", file=sys.stderr)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
