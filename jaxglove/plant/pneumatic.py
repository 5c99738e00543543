"""The SGPN soft pneumatic glove on a human hand, simulated in MuJoCo MJX.

A right hand (palm welded in place, five fingers of three hinges each, ``assets/hand_pneumatic.xml``)
wears a cloth glove with five pneumatic-network bending actuators (PNBA, Mosadegh et al. 2014): one
112 mm actuator of eleven chambers on the thumb, one 146 mm actuator of twelve chambers on each other
finger, driven by PWM solenoid valves between 0 and 13 psi (89.63 kPa) and sampled at 20 Hz, as in the
SGPN paper. A Leap Motion sensor reports the 78 joint-point coordinates of the paper, relative to the
palm centre.

Signal chain of one sample period ``T = 1 / RATE_HZ`` (all SI):

1. Valve / PWM: the command is a target pressure ``p_cmd`` [5] (Pa), held over the period. The chamber
   pressure follows it as a first-order lag with separate inflation and exhaust time constants,
   ``dp/dt = (p_cmd - p) / tau``, ``tau = tau_inflate if p_cmd > p else tau_deflate``, integrated exactly
   per physics substep.
2. Actuator (PNBA): a pressurised PNBA carries a bending moment that is nearly uniform along its
   length (pressure x chamber area x offset of the strain-limiting layer), so every joint ``j`` it
   spans receives ``w_j * G_f * p_f``, with ``w_j`` the fraction of the joint the actuator covers
   (``COVERAGE``). The silicone (Dragon Skin 30) resists bending with a stiffening (hyperelastic)
   moment ``-w_j * k_a * (1 + p_f / p_s) * (theta_j + theta_j**3 / theta_a**2)``; the actuator is
   straight at rest and, inflated, stiffer (its bending stiffness doubles at ``p_s``), so the
   pressurised glove holds the finger against gravity while the deflated one does not.
3. Wearer: passive joint stiffness about the relaxed posture, ``-k_j (theta_j - s * theta0_j)``,
   smooth end-range stops ``-k_s * d * (softplus((theta_j - theta_max_j) / d)
   - softplus((theta_min_j - theta_j) / d))`` and viscous damping ``-c_j dtheta_j/dt``.
4. Gravity and the hand's weight: the palm faces down (gravity along +z of the palm frame), tilted by
   ``hand_pitch`` (fingers down) and ``hand_roll``, plus a slow random wander of the unsupported wrist
   (Ornstein-Uhlenbeck, std ``wrist_wander``, time constant ``wrist_wander_tau``). At zero pressure the
   glove does not support the hand, so gravity and the weight of the fingers set the posture and the
   wander moves it; pressure stiffens the finger and the wander matters less (the paper's Fig. 5).
5. Sensors: Honeywell pressure sensors with white noise ``pressure_noise`` (Pa); the Leap Motion
   points with white noise ``position_noise`` (m, per coordinate; about 1.2 mm, the paper's [11]).

Torques of steps 2-3 are applied through ``qfrc_applied``; damping goes through ``dof_damping`` so the
Euler integrator treats it implicitly (physics substep 5 ms, 10 per sample). The MJCF has no joint
limits and no contacts, hence no constraint rows: ``mjx.step`` has no solver while-loop and
reverse-mode ``jax.grad`` works, as does ``jax.jacfwd``. Every physical parameter is a traced array
of ``PneumaticParams``.

Coordinates: palm frame, origin at the palm centre, x radial (towards the thumb), y distal (towards the
fingertips), z palmar (out of the palm); flexion moves fingertips towards +z. Since the palm is welded
at the world origin, the palm frame is the world frame and gravity is rotated instead of the hand.

Use ``simulate`` for a trial (unbatched; ``jax.vmap`` over trials, ``jax.jit`` with ``settle_s``
static), or ``init_state`` / ``step`` / ``observe`` to drive the plant sample by sample.

References:
  Use of Deep Learning for Position Estimation and Control of Soft Glove (the SGPN paper): PNBA glove,
  0-13 psi at 20 Hz, 78-dimensional Leap Motion positions, errors largest at zero pressure.
  B. Mosadegh et al., "Pneumatic networks for soft robotics that actuate rapidly", Adv. Funct. Mater.
  24 (2014) 2163-2170: the PNBA.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import io
from collections.abc import Mapping
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

with contextlib.redirect_stdout(io.StringIO()):  # mjx prints "Failed to import warp" without warp
    from mujoco import mjx

from jaxglove.errors import JaxgloveError

ASSET = Path(__file__).parent / "assets" / "hand_pneumatic.xml"

RATE_HZ = 20.0
"""Sampling rate of the pressure sensors and the Leap Motion (Hz)."""
PSI = 6894.757293168361
"""One psi in Pa."""
PRESSURE_MAX = 13.0 * PSI
"""Top of the paper's PWM pressure range, 13 psi = 89.63 kPa (Pa)."""

