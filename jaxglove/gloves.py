"""One description per glove: channels, units, rates, windows, objects, drive ratios, perturbations.

Every fact about a glove that more than one subsystem needs lives here, once: the protocols
(`jaxglove.data.protocols`), the plant (`jaxglove.plant.glove`'s sensor channels and rates), the
control loop (`jaxglove.control`), the sweeps (`jaxglove.sweep`), system identification
(`jaxglove.sysid`) and CSV import read them from `get`. Code asks the description (``glove.targets``,
``glove.drive_position``), never the glove's name.

`Glove.channels` is the one map from the plant's signals of a sample (or of a whole trial) to the
estimator's input channels: the protocols build their datasets with it and the closed loop builds
the estimator's window with it, so an estimator sees in the loop exactly the inputs it was trained
on.

This module imports numpy only (no jax, no MuJoCo), so that reading a glove's channel names (``jaxglove
data import``) stays light; `Glove.channels` computes with jax.numpy when given jax arrays.

References:
  SATA-LSTM paper: Sec. III.A-B, Table I (objects), Table II (inputs), Sec. IV.F (repeatability).
  BT-LSTM paper: Sec. III.A-B (hardware, protocol), Sec. III.C.1 (inputs x^(1)..x^(8)), Sec. IV.F.
  The SGPN paper: Sec. 3.1, Table 1 (pressures in, 78 Leap Motion coordinates out, 20 Hz).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from types import MappingProxyType
from typing import Any

import numpy as np

from jaxglove.errors import JaxgloveError

# ----------------------------------------------------------------------------------------------------
# Signals -> channels


def _xp(*arrays):
    """numpy for numpy inputs (datasets stay bit-exact numpy arithmetic), jax.numpy otherwise."""
    if all(isinstance(a, (np.ndarray, np.generic, float, int)) for a in arrays if a is not None):
        return np
    import jax.numpy as jnp  # only reached with jax arrays in hand: jax is imported already

    return jnp


def difference(x, prev):
    """``x - prev``, and 0 at a trial's first sample (``prev`` None). Same unit as ``x``."""
    return 0.0 * x if prev is None else x - prev


#: Below this change of the BT flexion command per sample (m) the movement state is "static"
#: (1.6 mm/s at 80 Hz): the small corrections of a force controller holding a force count as static,
#: like the protocol's holds.
MOVING_THRESHOLD = 2e-5


def moving_state(cmd, prev_cmd):
    """BT movement state x^(2): 1 while the commanded flexion position changes, else 0. Elementwise.

    ``|c_k - c_{k-1}| > MOVING_THRESHOLD`` (m per sample), 0 at a trial's first sample. The protocol
    (on its planned command) and the closed loop (on the PID's command) both call this, so the
    state means the same in training and in the loop.

    Args:
      cmd: ``[...]`` flexion command of this sample (m of wire).
      prev_cmd: the previous sample's, or None at the first sample.

    Returns:
      ``[...]`` float32 0/1.

    References:
      BT-LSTM paper, Sec. III.C.1 (movement state, static vs moving).
    """
    xp = _xp(cmd, prev_cmd)
    dc = difference(cmd, prev_cmd)
    return (xp.abs(dc) > np.float32(MOVING_THRESHOLD)).astype(np.float32)


def _stack(xp, cols):
    return xp.stack([xp.asarray(v, np.float32) for v in cols], axis=-1)


def _sata_channels(sig, prev, cmd, prev_cmd, grasping):
    """SATA Table II: extension tensions (middle, index), flexion tension (N), encoder (m), current (A),
    and the encoder's and current's differences to the previous sample."""
    xp = _xp(sig["encoder"])
    p = prev or {}
    return _stack(
        xp,
        [
            sig["ext_tension_middle"],
            sig["ext_tension_index"],
            sig["flex_tension"],
            sig["encoder"],
            sig["current"],
            difference(sig["encoder"], p.get("encoder")),
            difference(sig["current"], p.get("current")),
        ],
    )


def _bt_channels(sig, prev, cmd, prev_cmd, grasping):
    """BT Sec. III.C.1, x^(1)..x^(8): grasping state, movement state (`moving_state`), commanded and
    measured flexion position (m), flexion and extension tension (N), flexion and extension sheath
    bending (rad)."""
    c = cmd[..., 0]
    xp = _xp(c)
    return _stack(
        xp,
        [
            xp.asarray(grasping, np.float32) + 0.0 * c,
            moving_state(c, None if prev_cmd is None else prev_cmd[..., 0]),
            c,
            sig["position"],
            sig["flex_tension"],
            sig["ext_tension"],
            sig["flex_bending"],
            sig["ext_bending"],
        ],
    )


