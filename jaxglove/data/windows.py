"""Sliding windows, train/validation split by trial, and normalisation.

Windows are never materialised for a whole dataset: ``window_ends`` lists, for a set of trials, the
row index of every window's last step, and ``gather`` cuts the windows out of the concatenated
``[N, F]`` array inside jit. The target of a window is the target at its last step.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxglove.errors import JaxgloveError


def window_ends(offsets: np.ndarray, trial_ids: Sequence[int], window: int, stride: int = 1) -> np.ndarray:
    """Row indices of the last step of every full window inside the given trials.

    Args:
      offsets: ``[n_trials + 1]`` trial boundaries of the concatenated arrays.
      trial_ids: which trials to cut windows from.
      window: window length ``T`` in samples (>= 1).
      stride: step between consecutive windows of a trial (>= 1).

    Returns:
      ``[W]`` int64 row indices ``e`` such that rows ``e - T + 1 .. e`` lie in one trial.
    """
    if window < 1 or stride < 1:
        raise JaxgloveError(f"window ({window}) and stride ({stride}) must be >= 1")
    ends = [np.arange(offsets[i] + window - 1, offsets[i + 1], stride, dtype=np.int64) for i in trial_ids]
    return np.concatenate(ends) if ends else np.zeros((0,), np.int64)


def gather(x: jax.Array, ends: jax.Array, window: int) -> jax.Array:
    """Cuts windows ``x[e - T + 1 : e + 1]`` for every ``e`` in ``ends``; jit-able.

    Args:
      x: ``[N, F]`` concatenated trials.
      ends: ``[B]`` integer row indices from ``window_ends``.
      window: ``T`` (static).

    Returns:
      ``[B, T, F]`` windows.
    """
    f = x.shape[1]
    return jax.vmap(lambda e: jax.lax.dynamic_slice(x, (e - window + 1, 0), (window, f)))(ends)


def split_train_val(
    trial_objects: Sequence[str], trial_ids: Sequence[int], val_fraction: float, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """Splits trials (not windows) into training and validation, stratified by object.

    Each object keeps ``round(val_fraction * n)`` of its ``n`` trials for validation (at least one
    when ``val_fraction > 0`` and the object has two or more trials), so no trial contributes
    windows to both sets.

    Returns:
      ``(train_ids, val_ids)``, sorted int64 arrays of trial indices.
    """
    if not 0.0 <= val_fraction < 1.0:
        raise JaxgloveError(f"val_fraction must be in [0, 1), got {val_fraction}")
    rng = np.random.default_rng(seed)
    train, val = [], []
    by_obj: dict[str, list[int]] = {}
    for i in trial_ids:
        by_obj.setdefault(trial_objects[i], []).append(int(i))
    for obj in sorted(by_obj):
        ids = np.array(by_obj[obj])
        ids = ids[rng.permutation(len(ids))]
        n_val = int(round(val_fraction * len(ids)))
        if val_fraction > 0 and n_val == 0 and len(ids) >= 2:
            n_val = 1
        val.extend(ids[:n_val].tolist())
        train.extend(ids[n_val:].tolist())
    return np.array(sorted(train), np.int64), np.array(sorted(val), np.int64)


@struct.dataclass
class Normalizer:
    """Per-channel standardisation fitted on the training split only.

    Attributes:
      x_mean, x_std: ``[F]`` input statistics.
      y_mean, y_std: ``[Y]`` target statistics.
    """

    x_mean: jax.Array
    x_std: jax.Array
    y_mean: jax.Array
    y_std: jax.Array

    @classmethod
    def fit(cls, x: np.ndarray, y: np.ndarray, rows: np.ndarray | None = None, eps: float = 1e-8) -> Normalizer:
        """Fits mean and std on ``x[rows]``, ``y[rows]`` (all rows if None); constant channels get std 1."""
        xs = x if rows is None else x[rows]
        ys = y if rows is None else y[rows]
        if xs.shape[0] == 0:
            raise JaxgloveError("cannot fit normalisation on an empty training split")

        def stats(a):
            a = np.asarray(a, np.float64)
            m, s = a.mean(0), a.std(0)
            return m.astype(np.float32), np.where(s > eps, s, 1.0).astype(np.float32)

        xm, xsd = stats(xs)
        ym, ysd = stats(ys)
        return cls(jnp.asarray(xm), jnp.asarray(xsd), jnp.asarray(ym), jnp.asarray(ysd))

    def x(self, x):
        return (x - self.x_mean) / self.x_std

    def y(self, y):
        return (y - self.y_mean) / self.y_std

    def y_inverse(self, y_norm):
        return y_norm * self.y_std + self.y_mean

    def to_dict(self) -> dict:
        return {k: np.asarray(getattr(self, k)).tolist() for k in ("x_mean", "x_std", "y_mean", "y_std")}

    @classmethod
    def from_dict(cls, d: dict) -> Normalizer:
        return cls(**{k: jnp.asarray(np.asarray(d[k], np.float32)) for k in ("x_mean", "x_std", "y_mean", "y_std")})