FINGERS = ("thumb", "index", "middle", "ring", "pinky")
JOINTS = {
    "thumb": ("cmc", "mcp", "ip"),
    "index": ("mcp", "pip", "dip"),
    "middle": ("mcp", "pip", "dip"),
    "ring": ("mcp", "pip", "dip"),
    "pinky": ("mcp", "pip", "dip"),
}
JOINT_NAMES = tuple(f"{f}_{j}" for f in FINGERS for j in JOINTS[f])
"""The 15 hinges in ``qpos`` order: finger by finger (``FINGERS``), proximal to distal."""
POINTS = ("metacarpal", "proximal", "intermediate", "distal", "tip")
"""Leap Motion joint points of a finger: the base of each bone, then the tip."""
POSITION_NAMES = tuple(f"{f}_{p}_{c}" for f in FINGERS for p in POINTS for c in "xyz") + (
    "palm_x",
    "palm_y",
    "palm_z",
)
"""The 78 position channels of the SGPN paper, in order: for each finger (thumb, index, middle, ring,
pinky) the points metacarpal base, proximal base, intermediate base, distal base, tip, each as x, y, z;
then the palm centre (``palm_x``, ``palm_y``, ``palm_z``) last. Palm frame coordinates (m). The
thumb's metacarpal point equals its proximal point (Leap's zero-length thumb metacarpal)."""
PRESSURE_NAMES = tuple(f"p_{f}" for f in FINGERS)

# Per finger, proximal to distal joint (thumb: CMC, MCP, IP).
COVERAGE = np.array([[0.6, 1.0, 0.9]] + [[1.0, 1.0, 0.8]] * 4)
"""Fraction ``w_j`` of each joint spanned by its finger's actuator ``[5, 3]`` (the 112 mm thumb
actuator reaches only part of the CMC; the 146 mm ones end over the distal phalanx)."""
REST_ANGLES = np.array([[0.10, 0.15, 0.10]] + [[0.25, 0.35, 0.15]] * 4)
"""Relaxed-hand joint angles ``theta0`` without gravity and glove ``[5, 3]`` (rad)."""
JOINT_RANGE = np.array(
    [
        [[-0.3, 0.9], [-0.2, 1.0], [-0.3, 1.4]],
        [[-0.35, 1.6], [-0.05, 1.9], [-0.1, 1.4]],
        [[-0.35, 1.6], [-0.05, 1.9], [-0.1, 1.4]],
        [[-0.35, 1.6], [-0.05, 1.9], [-0.1, 1.4]],
        [[-0.35, 1.6], [-0.05, 1.9], [-0.1, 1.4]],
    ]
)
"""Anatomical range ``[5, 3, (min, max)]`` (rad) where the smooth end-range stops engage."""


class ParamSpec(NamedTuple):
    """A physical parameter: SI unit, plausible bounds (for sweeps / sysid) and meaning."""

    unit: str
    bounds: tuple[float, float]
    description: str


