"""What a training run is made of before its first step: optimiser, PRNG keys, window, prepared data.

`prepare` is the host preparation shared by `jaxglove.train.train` and the sweeps: it resolves a
`TrainConfig` against a dataset (model, channels, by-trial train/validation split, normalisation,
window ends). `optimizer` is the papers' Adam with L2 decay; `epoch_key` and `init_key` make every
epoch's randomness a pure function of the seed, so a resumed run repeats an uninterrupted one.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any, NamedTuple

import jax
import numpy as np
import optax

from jaxglove.data import windows
from jaxglove.data.dataset import Dataset
from jaxglove.errors import JaxgloveError
from jaxglove.train.config import TrainConfig


def optimizer(learning_rate: float = 1e-3, weight_decay: float = 1e-5) -> optax.GradientTransformation:
    """Adam with L2 weight decay applied as PyTorch's ``torch.optim.Adam(weight_decay=wd)`` does.

    PyTorch adds ``wd * param`` to the gradient *before* the moment estimates (an L2 penalty, not
    AdamW's decoupled decay), so the chain is::

        optax.chain(optax.add_decayed_weights(wd), optax.scale_by_adam(), optax.scale(-lr))

    with Adam's defaults ``b1 = 0.9, b2 = 0.999, eps = 1e-8`` (eps outside the square root).

    Args:
      learning_rate: step size (the papers: 1e-3).
      weight_decay: L2 coefficient (the papers: 1e-5).

    Returns:
      The `optax.GradientTransformation`.

    References:
      Kingma and Ba, Adam: a method for stochastic optimization, ICLR 2015; PyTorch ``torch.optim.Adam``.
    """
    return optax.chain(
        optax.add_decayed_weights(weight_decay),
        optax.scale_by_adam(b1=0.9, b2=0.999, eps=1e-8),
        optax.scale(-learning_rate),
    )


def window_of(model) -> int:
    """The model's window length ``T`` (1 for models without one, e.g. ``sgpn``)."""
    return int(getattr(model.config, "window", 1) or 1)


def epoch_key(seed: int, epoch: int) -> jax.Array:
    """The PRNG key of epoch ``epoch``: a pure function of ``(seed, epoch)``, so resumes are exact."""
    return jax.random.fold_in(jax.random.fold_in(jax.random.key(seed), 1), epoch)


def init_key(seed: int) -> jax.Array:
    """The PRNG key that initialises the parameters."""
    return jax.random.fold_in(jax.random.key(seed), 0)


class Prepared(NamedTuple):
    """A training config resolved against a dataset: model, channels, split, normalisation, windows."""

    cfg: TrainConfig  # fully resolved: channels named, model targets filled in
    net: Any
    window: int
    input_names: tuple[str, ...]
    x: np.ndarray  # [N, F] selected inputs (physical units)
    y: np.ndarray  # [N, Y] selected targets
    weights: tuple[float, ...]
    train_ids: np.ndarray
    val_ids: np.ndarray
    normalizer: windows.Normalizer
    train_ends: np.ndarray
    val_ends: np.ndarray
    val_weights: tuple[float, ...]


def prepare(cfg: TrainConfig, dataset: Dataset, label: str = "") -> Prepared:
    """The host steps of training before the first epoch (shared by ``train`` and the sweeps).

    Args:
      cfg: the training config.
      dataset: the data; its ``train`` trials are split into training and validation by trial.
      label: prefix of error messages (e.g. ``"member 3"``).

    Raises:
      JaxgloveError: protocol mismatch, missing channels, bad loss weights, no training windows.
    """
    where = f"{label}: " if label else ""
    if cfg.protocol != dataset.protocol:
        raise JaxgloveError(f"{where}config is for protocol '{cfg.protocol}' but the data is '{dataset.protocol}'")
    net = cfg.build_model()
    window = window_of(net)
    input_names = tuple(cfg.inputs) if cfg.inputs else dataset.input_names
    x_raw, y_raw = select_channels(dataset, input_names, net.targets)
    check_model_inputs(net, len(input_names), input_names)
    # The saved config is fully resolved: channels named, model targets filled in.
    model_table = dict(cfg.model)
    if "targets" in model_table and model_table["targets"] is None:
        model_table["targets"] = list(net.targets)
    cfg = dataclasses.replace(cfg, inputs=tuple(input_names), model=model_table)
    weights = tuple(float(v) for v in (cfg.loss_weights or net.loss_weights))
    if len(weights) != len(net.targets):
        raise JaxgloveError(
            f"{where}loss_weights has {len(weights)} values but model '{net.name}' has {len(net.targets)} targets"
        )
    val_weights = tuple(float(v) for v in cfg.val_weights) if cfg.val_weights else weights
    if len(val_weights) != len(net.targets) or not any(v > 0 for v in val_weights) or min(val_weights) < 0:
        raise JaxgloveError(
            f"{where}val_weights {list(val_weights)}: need {len(net.targets)} values >= 0, one of them > 0 "
            f"(targets {', '.join(net.targets)})"
        )
    train_all = dataset.trial_indices("train")
    if len(train_all) == 0:
        raise JaxgloveError("the dataset has no 'train' trials")
    objects = [t.object for t in dataset.trials]
    train_ids, val_ids = windows.split_train_val(objects, train_all, cfg.val_fraction, cfg.seed)
    normalizer = windows.Normalizer.fit(x_raw, y_raw, rows=trial_rows(dataset.offsets, train_ids))
    train_ends = windows.window_ends(dataset.offsets, train_ids, window, cfg.stride)
    val_ends = windows.window_ends(dataset.offsets, val_ids, window, cfg.stride)
    if len(train_ends) == 0:
        raise JaxgloveError(f"{where}no training window of length {window} fits in the training trials")
    return Prepared(
        cfg,
        net,
        window,
        input_names,
        x_raw,
        y_raw,
        weights,
        train_ids,
        val_ids,
        normalizer,
        train_ends,
        val_ends,
        val_weights,
    )


def select_channels(
    dataset: Dataset, inputs: Sequence[str] | None, targets: Sequence[str]
) -> tuple[np.ndarray, np.ndarray]:
    """``(x [N, F], y [N, Y])`` of the named input and target channels, in the given order.

    An input may name a target channel: ``configs/lstm_oracle.toml`` gives an LSTM the ``stiffness``
    target as its eighth input (a diagnostic of how much the stiffness value is worth).

    Raises:
      JaxgloveError: a channel the dataset lacks (named).
    """
    inputs = tuple(inputs) if inputs else dataset.input_names
    for name in inputs:
        if name not in dataset.input_names and name not in dataset.target_names:
            raise JaxgloveError(
                f"input channel '{name}' is not in this {dataset.protocol} dataset "
                f"(inputs: {', '.join(dataset.input_names)}; targets: {', '.join(dataset.target_names)})"
            )
    for name in targets:
        if name not in dataset.target_names:
            raise JaxgloveError(
                f"target channel '{name}' is not in this {dataset.protocol} dataset "
                f"(targets: {', '.join(dataset.target_names)})"
            )
    cols = [
        dataset.x[:, dataset.input_names.index(n)]
        if n in dataset.input_names
        else dataset.y[:, dataset.target_names.index(n)]
        for n in inputs
    ]
    yi = [dataset.target_names.index(n) for n in targets]
    x = np.stack(cols, axis=1) if cols else np.zeros((len(dataset.x), 0), np.float32)
    return np.ascontiguousarray(x, np.float32), np.ascontiguousarray(dataset.y[:, yi], np.float32)


def trial_rows(offsets: np.ndarray, trial_ids: Sequence[int]) -> np.ndarray:
    """All row indices of the given trials."""
    if len(trial_ids) == 0:
        return np.zeros((0,), np.int64)
    return np.concatenate([np.arange(offsets[i], offsets[i + 1]) for i in trial_ids])


def check_model_inputs(model, n_inputs: int, names: Sequence[str]) -> None:
    nf = getattr(model.config, "num_features", None)
    if nf is not None and nf != n_inputs:
        raise JaxgloveError(
            f"model '{model.name}' expects {nf} input channels (model.num_features) but {n_inputs} are "
            f"selected ({', '.join(names)}); set 'inputs' or 'model.num_features'"
        )
