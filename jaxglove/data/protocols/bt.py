"""BT-LSTM protocol: Exo-Glove Poly II grasping a hand dynamometer of 5 sizes, random sheath bending.

Each trial (BT Sec. III.B): from the fully extended glove the flexion actuator is commanded to a
random end-point, drawn uniformly per trial in a range calibrated per size so that the peak
dynamometer force lies in about 5-16 N (``calibrate_end_points``: two chunks of calibration grasps at
180 deg of bending before the trials; the ranges are in ``meta["command"]``), while the extension actuator pushes its wire out; the grasp lasts 2.0-3.0 s depending on the
distance (a ramp of ``1.5 + 1.0 u`` s to the end-point, ``u`` in [0, 1] its position in the
end-point range, then a 0.5 s hold), and the full release 1.5 s; then 0.3 s of rest. Sampling at
80 Hz; a trial lasts 4.0-5.0 s (320-400 samples, ``--quick``: the same).

Before every trial the sheaths are relocated at random ("we randomly relocated the sheath by wiring
and unwiring it"): the flexion sheath's bending ``theta_flex`` ~ U(0, 2 pi) rad (0-360 deg), the
extension sheath's ``theta_flex`` + N(0, 0.2 rad) (the two sheaths are routed together), constant
during the trial.

Splits and counts per size (full / ``quick``):

* ``train`` 40 / 8 and ``test`` 10 / 3 (BT: "40 trials for each object were used as training and
  validation data, and 10 trials ... as testing data");
* ``dynamic`` 10 / 2: the sheaths are moved during the grasp (BT Sec. IV.E, Fig. 7):
  ``theta(t) = theta_0 + A sin(2 pi f t + phi)`` with ``theta_0`` ~ U(2.0, 4.3) rad,
  ``A`` ~ U(0.8, 1.9) rad, ``f`` ~ U(0.25, 0.8) Hz, ``phi`` ~ U(0, 2 pi), so theta stays in 0-360 deg;
* ``repeat`` 10 / 2: another day on a re-assembled actuation system (BT Sec. IV.F): one draw,
  shared by the split, of the wire length adjusters (slack / pretension) ``flex_slack`` and
  ``ext_slack`` + N(0, 1 mm), unmeasured bending ``theta_offset`` + N(0, 0.1 rad), load-cell offsets + N(0, 0.3 N)
  and gains x (1 + N(0, 0.03)), dynamometer offset + N(0, 0.1 N); own noise realisations. The values
  are in ``meta["repeat_plant"]``.

Metadata per trial: ``size`` (m), ``theta`` (rad, the flexion sheath's mean bending), ``theta_ext``
(rad), ``end_point`` (m of flexion wire), ``grasp_s`` (s), and for ``dynamic`` the oscillation's
``theta_amplitude`` (rad) and ``theta_frequency`` (Hz).

Channels (BT Sec. III.C.1, x^(1)..x^(8)): ``grasp_state`` (1 while grasping, from the start of the
flexion command until the release starts; 0 otherwise), ``moving_state`` (1 while the commanded
position changes by more than 1.6 mm/s, `jaxglove.gloves.moving_state`), ``cmd_position`` (m, commanded flexion actuator position),
``position`` (m, flexion potentiometer), ``flex_tension``, ``ext_tension`` (N, load cells),
``flex_bending``, ``ext_bending`` (rad, BoA sensors); target ``force`` (N, dynamometer).

References:
  BT-LSTM paper: Sec. III.A-B (hardware, data
  collection), Sec. III.C.1 (inputs), Sec. IV.E (dynamic bending), Sec. IV.F (repeatability).
"""

from __future__ import annotations

import math

import numpy as np

from jaxglove import gloves
from jaxglove.data.dataset import Trial
from jaxglove.data.protocols import _tendon

GLOVE = gloves.BT
INPUTS = GLOVE.inputs
TARGETS = GLOVE.targets
UNITS = GLOVE.units
RATE_HZ = GLOVE.rate_hz
WINDOW = GLOVE.window
VARIANT = GLOVE.name