PARAMS: dict[str, ParamSpec] = {
    **{
        f"gain_{f}": ParamSpec(
            "N m/Pa",
            (1e-7, 1e-5),
            f"PNBA bending moment per chamber pressure on each {f} joint it spans (scaled by COVERAGE)",
        )
        for f in FINGERS
    },
    "actuator_stiffness": ParamSpec(
        "N m/rad", (0.0, 0.3), "linear bending stiffness of the actuator elastomer over one joint"
    ),
    "actuator_stiffening": ParamSpec(
        "rad", (0.3, 5.0), "bending angle at which the elastomer's cubic (hyperelastic) term equals the linear one"
    ),
    "stiffening_pressure": ParamSpec(
        "Pa", (5e3, 1e7), "chamber pressure at which the actuator's bending stiffness has doubled"
    ),
    "stiffness_proximal": ParamSpec("N m/rad", (0.005, 0.5), "wearer's passive stiffness of the MCP joints"),
    "stiffness_middle": ParamSpec("N m/rad", (0.002, 0.3), "wearer's passive stiffness of the PIP joints"),
    "stiffness_distal": ParamSpec("N m/rad", (0.001, 0.2), "wearer's passive stiffness of the DIP joints"),
    "thumb_stiffness_scale": ParamSpec(
        "1", (0.2, 10.0), "thumb CMC/MCP/IP passive stiffness relative to the fingers' MCP/PIP/DIP"
    ),
    "rest_scale": ParamSpec("1", (0.0, 2.0), "scale of the relaxed-hand joint angles REST_ANGLES"),
    "damping_proximal": ParamSpec("N m s/rad", (1e-4, 0.1), "viscous damping of MCP (thumb CMC) joints"),
    "damping_middle": ParamSpec("N m s/rad", (1e-4, 0.1), "viscous damping of PIP (thumb MCP) joints"),
    "damping_distal": ParamSpec("N m s/rad", (1e-4, 0.1), "viscous damping of DIP (thumb IP) joints"),
    "end_stop_stiffness": ParamSpec("N m/rad", (0.0, 5.0), "stiffness of the smooth end-range stops"),
    "end_stop_width": ParamSpec("rad", (0.01, 0.5), "softplus width of the end-range stops"),
    "mass_scale": ParamSpec("1", (0.5, 2.0), "scale of all finger masses and inertias (hand size / glove)"),
    "tau_inflate": ParamSpec("s", (0.02, 2.0), "pressure time constant while the valve fills the actuator"),
    "tau_deflate": ParamSpec("s", (0.02, 2.0), "pressure time constant while the actuator exhausts"),
    "hand_pitch": ParamSpec("rad", (-1.5, 1.5), "tilt of the palm-down hand about x, fingers downward positive"),
    "hand_roll": ParamSpec("rad", (-1.5, 1.5), "roll of the palm-down hand about y, thumb downward positive"),
    "wrist_wander": ParamSpec("rad", (0.0, 0.5), "std of the random wander of the wrist orientation"),
    "wrist_wander_tau": ParamSpec("s", (0.1, 10.0), "correlation time of the wrist wander"),
    "pressure_noise": ParamSpec("Pa", (0.0, 5000.0), "white noise std of the pressure sensors"),
    "position_noise": ParamSpec("m", (0.0, 0.01), "white noise std of each Leap Motion coordinate"),
}
"""Every field of ``PneumaticParams``: name -> ``ParamSpec(unit, bounds, description)``."""

_DEFAULTS = {
    "gain_thumb": 7.84e-7,
    "gain_index": 1.928e-6,
    "gain_middle": 1.601e-6,
    "gain_ring": 1.626e-6,
    "gain_pinky": 1.226e-6,
    "actuator_stiffness": 0.04,
    "actuator_stiffening": 1.2,
    "stiffening_pressure": 3.0e4,
    "stiffness_proximal": 0.05,
    "stiffness_middle": 0.03,
    "stiffness_distal": 0.015,
    "thumb_stiffness_scale": 2.0,
    "rest_scale": 1.0,
    "damping_proximal": 0.008,
    "damping_middle": 0.004,
    "damping_distal": 0.002,
    "end_stop_stiffness": 0.5,
    "end_stop_width": 0.05,
    "mass_scale": 1.0,
    "tau_inflate": 0.25,
    "tau_deflate": 0.35,
    "hand_pitch": 0.4,
    "hand_roll": 0.0,
    "wrist_wander": 0.2,
    "wrist_wander_tau": 1.5,
    "pressure_noise": 400.0,
    "position_noise": 1.2e-3,
}


