"""Differentiable tendon-driven glove plant in MuJoCo MJX (NAME-TAG / SATA and Exo-Glove Poly II / BT).

Signal chain per physics substep (``dt`` about 0.5 ms):

  command -> drive (DC motor with current-limited position loop, or linear servo) -> drive-side
  tension T_p (load cell) -> sheath (capstan friction over theta, direction memory) -> distal
  tension T_d -> MJX tendon actuators pulling spatial tendons through ring sites -> finger joints
  (wearer's passive stiffness, end-range and damping) -> fingertip Kelvin-Voigt contact with the
  object -> sensors (load cells, encoder / potentiometer, current, FSR / dynamometer, BoA).

MuJoCo contacts and joint limits are off (the MJCF has no constraint rows); the object force and the
end-range torques are smooth penalties computed here and applied as fingertip forces and
``qfrc_applied``. So MJX needs no constraint solver, every derivative exists (forward and reverse
mode), and the tendon-sheath layer costs only a few fused elementwise operations per substep.

Public API (also re-exported from ``jaxglove.plant``):
  ``GloveParams``, ``PARAMS``, ``default_params(variant)``, ``make_model(variant, rate_hz)``,
  ``init_state(model, params)``, ``sample_step(model, params, state, command, theta, key)``,
  ``rollout(model, params, command, theta, key)``, ``simulate(variant, params, command, theta, key)``.

Usage::

  params = default_params("sata")
  cmd = drives.sata_grasp_command(100.0)                  # [S, 2] m of wire
  theta = jnp.zeros_like(cmd)                             # [S, 2] rad (flexion, extension sheaths)
  out = jax.jit(simulate, static_argnums=0)("sata", params, cmd, theta, jax.random.key(0))
  out["force"], out["flex_tension"]                       # [S] N

Batch with ``jax.vmap`` over params (e.g. ``params.replace(object_stiffness=k)`` for a vector k),
commands, theta or keys.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

# The one private MJX function used: no public one advances the state with a given acceleration
# (``mjx.euler`` factorises ``M`` again and solves for its own).
from mujoco.mjx._src.forward import _advance as mjx_advance

from jaxglove import gloves
from jaxglove.errors import JaxgloveError
from jaxglove.plant import drives, objects, sensors, tsm
from jaxglove.plant._mjx import mjx

VARIANTS = ("sata", "bt")
#: Sensor rates of the papers (Hz): SATA 100 Hz, BT 80 Hz.
DEFAULT_RATE_HZ = {v: gloves.get(v).rate_hz for v in VARIANTS}
#: Largest physics substep (s); the substep is 1 / (rate * ceil(1 / (rate * DT_TARGET))): 1 ms at
#: 100 Hz (10 substeps), 0.96 ms at 80 Hz (13). Stable for the rigid object (20 kN/m): the fingertip
#: and tendon kinematics are advanced to the current state before the penalties are evaluated.
DT_TARGET = 1e-3
ASSET = os.path.join(os.path.dirname(__file__), "assets", "tendon_glove.xml")

JOINTS = ("index_mcp", "index_pip", "index_dip", "middle_mcp", "middle_pip", "middle_dip")
TENDONS = ("flex_index", "flex_middle", "ext_index", "ext_middle")
#: Relaxed posture of the wearer's hand (rad), per joint in JOINTS order.
Q_REST = (0.25, 0.30, 0.15, 0.25, 0.30, 0.15)
#: Soft end-range of motion (rad): extension and flexion limits.
Q_LOW = (-0.35, -0.10, -0.15, -0.35, -0.10, -0.15)
Q_HIGH = (1.45, 1.75, 1.25, 1.45, 1.75, 1.25)
#: Relative passive stiffness / damping of MCP, PIP, DIP (the parameters give the MCP value).
JOINT_SCALE = (1.0, 0.85, 1.1, 1.0, 0.85, 1.1)
#: Direction from the thumb support toward the fingertips, along which the object span is measured.
APPROACH = (1.0, 0.0, 0.0)


# ----------------------------------------------------------------------------------------------
# Parameters
# ----------------------------------------------------------------------------------------------

# name: (unit, (lower, upper), description, sata default, bt default)
_TABLE: dict[str, tuple[str, tuple[float, float], str, float, float]] = {
    # tendon-sheath
    "mu": ("1", (0.0, 0.5), "wire-sheath friction coefficient", 0.12, 0.15),
    "theta_offset": (
        "rad",
        (-1.0, 4.0),
        "unmeasured sheath bending added to the theta input (routing in the actuation box and glove)",
        0.6,
        0.3,
    ),
    "tendon_stiffness": (
        "N/m",
        (300.0, 5.0e4),
        "series stiffness of each tendon branch (wire + glove fabric + rings)",
        2.0e4,
        1500.0,
    ),
    "flex_slack": (
        "m",
        (-0.01, 0.08),
        "flexion wire slack at zero drive position (negative: pretension k_t |slack|)",
        0.0637,
        0.004,
    ),
    "ext_slack": ("m", (-0.01, 0.08), "extension wire slack at zero drive position", 0.0, 0.0),
    "proximal_compliance": (
        "1",
        (0.05, 0.95),
        "share of the series compliance between drive and sheath friction (the rest is glove side)",
        0.5,
        0.5,
    ),
    "transition_velocity": ("m/s", (1e-5, 1e-2), "v_s of the smooth sliding sign", 1e-3, 1e-3),
    "stick_length": ("m", (1e-5, 1e-2), "presliding wire travel over which friction reverses", 1e-3, 1e-3),
    # SATA DC motors (both motors identical)
    "motor_torque_constant": ("N m/A", (0.005, 0.05), "DC motor torque constant (1524 012SR class)", 0.0142, 0.0142),
    "gear_ratio": ("1", (10.0, 300.0), "gearhead reduction", 76.0, 76.0),
    "gear_efficiency": ("1", (0.3, 1.0), "gearhead efficiency", 0.7, 0.7),
    "spool_radius": ("m", (0.002, 0.02), "spool radius (SATA: 1 cm diameter)", 0.005, 0.005),
    "rotor_inertia": ("kg m^2", (1e-8, 1e-6), "motor rotor inertia", 6.5e-8, 6.5e-8),
    "motor_viscous": ("N s/m", (0.0, 500.0), "gearbox viscous friction in wire coordinates", 60.0, 60.0),
    "current_limit": ("A", (0.05, 2.0), "motor driver current limit (sets the stall tension)", 0.5, 0.33),
    "position_gain": ("A/m", (10.0, 5000.0), "position loop proportional gain", 400.0, 400.0),
    "velocity_gain": ("A s/m", (0.0, 100.0), "position loop derivative gain", 12.0, 12.0),
    # BT linear actuators
    "actuator_speed": ("m/s", (0.002, 0.1), "linear actuator speed limit (L16 class)", 0.02, 0.02),
    "actuator_force_limit": ("N", (5.0, 300.0), "linear actuator stall force", 100.0, 100.0),
    "actuator_gain": ("1/s", (1.0, 100.0), "linear actuator servo proportional band", 20.0, 20.0),
    # wearer's hand
    "hand_stiffness": ("N m/rad", (0.005, 1.0), "passive MCP stiffness (PIP x0.85, DIP x1.1)", 0.25, 0.25),
    "hand_damping": ("N m s/rad", (1e-4, 0.1), "passive MCP damping (PIP x0.85, DIP x1.1)", 0.01, 0.01),
    "hand_endrange_torque": (
        "N m",
        (1e-4, 0.2),
        "amplitude of the exponential end-range torque at the limits",
        0.01,
        0.01,
    ),
    "hand_endrange_width": ("rad", (0.02, 0.5), "angular scale of the end-range exponential", 0.12, 0.12),
    # object
    "object_stiffness": ("N/m", (50.0, 5.0e4), "Kelvin-Voigt stiffness k of the object", 1433.0, 1.5e4),
    "object_damping": ("N s/m", (0.0, 100.0), "Kelvin-Voigt damping c of the object", 5.0, 20.0),
    "object_span": (
        "m",
        (0.02, 0.12),
        "thumb-support-to-far-surface distance (SATA: diameter; BT: dynamometer size)",
        0.05,
        0.078,
    ),
    # sensors
    "flex_tension_gain": ("1", (0.5, 1.5), "flexion load cell gain", 1.0, 1.0),
    "flex_tension_offset": ("N", (-5.0, 5.0), "flexion load cell offset", 0.0, 0.0),
    "ext_tension_gain": ("1", (0.5, 1.5), "extension load cell(s) gain", 1.0, 1.0),
    "ext_tension_offset": ("N", (-5.0, 5.0), "extension load cell(s) offset", 0.0, 0.0),
    "loadcell_noise": ("N", (0.0, 1.0), "load cell white noise (std)", 0.05, 0.05),
    "encoder_resolution": ("m", (1e-7, 1e-3), "encoder quantisation in m of wire per count", 2.0e-5, 2.0e-5),
    "current_noise": ("A", (0.0, 0.1), "motor current sense noise (std)", 0.005, 0.005),
    "force_gain": ("1", (0.5, 1.5), "fingertip force sensor gain (SATA: FSR; BT: dynamometer)", 1.0, 1.0),
    "force_offset": ("N", (-2.0, 2.0), "fingertip force sensor offset", 0.0, 0.0),
    "force_nonlinearity": ("1", (0.0, 0.3), "FSR residual sub-linearity a", 0.05, 0.0),
    "force_noise": ("N", (0.0, 1.0), "force sensor white noise floor (std)", 0.05, 0.03),
    "force_noise_rel": ("1", (0.0, 0.2), "force sensor noise proportional to the force (std)", 0.02, 0.005),
    "bending_noise": ("rad", (0.0, 0.2), "BoA bending sensor noise (std)", 0.01, 0.01),
    "position_noise": ("m", (0.0, 1e-3), "potentiometer noise (std)", 5e-5, 5e-5),
}

#: name -> (unit, (lower, upper), description) of every user-settable plant parameter.
PARAMS: dict[str, tuple[str, tuple[float, float], str]] = {k: (v[0], v[1], v[2]) for k, v in _TABLE.items()}


@struct.dataclass
class GloveParams:
    """Physical parameters of the tendon glove plant; every field is a traced scalar array.

    See ``PARAMS`` for units, bounds and descriptions (SI units). Construct with
    ``default_params(variant)`` and modify with ``params.replace(name=value)``; give a field a leading
    batch axis to ``jax.vmap`` over it.
    """

    mu: jax.Array
    theta_offset: jax.Array
    tendon_stiffness: jax.Array
    flex_slack: jax.Array
    ext_slack: jax.Array
    proximal_compliance: jax.Array
    transition_velocity: jax.Array
    stick_length: jax.Array
    motor_torque_constant: jax.Array
    gear_ratio: jax.Array
    gear_efficiency: jax.Array
    spool_radius: jax.Array
    rotor_inertia: jax.Array
    motor_viscous: jax.Array
    current_limit: jax.Array
    position_gain: jax.Array
    velocity_gain: jax.Array
    actuator_speed: jax.Array
    actuator_force_limit: jax.Array
    actuator_gain: jax.Array
    hand_stiffness: jax.Array
    hand_damping: jax.Array
    hand_endrange_torque: jax.Array
    hand_endrange_width: jax.Array
    object_stiffness: jax.Array
    object_damping: jax.Array
    object_span: jax.Array
    flex_tension_gain: jax.Array
    flex_tension_offset: jax.Array
    ext_tension_gain: jax.Array
    ext_tension_offset: jax.Array
    loadcell_noise: jax.Array
    encoder_resolution: jax.Array
    current_noise: jax.Array
    force_gain: jax.Array
    force_offset: jax.Array
    force_nonlinearity: jax.Array
    force_noise: jax.Array
    force_noise_rel: jax.Array
    bending_noise: jax.Array
    position_noise: jax.Array


assert tuple(f.name for f in dataclasses.fields(GloveParams)) == tuple(_TABLE), "PARAMS out of sync"


def _check_variant(variant: str) -> None:
    if variant not in VARIANTS:
        raise JaxgloveError(f"unknown glove variant {variant!r}; expected one of {VARIANTS}")


def default_params(variant: str = "sata", **overrides: float) -> GloveParams:
    """Default parameters of a glove variant.

    Args:
      variant: ``"sata"`` (NAME-TAG, DC motors, 5 cm silicone cylinder O4 of 1433 N/m) or ``"bt"``
        (Exo-Glove Poly II, linear actuators, dynamometer of 78 mm).
      **overrides: ``name=value`` for any field of ``PARAMS``.

    Returns:
      ``GloveParams`` of float32 scalars.

    Raises:
      JaxgloveError: unknown variant or parameter name.
    """
    _check_variant(variant)
    col = 3 if variant == "sata" else 4
    values = {k: v[col] for k, v in _TABLE.items()}
    for k, v in overrides.items():
        if k not in values:
            raise JaxgloveError(f"unknown plant parameter {k!r}; known: {', '.join(sorted(values))}")
        values[k] = v
    return GloveParams(**{k: jnp.asarray(v, jnp.float32) for k, v in values.items()})


# ----------------------------------------------------------------------------------------------
# Model (static configuration + MJX model) and state
# ----------------------------------------------------------------------------------------------


@struct.dataclass
class GloveModel:
    """The compiled glove: MJX model and constants (pytree), plus static configuration.

    Build with :func:`make_model`. Array fields are constants of the hand (not fitted parameters).
    """

    mjx_model: Any
    q_rest: jax.Array  # [6] rad
    q_low: jax.Array  # [6] rad
    q_high: jax.Array  # [6] rad
    joint_scale: jax.Array  # [6]
    tendon_rest: jax.Array  # [4] m, tendon lengths at q_rest
    thumb_tip: jax.Array  # [3] m
    approach: jax.Array  # [3]
    variant: str = struct.field(pytree_node=False, default="sata")
    rate_hz: float = struct.field(pytree_node=False, default=100.0)
    n_substeps: int = struct.field(pytree_node=False, default=20)
    dt: float = struct.field(pytree_node=False, default=5e-4)
    tip_sites: tuple[int, ...] = struct.field(pytree_node=False, default=())
    tip_bodies: tuple[int, ...] = struct.field(pytree_node=False, default=())
    tip_joints: tuple[tuple[int, ...], ...] = struct.field(pytree_node=False, default=())


@struct.dataclass
class GloveState:
    """Plant state.

    Attributes:
      data: ``mjx.Data`` of the hand (qpos, qvel [6] rad, rad/s; kinematics of the last forward pass).
      drive_pos: [2] drive positions (flexion, extension), m of wire pulled in.
      drive_vel: [2] drive velocities, m/s.
      node: [4] wire position in the sheath y of the branches (flex_index, flex_middle, ext_index,
        ext_middle), m pulled in (see ``tsm.sheath_transmission``).
      direction: [4] friction direction state of the branches, in [-1, 1].
    """

    data: Any
    drive_pos: jax.Array
    drive_vel: jax.Array
    node: jax.Array
    direction: jax.Array


@functools.cache
def load_mj_model(dt: float = DT_TARGET) -> mujoco.MjModel:
    """The glove MJCF as a MuJoCo C model with timestep ``dt`` (s) (cached)."""
    m = mujoco.MjModel.from_xml_path(ASSET)
    m.opt.timestep = dt
    return m


def substeps_for(rate_hz: float) -> tuple[int, float]:
    """``(n_substeps, dt)`` for a sensor rate (Hz): the largest dt <= ``DT_TARGET`` dividing the period."""
    if not rate_hz > 0:
        raise JaxgloveError(f"rate_hz must be positive, got {rate_hz}")
    n = max(1, int(math.ceil(1.0 / (rate_hz * DT_TARGET) - 1e-9)))
    return n, 1.0 / (rate_hz * n)


@functools.cache
def make_model(variant: str = "sata", rate_hz: float | None = None) -> GloveModel:
    """Build (and cache) the glove model of a variant at a sensor rate.

    Args:
      variant: ``"sata"`` or ``"bt"``.
      rate_hz: Sensor rate (Hz); default 100 (SATA) or 80 (BT). Static.

    Returns:
      A ``GloveModel``.
    """
    _check_variant(variant)
    rate_hz = float(DEFAULT_RATE_HZ[variant] if rate_hz is None else rate_hz)
    n, dt = substeps_for(rate_hz)
    mj = load_mj_model(dt)
    _check_lean_step(mj)
    d = mujoco.MjData(mj)
    jid = [mj.joint(j).qposadr[0] for j in JOINTS]
    d.qpos[jid] = Q_REST
    mujoco.mj_forward(mj, d)
    tendon_rest = np.array([d.ten_length[mj.tendon(t).id] for t in TENDONS])
    tip_sites = (mj.site("index_tip").id, mj.site("middle_tip").id)
    tip_bodies = tuple(int(mj.site_bodyid[s]) for s in tip_sites)
    tip_joints = tuple(tuple(mj.joint(f"{f}_{j}").id for j in ("mcp", "pip", "dip")) for f in ("index", "middle"))
    thumb = d.site_xpos[mj.site("thumb_tip").id].copy()
    with jax.ensure_compile_time_eval():
        mx = mjx.put_model(mj)
        f32 = lambda x: jnp.asarray(np.asarray(x, np.float32))
        return GloveModel(
            mjx_model=mx,
            q_rest=f32(Q_REST),
            q_low=f32(Q_LOW),
            q_high=f32(Q_HIGH),
            joint_scale=f32(JOINT_SCALE),
            tendon_rest=f32(tendon_rest),
            thumb_tip=f32(thumb),
            approach=f32(APPROACH),
            variant=variant,
            rate_hz=rate_hz,
            n_substeps=n,
            dt=dt,
            tip_sites=tip_sites,
            tip_bodies=tip_bodies,
            tip_joints=tip_joints,
        )


def _mjx_model(model: GloveModel, params: GloveParams):
    """The MJX model with the traced joint damping of ``params`` (damping is integrated implicitly)."""
    damping = params.hand_damping * model.joint_scale
    return model.mjx_model.replace(dof_damping=damping.astype(model.mjx_model.dof_damping.dtype))


def init_state(model: GloveModel, params: GloveParams) -> GloveState:
    """Rest state: relaxed hand, drives at zero, friction direction neutral. Pure, jit/vmap-able."""
    m = _mjx_model(model, params)
    d = mjx.make_data(m)
    d = d.replace(qpos=model.q_rest.astype(d.qpos.dtype))
    d = mjx.forward(m, d)
    z2, z4 = jnp.zeros(2, jnp.float32), jnp.zeros(4, jnp.float32)
    return GloveState(data=d, drive_pos=z2, drive_vel=z2, node=z4, direction=z4)


# ----------------------------------------------------------------------------------------------
# Physics
# ----------------------------------------------------------------------------------------------


def passive_joint_torque(q: jax.Array, model: GloveModel, params: GloveParams) -> jax.Array:
    r"""Wearer's passive joint torque without damping [6] (N m).

    .. math:: \tau = -k_j (q - q_0) - A\left[e^{(q - q_{hi}) / w} - e^{(q_{lo} - q) / w}\right]

    A linear spring about the relaxed posture plus a double exponential that rises steeply toward the
    ends of the range of motion (soft joint limits; there are no MJCF limits). Damping
    ``b_j qdot`` is applied by MJX as ``dof_damping`` (implicit in the Euler integrator).

    Args:
      q: Joint angles [6] (rad).
      model: The glove model (rest posture, limits, per-joint scales).
      params: ``hand_stiffness``, ``hand_endrange_torque``, ``hand_endrange_width``.

    References:
      Esteki & Mansour, "An experimentally based nonlinear viscoelastic model of joint passive
      moment", J. Biomech. 1996; Kamper, Hornby, Rymer, "Extrinsic flexor muscles generate concurrent
      flexion of all three finger joints", J. Biomech. 2002 (passive finger moments).
    """
    k = params.hand_stiffness * model.joint_scale
    w = params.hand_endrange_width
    a = params.hand_endrange_torque
    return -k * (q - model.q_rest) - a * (jnp.exp((q - model.q_high) / w) - jnp.exp((model.q_low - q) / w))


@jax.custom_jvp
def _spd_solve(a: jax.Array, b: jax.Array) -> jax.Array:
    r"""``x = A^{-1} b`` for a symmetric positive definite ``A [n, n]`` (Cholesky), ``b [n]``.

    Forward mode reuses the primal factor: ``dx = A^{-1} (db - dA x)`` (one pair of triangular solves
    for all tangents, instead of differentiating the factorisation and both solves).
    """
    return jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(a), b)


@_spd_solve.defjvp
def _spd_solve_jvp(primals, tangents):
    a, b = primals
    da, db = tangents
    c = jax.scipy.linalg.cho_factor(a)
    x = jax.scipy.linalg.cho_solve(c, b)
    return x, jax.scipy.linalg.cho_solve(c, db - da @ x)


def _check_lean_step(mj: mujoco.MjModel) -> None:
    """The model features that `_mjx_step` leaves out must be absent (see its docstring)."""
    ok = (
        mj.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
        and mj.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
        and not mj.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_EULERDAMP
        and mj.ncam == 0
        and mj.nsensor == 0
        and mj.na == 0
        and mj.neq == 0
        and not np.any(mj.tendon_armature)
        and not np.any(mj.jnt_limited)
        and not np.any(mj.tendon_limited)
        and not np.any(mj.dof_frictionloss)
    )
    if not ok:
        raise JaxgloveError(f"{ASSET} uses a MuJoCo feature that the glove's lean MJX step leaves out")


def _mjx_step(m, d, bodies: tuple[int, ...], force: jax.Array, torque: jax.Array):
    r"""``mjx.step`` (Euler) of the glove MJCF with forces ``force, torque [B, 3]`` on ``bodies`` at their COM.

    The same operations as ``mjx.step(m, d.replace(xfrc_applied=...))`` for this model, minus the
    stages whose result is zero or unused here (checked by `_check_lean_step` when the model is built):
    tendon armature (zero: no ``M += J^T A J`` and no tendon bias force), the factorisation of ``M``
    and ``qacc_smooth = M^{-1} f`` (the Euler step solves with ``M + dt D`` instead), contacts and
    constraints (none), cameras and sensors (none), and ``xfrc_applied`` accumulated over every body
    (only the fingertip bodies carry a force). The Euler step (implicit joint damping ``D``):

    .. math:: (M + h D)\,\dot v = f_{passive} - c(q, v) + J_{ten}^T u + \tau + J_b^T F_b, \quad
       v' = v + h \dot v, \quad q' = q + h v'

    solved by `_spd_solve` (forward mode reuses the primal Cholesky factor). ``d.qacc`` is not
    updated (nothing reads it; MJX's step stores it only as the next warm start).
    """
    d = mjx.kinematics(m, d)
    d = mjx.com_pos(m, d)
    d = mjx.tendon(m, d)
    d = mjx.crb(m, d)
    d = mjx.transmission(m, d)
    d = d.tree_replace(
        {"_impl.actuator_velocity": d._impl.actuator_moment @ d.qvel, "_impl.ten_velocity": d._impl.ten_J @ d.qvel}
    )
    d = mjx.com_vel(m, d)
    d = mjx.passive(m, d)
    d = mjx.rne(m, d)
    d = mjx.fwd_actuation(m, d)
    idx = jnp.array(bodies)
    qfrc_x = jax.vmap(mjx.apply_ft, in_axes=(None, None, 0, 0, 0, 0))(m, d, force, torque, d.xipos[idx], idx).sum(0)
    qfrc = d.qfrc_passive - d.qfrc_bias + d.qfrc_actuator + d.qfrc_applied + qfrc_x
    qacc = _spd_solve(d._impl.M + jnp.diag(m.opt.timestep * m.dof_damping), qfrc)
    return mjx_advance(m, d.replace(qfrc_smooth=qfrc), d.act_dot, qacc)


def _substep(model: GloveModel, params: GloveParams, m, carry, command, theta):
    """One physics substep. Returns ``(state, aux)``; aux holds the true quantities of this substep."""
    state, _ = carry
    d = state.data
    dt = model.dt
    two = lambda v: jnp.stack([v[0], v[0], v[1], v[1]])  # [2] flex/ext -> [4] branches
    with jax.named_scope("tendon_sheath"):
        # glove-side wire taken up by the fingers (m), minus the slack of the glove fabric
        slack = jnp.stack([params.flex_slack, params.flex_slack, params.ext_slack, params.ext_slack])
        # tendon lengths at the current qpos: MJX's kinematics are those of the previous forward pass,
        # advanced by one step of the (already integrated) velocity: L + dt * J_ten qvel
        ten_j = d._impl.ten_J if hasattr(d, "_impl") and hasattr(d._impl, "ten_J") else d.ten_J
        length = d.ten_length + dt * (ten_j @ d.qvel)
        glove_pos = model.tendon_rest - length + slack
        inv = 1.0 / params.tendon_stiffness
        node, direction, tension_p, tension_d = tsm.sheath_transmission(
            two(state.drive_pos),
            glove_pos,
            state.node,
            state.direction,
            dt,
            proximal_stiffness=1.0 / (params.proximal_compliance * inv),
            distal_stiffness=1.0 / ((1.0 - params.proximal_compliance) * inv),
            mu=params.mu,
            wrap_angle=two(theta + params.theta_offset),
            stick_length=params.stick_length,
            transition_velocity=params.transition_velocity,
        )
        load = jnp.stack([tension_p[0] + tension_p[1], tension_p[2] + tension_p[3]])  # load cells
    with jax.named_scope("drive"):
        if model.variant == "sata":
            pos, vel, current = drives.dc_motor_step(
                state.drive_pos,
                state.drive_vel,
                command,
                load,
                dt,
                torque_constant=params.motor_torque_constant,
                gear_ratio=params.gear_ratio,
                gear_efficiency=params.gear_efficiency,
                spool_radius=params.spool_radius,
                rotor_inertia=params.rotor_inertia,
                viscous=params.motor_viscous,
                current_limit=params.current_limit,
                position_gain=params.position_gain,
                velocity_gain=params.velocity_gain,
            )
        else:
            pos, vel = drives.linear_actuator_step(
                state.drive_pos,
                command,
                load,
                dt,
                max_speed=params.actuator_speed,
                force_limit=params.actuator_force_limit,
                servo_gain=params.actuator_gain,
            )
            current = jnp.zeros(2, jnp.float32)
    with jax.named_scope("object_contact"):
        # fingertip pad position and velocity at the current state (hinge Jacobian axis x (p - anchor)
        # on the previous kinematics, advanced by dt * velocity like the tendon lengths)
        tips = d.site_xpos[jnp.array(model.tip_sites)]  # [2, 3]
        jnt = jnp.array(model.tip_joints)  # [2, 3]
        jac = jnp.cross(d.xaxis[jnt], tips[:, None, :] - d.xanchor[jnt])  # [2, 3 joints, 3]
        tip_vel = jnp.einsum("tjx,tj->tx", jac, d.qvel[jnt])
        tips = tips + dt * tip_vel
        delta = objects.pinch_penetration(tips, model.thumb_tip, model.approach, params.object_span)
        rate = -tip_vel @ model.approach
        force = objects.kelvin_voigt_force(delta, rate, params.object_stiffness, params.object_damping)  # [2]
        f = force[:, None] * model.approach
        torque = jnp.cross(tips - d.xipos[jnp.array(model.tip_bodies)], f)
    with jax.named_scope("hand_passive"):
        tau = passive_joint_torque(d.qpos, model, params)
    with jax.named_scope("mjx_step"):
        d = _mjx_step(m, d.replace(ctrl=-tension_d, qfrc_applied=tau), model.tip_bodies, f, torque)
    new = GloveState(data=d, drive_pos=pos, drive_vel=vel, node=node, direction=direction)
    aux = dict(
        tension_p=tension_p,
        tension_d=tension_d,
        current=current,
        force=force,
        delta=delta,
        wrap=theta + params.theta_offset,
        pos=pos,
        vel=vel,
        direction=direction[::2],
    )
    return new, aux


def _zero_aux() -> dict:
    z2, z4 = jnp.zeros(2, jnp.float32), jnp.zeros(4, jnp.float32)
    return dict(tension_p=z4, tension_d=z4, current=z2, force=z2, delta=z2, wrap=z2, pos=z2, vel=z2, direction=z2)


def _signals(model: GloveModel, params: GloveParams, state: GloveState, aux: dict, theta, key):
    """Sensor readings (noisy) and ground truth at the end of a sample interval. Scalars (N, m, A, rad)."""
    p = params
    z = jax.random.normal(key, (8,), jnp.float32)
    tp, td, force = aux["tension_p"], aux["tension_d"], aux["force"]
    flex_true = tp[0] + tp[1]
    ext_true = tp[2] + tp[3]
    q = state.data.qpos
    out = {
        "flex_tension_true": flex_true,
        "ext_tension_true": ext_true,
        "ext_tension_index_true": tp[2],
        "ext_tension_middle_true": tp[3],
        "flex_distal_tension_true": td[0] + td[1],
        "ext_distal_tension_true": td[2] + td[3],
        "force_index_true": force[0],
        "force_middle_true": force[1],
        "deformation_index": tsm.softplus_width(aux["delta"][0], 1e-5),
        "deformation_middle": tsm.softplus_width(aux["delta"][1], 1e-5),
        "drive_flex_true": aux["pos"][0],
        "drive_ext_true": aux["pos"][1],
        "drive_flex_velocity_true": aux["vel"][0],
        "theta_flex_true": aux["wrap"][0],
        "theta_ext_true": aux["wrap"][1],
        "sliding_flex": aux["direction"][0],
        "sliding_ext": aux["direction"][1],
    }
    for i, name in enumerate(JOINTS):
        out[f"q_{name}"] = q[i]
    ft = lambda v, zz: sensors.linear_sensor(v, p.flex_tension_gain, p.flex_tension_offset, p.loadcell_noise, zz)
    et = lambda v, zz: sensors.linear_sensor(v, p.ext_tension_gain, p.ext_tension_offset, p.loadcell_noise, zz)
    if model.variant == "sata":
        out["force_true"] = force[0]  # FSR on the index fingertip
        out["current_true"] = aux["current"][0]
        out["ext_tension_middle"] = et(tp[3], z[0])
        out["ext_tension_index"] = et(tp[2], z[1])
        out["flex_tension"] = ft(flex_true, z[2])
        out["encoder"] = sensors.quantize(aux["pos"][0], p.encoder_resolution)
        out["current"] = aux["current"][0] + p.current_noise * z[3]
        out["force"] = sensors.fsr(
            force[0], p.force_gain, p.force_offset, p.force_nonlinearity, p.force_noise, p.force_noise_rel, z[4]
        )
    else:
        total = force[0] + force[1]  # dynamometer: the fingers press its saddle
        out["force_true"] = total
        out["position"] = sensors.linear_sensor(aux["pos"][0], 1.0, 0.0, p.position_noise, z[0])
        out["flex_tension"] = ft(flex_true, z[1])
        out["ext_tension"] = et(ext_true, z[2])
        out["flex_bending"] = sensors.linear_sensor(theta[0], 1.0, 0.0, p.bending_noise, z[3])
        out["ext_bending"] = sensors.linear_sensor(theta[1], 1.0, 0.0, p.bending_noise, z[4])
        out["force"] = sensors.fsr(
            total, p.force_gain, p.force_offset, p.force_nonlinearity, p.force_noise, p.force_noise_rel, z[5]
        )
    return out


#: Noisy sensor channels returned by ``simulate`` per variant (the rest are ground truth).
SENSOR_CHANNELS = {v: gloves.get(v).sensor_channels for v in VARIANTS}


def sample_step(
    model: GloveModel,
    params: GloveParams,
    state: GloveState,
    command: jax.Array,
    theta: jax.Array,
    key: jax.Array,
) -> tuple[GloveState, dict[str, jax.Array]]:
    """Advance the plant by one sensor sample (``model.n_substeps`` physics substeps, inner scan).

    The command and theta are held (zero-order hold) over the sample interval. Use inside a
    closed-loop ``lax.scan`` (e.g. a PID on the FSR reading writing the next command).

    Args:
      model: From :func:`make_model` (fixes variant, rate, substep).
      params: ``GloveParams``.
      state: ``GloveState`` (from :func:`init_state` or a previous call).
      command: [2] drive position targets (flexion, extension), m of wire pulled in.
      theta: [2] sheath bending angles (flexion, extension) as measured by BoA, rad.
      key: PRNG key for the sensor noise of this sample.

    Returns:
      ``(state, signals)``; signals maps channel name -> scalar (see ``SENSOR_CHANNELS`` and the
      ``*_true`` ground-truth channels; units N, m, A, rad).
    """
    command = jnp.asarray(command, jnp.float32)
    theta = jnp.asarray(theta, jnp.float32)
    m = _mjx_model(model, params)

    def body(carry, _):
        return _substep(model, params, m, carry, command, theta), None

    (state, aux), _ = jax.lax.scan(body, (state, _zero_aux()), None, length=model.n_substeps)
    return state, _signals(model, params, state, aux, theta, key)


def rollout(
    model: GloveModel,
    params: GloveParams,
    command: jax.Array,
    theta: jax.Array,
    key: jax.Array,
    state: GloveState | None = None,
) -> tuple[GloveState, dict[str, jax.Array]]:
    """Run the plant over a command sequence; returns the final state and all per-sample signals.

    Args:
      model: From :func:`make_model`.
      params: ``GloveParams``.
      command: [S, 2] drive targets (flexion, extension), m of wire.
      theta: [S, 2] sheath bending (flexion, extension), rad.
      key: PRNG key (split per sample).
      state: Initial state; default :func:`init_state`.

    Returns:
      ``(final_state, trajectory)``, trajectory: channel -> [S] (sensor channels, ground truth,
      joint angles ``q_<joint>``, drive positions / velocities, friction direction states).
    """
    command = jnp.asarray(command, jnp.float32)
    theta = jnp.asarray(theta, jnp.float32)
    if command.ndim != 2 or command.shape[-1] != 2 or theta.shape != command.shape:
        raise JaxgloveError(f"command and theta must both be [S, 2]; got {command.shape}, {theta.shape}")
    if state is None:
        state = init_state(model, params)
    keys = jax.random.split(key, command.shape[0])

    def body(s, x):
        c, th, k = x
        return sample_step(model, params, s, c, th, k)

    return jax.lax.scan(body, state, (command, theta, keys))


def simulate(
    variant: str,
    params: GloveParams,
    command: jax.Array,
    theta: jax.Array,
    key: jax.Array,
    rate_hz: float | None = None,
) -> dict[str, jax.Array]:
    """Simulate one trial; the contract entry point for datasets (unbatched, jit/vmap-able).

    Args:
      variant: ``"sata"`` or ``"bt"`` (static).
      params: ``GloveParams`` (traced).
      command: [S, 2] drive position targets (flexion, extension) at the sensor rate, m of wire
        (see ``drives.sata_grasp_command`` / ``drives.bt_grasp_command``).
      theta: [S, 2] sheath bending (flexion, extension), rad.
      key: PRNG key for the sensor noise.
      rate_hz: Sensor rate (Hz, static); default 100 (SATA) / 80 (BT).

    Returns:
      channel -> [S]. SATA sensors: ``ext_tension_middle``, ``ext_tension_index``, ``flex_tension``
      (N), ``encoder`` (m of flexion wire), ``current`` (A, flexion motor), ``force`` (FSR, N). BT
      sensors: ``position`` (m, flexion potentiometer), ``flex_tension``, ``ext_tension`` (N),
      ``flex_bending``, ``ext_bending`` (rad, BoA), ``force`` (dynamometer, N). Ground truth:
      ``force_true`` (N), ``flex_tension_true`` etc. (see ``rollout``).
    """
    model = make_model(variant, rate_hz)
    _, traj = rollout(model, params, command, theta, key)
    return traj
