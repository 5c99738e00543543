"""Drives of the two tendon gloves and their grasp commands (pure JAX).

SATA / NAME-TAG: two antagonistic DC motors (FAULHABER 1524 012SR class) with a gearhead and a spool of
1 cm diameter (radius 5 mm). Each runs a position loop on its encoder whose output is a current
command; the motor driver limits the current. With the SATA defaults (0.5 A: the 1524 012SR's stall
torque at its 12 V nominal voltage, about 75 N of wire) the flexion motor nearly reaches its command
on the silicone cylinders and approaches the stall only on the rigid one; where the tension
balances the limited motor torque the position loop saturates and the motor stalls short of the
command, the stiffer the object the shorter.

BT / Exo-Glove Poly II: two linear actuators (Actuonix L16 class, non-backdrivable lead screw) with
potentiometers, each a position servo with a speed limit and a force limit (the servo stops pushing
in as the wire tension approaches the stall force).

All positions are metres of wire pulled in at the drive (positive = flexion wire pulled / extension
wire pulled), velocities m/s, currents A, tensions N. Commands are ``[S, 2]`` position targets
(flexion, extension) at the sensor rate.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxglove.errors import JaxgloveError


def dc_motor_step(
    position: jax.Array,
    velocity: jax.Array,
    target: jax.Array,
    load_tension: jax.Array,
    dt: float | jax.Array,
    *,
    torque_constant: jax.Array,
    gear_ratio: jax.Array,
    gear_efficiency: jax.Array,
    spool_radius: jax.Array,
    rotor_inertia: jax.Array,
    viscous: jax.Array,
    current_limit: jax.Array,
    position_gain: jax.Array,
    velocity_gain: jax.Array,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    r"""One semi-implicit Euler step of a current-limited, position-controlled geared DC motor.

  In wire coordinates x = r phi_out (m):

  .. math::
     i^* = K_p (x_{ref} - x) - K_d \dot x, \qquad i = i_{max} \tanh(i^* / i_{max}) \\
     m_{eff} \ddot x = \frac{k_\tau N \eta}{r} i - T_p - b \dot x, \qquad
     m_{eff} = \frac{J_{rotor} N^2}{r^2}

  The tanh is the driver's current limit (smooth, so the stall is differentiable); the electrical
  time constant (~10 us) is neglected (quasi-static current). At stall, ``T_p = k_tau N eta i_max / r``.

  Args:
    position: x (m), any shape.
    velocity: x_dot (m/s).
    target: x_ref (m).
    load_tension: T_p, the wire tension at the spool (N).
    dt: Step (s).
    torque_constant: k_tau (N m/A).
    gear_ratio: N (dimensionless).
    gear_efficiency: eta (dimensionless).
    spool_radius: r (m).
    rotor_inertia: J_rotor (kg m^2).
    viscous: b, gearbox and bearing viscous friction in wire coordinates (N s/m).
    current_limit: i_max (A).
    position_gain: K_p (A/m).
    velocity_gain: K_d (A s/m).

  Returns:
    ``(position, velocity, current)`` after the step (m, m/s, A).

  References:
    Standard DC-motor model (e.g. Spong, Hutchinson, Vidyasagar, "Robot Modeling and Control", ch. 6).
  """
    i_cmd = position_gain * (target - position) - velocity_gain * velocity
    current = current_limit * jnp.tanh(i_cmd / current_limit)
    force_per_amp = torque_constant * gear_ratio * gear_efficiency / spool_radius
    mass = rotor_inertia * gear_ratio**2 / spool_radius**2
    accel = (force_per_amp * current - load_tension - viscous * velocity) / mass
    velocity = velocity + dt * accel
    position = position + dt * velocity
    return position, velocity, current


def linear_actuator_step(
    position: jax.Array,
    target: jax.Array,
    load_tension: jax.Array,
    dt: float | jax.Array,
    *,
    max_speed: jax.Array,
    force_limit: jax.Array,
    servo_gain: jax.Array,
) -> tuple[jax.Array, jax.Array]:
    r"""One step of a position-servoed, non-backdrivable linear actuator.

    .. math::
       v^* = v_{max} \tanh\!\big(K (x_{ref} - x) / v_{max}\big), \qquad
       v = v^* \,\Big[1 - \tfrac{1 + \tanh(v^*/\epsilon)}{2}\,
            \sigma\!\big((T_p - F_{max}) / (0.05 F_{max})\big)\Big]

    The servo moves toward the target with a proportional band K (1/s) and speed limit v_max; while
    pulling in (v* > 0) the speed falls to zero as the wire tension approaches the stall force F_max
    (the lead screw holds; it is not back-driven).

    Args:
      position: x (m), any shape.
      target: x_ref (m).
      load_tension: T_p (N).
      dt: Step (s).
      max_speed: v_max (m/s).
      force_limit: F_max (N).
      servo_gain: K (1/s).

    Returns:
      ``(position, velocity)`` (m, m/s).
    """
    v_cmd = max_speed * jnp.tanh(servo_gain * (target - position) / max_speed)
    pulling = 0.5 * (1.0 + jnp.tanh(v_cmd / 1e-4))
    stall = jax.nn.sigmoid((load_tension - force_limit) / (0.05 * force_limit))
    velocity = v_cmd * (1.0 - pulling * stall)
    return position + dt * velocity, velocity


def _smooth_ramp(t: jax.Array, t0: float, duration: float) -> jax.Array:
    """0 before t0, 1 after t0 + duration, a raised-cosine in between (a step if duration <= 0)."""
    if duration <= 0:
        return jnp.where(t >= t0, 1.0, 0.0)
    u = jnp.clip((t - t0) / duration, 0.0, 1.0)
    return 0.5 - 0.5 * jnp.cos(jnp.pi * u)


def sata_grasp_command(
    rate_hz: float = 100.0,
    *,
    pull: float | jax.Array = 0.094,
    ext_release: float | jax.Array = 0.02,
    start_s: float = 0.2,
    grasp_s: float = 1.5,
    hold_s: float = 1.5,
    release_s: float = 1.5,
    rest_s: float = 0.5,
) -> jax.Array:
    """Drive position targets of one NAME-TAG grasp-and-release trial.

    The flexion motor pulls ``pull`` metres of flexion wire (SATA: about 9.4 cm on the 1 cm spool,
    about three turns) along a raised-cosine profile of ``grasp_s`` seconds while the extension motor
    releases ``ext_release`` metres of extension wire; after ``hold_s`` both return to their initial
    positions over ``release_s``. On stiff objects the current limit stops the flexion motor short of
    the target. Timing: SATA samples at 100 Hz; a trial lasts a few seconds (defaults: 5.2 s).

    Args:
      rate_hz: Sample rate (Hz), static.
      pull: Flexion wire travel (m); may be traced.
      ext_release: Extension wire released (m); may be traced.
      start_s, grasp_s, hold_s, release_s, rest_s: Phase durations (s), static.

    Returns:
      ``[S, 2]`` targets (flexion, extension) in m of wire, S = round(total duration * rate_hz).
    """
    total = start_s + grasp_s + hold_s + release_s + rest_s
    n = int(round(total * rate_hz))
    if n < 2:
        raise JaxgloveError(f"sata_grasp_command: {total} s at {rate_hz} Hz gives fewer than 2 samples")
    t = jnp.arange(n) / rate_hz
    up = _smooth_ramp(t, start_s, grasp_s)
    down = _smooth_ramp(t, start_s + grasp_s + hold_s, release_s)
    profile = up - down
    return jnp.stack([pull * profile, -ext_release * profile], axis=-1)


def bt_grasp_command(
    rate_hz: float = 80.0,
    end_point: float | jax.Array = 0.045,
    *,
    ext_ratio: float | jax.Array = 0.8,
    start_s: float = 0.2,
    grasp_s: float = 2.5,
    hold_s: float = 0.5,
    release_s: float = 1.5,
    rest_s: float = 0.3,
) -> jax.Array:
    """Actuator position targets of one Exo-Glove Poly II grasp-and-release trial.

    The flexion actuator is commanded to the (per-trial random) ``end_point``, reached along a
    raised-cosine profile of ``grasp_s`` (BT: 2-3 s depending on the distance), while the extension
    actuator pushes out ``ext_ratio * end_point`` of extension wire; both then return to the fully
    extended end-points (0) over ``release_s`` (BT: 1.5 s). BT samples at 80 Hz. Uniform random
    end-points of about 30-60 mm give peak dynamometer forces of about 5-16 N with the default plant.

    Args:
      rate_hz: Sample rate (Hz), static.
      end_point: Flexion end-point (m of wire); may be traced (vmap over trials).
      ext_ratio: Extension wire pushed out per metre of flexion wire (dimensionless).
      start_s, grasp_s, hold_s, release_s, rest_s: Phase durations (s), static.

    Returns:
      ``[S, 2]`` targets (flexion, extension) in m of wire.
    """
    total = start_s + grasp_s + hold_s + release_s + rest_s
    n = int(round(total * rate_hz))
    if n < 2:
        raise JaxgloveError(f"bt_grasp_command: {total} s at {rate_hz} Hz gives fewer than 2 samples")
    t = jnp.arange(n) / rate_hz
    profile = _smooth_ramp(t, start_s, grasp_s) - _smooth_ramp(t, start_s + grasp_s + hold_s, release_s)
    return jnp.stack([end_point * profile, -ext_ratio * end_point * profile], axis=-1)