@struct.dataclass
class PneumaticParams:
    """Physical parameters of the glove-and-hand plant; every field a traced scalar array (SI).

    See ``PARAMS`` for units, bounds and meaning. Build with ``default_params()`` and change with
    ``with_overrides`` (or ``dataclasses.replace``).
    """

    gain_thumb: jax.Array
    gain_index: jax.Array
    gain_middle: jax.Array
    gain_ring: jax.Array
    gain_pinky: jax.Array
    actuator_stiffness: jax.Array
    actuator_stiffening: jax.Array
    stiffening_pressure: jax.Array
    stiffness_proximal: jax.Array
    stiffness_middle: jax.Array
    stiffness_distal: jax.Array
    thumb_stiffness_scale: jax.Array
    rest_scale: jax.Array
    damping_proximal: jax.Array
    damping_middle: jax.Array
    damping_distal: jax.Array
    end_stop_stiffness: jax.Array
    end_stop_width: jax.Array
    mass_scale: jax.Array
    tau_inflate: jax.Array
    tau_deflate: jax.Array
    hand_pitch: jax.Array
    hand_roll: jax.Array
    wrist_wander: jax.Array
    wrist_wander_tau: jax.Array
    pressure_noise: jax.Array
    position_noise: jax.Array


assert tuple(f.name for f in dataclasses.fields(PneumaticParams)) == tuple(PARAMS) == tuple(_DEFAULTS)


def default_params() -> PneumaticParams:
    """The default plant: an adult hand (hand length 0.19 m) in the SGPN glove.

    Gains are calibrated so that 13 psi held from rest moves the fingertips by the paper's Table 2
    distances (thumb 34 mm, index 73 mm, middle 70 mm, ring 69 mm, pinky 46 mm, steady state, no
    wrist wander). Stiffness and damping magnitudes follow ``/work/shared/PLANT_NOTES.md`` (passive
    finger joints 0.01-0.5 N m/rad); masses are finger segments plus the glove's share (MJCF).
    """
    return PneumaticParams(**{k: jnp.asarray(v, dtype=jnp.float32) for k, v in _DEFAULTS.items()})


def with_overrides(params: PneumaticParams, overrides: Mapping[str, float] | None) -> PneumaticParams:
    """``params`` with some fields set by name (the ``PARAMS`` names).

    Raises:
      JaxgloveError: a name is not in ``PARAMS``.
    """
    if not overrides:
        return params
    unknown = [k for k in overrides if k not in PARAMS]
    if unknown:
        raise JaxgloveError(
            f"unknown pneumatic plant parameter(s) {', '.join(map(repr, unknown))}; known: {', '.join(PARAMS)}"
        )
    return params.replace(**{k: jnp.asarray(v, dtype=jnp.float32) for k, v in overrides.items()})


def params_to_dict(params: PneumaticParams) -> dict[str, float]:
    """All parameter values as plain floats, by ``PARAMS`` name (for dataset metadata)."""
    # str() of a float32 is its shortest round-tripping decimal (3.07e-07, not 3.0699999e-07).
    return {k: float(str(np.float32(getattr(params, k)))) for k in PARAMS}


@struct.dataclass
class PneumaticState:
    """State of the plant between samples.

    Attributes:
      data: ``mjx.Data`` of the hand (``qpos``/``qvel`` [15] rad, rad/s, in ``JOINT_NAMES`` order).
      pressure: ``[5]`` chamber pressures (Pa), ``FINGERS`` order.
      wander: ``[2]`` current wrist wander (pitch, roll) (rad).
    """

    data: mjx.Data
    pressure: jax.Array
    wander: jax.Array


class _Static(NamedTuple):
    model: mjx.Model
    data0: mjx.Data
    site_index: np.ndarray  # [26] site ids for the 25 finger points + palm centre
    substeps: int


