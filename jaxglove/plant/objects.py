"""Grasped objects as Kelvin-Voigt penalty contacts at the fingertips (pure JAX).

The object is not a MuJoCo body: MuJoCo contacts are disabled in the glove MJCF so that MJX has no
constraint rows (no solver while_loop: reverse-mode gradients and cheap batched steps). Instead the
fingertip penetration into a cylinder (its axis along the finger flexion axes, y) is computed here
and the Kelvin-Voigt force is applied to the distal phalanx through ``xfrc_applied``.

Objects (``jaxglove.plant.glove``): a cylinder of radius ``object_radius`` whose far surface lies
``object_span`` from the thumb support along the thumb-to-fingertip direction. SATA: the 5 cm
silicone cylinders (span 50 mm = diameter, resting on the thumb guard); BT: the saddle of the hand
dynamometer (span 68-88 mm between thumb and index finger).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

#: Stiffness standing in for the rigid PLA cylinder (N/m): 10x the stiffest silicone of SATA Table I;
#: 0.4 mm deformation at 8 N, stable with the 0.5 ms substep of the plant.
RIGID_STIFFNESS = 2.0e4

#: SATA Table I (N/m) and the daily objects of SATA Sec. IV.E.
SATA_OBJECTS = {
    "O1": 567.0, "O2": 683.0, "O3": 950.0, "O4": 1433.0, "O5": 1733.0, "O6": 1967.0,
    "O7": RIGID_STIFFNESS, "letter_cup": 1215.0, "tennis_ball": 4130.0,
}
#: BT dynamometer spans between thumb and index finger (m), objects 1-5.
BT_SPANS = {"1": 0.068, "2": 0.073, "3": 0.078, "4": 0.083, "5": 0.088}


def kelvin_voigt_force(
    penetration: jax.Array,
    penetration_rate: jax.Array,
    stiffness: jax.Array,
    damping: jax.Array,
    *,
    smoothing: float = 1e-4,
) -> jax.Array:
  r"""Normal contact force of a Kelvin-Voigt (spring-dashpot in parallel) object.

  .. math:: F = \max\big(k\,\delta_+ + c\,\dot\delta\,\sigma(\delta / w),\; 0\big)

  with ``delta_+`` a softplus of the penetration (width w), ``sigma`` a logistic contact gate, and a
  smooth max so that the dashpot never pulls the finger (no adhesion on release). Deep in contact
  this is exactly ``F = k delta + c delta_dot``.

  Args:
    penetration: delta (m), positive in contact, any shape.
    penetration_rate: d delta / dt (m/s), broadcastable.
    stiffness: k (N/m), broadcastable.
    damping: c (N s/m), broadcastable.
    smoothing: w (m), static.

  Returns:
    Force (N, >= 0), broadcast shape.

  References:
    Hunt & Crossley, "Coefficient of restitution interpreted as damping in vibroimpact", J. Appl.
    Mech. 1975 (linear Kelvin-Voigt contact as its special case); SATA paper (Table I stiffness).
  """
  gate = jax.nn.sigmoid(penetration / smoothing)
  delta_pos = smoothing * jax.nn.softplus(penetration / smoothing)
  raw = stiffness * delta_pos + damping * penetration_rate * gate
  # smooth max(raw, 0) with a 1 mN width
  return 1e-3 * jax.nn.softplus(raw / 1e-3)


def cylinder_penetration(
    point: jax.Array, center: jax.Array, radius: jax.Array
) -> tuple[jax.Array, jax.Array]:
  """Penetration of a point into a cylinder whose axis is along y.

  Args:
    point: Point (fingertip pad) [..., 3] (m), world frame.
    center: A point on the cylinder axis [..., 3] (m), broadcastable (only x and z are used).
    radius: Cylinder radius (m), broadcastable to point[..., 0].

  Returns:
    ``(delta, normal)``: penetration ``radius - distance`` [...] (m, positive inside) and the outward
    unit normal [..., 3] at the point (the direction of the force on the finger).
  """
  rel = (point - center) * jnp.array([1.0, 0.0, 1.0], point.dtype)
  dist = jnp.sqrt(jnp.sum(rel * rel, axis=-1) + 1e-12)
  return radius - dist, rel / dist[..., None]


def creep(
    force: jax.Array, stiffness: jax.Array, damping: jax.Array, dt: float, num_steps: int
) -> jax.Array:
  r"""Deformation of a massless Kelvin-Voigt object under a constant load (creep test).

  Integrates the force balance ``kelvin_voigt_force(delta, delta_dot, k, c) = F`` by backward Euler,
  solving each step with Newton iterations on :func:`kelvin_voigt_force` itself. The exact solution
  from rest is

  .. math:: \delta(t) = \frac{F}{k}\left(1 - e^{-k t / c}\right).

  Args:
    force: Constant load F (N), scalar.
    stiffness: k (N/m), scalar.
    damping: c (N s/m), scalar.
    dt: Time step (s), static.
    num_steps: Number of steps, static.

  Returns:
    delta at t = dt, 2 dt, ..., num_steps dt, shape [num_steps] (m).
  """

  def residual(x, x_prev):
    return kelvin_voigt_force(x, (x - x_prev) / dt, stiffness, damping) - force

  def step(x_prev, _):
    x = x_prev
    for _ in range(4):  # static unrolled Newton iterations
      r, dr = jax.jvp(lambda y: residual(y, x_prev), (x,), (jnp.ones_like(x),))
      x = x - r / dr
    return x, x

  x0 = jnp.zeros_like(jnp.asarray(force, jnp.float32))
  _, xs = jax.lax.scan(step, x0, None, length=num_steps)
  return xs
