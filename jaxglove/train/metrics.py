"""Error metrics of the three papers, as pure numpy functions of true and estimated values.

All inputs are in physical units (de-normalised); every function returns plain floats, lists and dicts
that ``json.dumps`` accepts. Conventions:

* RMSE and MAE are over every evaluated sample (window) of a split.
* MAPE excludes samples whose true value is small: ``|y| < MAPE_MIN_ABS`` (0.5 N by default; the
  unloaded glove reads about 0 N, where a percentage error is meaningless). The threshold is a
  parameter of `regression_metrics` and of ``jaxglove evaluate --mape-min``.
* Force ranges are 1 N bins of the true force (``[0, 1), [1, 2), ...``); bending-angle ranges are
  36 degree bins of the flexion sheath bending at the window's last step, as the BT paper's Fig. 6(b)
  (``[0, 36), ..., [324, 360)`` and one bin above 360 degrees).
* Stiffness (SATA Sec. IV-B), for models with a ``stiffness`` output: MAE, RMSE and both as % of
  the mean true stiffness, per object, on all windows and on the *in-contact* windows: those whose
  last sample has a force target above ``CONTACT_FORCE_N`` (0.2 N, four times the simulated FSR's
  noise floor; a real log has the same channel). A window before contact cannot know the object.
* Seeds: `summary` gives mean, sample std (``ddof = 1``; None for one value), min and max.
* SGPN (its Table 2): per fingertip (the ``*_tip_{x,y,z}`` point of each finger) the maximum and the
  RMS of the Euclidean position error over the split, the trajectory's extent ``||p_max - p_min||``
  (largest distance between two true positions of that fingertip) and ``NRMSE = RMSE / extent``, %.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

MAPE_MIN_ABS = 0.5
CONTACT_FORCE_N = 0.2
FORCE_BIN = 1.0
ANGLE_BIN_DEG = 36.0
ANGLE_MAX_DEG = 360.0
FINGERS = ("thumb", "index", "middle", "ring", "pinky")


def _f(v) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def rmse(err: np.ndarray) -> float | None:
    """Root mean squared error of an error array (None if empty)."""
    err = np.asarray(err, np.float64)
    return _f(np.sqrt(np.mean(err**2))) if err.size else None


def mae(err: np.ndarray) -> float | None:
    """Mean absolute error (None if empty)."""
    err = np.asarray(err, np.float64)
    return _f(np.mean(np.abs(err))) if err.size else None


def mape(y_true: np.ndarray, y_pred: np.ndarray, min_abs: float = MAPE_MIN_ABS) -> float | None:
    """Mean absolute percentage error (%) over the samples with ``|y_true| >= min_abs``.

    Returns None when no sample is large enough.
    """
    y_true = np.asarray(y_true, np.float64)
    y_pred = np.asarray(y_pred, np.float64)
    keep = np.abs(y_true) >= min_abs
    if not np.any(keep):
        return None
    return _f(100.0 * np.mean(np.abs(y_pred[keep] - y_true[keep]) / np.abs(y_true[keep])))


def regression_metrics(y_true: np.ndarray, y_pred: np.ndarray, min_abs: float = MAPE_MIN_ABS) -> dict:
    """``{rmse, mae, mape, n, n_mape}`` of one channel (or of all values of several, flattened)."""
    y_true = np.asarray(y_true, np.float64).ravel()
    y_pred = np.asarray(y_pred, np.float64).ravel()
    err = y_pred - y_true
    return {
        "rmse": rmse(err),
        "mae": mae(err),
        "mape": mape(y_true, y_pred, min_abs),
        "n": int(err.size),
        "n_mape": int(np.sum(np.abs(y_true) >= min_abs)),
    }


def contact_mask(force: np.ndarray, threshold: float = CONTACT_FORCE_N) -> np.ndarray:
    """``[W]`` bool: the windows whose force target at the last sample is above ``threshold`` (N)."""
    return np.asarray(force, np.float64) > threshold


def relative_metrics(y_true: np.ndarray, y_pred: np.ndarray) -> dict:
    """``{mae, rmse, mae_pct, rmse_pct, n}``: errors and the errors in % of ``mean(|y_true|)``.

    The SATA paper's "within 7.1 %" (Sec. IV-B) is ``rmse_pct`` of its worst object: 67.368 N/m of 950 N/m.
    """
    y_true = np.asarray(y_true, np.float64).ravel()
    err = np.asarray(y_pred, np.float64).ravel() - y_true
    scale = float(np.mean(np.abs(y_true))) if y_true.size else 0.0
    m, r = mae(err), rmse(err)
    pct = lambda v: _f(100.0 * v / scale) if v is not None and scale > 0 else None
    return {"mae": m, "rmse": r, "mae_pct": pct(m), "rmse_pct": pct(r), "n": int(err.size)}


def stiffness_metrics(
    groups: Sequence, k_true: np.ndarray, k_pred: np.ndarray, in_contact: np.ndarray, threshold: float
) -> dict:
    """Stiffness errors on all windows and on the in-contact windows, pooled and per group (object).

    Args:
      groups: ``[W]`` object of each window.
      k_true, k_pred: ``[W]`` true and estimated stiffness (N/m).
      in_contact: ``[W]`` bool, `contact_mask` of the windows' force targets.
      threshold: the force threshold (N) that made ``in_contact``, recorded as ``contact_force_n``.

    Returns:
      ``{"contact_force_n", "all": {...}, "in_contact": {...}}``, each `relative_metrics` with
      ``per_object`` (sorted labels; an object without in-contact windows has ``n`` 0 and None errors).
    """
    groups = np.asarray(groups)
    k_true = np.asarray(k_true, np.float64)
    k_pred = np.asarray(k_pred, np.float64)
    mask = np.asarray(in_contact, bool)
    labels = sorted(set(groups.tolist()))

    def block(keep):
        out = relative_metrics(k_true[keep], k_pred[keep])
        out["per_object"] = {
            str(g): relative_metrics(k_true[keep & (groups == g)], k_pred[keep & (groups == g)]) for g in labels
        }
        return out

    return {"contact_force_n": float(threshold), "all": block(np.ones_like(mask)), "in_contact": block(mask)}


def summary(values: Sequence) -> dict:
    """``{mean, std, min, max, n}`` of the non-None numbers (std with ``ddof = 1``, None below 2 values).

    All None (or empty): every statistic None and ``n`` 0.
    """
    v = np.asarray([x for x in values if x is not None], np.float64)
    if v.size == 0:
        return {"mean": None, "std": None, "min": None, "max": None, "n": 0}
    return {
        "mean": _f(np.mean(v)),
        "std": _f(np.std(v, ddof=1)) if v.size > 1 else None,
        "min": _f(np.min(v)),
        "max": _f(np.max(v)),
        "n": int(v.size),
    }


def group_metrics(groups: Sequence, y_true: np.ndarray, y_pred: np.ndarray, min_abs: float = MAPE_MIN_ABS) -> dict:
    """`regression_metrics` per group label (e.g. object), labels in sorted order."""
    groups = np.asarray(groups)
    return {
        str(g): regression_metrics(y_true[groups == g], y_pred[groups == g], min_abs)
        for g in sorted(set(groups.tolist()))
    }


def binned_rmse(values: np.ndarray, err: np.ndarray, edges: Sequence[float]) -> list[dict]:
    """RMSE of ``err`` in bins ``[edges[i], edges[i+1])`` of ``values`` (empty bins: rmse None)."""
    values = np.asarray(values, np.float64)
    err = np.asarray(err, np.float64)
    out = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = (values >= lo) & (values < hi)
        out.append(
            {
                "lo": _f(lo) if math.isfinite(lo) else None,
                "hi": _f(hi) if math.isfinite(hi) else None,
                "rmse": rmse(err[m]),
                "n": int(np.sum(m)),
            }
        )
    return out


def force_ranges(y_true: np.ndarray, y_pred: np.ndarray, width: float = FORCE_BIN) -> list[dict]:
    """RMSE per range of true force, bins of ``width`` from ``floor(min)`` to past the maximum (BT Fig. 6(c))."""
    y_true = np.asarray(y_true, np.float64)
    if y_true.size == 0:
        return []
    lo = math.floor(min(0.0, y_true.min()) / width) * width
    hi = (math.floor(y_true.max() / width) + 1) * width
    edges = np.arange(lo, hi + width / 2, width)
    return binned_rmse(y_true, np.asarray(y_pred) - y_true, edges.tolist())


def angle_ranges(
    angle_deg: np.ndarray, err: np.ndarray, width: float = ANGLE_BIN_DEG, top: float = ANGLE_MAX_DEG
) -> list[dict]:
    """RMSE per bending-angle range (degrees) at the windows' last step (BT Fig. 6(b)); one bin above ``top``."""
    edges = [*np.arange(0.0, top + width / 2, width).tolist(), math.inf]
    angle = np.asarray(angle_deg, np.float64)
    edges[0] = min(0.0, float(angle.min())) if angle.size else 0.0
    return binned_rmse(angle, err, edges)


