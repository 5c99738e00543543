"""Infer suite: batch-1 latency and batch-8192 throughput of each estimator against PyTorch.

jaxglove: ``jax.jit(jax.vmap(model.predict, (None, 0)))`` on ``[B, T, F]``. Peer: the
`benchmarks.torch_ref` module in ``eval()`` under ``torch.inference_mode()`` (cuDNN ``nn.LSTM`` on
GPU). Rows ``infer_b1/<model>`` (seconds per call, median of many calls) and
``infer_b8192/<model>`` (seconds per batch; the note gives windows per second).
"""

from __future__ import annotations

import sys
import time
import traceback
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.common import jax_sync, paired_median, row, torch_device, torch_sync
from benchmarks.train import MODELS, _models, knobs

BATCHES = (1, 8192)


def jax_predict(model: Any):
    """Jitted batched ``predict(params, x [B, T, F]) -> [B, Y]``."""
    return jax.jit(jax.vmap(model.predict, (None, 0)))


def bench_infer(model: Any, batch: int, quick: bool, seed: int = 0) -> dict:
    """The ``infer_b<batch>/<model>`` row."""
    import torch

    from benchmarks import torch_ref

    dev = torch_device()
    x = np.random.default_rng(seed).standard_normal(
        (batch, model.config.window, model.config.num_features), dtype=np.float32
    )
    params = model.init(jax.random.key(seed))
    module = torch_ref.build(model.name, model.config).from_jax(params).to(dev).eval()
    predict = jax_predict(model)
    xj = jnp.asarray(x)
    xt = torch.from_numpy(x).to(dev)

    def tfn():
        with torch.inference_mode():
            return module(xt)

    if batch == 1:
        repeats, min_time = (5, 0.1) if quick else (21, 0.3)
    else:
        repeats, min_time = (3, 0.0) if quick else (7, 0.5)
    warmup = 3 if batch == 1 else 1
    j_s, t_s = paired_median(
        (lambda: predict(params, xj), jax_sync),
        (tfn, lambda _: torch_sync(dev)),
        repeats=repeats,
        warmup=warmup,
        min_time=min_time,
    )
    note = f"B={batch}, T={model.config.window}, {knobs(model)}"
    if batch > 1:
        note += f"; jaxglove {batch / j_s:,.0f} windows/s, torch {batch / t_s:,.0f} windows/s"
    return row(f"infer_b{batch}/{model.name}", j_s, "torch eager (inference_mode)", t_s, note=note)


def run(quick: bool, models: tuple[str, ...] = MODELS, batches: tuple[int, ...] = BATCHES) -> list[dict]:
    """The infer suite's rows for each model and batch size."""
    rows = []
    for model in _models(models):
        for b in batches:
            t0 = time.perf_counter()
            try:
                r = bench_infer(model, b, quick)
            except Exception:  # noqa: BLE001 - one failing model does not lose the other rows
                print(f"[infer] {model.name} B={b} failed:\n{traceback.format_exc()}", file=sys.stderr)
                continue
            print(f"[infer] {r['name']}: {time.perf_counter() - t0:.0f} s wall", file=sys.stderr)
            rows.append(r)
    return rows
