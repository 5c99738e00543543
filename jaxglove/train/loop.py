"""`train`: one estimator trained (or fitted) on a dataset, written to an orbax run directory.

The impure host driver, in the spirit of brax's ``train(...)``: plain keyword arguments, a callback
for progress. It prepares the data (`jaxglove.train.setup.prepare`), runs the jitted epoch
(`jaxglove.train.epoch.make_epoch_fn`) in the shared epoch loop (`jaxglove.train.fit_epochs`),
writes checkpoints and ``metrics.jsonl``. The names of ``setup`` and ``epoch`` are importable from
here too.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxglove.data import windows
from jaxglove.data.dataset import Dataset
from jaxglove.errors import JaxgloveError
from jaxglove.train import checkpoint as ckpt
from jaxglove.train.config import TrainConfig
from jaxglove.train.driver import fit_epochs
from jaxglove.train.epoch import (
    _epoch_fn,
    _eval_fns,
    epoch_body,
    make_epoch_fn,
    make_eval_fn,
    pad_batches,
    predict_numpy,
    weighted_sq_error,
)
from jaxglove.train.setup import (
    Prepared,
    check_model_inputs,
    epoch_key,
    init_key,
    optimizer,
    prepare,
    select_channels,
    trial_rows,
    window_of,
)

ProgressFn = Callable[[int, dict], None]

__all__ = [
    "Prepared",
    "ProgressFn",
    "TrainResult",
    "TrainingDiverged",
    "check_model_inputs",
    "epoch_body",
    "epoch_key",
    "init_key",
    "make_epoch_fn",
    "make_eval_fn",
    "optimizer",
    "pad_batches",
    "predict_numpy",
    "prepare",
    "select_channels",
    "train",
    "trial_rows",
    "weighted_sq_error",
    "window_of",
]


class TrainingDiverged(JaxgloveError):
    """The training loss became NaN or infinite; the last good checkpoint is kept."""


# ----------------------------------------------------------------------------------------------------
# The driver (impure: files, host loop)


@dataclasses.dataclass
class TrainResult:
    """What `train` returns.

    Attributes:
      model: the `jaxglove.nn.Model`.
      params: parameters after the last epoch.
      best_params: parameters of the epoch with the lowest validation loss.
      best_epoch: that epoch (0-based).
      best_val_loss: its validation loss (normalised units).
      normalizer: the `jaxglove.data.windows.Normalizer` fitted on the training trials.
      config: the resolved `TrainConfig`.
      history: one dict per epoch run in this call (``epoch``, ``train_loss``, ``val_loss``, ``time_s``).
      train_ids, val_ids: trial indices used for training and validation.
      run_dir: where it was written (None: nowhere).
    """

    model: Any
    params: Any
    best_params: Any
    best_epoch: int
    best_val_loss: float
    normalizer: windows.Normalizer
    config: TrainConfig
    history: list
    train_ids: np.ndarray
    val_ids: np.ndarray
    run_dir: Path | None = None


def train(
    dataset: Dataset,
    *,
    model: dict | str,
    epochs: int,
    protocol: str = "",
    run_dir: str | Path | None = None,
    resume: bool = False,
    progress_fn: ProgressFn | None = None,
    **options: Any,
) -> TrainResult:
    """Trains (or fits) one estimator on the ``train`` split of ``dataset``. Impure host driver.

    Keyword arguments are the fields of `TrainConfig` (``batch_size``, ``learning_rate``,
    ``weight_decay``, ``seed``, ``inputs``, ``val_fraction``, ``stride``, ``noise_std``,
    ``loss_weights``, ``eval_batch_size``, ``checkpoint_every``, ``fit_max_windows``); ``model`` is the
    ``[model]`` table (``{"name": "lstm", "hidden_size": 64}``) or just a model name.

    The training trials are split by trial into training and validation (`split_train_val`,
    stratified by object); inputs and targets are standardised with statistics of the training trials.
    Each epoch is one call of the jitted scan of `make_epoch_fn`, then one batched validation pass; the
    epoch's key is ``fold_in(fold_in(key(seed), 1), epoch)``, so a resumed run repeats an uninterrupted
    one exactly. With ``run_dir`` every ``checkpoint_every`` epochs (and whenever the validation loss
    improves) an orbax checkpoint is written, the latest and the best kept, and a line is appended to
    ``run_dir/metrics.jsonl``.

    Non-gradient models (``lr``, ``rf``) are fitted once with ``model.fit`` on at most
    ``fit_max_windows`` training windows and saved as epoch 0.

    Args:
      dataset: the data (its ``train`` split is used).
      model: ``[model]`` table or name.
      epochs: number of epochs.
      protocol: expected ``dataset.protocol`` (empty: any).
      run_dir: run directory to write (None: keep everything in memory).
      resume: continue from the latest checkpoint in ``run_dir`` (starts afresh if there is none).
      progress_fn: called after every epoch as ``progress_fn(epoch, metrics)``.
      **options: further `TrainConfig` fields.

    Returns:
      A `TrainResult`.

    Raises:
      JaxgloveError: bad configuration, data without the model's channels or without training trials,
        a run directory that holds another run, `TrainingDiverged` on a NaN loss.
    """
    if isinstance(model, str):
        model = {"name": model}
    cfg = TrainConfig(protocol=protocol or dataset.protocol, epochs=epochs, model=dict(model), **options)
    (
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
    ) = prepare(cfg, dataset)

    run = None
    if run_dir is not None:
        run = ckpt.RunWriter(
            Path(run_dir),
            cfg,
            normalizer,
            input_names=input_names,
            target_names=net.targets,
            units={n: dataset.units.get(n, "") for n in (*input_names, *net.targets)},
            dataset_info={
                "protocol": dataset.protocol,
                "rate_hz": dataset.rate_hz,
                "train_ids": train_ids.tolist(),
                "val_ids": val_ids.tolist(),
            },
            resume=resume,
        )

    if not net.trainable:
        return _fit(
            net,
            cfg,
            dataset,
            x_raw,
            y_raw,
            normalizer,
            train_ends,
            val_ends,
            window,
            val_weights,
            run,
            train_ids,
            val_ids,
            progress_fn,
        )

    tx = optimizer(cfg.learning_rate, cfg.weight_decay)
    xn = jnp.asarray(normalizer.x(x_raw))
    yn = jnp.asarray(normalizer.y(y_raw))
    d_train_ends = jnp.asarray(train_ends, jnp.int32)
    val_b, val_m = pad_batches(val_ends, cfg.eval_batch_size)
    val_b, val_m = jnp.asarray(val_b), jnp.asarray(val_m)
    epoch_fn = _epoch_fn(
        net.name, net.config, cfg.learning_rate, cfg.weight_decay, cfg.batch_size, window, cfg.noise_std, weights
    )
    val_loss_fn, _ = _eval_fns(net.name, net.config, window, val_weights)

    start = 0
    best_val, best_epoch = math.inf, -1
    params = net.init(init_key(cfg.seed))
    opt_state = tx.init(params)
    if run is not None and run.resumed is not None:
        state, meta = run.resumed_state(params, opt_state)
        params, opt_state = state["params"], state["opt_state"]
        start = int(meta["epoch"]) + 1
        bv = meta.get("best_val_loss")
        best_val, best_epoch = (math.inf if bv is None else float(bv)), int(meta["best_epoch"])
    history = []
    best = {"params": None, "pending": None}  # pending: (epoch, params, opt_state, rec) of a best epoch not yet on disk

    def one_epoch(state, epoch):
        params, opt_state, loss = epoch_fn(*state, epoch_key(cfg.seed, epoch), xn, yn, d_train_ends)
        return (params, opt_state), loss

    def on_epoch(state, st):
        epoch = st.epoch
        if st.diverged >= 0:
            where = ""
            if run is not None and run.last_saved is not None:
                where = f"; the last good checkpoint (epoch {run.last_saved}) is kept in {run.run_dir}"
            raise TrainingDiverged(
                f"training diverged at epoch {epoch}: loss is {float(st.train_loss)} "
                f"(learning_rate={cfg.learning_rate}){where}"
            )
        params, opt_state = state
        rec = st.record()
        if st.improved:
            # Copies: the live buffers are donated to the next epoch.
            best["pending"] = (epoch, jax.tree.map(jnp.copy, params), jax.tree.map(jnp.copy, opt_state), rec)
            if run is None:
                best["params"] = best["pending"][1]
        if run is not None:
            # Log first: on resume, lines past the latest checkpoint are dropped.
            run.log(rec)
            if epoch == cfg.epochs - 1 or (epoch + 1) % cfg.checkpoint_every == 0:
                pending = best["pending"]
                if pending is not None and pending[0] != epoch:
                    run.save(pending[0], pending[1], pending[2], init_key(cfg.seed), pending[3])
                run.save(epoch, params, opt_state, init_key(cfg.seed), rec)
                best["pending"] = None
        history.append(rec)
        if progress_fn is not None:
            progress_fn(epoch, rec)

    val_fn = (lambda state: val_loss_fn(state[0], xn, yn, val_b, val_m)) if val_b.shape[0] else None
    fitted = fit_epochs(
        one_epoch,
        val_fn,
        (params, opt_state),
        epochs=cfg.epochs,
        start=start,
        best_val_loss=best_val,
        best_epoch=best_epoch,
        on_epoch=on_epoch,
    )
    (params, opt_state), best_val, best_epoch = fitted.state, float(fitted.best_val_loss), int(fitted.best_epoch)
    best_params = best["params"]
    if run is not None:
        best_params = run.best_params(params, opt_state)
        run.close()
    elif best_params is None:
        best_params = params
    return TrainResult(
        net,
        params,
        best_params,
        best_epoch,
        best_val,
        normalizer,
        cfg,
        history,
        train_ids,
        val_ids,
        None if run is None else run.run_dir,
    )


def _fit(
    net,
    cfg,
    dataset,
    x_raw,
    y_raw,
    normalizer,
    train_ends,
    val_ends,
    window,
    weights,
    run,
    train_ids,
    val_ids,
    progress_fn,
):
    """Fits a non-gradient model (``lr``, ``rf``) on (a seeded subsample of) the training windows."""
    if net.fit is None:
        raise JaxgloveError(f"model '{net.name}' is not trainable and has no fit()")
    t0 = time.perf_counter()
    rng = np.random.default_rng(cfg.seed)
    ends = train_ends
    if len(ends) > cfg.fit_max_windows:
        ends = np.sort(rng.choice(ends, cfg.fit_max_windows, replace=False))
    xn = np.asarray(normalizer.x(x_raw), np.float32)
    yn = np.asarray(normalizer.y(y_raw), np.float32)
    offs = np.arange(-window + 1, 1)
    xw = xn[ends[:, None] + offs[None, :]]  # [N, T, F]
    params = net.fit(xw, yn[ends])
    del xw
    w = np.asarray(weights, np.float32)
    val = math.nan
    if len(val_ends):
        pred = predict_numpy(net, params, xn, val_ends, window, cfg.eval_batch_size)
        val = float(np.mean(np.sum(w * (pred - yn[val_ends]) ** 2, axis=-1)))
    rec = {
        "epoch": 0,
        "train_loss": math.nan,
        "val_loss": val,
        "best_val_loss": val,
        "best_epoch": 0,
        "time_s": round(time.perf_counter() - t0, 4),
        "fit_windows": int(len(ends)),
    }
    if run is not None:
        run.save_fitted(params, rec)
        run.log(rec)
        run.close()
    if progress_fn is not None:
        progress_fn(0, rec)
    return TrainResult(
        net, params, params, 0, val, normalizer, cfg, [rec], train_ids, val_ids, None if run is None else run.run_dir
    )
