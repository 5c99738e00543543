"""The estimator's window buffer and the whole-window estimator step (pure; the closed loop's too).

Warm-up (fewer than ``T`` samples so far): the window is padded by repeating the *first* sample (the
buffer is filled with it when it arrives), so the first estimate is the model's output on a
constant window and an estimate is returned from the very first sample on.
"""

from __future__ import annotations

from collections.abc import Callable

import jax.numpy as jnp


def window_init(window: int, num_features: int):
    """An empty window: ``(buffer [T, F] f32 zeros, count [] i32 0)``."""
    return jnp.zeros((window, num_features), jnp.float32), jnp.zeros((), jnp.int32)


def window_push(buffer, count, xn):
    """Shifts one normalised sample into the window (oldest row out, newest last).

    The first sample (``count == 0``) fills the whole window, so that a window of fewer than ``T``
    real samples is padded by repeating the first one.

    Args:
      buffer: ``[T, F]`` normalised window, oldest first.
      count: ``[]`` int32 samples pushed so far (saturates at ``2**30``).
      xn: ``[F]`` the new normalised sample.

    Returns:
      ``(buffer, count)`` after the push.
    """
    shifted = jnp.concatenate([buffer[1:], xn[None, :].astype(buffer.dtype)], axis=0)
    first = jnp.broadcast_to(xn.astype(buffer.dtype), buffer.shape)
    buffer = jnp.where(count == 0, first, shifted)
    return buffer, jnp.minimum(count + 1, 2**30)


def make_step(predict: Callable, normalizer) -> Callable:
    """The pure estimator step of a model and its training normalisation.

    Args:
      predict: ``predict(params, x [T, F]) -> y [Y]`` on a normalised window (`jaxglove.nn.Model`).
      normalizer: the run's `jaxglove.data.windows.Normalizer`.

    Returns:
      ``step(params, buffer [T, F], count [], sample [F]) -> (buffer, count, y [Y])``; ``sample``
      in physical units (the run's channel order), ``y`` in physical target units.
    """
    x_mean = jnp.asarray(normalizer.x_mean, jnp.float32)
    x_std = jnp.asarray(normalizer.x_std, jnp.float32)
    y_mean = jnp.asarray(normalizer.y_mean, jnp.float32)
    y_std = jnp.asarray(normalizer.y_std, jnp.float32)

    def step(params, buffer, count, sample):
        xn = (jnp.asarray(sample, jnp.float32) - x_mean) / x_std
        buffer, count = window_push(buffer, count, xn)
        y = predict(params, buffer) * y_std + y_mean
        return buffer, count, y

    return step
