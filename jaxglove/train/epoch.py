"""The pure parts of training: the loss, one epoch as one jitted ``lax.scan``, batched evaluation.

Functions of pytrees, compiled once per model configuration and batch shape. Inside an epoch nothing
leaves the device: the window-end indices of the training windows are permuted with the epoch's
key, reshaped to ``[steps, B]`` and scanned over; each step gathers its ``[B, T, F]`` windows from the
normalised ``[N, F]`` trial arrays with `jaxglove.data.windows.gather` (no stride-1 copy of the
dataset), takes one gradient step and carries ``(params, opt_state)``. Parameters and optimiser
state are donated to the epoch function. The loss comes back to the host once per epoch.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxglove.data import windows
from jaxglove.nn import get_model
from jaxglove.train.setup import optimizer


def weighted_sq_error(pred: jax.Array, y: jax.Array, weights: jax.Array) -> jax.Array:
    """Per-window loss ``sum_j w_j (pred_j - y_j)^2`` for ``[B, Y]`` predictions; returns ``[B]``.

    The mean of this over a batch is the SATA paper's eq. (3) for ``sata_lstm`` (weights (1, 1) on the
    normalised force and stiffness) and plain MSE for single-target models.
    """
    return jnp.sum(weights * (pred - y) ** 2, axis=-1)


@functools.lru_cache(maxsize=64)
def _epoch_fn(model_name, model_config, learning_rate, weight_decay, batch_size, window, noise_std, weights):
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