#: Dynamometer sizes (BT Sec. III.A.1): distance between thumb and index finger (m).
OBJECTS = GLOVE.objects

#: Trials per size: split -> (full, quick).
COUNTS = {"train": (40, 8), "test": (10, 3), "dynamic": (10, 2), "repeat": (10, 2)}
#: Target range of the peak dynamometer force (N), BT Sec. III.B.
FORCE_RANGE = (5.0, 16.0)
#: End-points of the calibration grasps (m of wire), and the limits of the calibrated range.
CALIBRATION_END_POINTS = (0.015, 0.075)
END_POINT_LIMITS = (0.01, 0.08)
CALIBRATION_THETA = math.pi  # rad, the middle of the 0-360 deg relocation range
CALIBRATION_CHUNKS = 2  # vmapped chunks of calibration grasps (6 end-points per size for 5 sizes)
EXT_RATIO = GLOVE.ext_ratio
START_S, HOLD_S, RELEASE_S, REST_S = 0.2, 0.5, 1.5, 0.3
RAMP_S = (1.5, 2.5)  # ramp to the end-point; grasp = ramp + hold = 2.0-3.0 s (BT Sec. III.B)
THETA_RANGE = (0.0, 2.0 * math.pi)
EXT_THETA_STD = 0.2
DYNAMIC = {"theta0": (2.0, 4.3), "amplitude": (0.8, 1.9), "frequency": (0.25, 0.8)}

REPEAT_PERTURBATION = GLOVE.repeat_perturbation
_PROTECTED = {"object_span": "the dynamometer size; choose sizes with --objects"}
OUTPUTS = GLOVE.sensor_channels


def trial_length(quick: bool = False) -> int:
    """Samples of the longest trial (all trials are simulated this long, then cut)."""
    return int(round((START_S + RAMP_S[1] + HOLD_S + RELEASE_S + REST_S) * RATE_HZ))


