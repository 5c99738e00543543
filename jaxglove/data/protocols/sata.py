"""SATA-LSTM protocol: grasp-and-release of 7 cylinders of graded stiffness with the NAME-TAG glove.

Each trial (SATA Sec. III.B.2): the glove starts open with the encoders zeroed; the flexion motor
pulls about 9.4 cm of flexion wire on its 1 cm spool while the extension motor slightly releases the
extension wire; after a hold both return to their initial positions. The FSR on the index fingertip
measures the force. Sampling at 100 Hz.

Trial timing (``jaxglove.plant.drives.sata_grasp_command``): rest 0.2 s, close 1.5 s (raised
cosine), hold 1.5 s, release 1.5 s, rest 0.5 s = 5.2 s, 520 samples; ``--quick``: hold 0.8 s and
final rest 0.3 s = 4.3 s, 430 samples. On the default plant the 9.4 cm command first takes up the
glove's 63.7 mm of wire slack, closes the fingers and then presses them into the object; on the six
silicone cylinders the flexion motor (nearly) reaches its command (92-93 mm at the hold, its current
below the driver's 0.5 A limit), so the hold is position-limited: the deformation is similar and the
force grows with the object's stiffness (peak fingertip forces O1 ... O6 about 4.9, 5.4, 6.1, 7.2,
7.5, 7.7 N: the paper's O2 ~5 N and O5 ~7.5 N, whose 80 % are its 4 N and 6 N force-control
targets), and so does the hold tension (51-60 N); the encoder falls slightly with stiffness (the
position loop's error). The rigid O7 (10.7 N) drives the motor toward its stall tension (75 N). See
``docs/train.md`` for the plant candidates tried.

Splits and counts (full / ``quick``):

* ``train`` 80 / 10 and ``test`` 20 / 3 trials of each of ``O1``..``O7`` (SATA Table I: "80 trials
  for each object were used for training and validation, and 20 trials were used for testing");
* ``daily`` 20 / 3 trials of each of ``letter_cup`` and ``tennis_ball`` (SATA Sec. IV.E; never used
  for training);
* ``repeat`` 20 / 3 trials of each of ``O1``..``O7`` on a *reassembled system* on *another day*
  (SATA Sec. IV.F): one draw, shared by the whole split, of a re-mounted actuation: sheath bending
  ``theta_offset`` + N(0, 0.15 rad), wire slack / pretension ``flex_slack`` + N(0, 2 mm) and
  ``ext_slack`` + N(0, 1 mm), load-cell offsets + N(0, 0.3 N) and gains x (1 + N(0, 0.03)) (flexion and extension),
  FSR offset + N(0, 0.1 N); and its own noise realisations. The values used are in
  ``meta["repeat_plant"]``.

Per trial: the object's stiffness is drawn from N(mean, std) of Table I. O7 (rigid PLA) is simulated
with the plant's rigid contact stiffness ``jaxglove.gloves.RIGID_STIFFNESS`` (std 0) but
labelled ``RIGID_LABEL`` (5000 N/m) in the ``stiffness`` target: Table I gives no number ("Rigid"),
and 2.5x the stiffest silicone keeps O7 the stiffest class without squeezing O1-O6 into a fraction
of the normalised target's spread. Variability the actuator side does not observe (the real
glove's trial-to-trial scatter): the object is placed against the thumb guard with a jitter of
N(0, ``PLACEMENT_STD`` = 1 mm) along the grasp direction (``object_span``), and the wearer's passive
finger stiffness is ``hand_stiffness`` x (1 + N(0, ``HAND_STIFFNESS_REL_STD`` = 0.05)) (clipped to
[0.5, 1.5]; one seated user keeping a relaxed hand, Sec. III.B.2, so only small changes of muscle
tone and finger posture in the glove between trials), so the same actuator signals map to slightly
different fingertip forces from trial to trial. Metadata per trial:
``stiffness`` (N/m, float32-rounded, = the ``stiffness`` target), ``contact_stiffness`` (N/m, the
plant's), ``rigid``, ``span`` (m), ``hand_stiffness`` (N m/rad), and ``reassembled`` for
``repeat``.

Channels (SATA Table II): inputs ``ext_tension_middle``, ``ext_tension_index``, ``flex_tension``
(N, drive-side load cells), ``encoder`` (m of flexion wire pulled in at the spool), ``current`` (A,
flexion motor), ``d_encoder`` (m), ``d_current`` (A) (differences to the previous sample, the first
sample 0); targets ``force`` (FSR reading, N) and ``stiffness`` (N/m, the trial's object).

References:
  SATA-LSTM paper: Sec. III.A-B, Table I (objects),
  Table II (inputs), Sec. IV.E (daily objects), Sec. IV.F (repeatability).
"""

