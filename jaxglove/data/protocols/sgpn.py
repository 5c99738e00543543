"""SGPN protocol: PWM pressure grasps of the soft pneumatic glove, Leap Motion positions at 20 Hz.

The paper's data (Section 3.1, Table 1): the glove, worn on a relaxed hand and driven only by the
applied pressure, performs grasp motions with PWM pressures of 0-13 psi (0-89.63 kPa); the five
actuator pressures and the 78 Leap Motion joint-point coordinates (relative to the palm centre) are
recorded at 20 Hz. Ten training grasps give 2,950 samples and two test grasps in the same pressure
range give 400. Each grasp here follows the paper's Fig. 5: rest at zero pressure, ramp up (sometimes
in two stages, pre-shape then grasp), hold, release, rest. Peak pressure, the per-finger share of it
and each finger's onset and release timing vary between grasps, so that the training data cover the
whole range. Test grasps last 10 s each (pressure around 5 s and 16 s of the 20 s test run, zero at
0, 10 and 20 s, as in Fig. 5).

Simulated on ``jaxglove.plant.pneumatic`` (one trial per grasp, object ``"grasp"``, splits ``train``
and ``test``). Inputs are the measured pressures (Pa), targets the noisy Leap Motion positions (m).

References:
  Use of Deep Learning for Position Estimation and Control of Soft Glove (the SGPN paper).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import jax
import numpy as np
from tqdm.auto import tqdm

from jaxglove import gloves
from jaxglove.data.dataset import Dataset, Trial
from jaxglove.errors import JaxgloveError
from jaxglove.plant import pneumatic

GLOVE = gloves.SGPN
INPUTS = GLOVE.inputs
"""Measured actuator pressures (Pa): thumb, index, middle, ring, pinky."""
TARGETS = GLOVE.targets
"""The 78 Leap Motion coordinates (m, palm frame), ``jaxglove.plant.pneumatic.POSITION_NAMES``."""
UNITS = GLOVE.units
RATE_HZ = GLOVE.rate_hz
WINDOW = GLOVE.window
"""SGPN is a feed-forward network on the current sample."""

OBJECTS = GLOVE.objects
PSI = gloves.PSI
PRESSURE_MAX = gloves.PRESSURE_MAX

FULL = {"train": (10, 2950), "test": (2, 400)}
"""Full mode: (number of grasps, total samples) per split, the paper's Table 1."""
QUICK = {"train": (3, 300), "test": (1, 100)}
"""Quick mode: fewer, shorter grasps."""
PAD_SAMPLES = 350
"""Every trial is simulated padded (zero pressure) to this length, so one compiled rollout serves all
trials of both modes; the padding is dropped."""


def _lengths(total: int, n: int, u: np.ndarray) -> np.ndarray:
    """``n`` trial lengths that vary by about +-15% and sum exactly to ``total``."""
    w = 0.85 + 0.3 * u
    raw = total * w / w.sum()
    lengths = np.floor(raw).astype(np.int64)
    order = np.argsort(-(raw - lengths), kind="stable")
    lengths[order[: total - lengths.sum()]] += 1
    return lengths


def _grasp(length: int, peak: float, u: np.ndarray) -> tuple[np.ndarray, dict]:
    """One grasp's PWM pressure command ``[length, 5]`` (Pa) from 24 uniform draws ``u``.

    Rest (12-20% of the grasp), ramp up (5-10%; two-stage when ``u[0] < 0.5``: a pre-shape plateau
    of 7% at 40-70% of the peak), hold (25-35%), release ramp (5-10%), rest (at least 10%); finger
    ``f`` holds ``peak * share_f`` (share 0.85-1, the largest 1) and starts and releases with its own delay of up to
    4% of the grasp (0.6 s in a 15 s grasp).
    """
    dur = length / RATE_HZ
    t = np.arange(length) / RATE_HZ
    rest0 = dur * (0.12 + 0.08 * u[1])
    ramp_up = dur * (0.05 + 0.05 * u[2])
    hold = dur * (0.25 + 0.1 * u[3])
    ramp_down = dur * (0.05 + 0.05 * u[4])
    two_stage = bool(u[0] < 0.5)
    pre_level = 0.4 + 0.3 * u[5]
    pre_hold = dur * 0.07 * two_stage
    share = 0.85 + 0.15 * u[6:11]
    share = share / share.max()  # the leading finger reaches the peak
    onset = dur * 0.04 * u[11:16]
    release = dur * 0.04 * u[16:21]
    cmd = np.zeros((length, 5))
    for f in range(5):
        t0 = rest0 + onset[f]
        t_up = t0 + ramp_up
        t_hold = t_up + pre_hold + hold
        t_off = t_hold + release[f]
        # Piecewise linear knots: rest, (pre-shape plateau,) full, hold, release, rest.
        if two_stage:
            kt = [
                0.0,
                t0,
                t0 + ramp_up * pre_level,
                t0 + ramp_up * pre_level + pre_hold,
                t_up + pre_hold,
                t_off,
                t_off + ramp_down,
                dur + 1.0,
            ]
            kv = [0.0, 0.0, pre_level, pre_level, 1.0, 1.0, 0.0, 0.0]
        else:
            kt = [0.0, t0, t_up, t_off, t_off + ramp_down, dur + 1.0]
            kv = [0.0, 0.0, 1.0, 1.0, 0.0, 0.0]
        cmd[:, f] = np.interp(t, kt, kv) * peak * share[f]
    meta = {
        "peak_pressure": float(peak),
        "finger_peak_pressure": (peak * share).tolist(),
        "onset_s": (rest0 + onset).tolist(),
        "release_s": (rest0 + onset + ramp_up + pre_hold + hold + release).tolist(),
        "two_stage": two_stage,
    }
    return np.clip(cmd, 0.0, PRESSURE_MAX), meta