@functools.lru_cache(maxsize=1)
def _static() -> _Static:
    mj = mujoco.MjModel.from_xml_path(str(ASSET))
    if mj.njnt != 15 or tuple(mj.joint(i).name for i in range(mj.njnt)) != JOINT_NAMES:
        raise JaxgloveError(f"{ASSET}: joints do not match JOINT_NAMES")
    sites = []
    for f in FINGERS:
        for p in POINTS:
            if f == "thumb" and p == "metacarpal":
                p = "proximal"  # Leap publishes the thumb's metacarpal at its proximal point.
            sites.append(f"{f}_{p}_base" if p != "tip" else f"{f}_tip")
    sites.append("palm_centre")
    site_index = np.array([mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_SITE, s) for s in sites])
    if np.any(site_index < 0):
        raise JaxgloveError(f"{ASSET}: missing Leap Motion sites")
    substeps = int(round(1.0 / (RATE_HZ * mj.opt.timestep)))
    with jax.ensure_compile_time_eval():  # concrete arrays even when first called under jit
        model = mjx.put_model(mj)
        data0 = mjx.make_data(model)
    return _Static(model, data0, site_index, substeps)


def _per_joint(params: PneumaticParams) -> dict[str, jax.Array]:
    """Per-joint ``[5, 3]`` arrays of the traced parameters."""
    one = jnp.ones((5, 1))
    thumb = jnp.array([1.0, 0, 0, 0, 0])[:, None]
    scale = 1.0 + thumb * (params.thumb_stiffness_scale - 1.0)
    stiff = jnp.stack([params.stiffness_proximal, params.stiffness_middle, params.stiffness_distal]) * one * scale
    damp = jnp.stack([params.damping_proximal, params.damping_middle, params.damping_distal]) * one
    gain = jnp.stack([params.gain_thumb, params.gain_index, params.gain_middle, params.gain_ring, params.gain_pinky])
    return {"stiffness": stiff, "damping": damp, "gain": gain[:, None] * jnp.asarray(COVERAGE, jnp.float32)}


def joint_torques(params: PneumaticParams, qpos: jax.Array, pressure: jax.Array) -> jax.Array:
    """Actuator and passive torques on the 15 hinges (damping excluded, it goes to ``dof_damping``).

    ``tau_j = w_j G_f p_f - w_j k_a (1 + p_f / p_s) (theta_j + theta_j^3 / theta_a^2)
    - k_j (theta_j - s theta0_j)
    - k_s d [softplus((theta_j - theta_max_j) / d) - softplus((theta_min_j - theta_j) / d)]``.

    Args:
      params: plant parameters.
      qpos: ``[15]`` joint angles (rad), ``JOINT_NAMES`` order.
      pressure: ``[5]`` chamber pressures (Pa).

    Returns:
      ``[15]`` joint torques (N m), flexion positive.

    References:
      Mosadegh et al. 2014 (PNBA bending moment); the SGPN paper (PNBA glove).
    """
    pj = _per_joint(params)
    theta = qpos.reshape(5, 3)
    cover = jnp.asarray(COVERAGE, qpos.dtype)
    act = pj["gain"] * pressure[:, None]
    k_act = params.actuator_stiffness * (1.0 + pressure[:, None] / params.stiffening_pressure)
    elastomer = cover * k_act * (theta + theta**3 / params.actuator_stiffening**2)
    wearer = pj["stiffness"] * (theta - params.rest_scale * jnp.asarray(REST_ANGLES, qpos.dtype))
    d = params.end_stop_width
    lo, hi = jnp.asarray(JOINT_RANGE[..., 0], qpos.dtype), jnp.asarray(JOINT_RANGE[..., 1], qpos.dtype)
    stops = params.end_stop_stiffness * d * (jax.nn.softplus((theta - hi) / d) - jax.nn.softplus((lo - theta) / d))
    return (act - elastomer - wearer - stops).reshape(15)


def gravity_vector(params: PneumaticParams, wander: jax.Array) -> jax.Array:
    """Gravity in the palm frame ``[3]`` (m/s^2): ``g (sin r, sin p cos r, cos p cos r)``.

    ``p = hand_pitch + wander[0]``, ``r = hand_roll + wander[1]``; ``p = r = 0`` is palm down.
    """
    p = params.hand_pitch + wander[0]
    r = params.hand_roll + wander[1]
    return 9.81 * jnp.stack([jnp.sin(r), jnp.sin(p) * jnp.cos(r), jnp.cos(p) * jnp.cos(r)])