def _sgpn_channels(sig, prev, cmd, prev_cmd, grasping):
    """SGPN: the five measured chamber pressures (Pa)."""
    return _xp(sig["pressure"]).asarray(sig["pressure"], np.float32)


# ----------------------------------------------------------------------------------------------------
# The description


@dataclasses.dataclass(frozen=True, eq=False)
class Glove:
    """What jaxglove knows about one glove and its paper's protocol (static facts, SI units).

    Attributes:
      name: ``"sata"``, ``"bt"`` or ``"sgpn"`` (= the protocol's name and the plant variant's).
      inputs: the estimator's input channels, in column order.
      targets: the estimator's targets, in column order.
      units: channel -> SI unit, for every input and target.
      rate_hz: sensor (= protocol) sampling rate.
      window: the paper's window length ``T`` (samples).
      objects: the protocol's object table, name -> properties (recorded in ``dataset.meta``).
      main_objects: the objects of the ``train`` / ``test`` splits, in table order.
      sensor_channels: the plant's noisy sensor outputs (``jaxglove.plant.glove.simulate``).
      fit_channels: the sensor channels system identification fits (the bending is an input).
      drive_position: the signal that measures the flexion drive's position.
      command_channel: the input channel that records the flexion command (BT), or "" where the
        command is the protocol's standard grasp (SATA, `SATA_PULL`, `SATA_EXT_RELEASE`).
      ext_ratio: extension wire released per metre of flexion wire pulled (the drives' coupling).
      repeat_perturbation: the reassembled system of the ``repeat`` split: plant parameter ->
        ``("add" | "mul", std)`` (`jaxglove.data.protocols`).
      loop_theta: sheath bending held during force-control runs, (flexion, extension) rad.
      random_bending: whether the sheaths are relocated at random per trial (BT).
      grasp_levels: range of flexion command levels of random control grasps (m of wire).
      channel_fn: the signals -> channels map (`channels`).
    """

    name: str
    inputs: tuple[str, ...]
    targets: tuple[str, ...]
    units: Mapping[str, str]
    rate_hz: float
    window: int
    objects: Mapping[str, Mapping[str, Any]]
    main_objects: tuple[str, ...]
    channel_fn: Callable = dataclasses.field(repr=False)
    sensor_channels: tuple[str, ...] = ()
    fit_channels: tuple[str, ...] = ()
    drive_position: str = ""
    command_channel: str = ""
    ext_ratio: float = 0.0
    repeat_perturbation: Mapping[str, tuple[str, float]] = dataclasses.field(default_factory=dict)
    loop_theta: tuple[float, float] = (0.0, 0.0)
    random_bending: bool = False
    grasp_levels: tuple[float, float] = (0.0, 0.0)

    @property
    def has_stiffness(self) -> bool:
        """Whether the estimator also estimates the object's stiffness (SATA)."""
        return "stiffness" in self.targets

    def channels(self, sig: Mapping, prev: Mapping | None, cmd=None, prev_cmd=None, grasping=None):
        """The estimator's input channels of one sample (scalars) or of a whole trial (``[S]`` arrays).

        Elementwise: the same call computes one sample of the closed loop and, with ``prev`` the
        signals shifted by one sample (`trial_channels`), a whole trial of a dataset.

        Args:
          sig: the plant's signals (`jaxglove.plant.glove.sample_step`, ``simulate``).
          prev: the previous sample's signals, or None at a trial's first sample (differences 0).
          cmd: ``[..., 2]`` drive command applied over the sample (m; BT).
          prev_cmd: the previous sample's command, or None at the first sample.
          grasping: ``[...]`` 1 while the operator grasps (BT state x^(1)), else 0.

        Returns:
          ``[..., F]`` float32 channels in `inputs` order (physical units).
        """
        return self.channel_fn(sig, prev, cmd, prev_cmd, grasping)

    def trial_channels(self, traj: Mapping, cmd=None, grasping=None):
        """`channels` of a whole trial: ``traj`` channel -> ``[S]``, ``cmd [S, 2]``; returns ``[S, F]``."""
        prev = {k: _shift(v) for k, v in traj.items()}
        return self.channels(traj, prev, cmd, None if cmd is None else _shift(cmd), grasping)


def _shift(a):
    """``a`` delayed by one sample along the first axis, the first sample repeated."""
    xp = _xp(a)
    return xp.concatenate([a[:1], a[:-1]])


def _frozen(d: Mapping) -> Mapping:
    return MappingProxyType({k: MappingProxyType(dict(v)) if isinstance(v, Mapping) else v for k, v in d.items()})