def cumulative_change(windows_channel: np.ndarray) -> np.ndarray:
    """``sum_{t=2}^T |x_t - x_{t-1}|`` per window for ``[W, T]`` values of one channel (BT IV.E)."""
    w = np.asarray(windows_channel, np.float64)
    return np.sum(np.abs(np.diff(w, axis=1)), axis=1)


def extremes_rmse(score: np.ndarray, err: np.ndarray, k: int) -> dict:
    """RMSE of the ``k`` windows with the smallest and the ``k`` with the largest ``score``."""
    order = np.argsort(np.asarray(score), kind="stable")
    k = int(min(k, len(order)))
    return {
        "k": k,
        "smallest": rmse(np.asarray(err)[order[:k]]),
        "largest": rmse(np.asarray(err)[order[len(order) - k :]]),
    }


def trajectory_extent(points: np.ndarray, max_points: int = 4000) -> float:
    """``||p_max - p_min||``: the largest distance between two of ``points [n, 3]``.

    Computed exactly for up to ``max_points`` points (evenly subsampled beyond that).
    """
    p = np.asarray(points, np.float64)
    if len(p) > max_points:
        p = p[np.linspace(0, len(p) - 1, max_points).astype(int)]
    if len(p) < 2:
        return 0.0
    best = 0.0
    for i in range(0, len(p), 512):
        d = np.linalg.norm(p[i : i + 512, None, :] - p[None, :, :], axis=-1)
        best = max(best, float(d.max()))
    return best


