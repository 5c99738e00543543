"""Training: the optimiser, one jitted ``lax.scan`` per epoch, validation, and the `train` driver.

The pure parts are `optimizer`, `make_epoch_fn` and `make_eval_fn`: functions of pytrees, compiled once
per model configuration and batch shape. `train` is the impure host driver (it reads the dataset,
writes checkpoints and ``metrics.jsonl``, and calls ``progress_fn``), in the spirit of brax's
``train(...)``: plain keyword arguments, a callback for progress.

Inside an epoch nothing leaves the device: the window-end indices of the training windows are permuted
with the epoch's key, reshaped to ``[steps, B]`` and scanned over; each step gathers its ``[B, T, F]``
windows from the normalised ``[N, F]`` trial arrays with `jaxglove.data.windows.gather` (no stride-1
copy of the dataset), takes one gradient step and carries ``(params, opt_state)``. Parameters and
optimiser state are donated to the epoch function. The loss comes back to the host once per epoch.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxglove.data import windows
from jaxglove.data.dataset import Dataset
from jaxglove.errors import JaxgloveError
from jaxglove.train.config import TrainConfig

ProgressFn = Callable[[int, dict], None]


class TrainingDiverged(JaxgloveError):
    """The training loss became NaN or infinite; the last good checkpoint is kept."""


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


def weighted_sq_error(pred: jax.Array, y: jax.Array, weights: jax.Array) -> jax.Array:
    """Per-window loss ``sum_j w_j (pred_j - y_j)^2`` for ``[B, Y]`` predictions; returns ``[B]``.

    The mean of this over a batch is the SATA paper's eq. (3) for ``sata_lstm`` (weights (1, 1) on the
    normalised force and stiffness) and plain MSE for single-target models.
    """
    return jnp.sum(weights * (pred - y) ** 2, axis=-1)


def epoch_key(seed: int, epoch: int) -> jax.Array:
    """The PRNG key of epoch ``epoch``: a pure function of ``(seed, epoch)``, so resumes are exact."""
    return jax.random.fold_in(jax.random.fold_in(jax.random.key(seed), 1), epoch)


def init_key(seed: int) -> jax.Array:
    """The PRNG key that initialises the parameters."""
    return jax.random.fold_in(jax.random.key(seed), 0)


@functools.lru_cache(maxsize=64)
def _epoch_fn(model_name, model_config, learning_rate, weight_decay, batch_size, window, noise_std, weights):
    from jaxglove.nn import get_model

    model = get_model(model_name, config=model_config)
    return make_epoch_fn(model, optimizer(learning_rate, weight_decay), batch_size, window, noise_std, weights)


def epoch_body(model, batch_size: int, window: int, noise: bool) -> Callable:
    """The unjitted epoch shared by ``make_epoch_fn`` and the sweeps (hyperparameters traceable).

    Returns ``epoch(params, opt_state, key, x, y, ends, tx, weights, noise_std, norm=None) ->
    (params, opt_state, loss)``: the windows ending at ``ends [W]`` are shuffled with ``key``, the
    last minibatch is padded (cyclically) and masked, each step gathers ``[B, T, F]`` windows from
    ``x [N, F]``, standardises them with ``norm`` (a `windows.Normalizer`; None: ``x`` and ``y`` are
    normalised already), adds ``noise_std``-scaled Gaussian noise when ``noise`` (static), and takes
    one step of ``tx``. ``loss`` is the mean training loss over the epoch's windows.
    """
    predict = jax.vmap(model.predict, in_axes=(None, 0))

    def loss_fn(params, xb, yb, mask, w):
        per = weighted_sq_error(predict(params, xb), yb, w.astype(yb.dtype))
        return jnp.sum(per * mask) / jnp.maximum(jnp.sum(mask), 1.0)

    grad_fn = jax.value_and_grad(loss_fn)

    def epoch(params, opt_state, key, x, y, ends, tx, weights, noise_std, norm=None):
        n = ends.shape[0]
        steps = -(-n // batch_size)
        pad = steps * batch_size - n
        k_perm, k_noise = jax.random.split(key)
        perm = jax.random.permutation(k_perm, n)
        # Cyclic padding: a batch larger than the epoch repeats windows, masked out of the loss.
        perm = jnp.concatenate([perm, perm[jnp.arange(pad) % n]])
        idx = ends[perm].reshape(steps, batch_size)
        mask = (jnp.arange(steps * batch_size) < n).astype(y.dtype).reshape(steps, batch_size)
        noise_keys = jax.random.split(k_noise, steps)

        def step(carry, inp):
            params, opt_state = carry
            e, m, k = inp
            xb = windows.gather(x, e, window)
            yb = y[e]
            if norm is not None:
                xb = (xb - norm.x_mean) / norm.x_std
                yb = (yb - norm.y_mean) / norm.y_std
            if noise:
                xb = xb + noise_std * jax.random.normal(k, xb.shape, xb.dtype)
            loss, grads = grad_fn(params, xb, yb, m, weights)
            updates, opt_state = tx.update(grads, opt_state, params)
            params = optax.apply_updates(params, updates)
            return (params, opt_state), loss * jnp.sum(m)

        (params, opt_state), losses = jax.lax.scan(step, (params, opt_state), (idx, mask, noise_keys))
        return params, opt_state, jnp.sum(losses) / n

    return epoch


def make_epoch_fn(
    model, tx: optax.GradientTransformation, batch_size: int, window: int, noise_std: float, weights: Sequence[float]
) -> Callable:
    """One epoch as one jitted ``lax.scan`` over shuffled minibatches.

    The returned function is ``epoch(params, opt_state, key, x, y, ends) -> (params, opt_state, loss)``
    with ``x [N, F]`` and ``y [N, Y]`` normalised trial arrays, ``ends [W]`` the training windows'
    last rows, and ``loss`` the mean training loss over the epoch's windows. The windows are shuffled
    with ``key``; the last, partial minibatch is padded and masked so that every window is used once
    per epoch (as PyTorch's ``DataLoader(shuffle=True, drop_last=False)``). ``params`` and
    ``opt_state`` are donated.

    Args:
      model: a trainable `jaxglove.nn.Model`.
      tx: the optimiser (`optimizer`).
      batch_size: ``B``.
      window: ``T``.
      noise_std: std of Gaussian noise added to the normalised input windows (0: none).
      weights: per-target loss weights.
    """
    body = epoch_body(model, batch_size, window, noise_std > 0)
    w = jnp.asarray(weights, jnp.float32)

    def epoch(params, opt_state, key, x, y, ends):
        return body(params, opt_state, key, x, y, ends, tx, w, noise_std)

    return jax.jit(epoch, donate_argnums=(0, 1))


def pad_batches(ends: np.ndarray, batch_size: int) -> tuple[np.ndarray, np.ndarray]:
    """Pads ``ends [W]`` to ``[nb, batch]`` (repeating the first end) with a 0/1 validity mask."""
    ends = np.asarray(ends, np.int64)
    n = ends.shape[0]
    if n == 0:
        return np.zeros((0, batch_size), np.int32), np.zeros((0, batch_size), np.float32)
    batch_size = min(batch_size, n)
    nb = -(-n // batch_size)
    padded = np.full(nb * batch_size, ends[0], np.int64)
    padded[:n] = ends
    mask = (np.arange(nb * batch_size) < n).astype(np.float32)
    return padded.reshape(nb, batch_size).astype(np.int32), mask.reshape(nb, batch_size)


@functools.lru_cache(maxsize=64)
def _eval_fns(model_name, model_config, window, weights):
    from jaxglove.nn import get_model

    return make_eval_fn(get_model(model_name, config=model_config), window, weights)


def make_eval_fn(model, window: int, weights: Sequence[float]) -> tuple[Callable, Callable]:
    """Jitted batched validation loss and prediction.

    Returns:
      ``(loss_fn, predict_fn)``: ``loss_fn(params, x, y, ends [nb, b], mask [nb, b]) -> mean loss``
      (the training loss, unweighted by batch) and ``predict_fn(params, x, ends [nb, b]) ->
      [nb, b, Y]`` normalised predictions; both ``lax.map`` over the batches.
    """
    w = jnp.asarray(weights, jnp.float32)
    predict = jax.vmap(model.predict, in_axes=(None, 0))

    @jax.jit
    def predict_fn(params, x, ends):
        return jax.lax.map(lambda e: predict(params, windows.gather(x, e, window)), ends)

    @jax.jit
    def loss_fn(params, x, y, ends, mask):
        def one(args):
            e, m = args
            per = weighted_sq_error(predict(params, windows.gather(x, e, window)), y[e], w.astype(y.dtype))
            return jnp.sum(per * m)

        return jnp.sum(jax.lax.map(one, (ends, mask))) / jnp.maximum(jnp.sum(mask), 1.0)

    return loss_fn, predict_fn


# ----------------------------------------------------------------------------------------------------
# Data preparation (host)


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
    from jaxglove.train import checkpoint as ckpt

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
    best_params = None
    if run is not None and run.resumed is not None:
        state, meta = run.resumed_state(params, opt_state)
        params, opt_state = state["params"], state["opt_state"]
        start = int(meta["epoch"]) + 1
        bv = meta.get("best_val_loss")
        best_val, best_epoch = (math.inf if bv is None else float(bv)), int(meta["best_epoch"])
    history = []
    pending = None  # (epoch, params, opt_state, rec) of a best epoch not yet on disk
    for epoch in range(start, cfg.epochs):
        t0 = time.perf_counter()
        params, opt_state, loss = epoch_fn(params, opt_state, epoch_key(cfg.seed, epoch), xn, yn, d_train_ends)
        loss = float(loss)
        val = float(val_loss_fn(params, xn, yn, val_b, val_m)) if val_b.shape[0] else loss
        if not (math.isfinite(loss) and math.isfinite(val)):
            where = ""
            if run is not None and run.last_saved is not None:
                where = f"; the last good checkpoint (epoch {run.last_saved}) is kept in {run.run_dir}"
            raise TrainingDiverged(
                f"training diverged at epoch {epoch}: loss is {loss} (learning_rate={cfg.learning_rate}){where}"
            )
        improved = val < best_val
        if improved:
            best_val, best_epoch = val, epoch
        rec = {
            "epoch": epoch,
            "train_loss": loss,
            "val_loss": val,
            "best_val_loss": best_val,
            "best_epoch": best_epoch,
            "time_s": round(time.perf_counter() - t0, 4),
        }
        if improved:
            # Copies: the live buffers are donated to the next epoch.
            pending = (epoch, jax.tree.map(jnp.copy, params), jax.tree.map(jnp.copy, opt_state), rec)
            if run is None:
                best_params = pending[1]
        if run is not None:
            # Log first: on resume, lines past the latest checkpoint are dropped.
            run.log(rec)
            if epoch == cfg.epochs - 1 or (epoch + 1) % cfg.checkpoint_every == 0:
                if pending is not None and pending[0] != epoch:
                    run.save(pending[0], pending[1], pending[2], init_key(cfg.seed), pending[3])
                run.save(epoch, params, opt_state, init_key(cfg.seed), rec)
                pending = None
        history.append(rec)
        if progress_fn is not None:
            progress_fn(epoch, rec)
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


def predict_numpy(net, params, xn: np.ndarray, ends: np.ndarray, window: int, batch_size: int = 1024) -> np.ndarray:
    """Normalised predictions ``[W, Y]`` for the windows ending at ``ends`` (any model, host loop).

    Trainable models use the jitted batched `make_eval_fn`; fitted models (``lr``, ``rf``) call
    ``predict`` on materialised windows a batch at a time.
    """
    ends = np.asarray(ends, np.int64)
    if len(ends) == 0:
        return np.zeros((0, len(net.targets)), np.float32)
    if net.trainable:
        _, pred_fn = _eval_fns(net.name, net.config, window, tuple(net.loss_weights))
        b, m = pad_batches(ends, batch_size)
        out = np.asarray(pred_fn(params, jnp.asarray(xn), jnp.asarray(b)))
        return out.reshape(-1, out.shape[-1])[: len(ends)]
    offs = np.arange(-window + 1, 1)
    outs = []
    batch = max(batch_size, 4096)
    for i in range(0, len(ends), batch):
        e = ends[i : i + batch]
        xw = xn[e[:, None] + offs[None, :]]
        outs.append(
            np.asarray(
                jax.vmap(net.predict, (None, 0))(params, xw) if _jittable(params) else _batched_predict(net, params, xw)
            )
        )
    return np.concatenate(outs).astype(np.float32)


def _jittable(params) -> bool:
    return all(hasattr(l, "shape") for l in jax.tree.leaves(params))


def _batched_predict(net, params, xw):
    try:
        return net.predict(params, xw)  # a fitted model may accept a batch directly
    except Exception:  # noqa: BLE001 - fall back to one window at a time
        return np.stack([np.asarray(net.predict(params, w)) for w in xw])
