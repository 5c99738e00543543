"""Sensor models of the tendon gloves (pure JAX): load cells, encoders, current, FSR, BoA, potentiometer.

Each function maps a true physical quantity and a standard-normal draw ``z`` to a reading; noise levels,
gains and offsets are traced parameters (``jaxglove.plant.glove.GloveParams``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def linear_sensor(
    value: jax.Array, gain: jax.Array, offset: jax.Array, noise_std: jax.Array, z: jax.Array
) -> jax.Array:
    """``gain * value + offset + noise_std * z``: load cells, current sense, potentiometer, BoA.

    Args:
      value: True quantity (N, A, m or rad), any shape.
      gain: Calibration gain (dimensionless).
      offset: Calibration offset (unit of value).
      noise_std: Standard deviation of additive white noise (unit of value).
      z: Standard-normal draw, same shape as value.

    Returns:
      Reading, same unit as value.
    """
    return gain * value + offset + noise_std * z


def quantize(value: jax.Array, resolution: jax.Array) -> jax.Array:
    """Round to multiples of ``resolution`` (encoder counts), with a straight-through gradient.

    The forward value is ``resolution * round(value / resolution)``; the derivative is that of the
    identity (the staircase has zero derivative almost everywhere, useless for identification).

    Args:
      value: True position (m of wire), any shape.
      resolution: Quantisation step (m of wire per count).

    Returns:
      Quantised position (m).
    """
    q = resolution * jnp.round(value / resolution)
    return value + jax.lax.stop_gradient(q - value)


def fsr(
    force: jax.Array,
    gain: jax.Array,
    offset: jax.Array,
    nonlinearity: jax.Array,
    noise_abs: jax.Array,
    noise_rel: jax.Array,
    z: jax.Array,
    *,
    saturation: float = 10.0,
) -> jax.Array:
    r"""Force-sensing-resistor reading after its (calibrated) conditioning circuit.

    .. math:: \hat F = g F \big(1 - a \tanh(F / F_s)\big) + b + (\sigma_a + \sigma_r F) z

    ``a`` (nonlinearity) is the residual sub-linear curvature left after a linear calibration (an FSR's
    conductance is a power law of force with exponent below 1), ``sigma_r`` is noise proportional
    to the reading (drift, repeatability), ``sigma_a`` the electronic floor.

    Args:
      force: True normal force (N), any shape.
      gain, offset: Calibration (dimensionless, N).
      nonlinearity: a (dimensionless, about 0.05).
      noise_abs: sigma_a (N).
      noise_rel: sigma_r (dimensionless fraction of the reading).
      z: Standard-normal draw, same shape as force.
      saturation: F_s (N), static.

    Returns:
      Reading (N).

    References:
      Interlink FSR 402 integration guide (force-conductance power law, +-2 % to +-25 % accuracy).
    """
    shaped = force * (1.0 - nonlinearity * jnp.tanh(force / saturation))
    return gain * shaped + offset + (noise_abs + noise_rel * jnp.abs(force)) * z