# ----------------------------------------------------------------------------------------------------
# SATA: the NAME-TAG tendon glove, 7 cylinders of graded stiffness

#: Stiffness standing in for the rigid PLA cylinder O7 in the plant's contact (N/m): 10x the stiffest
#: silicone of SATA Table I; 0.4 mm deformation at 8 N, stable with the plant's 0.5 ms substep.
RIGID_STIFFNESS = 2.0e4
#: The ``stiffness`` *label* (target) of the rigid O7 (N/m). SATA Table I gives no number for O7
#: ("Rigid"); a label of ~2.5x the stiffest silicone (O6, 1967 N/m) keeps O7 the stiffest class while
#: leaving O1-O6 spread over ~1 std of the normalised target (with 2e4 they share ~0.2 std and the
#: stiffness heads learn little beyond "rigid or not"). The plant still uses `RIGID_STIFFNESS`.
RIGID_LABEL = 5.0e3
#: Flexion wire the SATA grasp pulls (m; SATA Sec. III.B.2: "about 9.4 cm" on the 1 cm spool).
SATA_PULL = 0.094
#: Extension wire the SATA grasp releases meanwhile (m; "slightly release").
SATA_EXT_RELEASE = 0.02
#: Extension wire the BT actuator pushes out per metre of flexion wire.
BT_EXT_RATIO = 0.8


def _cylinder(material: str, mean: float, std: float, **extra) -> dict:
    return {
        "material": material,
        "stiffness_mean": mean,
        "stiffness_std": std,
        "rigid": False,
        "diameter": 0.05,
        **extra,
    }


SATA = Glove(
    name="sata",
    inputs=("ext_tension_middle", "ext_tension_index", "flex_tension", "encoder", "current", "d_encoder", "d_current"),
    targets=("force", "stiffness"),
    units=_frozen(
        {
            "ext_tension_middle": "N",
            "ext_tension_index": "N",
            "flex_tension": "N",
            "encoder": "m",
            "current": "A",
            "d_encoder": "m",
            "d_current": "A",
            "force": "N",
            "stiffness": "N/m",
        }
    ),
    rate_hz=100.0,
    window=40,
    # SATA Table I (5 cm x 10 cm cylinders; stiffness mean / std in N/m; diameter = the object span
    # between thumb guard and fingertips, m) and the daily objects of Sec. IV.E.
    objects=_frozen(
        {
            "O1": _cylinder("Ecoflex-0030", 567.0, 17.0),
            "O2": _cylinder("Ecoflex-0050", 683.0, 15.0),
            "O3": _cylinder("Ecoflex-0030 : Dragonskin 10 = 1:1", 950.0, 19.0),
            "O4": _cylinder("Ecoflex-0030 : Dragonskin 10 = 1:3", 1433.0, 33.0),
            "O5": _cylinder("Ecoflex-0030 : Dragonskin 10 = 1:6", 1733.0, 21.0),
            "O6": _cylinder("Dragonskin 10", 1967.0, 15.0),
            "O7": {
                **_cylinder("3D-printed PLA", RIGID_LABEL, 0.0),
                "rigid": True,
                "contact_stiffness": RIGID_STIFFNESS,
            },
            "letter_cup": _cylinder("paper letter cup", 1215.0, 24.0),
            "tennis_ball": _cylinder("tennis ball", 4130.0, 65.0),
        }
    ),
    main_objects=("O1", "O2", "O3", "O4", "O5", "O6", "O7"),
    channel_fn=_sata_channels,
    sensor_channels=("ext_tension_middle", "ext_tension_index", "flex_tension", "encoder", "current", "force"),
    fit_channels=("ext_tension_middle", "ext_tension_index", "flex_tension", "encoder", "current", "force"),
    drive_position="encoder",
    ext_ratio=SATA_EXT_RELEASE / SATA_PULL,
    # SATA Sec. IV.F, a reassembled system on another day: sheath routing, wire slack / pretension,
    # load-cell offsets and gains, FSR offset.
    repeat_perturbation=_frozen(
        {
            "theta_offset": ("add", 0.15),
            "flex_slack": ("add", 0.002),
            "ext_slack": ("add", 0.001),
            "flex_tension_offset": ("add", 0.3),
            "ext_tension_offset": ("add", 0.3),
            "flex_tension_gain": ("mul", 0.03),
            "ext_tension_gain": ("mul", 0.03),
            "force_offset": ("add", 0.1),
        }
    ),
    grasp_levels=(0.055, 0.11),
)

# ----------------------------------------------------------------------------------------------------
# BT: Exo-Glove Poly II on a hand dynamometer of 5 sizes

