"""Streaming latency: one `jaxglove.realtime.Estimator.update` per sensor sample, on one CPU core.

``run(quick) -> rows``: for SATA-LSTM (T = 20, 40, 60) and BT-LSTM (T = 40) at the papers' sizes,
untrained parameters (a 1-epoch run on a tiny synthetic data set: the time does not depend on the
values), the median time per estimate in a fresh process pinned to one core with single-threaded XLA
(``jaxglove latency --json``). Peers:

* ``paper: SATA Titan RTX``: the SATA paper's reported 9.8 / 11.9 / 15.9 ms per estimate at
  T = 20 / 40 / 60 on a Titan RTX GPU (section IV.C), a constant reference, not re-measured;
* ``torch eager, 1 thread``: `benchmarks.torch_ref`'s PyTorch module on the same window, batch 1,
  ``torch.set_num_threads(1)``, in this process (when torch is installed).

``ratio = peer_s / jaxglove_s`` (above 1: jaxglove is faster).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PAPER_S = {20: 0.0098, 40: 0.0119, 60: 0.0159}  # SATA paper IV.C, Titan RTX, per estimate
BT_RATE_S = 1.0 / 125.0  # BT paper IV.G: 125 Hz on a laptop


def _row(name, device, j_s, peer, peer_s, note=""):
    return {
        "name": name,
        "device": device,
        "jaxglove_s": j_s,
        "peer": peer,
        "peer_s": peer_s,
        "ratio": (peer_s / j_s) if (peer_s and j_s) else None,
        "note": note,
    }


def _make_run(root: Path, model: dict) -> Path:
    from jaxglove.train import train
    from jaxglove.train.synthetic import synthetic_dataset

    nf = model.get("num_features", 8 if model["name"] == "bt_lstm" else 7)
    ds = synthetic_dataset(n_objects=2, trials_per_object=2, test_per_object=1, length=45, num_features=nf)
    run_dir = root / model["name"]
    train(ds, model=model, run_dir=run_dir, epochs=1, batch_size=16)
    return run_dir


def _latency(run_dir: Path, window: int, n: int) -> dict:
    cmd = [
        sys.executable,
        "-m",
        "jaxglove",
        "latency",
        str(run_dir),
        "--json",
        "--window",
        str(window),
        "-n",
        str(n),
        "--warmup",
        str(max(20, n // 10)),
    ]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


def _torch_s(run_dir: Path, window: int, n: int) -> float | None:
    try:
        import numpy as np
        import torch

        from benchmarks import torch_ref
    except Exception:  # noqa: BLE001 - no torch: no peer row
        return None
    from jaxglove.train import load_run

    model, params, _, _ = load_run(run_dir)
    torch.set_num_threads(1)
    mod = torch_ref.build(model.name, model.config).from_jax(params).eval()
    x = torch.from_numpy(
        np.random.default_rng(0).standard_normal((1, window, model.config.num_features), dtype=np.float32)
    )
    ts = []
    with torch.inference_mode():
        for i in range(n + 20):
            t0 = time.perf_counter()
            out = mod(x)
            torch_ref.outputs(model.name, out)[0, 0].item()
            if i >= 20:
                ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def run(quick: bool) -> list[dict]:
    from jaxglove.realtime import cpu_name

    n = 300 if quick else 3000
    cases = [
        ("sata_lstm", {"name": "sata_lstm"}, (40,) if quick else (20, 40, 60)),
        ("bt_lstm", {"name": "bt_lstm"}, (40,)),
    ]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, model, windows in cases:
            run_dir = _make_run(Path(tmp), model)
            for t in windows:
                lat = _latency(run_dir, t, n)
                j_s = lat["p50_ms"] / 1e3
                dev = f"cpu: {cpu_name()}, 1 core pinned (of {os.cpu_count()})"
                note = (
                    f"T={t}, p99 {lat['p99_ms']:.3f} ms, unroll {lat['unroll']}, compile {lat['compile_s']:.1f} s, "
                    f"load average {os.getloadavg()[0]:.1f}, untrained paper-size params"
                )
                if name == "sata_lstm" and t in PAPER_S:
                    rows.append(
                        _row(
                            f"latency/{name}/T{t}",
                            dev,
                            j_s,
                            "paper: SATA Titan RTX (reported, constant)",
                            PAPER_S[t],
                            note,
                        )
                    )
                if name == "bt_lstm":
                    rows.append(
                        _row(
                            f"latency/{name}/T{t}",
                            dev,
                            j_s,
                            "paper: BT 125 Hz laptop (reported period)",
                            BT_RATE_S,
                            note,
                        )
                    )
                t_s = _torch_s(run_dir, t, n // 3)
                if t_s is not None:
                    rows.append(
                        _row(f"latency_torch/{name}/T{t}", dev, j_s, "torch eager, 1 thread, batch 1", t_s, note)
                    )
    return rows


if __name__ == "__main__":
    print(json.dumps(run("--quick" in sys.argv), indent=1))
