"""The pure parts of a training sweep: one member's epoch and validation, vmapped over members.

Per-member traced hyperparameters (`Hyper`) and normalisation statistics (`Norm`) enter the same
epoch as `jaxglove.train.epoch.make_epoch_fn`'s (`jaxglove.train.epoch.epoch_body`); `sweep_fns`
builds and caches the jitted, member-vmapped functions of one group (`jaxglove.sweep.models`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from jaxglove.data import windows
from jaxglove.nn import get_model
from jaxglove.train.epoch import epoch_body, weighted_sq_error
from jaxglove.train.setup import epoch_key, init_key, optimizer


class Hyper(NamedTuple):
    """Per-member traced hyperparameters (each ``[M]``, ``loss_weights`` ``[M, Y]``)."""

    seed: jax.Array
    learning_rate: jax.Array
    weight_decay: jax.Array
    noise_std: jax.Array
    loss_weights: jax.Array


class Norm(NamedTuple):
    """Per-member normalisation statistics (``[M, F]`` and ``[M, Y]``)."""

    x_mean: jax.Array
    x_std: jax.Array
    y_mean: jax.Array
    y_std: jax.Array


def member_epoch_fn(model, batch_size: int, window: int, noise: bool) -> Callable:
    """One member's epoch: `jaxglove.train.loop.make_epoch_fn`'s scan with traced hyperparameters.

    Returns ``epoch(params, opt_state, h: Hyper, norm: Norm, epoch, x_raw, y_raw, ends) -> (params,
    opt_state, loss)`` for unbatched ``h`` and ``norm`` (scalars and ``[F]``/``[Y]`` vectors): the
    windows ending at ``ends [W]`` are shuffled with ``epoch_key(h.seed, epoch)``, the last batch is
    padded and masked, each step gathers ``[B, T, F]`` raw windows, normalises them, adds
    ``noise_std``-scaled Gaussian noise (when ``noise``; static) and takes one step of
    ``optimizer(h.learning_rate, h.weight_decay)``.
    """
    body = epoch_body(model, batch_size, window, noise)

    def epoch(params, opt_state, h, norm, epoch_index, x, y, ends):
        tx = optimizer(h.learning_rate, h.weight_decay)
        return body(
            params, opt_state, epoch_key(h.seed, epoch_index), x, y, ends, tx, h.loss_weights, h.noise_std, norm
        )

    return epoch


def member_val_fn(model, window: int) -> Callable:
    """One member's validation loss over ``[nb, b]`` batches (`make_eval_fn`'s ``loss_fn``)."""
    predict = jax.vmap(model.predict, in_axes=(None, 0))

    def val(params, norm, w, x, y, ends, mask):
        def one(args):
            e, m = args
            xb = (windows.gather(x, e, window) - norm.x_mean) / norm.x_std
            yb = (y[e] - norm.y_mean) / norm.y_std
            return jnp.sum(weighted_sq_error(predict(params, xb), yb, w.astype(y.dtype)) * m)

        return jnp.sum(jax.lax.map(one, (ends, mask))) / jnp.maximum(jnp.sum(mask), 1.0)

    return val


class SweepFns(NamedTuple):
    """The jitted, member-vmapped functions of one group."""

    init: Callable  # (seeds [M]) -> (params, opt_state)
    epoch: Callable  # (params, opt_state, h, norm, epoch, x, y, ends [M, W]) -> (params, opt_state, loss [M])
    val: Callable  # (params, norm, w [M, Y], x, y, ends [M, nb, b], mask) -> [M]
    select: Callable  # (mask [M], new, old) -> tree: new where mask else old
    width: int | None  # members vmapped together (None: all)


@functools.lru_cache(maxsize=32)
def sweep_fns(
    model_name: str, model_config: Any, batch_size: int, window: int, noise: bool, width: int | None = None
) -> SweepFns:
    """Builds (and caches) the vmapped, jitted functions of a group.

    Args:
      model_name, model_config: the group's model.
      batch_size, window, noise: the group's static training settings.
      width: members vmapped together in the epoch; None: all of them (one vmap, the GPU default);
        ``k``: chunks of ``k`` vmapped members, unrolled side by side in the same compiled program
        (``1``: every member its own unbatched computation, for CPUs where batched small matmuls
        lose to plain ones; compile time grows with the number of chunks).
    """
    model = get_model(model_name, config=model_config)
    tx0 = optimizer(1e-3, 0.0)  # the state's structure does not depend on the hyperparameters

    def init_one(seed):
        params = model.init(init_key(seed))
        return params, tx0.init(params)

    member = member_epoch_fn(model, batch_size, window, noise)
    if width is None:
        epoch = jax.vmap(member, in_axes=(0, 0, 0, 0, None, None, None, 0))
    else:
        many = jax.vmap(member, in_axes=(0, 0, 0, 0, None, None, None, 0))

        def epoch(params, opt_state, h, norm, epoch_index, x, y, ends):
            # Chunks unrolled at trace time: width 1 gives plain (unbatched) matmuls, which XLA:CPU
            # hands to Eigen, where batched dots of small matrices get a slower loop.
            m = ends.shape[0]
            outs = []
            for lo in range(0, m, width):
                hi = min(lo + width, m)
                args = jax.tree.map(lambda a: a[lo:hi], (params, opt_state, h, norm, ends))
                if outs:  # one chunk after another (no oversubscription of the intra-op threads)
                    args, _ = jax.lax.optimization_barrier((args, outs[-1]))
                if hi - lo == 1:
                    sq = jax.tree.map(lambda a: a[0], args)
                    outs.append(jax.tree.map(lambda a: a[None], member(*sq[:4], epoch_index, x, y, sq[4])))
                else:
                    outs.append(many(*args[:4], epoch_index, x, y, args[4]))
            return jax.tree.map(lambda *a: jnp.concatenate(a, axis=0), *outs)

    val = jax.vmap(member_val_fn(model, window), in_axes=(0, 0, 0, None, None, 0, 0))

    def select(mask, new, old):
        return jax.tree.map(lambda a, b: jnp.where(mask.reshape((-1,) + (1,) * (a.ndim - 1)), a, b), new, old)

    return SweepFns(
        jax.jit(jax.vmap(init_one)), jax.jit(epoch, donate_argnums=(0, 1)), jax.jit(val), jax.jit(select), width
    )
