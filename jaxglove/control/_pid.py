"""PID force controller on the fingertip-force error: gains, static settings, state, one step.

Position form on the error ``e = F* - F`` (N) with ``u = u_0 + K_p e + K_i I + K_d de/dt`` (m of
wire), derivative on the filtered measurement (no derivative kick), command limits
``[u_min, u_max]`` and anti-windup by conditional integration (the integrator is frozen while the
command is held by its range or rate limit and the error pushes it further). Gains are in m/N,
m/(N s), m s/N.

References:
  Astrom and Hagglund, Advanced PID Control, ISA 2006; SATA-LSTM paper IV.G and BT-LSTM paper IV.G
  (PID force control).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp


class PIDGains(NamedTuple):
    """PID gains on the force error (traced; tune them by gradient).

    Attributes:
      kp: proportional gain, m of wire per N.
      ki: integral gain, m per (N s).
      kd: derivative gain, m s per N (on the filtered measurement).
    """

    kp: jax.Array
    ki: jax.Array
    kd: jax.Array


@dataclasses.dataclass(frozen=True)
class PIDConfig:
    """Static settings of the PID: command offset and limits, rate limit, derivative filter.

    Attributes:
      u0: command offset (m of wire) added to the PID terms (0: the integrator does all the work).
      u_min, u_max: command limits (m of flexion wire).
      rate_limit: maximum command change (m/s).
      deriv_tau: time constant of the first-order filter of the measurement for the D term (s).
      deadband: error deadband (N): the P and I terms act on ``e - clip(e, -deadband, deadband)``, so
        the command rests while the fed-back force is within ``deadband`` of the target.
    """

    u0: float = 0.0
    u_min: float = 0.0
    u_max: float = 0.12
    rate_limit: float = 0.3
    deriv_tau: float = 0.03
    deadband: float = 0.0


#: Hand-tuned gains per glove variant (tuned on true-force feedback, object O2 / S3).
HAND_GAINS = {"sata": (0.004, 0.04, 0.0), "bt": (0.002, 0.03, 0.0)}
#: Command limits per variant (m): SATA up to 12 cm of flexion wire at up to 0.3 m/s; BT linear
#: actuators up to 8 cm at their own speed limit (0.02 m/s: a faster command only runs ahead of the
#: non-backdrivable actuator and overshoots). SATA's 0.05 N deadband is twice the standard deviation
#: of the estimate over a settled hold (0.026 N): without it the estimate's noise (times K_p) makes
#: the command reverse every few samples, which moves the sheath friction from the pulling branch
#: into its stick band; there the load cell reads up to exp(-mu theta) less tension at the same
#: fingertip force and the estimators under-read the force (docs/control.md, set F).
PID_CONFIGS = {
    "sata": PIDConfig(u_max=0.12, rate_limit=0.3, deadband=0.05),
    "bt": PIDConfig(u_max=0.08, rate_limit=0.02),
}


class PIDState(NamedTuple):
    """PID memory: error integral (N s), filtered measurement (N), last command (m)."""

    integral: jax.Array
    measure: jax.Array
    command: jax.Array


def pid_init(measurement: jax.Array = 0.0, command: jax.Array = 0.0) -> PIDState:
    """A PID with an empty integrator at the given measurement and command."""
    z = jnp.zeros((), jnp.float32)
    return PIDState(z, z + measurement, z + command)


def pid_step(
    gains: PIDGains, cfg: PIDConfig, state: PIDState, target: jax.Array, measurement: jax.Array, dt: float
) -> tuple[PIDState, jax.Array]:
    """One PID update; returns the new state and the command for the next sample (m).

    ``u = u_0 + K_p e + K_i I + K_d d(-y_f)/dt``, clipped to ``[u_min, u_max]`` and rate-limited to
    ``rate_limit`` m/s; ``e = F* - y`` (N); ``y_f`` is the measurement through a first-order filter of
    time constant ``deriv_tau`` (derivative on measurement: no kick when the target steps). Anti-windup
    by conditional integration: the integral is held while the command is limited (by the range or
    by the rate limit) and the error would drive it further out. With a ``deadband`` the P and I
    terms act on ``e - clip(e, -deadband, deadband)``: within the band the command rests, so the
    estimate's noise does not make the small command reversals that walk the sheath friction off
    the pulling branch (see `PID_CONFIGS`).

    Args:
      gains: `PIDGains`.
      cfg: `PIDConfig` (static).
      state: `PIDState`.
      target: ``F*`` (N).
      measurement: the fed-back force ``y`` (N), estimated or true.
      dt: sample period (s).

    Returns:
      ``(state, u)``.

    References:
      Astrom and Hagglund, Advanced PID Control, ISA 2006 (derivative on measurement, conditional
      integration, deadband); SATA-LSTM paper IV.G and BT-LSTM paper IV.G (PID force control).
    """
    e = target - measurement
    e = e - jnp.clip(e, -cfg.deadband, cfg.deadband)
    a = dt / (cfg.deriv_tau + dt)
    y_f = state.measure + a * (measurement - state.measure)
    d = -(y_f - state.measure) / dt
    step = cfg.rate_limit * dt

    def output(integral):
        raw = cfg.u0 + gains.kp * e + gains.ki * integral + gains.kd * d
        u = state.command + jnp.clip(raw - state.command, -step, step)
        return raw, jnp.clip(u, cfg.u_min, cfg.u_max)

    # The output is already limited (range or rate) without this step's integration and the error
    # would push it further: hold the integral.
    raw0, u0 = output(state.integral)
    held = ((raw0 > u0) & (e > 0)) | ((raw0 < u0) & (e < 0))
    integral = jnp.where(held, state.integral, state.integral + e * dt)
    raw, u = output(integral)
    return PIDState(integral, y_f, u), u


def as_gains(g) -> PIDGains:
    """``(kp, ki, kd)`` numbers as float32 `PIDGains`."""
    return PIDGains(*(jnp.float32(v) for v in g))


def gains_dict(g) -> dict:
    """``(kp, ki, kd)`` as a JSON-ready dict."""
    return {"kp": float(g[0]), "ki": float(g[1]), "kd": float(g[2])}
