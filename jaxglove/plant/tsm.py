"""Tendon-sheath mechanism (TSM): capstan friction with direction switching, and tendon elasticity.

Pure JAX, elementwise, differentiable everywhere. Conventions: tensions in N, angles in rad,
lengths in m, velocities in m/s; a *positive sliding velocity* means the wire slides through the
sheath toward the drive (pulling, loading), a negative one toward the glove (releasing).

The plant (``jaxglove.plant.glove``) uses :func:`tendon_tension` for the series elasticity between
drive and glove, :func:`sliding_direction_step` for the presliding memory of the sliding direction,
and :func:`capstan_ratio` for the tension transmitted through the sheath. :func:`distal_tension` is
the memoryless steady-sliding law that the plant reduces to while the wire slides.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

#: Default transition velocity v_s of the smooth sign (m/s): |v| >> v_s is fully developed sliding.
TRANSITION_VELOCITY = 1e-3
#: Default presliding length (m): wire travel over which the friction direction reverses.
STICK_LENGTH = 1e-3


def capstan_ratio(mu: jax.Array, wrap_angle: jax.Array, direction: jax.Array) -> jax.Array:
    r"""Distal-to-proximal tension ratio of a sheath, ``T_d / T_p``.

    .. math:: T_d / T_p = \exp(-\mu \theta s), \quad s \in [-1, 1]

    ``s = +1`` while the wire slides toward the drive (friction opposes pulling, ``T_d < T_p``),
    ``s = -1`` while it slides toward the glove (``T_d > T_p``), and values in between during the stick
    (presliding) band, where friction is only partly mobilised.

    Args:
      mu: Coulomb friction coefficient between wire and sheath (dimensionless), any shape.
      wrap_angle: Accumulated bending angle of the sheath theta (rad), broadcastable.
      direction: Sliding direction s in [-1, 1] (dimensionless), broadcastable.

    Returns:
      The ratio (dimensionless), broadcast shape.

    References:
      Euler-Eytelwein (capstan) equation; Kaneko, Wada, Maekawa, Tanie, "A new consideration on
      tendon-tension control system of robot hands", ICRA 1991.
    """
    return jnp.exp(-mu * wrap_angle * direction)


def smooth_sign(v: jax.Array, transition_velocity: float | jax.Array = TRANSITION_VELOCITY) -> jax.Array:
    """``tanh(v / v_s)``: a differentiable sign of the sliding velocity (dimensionless)."""
    return jnp.tanh(v / transition_velocity)


def distal_tension(
    proximal_tension: jax.Array,
    mu: jax.Array,
    wrap_angle: jax.Array,
    sliding_velocity: jax.Array,
    *,
    transition_velocity: float | jax.Array = TRANSITION_VELOCITY,
) -> jax.Array:
    r"""Glove-side (distal) tension of a wire sliding through a bent sheath.

    .. math:: T_d = T_p \exp\!\big(-\mu\,\theta\,\tanh(v / v_s)\big)

    For ``v >> v_s`` (pulling, loading) this is the capstan law ``T_d = T_p exp(-mu theta)``; for
    ``v << -v_s`` (releasing) ``T_d = T_p exp(+mu theta)``; the tanh makes the switch smooth and
    differentiable through small sliding velocities (``T_d = T_p`` at ``v = 0``).

    Args:
      proximal_tension: Drive-side tension T_p (N), any shape.
      mu: Friction coefficient (dimensionless), broadcastable.
      wrap_angle: Accumulated sheath bending theta (rad), broadcastable; may vary in time.
      sliding_velocity: Wire velocity in the sheath v (m/s), positive toward the drive, broadcastable.
      transition_velocity: Width v_s of the smooth switch (m/s), keyword only.

    Returns:
      Distal tension T_d (N), broadcast shape.

    References:
      Euler-Eytelwein capstan equation; Kaneko et al., ICRA 1991; Palli & Melchiorri, "Model and control
      of tendon-sheath transmission systems", ICRA 2006; Do, Tjahjowidodo, Lau, Phee, "An investigation
      of friction-based tendon sheath model appropriate for control purposes", MSSP 2014.
    """
    s = smooth_sign(sliding_velocity, transition_velocity)
    return proximal_tension * capstan_ratio(mu, wrap_angle, s)


def sliding_direction_step(
    direction: jax.Array,
    sliding_velocity: jax.Array,
    dt: float | jax.Array,
    *,
    stick_length: float | jax.Array = STICK_LENGTH,
    transition_velocity: float | jax.Array = TRANSITION_VELOCITY,
) -> jax.Array:
    r"""Advance the friction direction state s of a sheath by one time step (presliding memory).

    A Dahl-type rate-independent law: the direction relaxes toward the sliding sign over a wire travel
    of ``stick_length`` and is frozen while the wire does not move (stick, e.g. a stalled motor):

    .. math:: \dot s = \frac{|v|}{\delta} \big(\tanh(v / v_s) - s\big)

    integrated exactly for constant v over dt: ``s' = sgn + (s - sgn) exp(-|v| dt / delta)``, so the
    update is unconditionally stable. Under steady sliding s equals ``tanh(v / v_s)``, i.e. the plant
    reduces to :func:`distal_tension`; on a reversal, the ratio moves continuously from exp(-mu theta)
    to exp(+mu theta) over ``stick_length`` of travel, which rounds the hysteresis loops.

    Args:
      direction: Current s in [-1, 1], any shape.
      sliding_velocity: v (m/s), positive toward the drive, broadcastable.
      dt: Time step (s).
      stick_length: Presliding travel delta (m), keyword only.
      transition_velocity: v_s (m/s), keyword only.

    Returns:
      Updated s, broadcast shape.

    References:
      Dahl, "A solid friction model", Aerospace Corp. TOR-0158, 1968; Do, Tjahjowidodo, Lau, Phee,
      "Dynamic friction-based force feedback for tendon-sheath mechanism in NOTES system", IJCEE 2014
      (tendon-sheath friction with presliding memory).
    """
    sgn = smooth_sign(sliding_velocity, transition_velocity)
    speed = sliding_velocity * sgn  # smooth |v| >= 0
    return sgn + (direction - sgn) * jnp.exp(-speed * dt / stick_length)


def softplus_width(x: jax.Array, width: float | jax.Array) -> jax.Array:
    """``width * log(1 + exp(x / width))``: a smooth max(x, 0) with transition width ``width``."""
    return width * jax.nn.softplus(x / width)


def tendon_tension(
    stretch: jax.Array,
    stiffness: jax.Array,
    *,
    pretension: jax.Array | float = 0.0,
    smoothing: float = 2e-4,
) -> jax.Array:
    r"""Tension of the series-elastic tendon (wire plus glove fabric and rings), one-sided.

    .. math:: T = T_0 + k_t\, w \log(1 + e^{e / w})

    A wire cannot push: the tension rises linearly with the stretch ``e`` (m) beyond the slack and is
    ``T_0`` (pretension) when slack; ``w`` smooths the kink.

    Args:
      stretch: Elongation e of the tendon beyond its slack length (m), any shape.
      stiffness: Series stiffness k_t (N/m), broadcastable.
      pretension: Baseline tension T_0 (N) from the length adjusters / glove preload.
      smoothing: Width w of the kink (m), static.

    Returns:
      Tension (N), broadcast shape.

    References:
      Palli & Melchiorri, ICRA 2006 (elastic tendon in a sheath); Do et al., MSSP 2014.
    """
    return pretension + stiffness * softplus_width(stretch, smoothing)


def sheath_transmission(
    drive_position: jax.Array,
    glove_position: jax.Array,
    node_prev: jax.Array,
    direction_prev: jax.Array,
    dt: float | jax.Array,
    *,
    proximal_stiffness: jax.Array,
    distal_stiffness: jax.Array,
    mu: jax.Array,
    wrap_angle: jax.Array,
    stick_length: jax.Array | float = STICK_LENGTH,
    transition_velocity: jax.Array | float = TRANSITION_VELOCITY,
    iterations: int = 4,
    smoothing: float = 2e-4,
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    r"""Elastic tendon through a frictional sheath: solve the wire position in the sheath for one step.

    Lumped model: drive --k_1-- [sheath, wire position y] --k_2-- glove, with

    .. math::
       T_p = k_1 (x - y)_+, \qquad T_d = k_2 (y - s)_+, \qquad
       T_d = T_p \exp(-\mu \theta s_f), \qquad
       s_f = \mathrm{dahl}(s_f^{-}, \dot y), \; \dot y = (y - y^-) / \Delta t

    ``x`` is the wire pulled in at the drive, ``s`` the wire taken up by the glove (finger
    kinematics minus slack), ``(.)_+`` a softplus (a wire cannot push) and ``s_f`` the friction
    direction state of :func:`sliding_direction_step` driven by the sliding velocity of the wire in the
    sheath. The residual ``T_d - T_p exp(-mu theta s_f)`` is solved for ``y`` by a few Newton
    iterations (implicit in y and s_f, so stable at any dt). While pulling, ``T_p = T_d e^{mu theta}``:
    the load cell reads more than reaches the glove, and the proximal spring stretches more, so less of
    the stroke reaches the finger. On reversal the wire sticks (``y`` nearly constant while ``s_f``
    crosses 0) and the drive-side tension falls by ``e^{2 mu theta}`` before the wire slides back: the
    hysteresis loops of the papers' Figs. 2. The distal tension stays continuous.

    Args:
      drive_position: x (m), any shape [...].
      glove_position: s (m), [...].
      node_prev: y at the previous step (m), [...].
      direction_prev: s_f at the previous step, [...].
      dt: Step (s).
      proximal_stiffness: k_1 (N/m), drive-side share of the series stiffness.
      distal_stiffness: k_2 (N/m), glove-side share.
      mu: Friction coefficient.
      wrap_angle: theta (rad).
      stick_length: Presliding travel (m).
      transition_velocity: v_s (m/s).
      iterations: Newton iterations (static).
      smoothing: Softplus width of the slack kink (m), static.

    Returns:
      ``(y, s_f, T_p, T_d)`` (m, 1, N, N), each [...].

    References:
      Kaneko et al., ICRA 1991; Palli & Melchiorri, ICRA 2006; Do, Tjahjowidodo, Lau, Phee, MSSP 2014
      and Mechatronics 2015 (elastic tendon in a sheath with Coulomb friction and presliding).
    """

    def parts(y):
        direction = sliding_direction_step(
            direction_prev, (y - node_prev) / dt, dt, stick_length=stick_length, transition_velocity=transition_velocity
        )
        t_p = proximal_stiffness * softplus_width(drive_position - y, smoothing)
        t_d = distal_stiffness * softplus_width(y - glove_position, smoothing)
        return t_d - t_p * capstan_ratio(mu, wrap_angle, direction), (direction, t_p, t_d)

    reg = 1e-3 * (proximal_stiffness + distal_stiffness)
    y = node_prev
    for _ in range(iterations):  # static, unrolled
        r, dr = jax.jvp(lambda yy: parts(yy)[0], (y,), (jnp.ones_like(y),))
        y = y - r / (dr + reg)
    _, (direction, t_p, t_d) = parts(y)
    return y, direction, t_p, t_d