BT = Glove(
    name="bt",
    inputs=(
        "grasp_state",
        "moving_state",
        "cmd_position",
        "position",
        "flex_tension",
        "ext_tension",
        "flex_bending",
        "ext_bending",
    ),
    targets=("force",),
    units=_frozen(
        {
            "grasp_state": "1",
            "moving_state": "1",
            "cmd_position": "m",
            "position": "m",
            "flex_tension": "N",
            "ext_tension": "N",
            "flex_bending": "rad",
            "ext_bending": "rad",
            "force": "N",
        }
    ),
    rate_hz=80.0,
    window=40,
    # BT Sec. III.A.1: the dynamometer's size, the distance between thumb and index finger (m).
    objects=_frozen(
        {f"S{i + 1}": {"size": s, "spacers": i} for i, s in enumerate((0.068, 0.073, 0.078, 0.083, 0.088))}
    ),
    main_objects=("S1", "S2", "S3", "S4", "S5"),
    channel_fn=_bt_channels,
    sensor_channels=("position", "flex_tension", "ext_tension", "flex_bending", "ext_bending", "force"),
    fit_channels=("position", "flex_tension", "ext_tension", "force"),
    drive_position="position",
    command_channel="cmd_position",
    ext_ratio=BT_EXT_RATIO,
    # BT Sec. IV.F: re-assembled wire length adjusters, unmeasured bending, load cells, dynamometer.
    repeat_perturbation=_frozen(
        {
            "theta_offset": ("add", 0.1),
            "flex_slack": ("add", 0.001),
            "ext_slack": ("add", 0.001),
            "flex_tension_offset": ("add", 0.3),
            "ext_tension_offset": ("add", 0.3),
            "flex_tension_gain": ("mul", 0.03),
            "ext_tension_gain": ("mul", 0.03),
            "force_offset": ("add", 0.1),
        }
    ),
    # A quarter turn on each sheath during force control.
    loop_theta=(math.pi / 2, math.pi / 2),
    random_bending=True,
    grasp_levels=(0.02, 0.06),
)

# ----------------------------------------------------------------------------------------------------
# SGPN: the five-actuator pneumatic glove

#: Fingers of the pneumatic glove, thumb first.
FINGERS = ("thumb", "index", "middle", "ring", "pinky")
#: Leap Motion joint points per finger, proximal to distal.
POINTS = ("metacarpal", "proximal", "intermediate", "distal", "tip")
#: One psi in Pa.
PSI = 6894.757293168361
#: The PWM pressure range's top, 13 psi (89.63 kPa; SGPN Sec. 3.1).
PRESSURE_MAX = 13.0 * PSI

_SGPN_INPUTS = tuple(f"p_{f}" for f in FINGERS)
_SGPN_TARGETS = tuple(f"{f}_{p}_{c}" for f in FINGERS for p in POINTS for c in "xyz") + ("palm_x", "palm_y", "palm_z")

SGPN = Glove(
    name="sgpn",
    inputs=_SGPN_INPUTS,
    targets=_SGPN_TARGETS,
    units=_frozen({**{n: "Pa" for n in _SGPN_INPUTS}, **{n: "m" for n in _SGPN_TARGETS}}),
    rate_hz=20.0,
    window=1,
    objects=_frozen({"grasp": {"description": "free grasp-and-release motion of the gloved hand, no object"}}),
    main_objects=("grasp",),
    channel_fn=_sgpn_channels,
)

#: Every glove, by name (the protocols' and plant variants' names).
GLOVES: Mapping[str, Glove] = MappingProxyType({g.name: g for g in (SATA, BT, SGPN)})
NAMES = tuple(GLOVES)


def get(name: str) -> Glove:
    """The description of glove ``name`` (``"sata"``, ``"bt"``, ``"sgpn"``).

    Raises:
      JaxgloveError: an unknown name.
    """
    try:
        return GLOVES[name]
    except KeyError:
        raise JaxgloveError(f"unknown glove '{name}' (choose from {', '.join(NAMES)})") from None


def plain(obj: Any) -> Any:
    """A description's tables as plain dicts and lists (for JSON, ``dataset.meta``)."""
    if isinstance(obj, Mapping):
        return {k: plain(v) for k, v in obj.items()}
    return obj


__all__ = [
    "BT",
    "BT_EXT_RATIO",
    "FINGERS",
    "GLOVES",
    "MOVING_THRESHOLD",
    "NAMES",
    "POINTS",
    "PRESSURE_MAX",
    "PSI",
    "RIGID_LABEL",
    "RIGID_STIFFNESS",
    "SATA",
    "SATA_EXT_RELEASE",
    "SATA_PULL",
    "SGPN",
    "Glove",
    "difference",
    "get",
    "moving_state",
    "plain",
]
