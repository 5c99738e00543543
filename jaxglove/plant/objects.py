"""Grasped objects as Kelvin-Voigt penalty contacts at the fingertips (pure JAX).

The object is not a MuJoCo body: MuJoCo contacts are disabled in the glove MJCF so that MJX has no
constraint rows (no solver while_loop: reverse-mode gradients and cheap batched steps). Instead the
fingertip penetration is computed here and the Kelvin-Voigt force is applied to the distal phalanges
(at the pad: at the body's COM with the moment ``(p - com) x F``).

Geometry (``jaxglove.plant.glove``): the object is held against the thumb support and its far
surface lies ``object_span`` away along the pinch axis (thumb toward fingertips). SATA: the 5 cm
silicone cylinders (span 50 mm, the diameter); BT: the hand dynamometer (span 68-88 mm between thumb
and index finger). The contact is frictionless, so the object surface at the fingertip is its tangent
plane with the normal along the pinch axis: on a curved frictionless surface the fingertip would slide
around the object, which the real pad (FSR with PLA disks, glove fabric) does not do.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

#: Damping of the rigid stand-in (N s/m, stiffness `jaxglove.gloves.RIGID_STIFFNESS`): damping ratio
#: about 0.15 for the fingertip's ~60 g effective mass.
RIGID_DAMPING = 10.0
#: Damping of the silicone objects (N s/m): creep time constant c/k of 3-9 ms.
SILICONE_DAMPING = 5.0


def kelvin_voigt_force(
    penetration: jax.Array,
    penetration_rate: jax.Array,
    stiffness: jax.Array,
    damping: jax.Array,
    *,
    smoothing: float = 5e-6,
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


def pinch_penetration(point: jax.Array, origin: jax.Array, axis: jax.Array, span: jax.Array) -> jax.Array:
    r"""Penetration of a fingertip into an object held against the thumb support.

    .. math:: \delta = s - \hat u \cdot (p - p_{thumb})

    The object fills the space between the thumb support and its far surface at distance ``s`` (the
    span: the cylinder's diameter, or the dynamometer's size) along the pinch axis ``u``; its surface
    at the fingertip is modelled by the tangent plane, so the contact normal is ``u``.

    Args:
      point: Fingertip pad position [..., 3] (m).
      origin: Thumb support contact point [3] (m).
      axis: Unit pinch axis u [3], from the thumb toward the fingertips.
      span: s (m), broadcastable to point[..., 0].

    Returns:
      delta [...] (m), positive in contact; the force on the finger acts along +u.
    """
    return span - jnp.sum((point - origin) * axis, axis=-1)


def creep(force: jax.Array, stiffness: jax.Array, damping: jax.Array, dt: float, num_steps: int) -> jax.Array:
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