def fingertip_metrics(target_names: Sequence[str], y_true: np.ndarray, y_pred: np.ndarray, scale: float = 1.0) -> dict:
    """The SGPN paper's Table 2: per fingertip max error, RMSE, trajectory extent and NRMSE.

    Args:
      target_names: the position channels (``{finger}_tip_{x,y,z}`` must be among them).
      y_true, y_pred: ``[W, Y]`` positions.
      scale: factor to the reported unit (1000 for metres to millimetres).

    Returns:
      ``{finger: {max_error, rmse, distance, nrmse}, ..., "average": {...}}``; errors and distances in
      the scaled unit, NRMSE in %. Empty if the channels are missing.
    """
    names = list(target_names)
    out = {}
    for finger in FINGERS:
        cols = [f"{finger}_tip_{a}" for a in "xyz"]
        if not all(c in names for c in cols):
            continue
        idx = [names.index(c) for c in cols]
        t = np.asarray(y_true, np.float64)[:, idx] * scale
        p = np.asarray(y_pred, np.float64)[:, idx] * scale
        e = np.linalg.norm(p - t, axis=1)
        r = float(np.sqrt(np.mean(e**2)))
        dist = trajectory_extent(t)
        out[finger] = {
            "max_error": _f(e.max()),
            "rmse": _f(r),
            "distance": _f(dist),
            "nrmse": _f(100.0 * r / dist) if dist > 0 else None,
        }
    if out:
        keys = ("max_error", "rmse", "distance", "nrmse")
        out["average"] = {k: _f(np.mean([v[k] for v in out.values() if v[k] is not None])) for k in keys}
    return out