def _model(params: PneumaticParams, wander: jax.Array) -> mjx.Model:
    st = _static()
    m = st.model
    return m.replace(
        opt=m.opt.replace(gravity=gravity_vector(params, wander).astype(m.opt.gravity.dtype)),
        dof_damping=_per_joint(params)["damping"].reshape(15).astype(m.dof_damping.dtype),
        body_mass=m.body_mass * params.mass_scale,
        body_inertia=m.body_inertia * params.mass_scale,
    )


def init_state(params: PneumaticParams, wander: jax.Array | None = None) -> PneumaticState:
    """The hand at its relaxed angles ``rest_scale * REST_ANGLES``, at rest, at zero pressure.

    Not yet settled under gravity and the glove; ``simulate`` settles it first.

    Args:
      params: plant parameters.
      wander: ``[2]`` initial wrist wander (rad); zeros if None.
    """
    d0 = _static().data0
    qpos = (params.rest_scale * jnp.asarray(REST_ANGLES, jnp.float32)).reshape(15).astype(d0.qpos.dtype)
    wander = jnp.zeros(2, d0.qpos.dtype) if wander is None else wander
    return PneumaticState(data=d0.replace(qpos=qpos), pressure=jnp.zeros(5, d0.qpos.dtype), wander=wander)


def _advance(
    params: PneumaticParams, state: PneumaticState, pressure_cmd: jax.Array, wander_noise: jax.Array
) -> tuple[PneumaticState, jax.Array]:
    """``step``, also returning the Leap points ``[26, 3]`` of ``state`` (from the first substep's
    forward kinematics, so that a rollout needs no extra kinematics pass)."""
    st = _static()
    dtype = state.pressure.dtype
    h = st.model.opt.timestep
    model = _model(params, state.wander)

    def substep(carry, _):
        data, p = carry
        tau = jnp.where(pressure_cmd > p, params.tau_inflate, params.tau_deflate)
        p = p + (1.0 - jnp.exp(-h / tau)) * (pressure_cmd - p)
        data = data.replace(qfrc_applied=joint_torques(params, data.qpos, p).astype(data.qpos.dtype))
        data = mjx.step(model, data)  # site_xpos: forward kinematics of the qpos before this substep
        return (data, p), data.site_xpos[st.site_index]

    with jax.named_scope("pneumatic_substeps"):
        (data, p), points = jax.lax.scan(substep, (state.data, state.pressure), None, length=st.substeps)
    a = jnp.exp(-1.0 / (RATE_HZ * params.wrist_wander_tau))
    wander = a * state.wander + params.wrist_wander * jnp.sqrt(1.0 - a**2) * wander_noise
    return PneumaticState(data=data, pressure=p, wander=wander.astype(dtype)), points[0]


def step(
    params: PneumaticParams, state: PneumaticState, pressure_cmd: jax.Array, wander_noise: jax.Array | None = None
) -> PneumaticState:
    """Advances the plant by one sample period ``1 / RATE_HZ`` (an inner scan of physics substeps).

    Per substep ``h`` (``assets/hand_pneumatic.xml`` timestep, 5 ms): pressure
    ``p <- p + (1 - exp(-h / tau)) (p_cmd - p)``, joint torques ``joint_torques(params, q, p)`` into
    ``qfrc_applied``, then ``mjx.step`` (Euler, damping implicit). Wrist wander per sample (exact
    Ornstein-Uhlenbeck): ``w <- a w + sigma sqrt(1 - a^2) n``, ``a = exp(-T / tau_w)``.

    Args:
      params: plant parameters.
      state: current state.
      pressure_cmd: ``[5]`` PWM target pressures (Pa), held over the period.
      wander_noise: ``[2]`` standard normal draws for the wrist wander; zeros if None.

    Returns:
      The state one sample later.
    """
    if wander_noise is None:
        wander_noise = jnp.zeros(2, state.pressure.dtype)
    return _advance(params, state, pressure_cmd, wander_noise)[0]