def grasp_profiles(seed: int = 0, quick: bool = False) -> list[tuple[str, np.ndarray, dict]]:
    """The PWM pressure commands of all grasps, without simulating.

    Training peaks are stratified over 35-100% of 13 psi (one grasp per ``1/n`` of that interval, in
    random order; the top one at exactly 13 psi); test peaks are drawn from 50-95%.

    Args:
      seed: the protocol seed (``jax.random``).
      quick: the small version (``QUICK`` instead of ``FULL``).

    Returns:
      ``(split, command [S, 5] Pa, per-trial meta)`` per grasp, training grasps first.
    """
    plan = QUICK if quick else FULL
    n_all = sum(n for n, _ in plan.values())
    # One draw for everything (cheap: a single random kernel per mode): lengths, peaks, strata, shape.
    u_all = np.asarray(jax.random.uniform(jax.random.fold_in(jax.random.key(seed), 1), (n_all, 27)), np.float64)
    out = []
    row = 0
    for split, (n, total) in plan.items():
        u = u_all[row : row + n]
        row += n
        lengths = _lengths(total, n, u[:, 0])
        if split == "train":
            strata = np.argsort(u[:, 2], kind="stable")  # a random permutation of 0..n-1
            peaks = 0.35 + 0.65 * (strata + u[:, 1]) / n
            peaks[np.argmax(strata)] = 1.0  # the full 13 psi is in the training data
        else:
            peaks = 0.5 + 0.45 * u[:, 1]
        for i in range(n):
            cmd, meta = _grasp(int(lengths[i]), float(peaks[i] * PRESSURE_MAX), u[i, 3:])
            out.append((split, cmd, meta))
    return out


def simulate(
    seed: int = 0,
    quick: bool = False,
    objects: Sequence[str] | None = None,
    plant_overrides: Mapping[str, float] | None = None,
    progress: bool = False,
) -> Dataset:
    """Simulates the SGPN data set on the pneumatic glove.

    Args:
      seed: seeds the grasp profiles, the wrist wander and the sensor noise (same seed, same arrays).
      quick: 3 + 1 shorter grasps (400 samples) instead of 10 + 2 (2,950 + 400 samples).
      objects: subset of ``OBJECTS`` (only ``"grasp"``); None for all.
      plant_overrides: ``jaxglove.plant.pneumatic.PARAMS`` name -> value (SI).
      progress: show a tqdm progress bar over grasps.

    Returns:
      A ``Dataset`` (protocol ``sgpn``, 20 Hz): ``x`` the measured pressures ``INPUTS`` (Pa), ``y`` the
      Leap Motion positions ``TARGETS`` (m); ``meta`` holds ``plant`` (all parameter values),
      ``plant_overrides``, ``seed``, ``source``, ``objects``, ``quick``.

    Raises:
      JaxgloveError: unknown object or plant parameter name.
    """
    if objects is not None:
        unknown = [o for o in objects if o not in OBJECTS]
        if unknown:
            raise JaxgloveError(f"unknown sgpn object(s) {unknown}; known: {', '.join(OBJECTS)}")
        if not objects:
            raise JaxgloveError("no sgpn objects selected")
    params = pneumatic.with_overrides(pneumatic.default_params(), plant_overrides)
    profiles = grasp_profiles(seed, quick)
    keys = jax.random.split(jax.random.fold_in(jax.random.key(seed), 2), len(profiles))
    xs, ys, times, trials = [], [], [], []
    counts: dict[str, int] = {}
    for i, (split, cmd, meta) in enumerate(tqdm(profiles, desc="sgpn grasps", disable=not progress)):
        n = cmd.shape[0]
        if n > PAD_SAMPLES:
            raise JaxgloveError(f"grasp {i} has {n} samples, more than PAD_SAMPLES={PAD_SAMPLES}")
        padded = np.zeros((PAD_SAMPLES, 5), np.float32)
        padded[:n] = cmd
        out = pneumatic.simulate_jit(params, padded, keys[i])
        xs.append(GLOVE.channels({"pressure": np.asarray(out["pressure"][:n])}, None))
        ys.append(np.asarray(out["positions"][:n], np.float32))
        times.append(np.arange(n, dtype=np.float64) / RATE_HZ)
        counts[split] = counts.get(split, 0) + 1
        trials.append(Trial("grasp", split, {"index": counts[split] - 1, "num_samples": n, **meta}))
    lengths = [x.shape[0] for x in xs]
    return Dataset(
        protocol="sgpn",
        rate_hz=RATE_HZ,
        input_names=INPUTS,
        target_names=TARGETS,
        units=dict(UNITS),
        x=np.concatenate(xs),
        y=np.concatenate(ys),
        time=np.concatenate(times),
        offsets=np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
        trials=tuple(trials),
        meta={
            "objects": {k: dict(v) for k, v in OBJECTS.items()},
            "plant": pneumatic.params_to_dict(params),
            "plant_overrides": {k: float(v) for k, v in (plant_overrides or {}).items()},
            "plant_model": "jaxglove.plant.pneumatic",
            "seed": int(seed),
            "source": "simulated",
            "quick": bool(quick),
            "pressure_range": [0.0, PRESSURE_MAX],
            "frame": "palm frame: origin palm centre, x radial, y distal, z palmar (m)",
        },
    )