from __future__ import annotations

import jax
import numpy as np

from jaxglove import gloves
from jaxglove.data.dataset import Trial
from jaxglove.data.protocols import _tendon
from jaxglove.plant import drives

GLOVE = gloves.SATA
INPUTS = GLOVE.inputs
TARGETS = GLOVE.targets
UNITS = GLOVE.units
RATE_HZ = GLOVE.rate_hz
WINDOW = GLOVE.window
VARIANT = GLOVE.name
RIGID_STIFFNESS = gloves.RIGID_STIFFNESS
RIGID_LABEL = gloves.RIGID_LABEL
#: Objects: SATA Table I and the daily objects of Sec. IV.E (`jaxglove.gloves.SATA`).
OBJECTS = GLOVE.objects
MAIN_OBJECTS = GLOVE.main_objects
DAILY_OBJECTS = tuple(o for o in OBJECTS if o not in MAIN_OBJECTS)

#: Trials per object: split -> (full, quick).
COUNTS = {"train": (80, 10), "test": (20, 3), "daily": (20, 3), "repeat": (20, 3)}
#: Trial phases (s): full and quick.
TIMING = {
    False: {"start_s": 0.2, "grasp_s": 1.5, "hold_s": 1.5, "release_s": 1.5, "rest_s": 0.5},
    True: {"start_s": 0.2, "grasp_s": 1.5, "hold_s": 0.8, "release_s": 1.5, "rest_s": 0.3},
}
PULL = gloves.SATA_PULL
EXT_RELEASE = gloves.SATA_EXT_RELEASE
PLACEMENT_STD = 0.001  # m, object placement jitter along the grasp direction (cylinder against the guard)
#: Relative std of the wearer's passive finger stiffness per trial (``hand_stiffness`` x (1 + N(0, s))):
#: SATA Sec. III.B.2 has one user, seated, keeping a relaxed hand, so only small changes of muscle tone
#: and finger posture inside the glove remain from trial to trial (a few % of the passive moment).
HAND_STIFFNESS_REL_STD = 0.05

#: The reassembled system of the ``repeat`` split: name -> ("add" | "mul", std or half-width).
REPEAT_PERTURBATION = GLOVE.repeat_perturbation
_PROTECTED = {
    "object_stiffness": "drawn per trial from the objects' stiffness; choose objects with --objects",
    "object_span": "the objects' diameter with a placement jitter",
}
OUTPUTS = GLOVE.sensor_channels


def _trial_plan(objects, quick):
    """[(split, object)] in dataset order: train, test of each main object, then daily, repeat."""
    plan = []
    for split in ("train", "test"):
        plan += [(split, o) for o in MAIN_OBJECTS if o in objects]
    plan += [("daily", o) for o in DAILY_OBJECTS if o in objects]
    plan += [("repeat", o) for o in MAIN_OBJECTS if o in objects]
    return [(s, o, COUNTS[s][1 if quick else 0]) for s, o in plan]


