"""Latency of the streaming estimators: wall time per `update`, host sample in, Python float out."""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

from jaxglove.realtime._host import _Streaming

#: The SATA paper's reported time per estimate at T = 40 on a Titan RTX GPU (s), section IV.C.
PAPER_SATA_T40_S = 0.0119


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
