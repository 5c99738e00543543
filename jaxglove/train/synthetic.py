"""Hand-built datasets with a known answer, for tests and benchmarks of the training machinery.

The target is a fixed nonlinear function of *lagged* inputs, so a recurrent model with a long enough
window can learn it and a model of the last step alone cannot.
"""

from __future__ import annotations

import numpy as np

from jaxglove.data.dataset import Dataset, Trial


def synthetic_dataset(
    n_objects: int = 3,
    trials_per_object: int = 6,
    test_per_object: int = 2,
    length: int = 60,
    num_features: int = 7,
    rate_hz: float = 100.0,
    seed: int = 0,
    protocol: str = "sata",
    with_stiffness: bool = True,
    extra_splits: tuple[str, ...] = (),
    input_names: tuple[str, ...] | None = None,
) -> Dataset:
    """A dataset whose ``force`` is ``2 tanh(x0[t-3]) + 0.5 x1[t-5]^2 + 0.3 k`` (k: object constant).

    Args:
      n_objects: objects ``O1..On``, each with its own "stiffness" constant.
      trials_per_object: trials per object in the ``train`` split.
      test_per_object: trials per object in the ``test`` split (and in each of ``extra_splits``).
      length: samples per trial.
      num_features: input channels ``x0..x{F-1}`` (smoothed random walks).
      rate_hz: sampling rate.
      seed: numpy seed.
      protocol: the ``protocol`` field.
      with_stiffness: add a ``stiffness`` target (the object's constant, N/m scale).
      extra_splits: more splits (``daily``, ``repeat`` ...) with ``test_per_object`` trials each.
      input_names: channel names (default ``x0..x{F-1}``), e.g. a protocol's ``INPUTS``.
    """
    rng = np.random.default_rng(seed)
    xs, ys, trials = [], [], []
    names = tuple(input_names) if input_names else tuple(f"x{i}" for i in range(num_features))
    num_features = len(names)
    for o in range(n_objects):
        k = 1.0 + o
        for split, n in (
            ("train", trials_per_object),
            ("test", test_per_object),
            *((s, test_per_object) for s in extra_splits),
        ):
            for _ in range(n):
                w = rng.normal(size=(length + 8, num_features)).astype(np.float64)
                x = np.cumsum(w, axis=0) * 0.3
                x = x - x.mean(0)
                force = 2.0 * np.tanh(x[5:-3, 0]) + 0.5 * x[3:-5, 1] ** 2 + 0.3 * k
                x = x[8:]
                force = force[:length]
                cols = [force]
                if with_stiffness:
                    cols.append(np.full(length, 500.0 * k))
                xs.append(x)
                ys.append(np.stack(cols, axis=1))
                trials.append(Trial(f"O{o + 1}", split, {"stiffness": 500.0 * k}))
    x = np.concatenate(xs).astype(np.float32)
    y = np.concatenate(ys).astype(np.float32)
    lengths = [len(a) for a in xs]
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    time = np.concatenate([np.arange(n) / rate_hz for n in lengths])
    targets = ("force", "stiffness") if with_stiffness else ("force",)
    units = {**{n: "" for n in names}, "force": "N", "stiffness": "N/m"}
    return Dataset(
        protocol=protocol,
        rate_hz=rate_hz,
        input_names=names,
        target_names=targets,
        units=units,
        x=x,
        y=y,
        time=time,
        offsets=offsets,
        trials=tuple(trials),
        meta={
            "objects": {f"O{o + 1}": {"stiffness": 500.0 * (1 + o)} for o in range(n_objects)},
            "source": "synthetic",
        },
    )