def observe(state: PneumaticState) -> jax.Array:
    """Noise-free Leap Motion positions ``[78]`` (m, palm frame) in ``POSITION_NAMES`` order."""
    st = _static()
    d = mjx.kinematics(st.model, state.data)
    return d.site_xpos[st.site_index].reshape(78)


def simulate(
    params: PneumaticParams, pressure_cmd: jax.Array, key: jax.Array, *, settle_s: float = 2.0
) -> dict[str, jax.Array]:
    """One trial: settle at zero pressure, then follow the PWM pressure commands at 20 Hz.

    Sample ``k`` is read at ``t = k / RATE_HZ`` (the sensors are read, then ``pressure_cmd[k]`` is sent
    and held until the next sample). Unbatched; ``jax.vmap`` over trials; ``jax.jit`` with
    ``static_argnames="settle_s"``.

    Args:
      params: plant parameters.
      pressure_cmd: ``[S, 5]`` PWM target pressures (Pa), 0 to ``PRESSURE_MAX``, ``FINGERS`` order.
      key: PRNG key for the wrist wander and the sensor noise.
      settle_s: static; seconds at zero pressure before the first sample, from the relaxed angles.

    Returns:
      ``pressure`` ``[S, 5]`` measured pressures (Pa, with sensor noise); ``pressure_true`` ``[S, 5]``;
      ``positions`` ``[S, 78]`` Leap Motion positions (m, palm frame, with sensor noise; the thumb's
      metacarpal and proximal points carry the same reading); ``positions_clean`` ``[S, 78]``
      noise-free; ``qpos`` ``[S, 15]`` joint angles (rad); ``gravity`` ``[S, 3]`` (m/s^2, palm frame).

    Examples:
      >>> import jax, jax.numpy as jnp
      >>> from jaxglove.plant import pneumatic as pn
      >>> cmd = jnp.full((40, 5), pn.PRESSURE_MAX)  # 2 s at 13 psi
      >>> out = pn.simulate_jit(pn.default_params(), cmd, jax.random.key(0))
      >>> out["positions"].shape
      (40, 78)

    References:
      The SGPN paper (Sections 2.2 and 3.1: 0-13 psi, 20 Hz, 78 positions relative to the palm).
    """
    pressure_cmd = jnp.asarray(pressure_cmd)
    num = pressure_cmd.shape[0]
    n_settle = int(round(settle_s * RATE_HZ))
    dtype = _static().data0.qpos.dtype
    k_init, k_wander, k_press, k_pos = jax.random.split(key, 4)
    state = init_state(params, params.wrist_wander * jax.random.normal(k_init, (2,), dtype))
    cmd = jnp.concatenate([jnp.zeros((n_settle, 5), dtype), pressure_cmd.astype(dtype)])
    noise = jax.random.normal(k_wander, (n_settle + num, 2), dtype)

    def sample(state, inputs):
        c, n = inputs
        new_state, points = _advance(params, state, c, n)
        return new_state, (state.pressure, points.reshape(78), state.data.qpos, gravity_vector(params, state.wander))

    _, (p_true, pos, qpos, grav) = jax.lax.scan(sample, state, (cmd, noise))
    p_true, pos, qpos, grav = (a[n_settle:] for a in (p_true, pos, qpos, grav))
    pos_noise = jax.random.normal(k_pos, (num, 26, 3), dtype)
    pos_noise = pos_noise.at[:, 0].set(pos_noise[:, 1])  # thumb metacarpal == thumb proximal reading
    return {
        "pressure": p_true + params.pressure_noise * jax.random.normal(k_press, (num, 5), dtype),
        "pressure_true": p_true,
        "positions": pos + params.position_noise * pos_noise.reshape(num, 78),
        "positions_clean": pos,
        "qpos": qpos,
        "gravity": grav,
    }


simulate_jit = jax.jit(simulate, static_argnames=("settle_s",))
"""``jax.jit(simulate)``, one cache shared by the SGPN protocol and its callers."""


def fingertip_indices(finger: str) -> np.ndarray:
    """Columns ``[3]`` (x, y, z) of a finger's tip in the 78 positions."""
    return np.array([POSITION_NAMES.index(f"{finger}_tip_{c}") for c in "xyz"])
