"""Loading a run directory, estimating with it, and evaluating it on a dataset split.

`load_run` rebuilds ``(model, params, normalizer, config)`` from a run directory alone; `predict`
returns per-window estimates in physical units; `evaluate` computes the papers' metrics and
breakdowns (see `jaxglove.train.metrics` for the definitions).

Windows are cut at stride 1 from every trial of the split; a window's estimate is compared with the
target at its last step, so the first ``T - 1`` samples of each trial are not evaluated.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from jaxglove.data import windows
from jaxglove.data.dataset import Dataset
from jaxglove.errors import JaxgloveError
from jaxglove.train import metrics as M
from jaxglove.train.checkpoint import read_run_config, read_run_json, restore_params
from jaxglove.train.config import TrainConfig
from jaxglove.train.loop import predict_numpy
from jaxglove.train.setup import select_channels

WORST_TRIALS = 5
BENDING_CHANNEL = "flex_bending"  # the BT paper's x^(7): sheath bending of the flexion wire


class Run(NamedTuple):
    """A trained estimator rebuilt from its run directory.

    Attributes:
      model: the `jaxglove.nn.Model`.
      params: its parameters (best validation checkpoint, unless asked otherwise).
      normalizer: the training-set `Normalizer` of the model's input and target channels.
      config: the resolved `TrainConfig` (``config.inputs`` names the input channels in order).
    """

    model: Any
    params: Any
    normalizer: windows.Normalizer
    config: TrainConfig


def load_run(run_dir: str | Path, which: str = "best") -> Run:
    """Rebuilds a trained model from a run directory written by ``jaxglove train``.

    Args:
      run_dir: the run directory.
      which: ``"best"`` (lowest validation loss) or ``"latest"`` checkpoint.

    Returns:
      `Run` ``(model, params, normalizer, config)``.

    Raises:
      JaxgloveError: not a run directory, corrupt or foreign files, a checkpoint of another model.

    Examples:
      >>> model, params, normalizer, config = load_run("runs/sata_lstm")  # doctest: +SKIP
    """
    if which not in ("best", "latest"):
        raise JaxgloveError(f"which must be 'best' or 'latest', got {which!r}")
    run_dir = Path(run_dir)
    info = read_run_json(run_dir)
    config = read_run_config(run_dir)
    if config.model_name != info["model"]:
        raise JaxgloveError(
            f"{run_dir}: run.json is for model '{info['model']}' but config.json for '{config.model_name}'"
        )
    model = config.build_model()
    params, meta = restore_params(run_dir, model, which)
    if meta.get("model") != config.model_name:
        raise JaxgloveError(f"{run_dir}: the checkpoint is of model '{meta.get('model')}', not '{config.model_name}'")
    try:
        normalizer = windows.Normalizer.from_dict(info["normalizer"])
    except (KeyError, TypeError, ValueError) as err:
        raise JaxgloveError(f"{run_dir}: corrupt normalisation in run.json ({err})") from None
    if normalizer.x_mean.shape != (len(info["inputs"]),) or normalizer.y_mean.shape != (len(model.targets),):
        raise JaxgloveError(f"{run_dir}: normalisation does not match the model's channels")
    if config.inputs is None:
        import dataclasses

        config = dataclasses.replace(config, inputs=tuple(info["inputs"]))
    return Run(model, params, normalizer, config)


class Predictions(NamedTuple):
    """Per-window estimates of one run on some trials, in physical units.

    Attributes:
      ends: ``[W]`` dataset row of each window's last step.
      trial: ``[W]`` trial index of each window.
      y_true: ``[W, Y]`` targets at the last step.
      y_pred: ``[W, Y]`` estimates.
      target_names: the ``Y`` channels.
    """

    ends: np.ndarray
    trial: np.ndarray
    y_true: np.ndarray
    y_pred: np.ndarray
    target_names: tuple[str, ...]


def _window(model) -> int:
    return int(getattr(model.config, "window", 1) or 1)


def predict(run: Run | tuple, dataset: Dataset, trial_ids: Sequence[int], batch_size: int = 1024) -> Predictions:
    """Estimates every stride-1 window of the given trials with a loaded run.

    Args:
      run: `load_run`'s result (or the same 4-tuple).
      dataset: data with the run's input (and target) channels.
      trial_ids: which trials.
      batch_size: windows per jitted batch.

    Returns:
      `Predictions` in physical units.
    """
    model, params, normalizer, config = run
    window = _window(model)
    x, y = select_channels(dataset, config.inputs, model.targets)
    if x.shape[1] != normalizer.x_mean.shape[0]:
        raise JaxgloveError("the dataset's channels do not match the run's normalisation")
    ends = windows.window_ends(dataset.offsets, list(trial_ids), window, 1)
    trial = np.searchsorted(dataset.offsets, ends, side="right") - 1
    xn = np.asarray(normalizer.x(x), np.float32)
    pred_n = predict_numpy(model, params, xn, ends, window, batch_size)
    y_pred = np.asarray(normalizer.y_inverse(pred_n), np.float64)
    return Predictions(ends, trial.astype(np.int64), y[ends].astype(np.float64), y_pred, tuple(model.targets))


def evaluate(
    run_dir: str | Path | Run,
    dataset: Dataset,
    split: str = "test",
    *,
    mape_min: float = M.MAPE_MIN_ABS,
    contact_force: float = M.CONTACT_FORCE_N,
    worst: int = WORST_TRIALS,
    extremes_k: int = 5000,
) -> dict:
    """Evaluates a run on one split of a dataset; every number in physical units.

    Args:
      run_dir: a run directory or a loaded `Run`.
      dataset: the data.
      split: which split (``test``, ``daily``, ``repeat``, ``dynamic``, ``train``).
      mape_min: samples with ``|y| < mape_min`` are left out of MAPE.
      contact_force: a window is in contact when its force target at the last sample is above this (N).
      worst: how many worst trials to list.
      extremes_k: windows in the smallest/largest cumulative bending change sets (BT IV.E).

    Returns:
      A JSON-ready dict: ``rmse``, ``mae``, ``mape`` of the first target (force; for ``sgpn`` of all
      position channels), ``unit``, ``targets`` (per target channel), ``per_object``,
      ``per_force_range``, ``per_angle_range`` and ``bending_change`` (when the data have
      ``flex_bending``), ``worst_trials``, ``fingertips`` (SGPN Table 2) for position models, and
      ``stiffness`` (`metrics.stiffness_metrics`: on all and on the in-contact windows) for models
      that estimate the ``stiffness`` target beside the ``force``.

    Raises:
      JaxgloveError: no trials in the split, missing channels, an unreadable run.
    """
    run = run_dir if isinstance(run_dir, Run) else load_run(run_dir)
    model = run.model
    ids = dataset.trial_indices(split)
    if len(ids) == 0:
        raise JaxgloveError(
            f"the dataset has no '{split}' trials (splits: {', '.join(sorted({t.split for t in dataset.trials}))})"
        )
    p = predict(run, dataset, ids, run.config.eval_batch_size)
    if len(p.ends) == 0:
        raise JaxgloveError(f"no window of length {_window(model)} fits in the '{split}' trials")
    names = p.target_names
    position_model = any(n.endswith("_tip_x") for n in names)
    units = {n: dataset.units.get(n, "") for n in names}
    out: dict[str, Any] = {
        "model": model.name,
        "split": split,
        "n_windows": int(len(p.ends)),
        "n_trials": int(len(ids)),
        "mape_min_abs": mape_min,
    }
    if position_model:
        head = M.regression_metrics(p.y_true, p.y_pred, mape_min)
        out["unit"] = units[names[0]]
    else:
        head = M.regression_metrics(p.y_true[:, 0], p.y_pred[:, 0], mape_min)
        out["unit"] = units[names[0]]
    out.update({k: head[k] for k in ("rmse", "mae", "mape")})
    out["abs_error_std"] = M._f(np.std(np.abs(p.y_pred[:, 0] - p.y_true[:, 0])))
    out["targets"] = {n: M.regression_metrics(p.y_true[:, j], p.y_pred[:, j], mape_min) for j, n in enumerate(names)}
    objects = np.array([dataset.trials[i].object for i in p.trial])
    err0 = p.y_pred[:, 0] - p.y_true[:, 0]
    if position_model:
        e = np.sqrt(np.mean((p.y_pred - p.y_true) ** 2, axis=1))
        out["per_object"] = {
            o: {
                "rmse": M.rmse(np.sqrt(np.mean((p.y_pred - p.y_true)[objects == o] ** 2, axis=1))),
                "n": int(np.sum(objects == o)),
            }
            for o in sorted(set(objects.tolist()))
        }
        scale = 1000.0 if units.get(names[0]) == "m" else 1.0
        out["fingertips"] = M.fingertip_metrics(names, p.y_true, p.y_pred, scale)
        out["fingertip_unit"] = "mm" if scale == 1000.0 else units.get(names[0])
        per_trial_err = e
    else:
        out["per_object"] = M.group_metrics(objects, p.y_true[:, 0], p.y_pred[:, 0], mape_min)
        out["per_force_range"] = M.force_ranges(p.y_true[:, 0], p.y_pred[:, 0])
        per_trial_err = err0
        for j, n in enumerate(names[1:], start=1):
            out[f"per_object_{n}"] = M.group_metrics(objects, p.y_true[:, j], p.y_pred[:, j], mape_min)
        if names[0] == "force" and "stiffness" in names:
            j = names.index("stiffness")
            contact = M.contact_mask(p.y_true[:, 0], contact_force)
            out["stiffness"] = M.stiffness_metrics(objects, p.y_true[:, j], p.y_pred[:, j], contact, contact_force)
        if BENDING_CHANNEL in dataset.input_names:
            bend = dataset.channel(BENDING_CHANNEL)
            unit = dataset.units.get(BENDING_CHANNEL) or "rad"  # datasets are SI: radians unless marked
            to_deg = 1.0 if unit in ("deg", "degree", "degrees") else 180.0 / math.pi
            out["per_angle_range"] = M.angle_ranges(bend[p.ends] * to_deg, err0)
            w = _window(model)
            if w > 1:
                wins = bend[p.ends[:, None] + np.arange(-w + 1, 1)[None, :]]
                k = min(extremes_k, len(p.ends) // 2)
                out["bending_change"] = M.extremes_rmse(M.cumulative_change(wins), err0, k)
                out["bending_change"]["unit"] = unit
    tr = []
    for i in ids:
        m = p.trial == i
        if np.any(m):
            tr.append(
                {
                    "trial": int(i),
                    "object": dataset.trials[i].object,
                    "rmse": M.rmse(per_trial_err[m]),
                    "n": int(np.sum(m)),
                }
            )
    tr.sort(key=lambda d: -(d["rmse"] or 0.0))
    out["worst_trials"] = tr[:worst]
    return out