def simulate(seed: int = 0, quick: bool = False, objects=None, plant_overrides=None, progress: bool = False):
    """Simulates the SATA data collection on the NAME-TAG plant.

    Args:
      seed: random seed: stiffness draws, placements, the reassembly and all sensor noise.
      quick: the small version (10 + 3 trials per object, 3 per daily / repeat object, 0.8 s holds).
      objects: names among ``O1``..``O7``, ``letter_cup``, ``tennis_ball``; default all.
      plant_overrides: plant parameter name -> value (``--set plant.NAME=VALUE``).
      progress: tqdm bar of simulated chunks.

    Returns:
      A ``Dataset`` (see the module docstring for splits, channels and metadata).

    Raises:
      JaxgloveError: unknown object, unknown or out-of-bounds plant parameter.

    References:
      SATA paper, Sec. III.B.2 (protocol), Table I (stiffness), Sec. IV.E-F (daily, repeat).
    """
    names = _tendon.select_objects(tuple(OBJECTS), objects, "sata")
    base = _tendon.plant_params(VARIANT, plant_overrides, _PROTECTED)
    _, repeat_changed = _tendon.perturb(base, seed, REPEAT_PERTURBATION)
    timing = TIMING[bool(quick)]
    # One compiled call instead of a dozen eager ones (each would compile on first use).
    build = jax.jit(drives.sata_grasp_command, static_argnames=("rate_hz", *timing))
    command = np.asarray(build(rate_hz=RATE_HZ, pull=PULL, ext_release=EXT_RELEASE, **timing))
    n_samples = command.shape[0]

    pieces = []
    plan = _trial_plan(names, quick)
    groups: dict[bool, list] = {False: [], True: []}  # reassembled? -> [(split, obj, i, key, k, span)]
    for split, obj, n in plan:
        info = OBJECTS[obj]
        code = list(OBJECTS).index(obj)
        keys, draws, _ = _tendon.trial_draws(seed, split, code, n)
        k = info["stiffness_mean"] + info["stiffness_std"] * draws[:, 0]
        k_contact = np.full(n, info["contact_stiffness"]) if "contact_stiffness" in info else k
        span = info["diameter"] + PLACEMENT_STD * draws[:, 1]
        hand = np.clip(1.0 + HAND_STIFFNESS_REL_STD * draws[:, 2], 0.5, 1.5)
        for i in range(n):
            groups[split == "repeat"].append(
                (
                    split,
                    obj,
                    i,
                    keys[i],
                    float(np.float32(k[i])),
                    float(np.float32(span[i])),
                    info,
                    float(np.float32(k_contact[i])),
                    float(hand[i]),
                )
            )

    # One batched run: the reassembled system of ``repeat`` enters as per-trial parameter values.
    trials = groups[False] + groups[True]
    b = len(trials)
    flags = [t[0] == "repeat" for t in trials]
    hand0 = float(np.asarray(base.hand_stiffness))
    per_trial = {
        "object_stiffness": np.array([t[7] for t in trials]),
        "object_span": np.array([t[5] for t in trials]),
        "hand_stiffness": np.array([hand0 * t[8] for t in trials]),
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
        np.broadcast_to(command, (b,) + command.shape),
        np.zeros((b, n_samples, 2), np.float32),
        np.stack([t[3] for t in trials]),
        OUTPUTS,
        progress=progress,
        desc="sata",
    )
    results = {}
    for j, t in enumerate(trials):
        results[(t[0], t[1], t[2])] = (t, {c: out[c][j] for c in OUTPUTS})

    for split, obj, n in plan:
        for i in range(n):
            (_, _, _, _, k, span, info, k_contact, hand), r = results[(split, obj, i)]
            x = GLOVE.trial_channels(r)
            y = np.stack([r["force"], np.full(n_samples, k, np.float32)], axis=1)
            meta = {
                "stiffness": k,
                "rigid": bool(info["rigid"]),
                "span": span,
                "contact_stiffness": k_contact,
                "hand_stiffness": float(np.float32(hand0 * hand)),
            }
            if split == "repeat":
                meta["reassembled"] = True
            pieces.append((Trial(obj, split, meta), x, y))

    meta = {
        "source": "simulated",
        "seed": int(seed),
        "quick": bool(quick),
        "objects": {o: dict(OBJECTS[o]) for o in names},
        "plant_variant": VARIANT,
        "plant": _tendon.param_values(base),
        "plant_overrides": {k: float(v) for k, v in (plant_overrides or {}).items()},
        "repeat_plant": repeat_changed,
        "trial_timing_s": dict(timing),
        "command": {
            "pull_m": PULL,
            "ext_release_m": EXT_RELEASE,
            "placement_std_m": PLACEMENT_STD,
            "hand_stiffness_rel_std": HAND_STIFFNESS_REL_STD,
        },
        "protocol_notes": (
            "SATA (Sec. III.B.2): grasp-and-release at 100 Hz; train/test 80/20 (quick 10/3) per object O1-O7; "
            "daily: letter_cup, tennis_ball (never trained on); repeat: reassembled actuation (repeat_plant) "
            "on another day (own noise). O7 rigid: plant rigid contact stiffness, stiffness label RIGID_LABEL; "
            "per trial: placement jitter and the wearer's hand stiffness."
        ),
    }
    return _tendon.assemble("sata", RATE_HZ, INPUTS, TARGETS, UNITS, pieces, meta)