def command_profile(end_point: float, ramp_s: float, n: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Flexion command of one trial and its grasping state.

    Args:
      end_point: flexion end-point (m of wire).
      ramp_s: duration of the ramp to the end-point (s).
      n: samples to generate (>= the trial's length).

    Returns:
      ``(command [n, 2] m, grasp_state [n], length)``: drive targets (flexion, extension), the
      grasping state (the movement state follows from the command, `jaxglove.gloves.moving_state`),
      and the trial's own length in samples.
    """
    t = np.arange(n) / RATE_HZ
    t_hold = START_S + ramp_s
    t_rel = t_hold + HOLD_S
    t_end = t_rel + RELEASE_S

    def ramp(t0, dur):
        u = np.clip((t - t0) / dur, 0.0, 1.0)
        return 0.5 - 0.5 * np.cos(np.pi * u)

    profile = ramp(START_S, ramp_s) - ramp(t_rel, RELEASE_S)
    flex = end_point * profile
    command = np.stack([flex, -EXT_RATIO * flex], axis=1)
    grasp = ((t >= START_S) & (t < t_rel)).astype(np.float32)
    length = int(round((t_end + REST_S) * RATE_HZ))
    return command.astype(np.float32), grasp, min(length, n)


def calibrate_end_points(params, names, progress: bool = False) -> dict[str, tuple[float, float]]:
    """Per size, the flexion end-points whose grasps peak at the ends of ``FORCE_RANGE``.

    Like an experimenter setting up the BT protocol, a few calibration grasps (two vmapped chunks:
    end-points spread over ``CALIBRATION_END_POINTS``, sheath bending ``CALIBRATION_THETA``, no
    noise used) measure the true peak force against the end-point; the range is read off by
    linear interpolation (clipped to ``END_POINT_LIMITS``). Trials then draw their end-point
    uniformly in it, so the peak forces span about 5-16 N whatever the plant's parameters.

    Args:
      params: ``GloveParams`` of the plant (after overrides).
      names: the sizes to calibrate.

    Returns:
      size -> ``(lo, hi)`` end-points (m of wire), float32-rounded.

    References:
      BT paper, Sec. III.B: "commanded end-point encoder values for the flexion actuator were
      randomly assigned with uniform distribution in order for the output fingertip forces to have
      the values between 5 to 16 Newtons during firm grasp".
    """
    per = max(3, CALIBRATION_CHUNKS * _tendon.CHUNK // len(names))
    grid = np.linspace(CALIBRATION_END_POINTS[0], CALIBRATION_END_POINTS[1], per)
    n_max = trial_length()
    rows = [(o, e) for o in names for e in grid]
    commands = np.stack([command_profile(e, RAMP_S[1], n_max)[0] for _, e in rows])
    theta = np.full(commands.shape, CALIBRATION_THETA, np.float32)
    keys, _, _ = _tendon.trial_draws(0, "reassembly", 1, len(rows))
    out = _tendon.run_batched(
        VARIANT,
        RATE_HZ,
        params,
        {"object_span": np.array([OBJECTS[o]["size"] for o, _ in rows])},
        commands,
        theta,
        keys,
        ("force_true",),
        progress=progress,
        desc="bt calibration",
    )
    peaks = out["force_true"].max(axis=1)
    ranges = {}
    for o in names:
        f = np.maximum.accumulate(peaks[[j for j, (oo, _) in enumerate(rows) if oo == o]])
        lo, hi = (float(np.interp(target, f + 1e-6 * np.arange(len(f)), grid)) for target in FORCE_RANGE)
        lo, hi = (float(np.float32(np.clip(v, *END_POINT_LIMITS))) for v in (lo, hi))
        ranges[o] = (lo, max(hi, lo + 1e-3))
    return ranges


def simulate(seed: int = 0, quick: bool = False, objects=None, plant_overrides=None, progress: bool = False):
    """Simulates the BT data collection on the Exo-Glove Poly II plant.

    Args:
      seed: random seed: end-points, sheath bending, the reassembly and all sensor noise.
      quick: the small version (8 + 3 trials per size, 2 dynamic, 2 repeat).
      objects: sizes among ``S1``..``S5``; default all.
      plant_overrides: plant parameter name -> value (``--set plant.NAME=VALUE``).
      progress: tqdm bar of simulated chunks.

    Returns:
      A ``Dataset`` (see the module docstring).

    Raises:
      JaxgloveError: unknown size, unknown or out-of-bounds plant parameter.

    References:
      BT paper, Sec. III.B (protocol), Sec. IV.E (dynamic bending), Sec. IV.F (repeatability).
    """
    names = _tendon.select_objects(tuple(OBJECTS), objects, "bt")
    base = _tendon.plant_params(VARIANT, plant_overrides, _PROTECTED)
    _, repeat_changed = _tendon.perturb(base, seed, REPEAT_PERTURBATION)
    n_max = trial_length(quick)
    t = np.arange(n_max) / RATE_HZ

    ranges = calibrate_end_points(base, names, progress=progress)
    plan = [
        (split, o, COUNTS[split][1 if quick else 0]) for split in ("train", "test", "dynamic", "repeat") for o in names
    ]
    specs = []  # dicts, in dataset order
    for split, obj, n in plan:
        keys, z, u = _tendon.trial_draws(seed, split, list(OBJECTS).index(obj), n)
        for i in range(n):
            lo, hi = ranges[obj]
            end_point = lo + (hi - lo) * u[i, 0]
            ramp_s = RAMP_S[0] + (RAMP_S[1] - RAMP_S[0]) * u[i, 0]
            command, grasp, length = command_profile(end_point, ramp_s, n_max)
            meta = {"size": OBJECTS[obj]["size"], "end_point": float(np.float32(end_point)), "grasp_s": ramp_s + HOLD_S}
            if split == "dynamic":
                th0 = DYNAMIC["theta0"][0] + (DYNAMIC["theta0"][1] - DYNAMIC["theta0"][0]) * u[i, 1]
                amp = DYNAMIC["amplitude"][0] + (DYNAMIC["amplitude"][1] - DYNAMIC["amplitude"][0]) * u[i, 2]
                freq = DYNAMIC["frequency"][0] + (DYNAMIC["frequency"][1] - DYNAMIC["frequency"][0]) * u[i, 3]
                phase = 2.0 * math.pi * u[i, 4]
                flex_th = th0 + amp * np.sin(2.0 * math.pi * freq * t + phase)
                meta.update(theta_amplitude=float(amp), theta_frequency=float(freq))
            else:
                th0 = THETA_RANGE[0] + (THETA_RANGE[1] - THETA_RANGE[0]) * u[i, 1]
                flex_th = np.full(n_max, th0)
            ext_th = np.maximum(flex_th + EXT_THETA_STD * z[i, 0], 0.0)
            meta.update(theta=float(np.float32(th0)), theta_ext=float(np.float32(ext_th[:length].mean())))
            if split == "repeat":
                meta["reassembled"] = True
            specs.append(
                dict(
                    split=split,
                    obj=obj,
                    key=keys[i],
                    command=command,
                    grasp=grasp,
                    length=length,
                    theta=np.stack([flex_th, ext_th], axis=1).astype(np.float32),
                    meta=meta,
                )
            )

    # One batched run: the reassembled system of ``repeat`` enters as per-trial parameter values.
    flags = [sp["split"] == "repeat" for sp in specs]
    per_trial = {
        "object_span": np.array([OBJECTS[sp["obj"]]["size"] for sp in specs]),
        **{
            name: np.array([repeat_changed[name] if f else float(np.asarray(getattr(base, name))) for f in flags])
            for name in repeat_changed
        },
    }
    out = _tendon.run_batched(
        VARIANT,
        RATE_HZ,
        base,
        per_trial,
        np.stack([sp["command"] for sp in specs]),
        np.stack([sp["theta"] for sp in specs]),
        np.stack([sp["key"] for sp in specs]),
        OUTPUTS,
        progress=progress,
        desc="bt",
    )
    results = {j: {c: out[c][j] for c in OUTPUTS} for j in range(len(specs))}

    pieces = []
    for j, s in enumerate(specs):
        r, m = results[j], s["length"]
        x = GLOVE.trial_channels(r, s["command"], s["grasp"])[:m]
        y = r["force"][:m, None]
        pieces.append((Trial(s["obj"], s["split"], s["meta"]), x, y))

    meta = {
        "source": "simulated",
        "seed": int(seed),
        "quick": bool(quick),
        "objects": {o: dict(OBJECTS[o]) for o in names},
        "plant_variant": VARIANT,
        "plant": _tendon.param_values(base),
        "plant_overrides": {k: float(v) for k, v in (plant_overrides or {}).items()},
        "repeat_plant": repeat_changed,
        "trial_timing_s": {
            "start_s": START_S,
            "ramp_s": list(RAMP_S),
            "hold_s": HOLD_S,
            "release_s": RELEASE_S,
            "rest_s": REST_S,
        },
        "command": {
            "end_point_range_m": {o: list(r) for o, r in ranges.items()},
            "ext_ratio": EXT_RATIO,
            "force_range_n": list(FORCE_RANGE),
        },
        "protocol_notes": (
            "BT (Sec. III.B): 80 Hz; random end-point per trial (peak force about 5-16 N), random sheath "
            "relocation per trial (bending 0-360 deg); train/test 40/10 (quick 8/3) per size S1-S5; dynamic: "
            "sheath bending oscillates during the grasp (Sec. IV.E); repeat: reassembled actuation "
            "(repeat_plant) on another day (own noise)."
        ),
    }
    return _tendon.assemble("bt", RATE_HZ, INPUTS, TARGETS, UNITS, pieces, meta)
