"""Closed-loop force control of the simulated tendon glove, and SGPN position control.

Force control (the SATA paper's IV.G, the BT paper's IV.G): a PID on the *estimated* fingertip force
writes the flexion drive's position command; the trained estimator runs in the loop at the sensor
rate on the window of the protocol's input channels computed from the plant's sensor signals. The
whole loop (plant `jaxglove.plant.glove.sample_step`, channel computation `channels`, window update
`jaxglove.realtime.window_push`, estimator, PID) is one jitted ``lax.scan`` (`closed_loop`). The same
loop with the plant's ``force_true`` as feedback separates estimator error from loop tuning.

Timing of one loop sample ``k`` (period ``1 / rate``): the command ``u_k`` is applied over
``[k, k + 1)``; at the end the sensors are read, the channels of sample ``k`` computed and pushed into
the window, the estimator gives ``F_hat_k`` and the PID computes ``u_{k+1}``.

PID (`pid_step`): position form on the error ``e = F* - F`` (N) with
``u = u_0 + K_p e + K_i I + K_d de/dt`` (m of wire), derivative on the filtered measurement
(no derivative kick), command limits ``[u_min, u_max]`` and anti-windup by conditional integration
(the integrator is frozen while the command is held by its range or rate limit and the error
pushes it further). Gains are in m/N, m/(N s), m s/N.

Differentiable tuning (`tune_gains`): the glove model has no constraint rows (MuJoCo contacts and
limits are off, see `jaxglove.plant.glove`), so reverse mode works through the rollout;
`jax.grad` of a smooth loss (integrated squared error after the first ``settle_s``, plus a softplus
overshoot penalty and a small command-rate penalty) over log-gains, optimised with optax Adam.

SGPN position control (`solve_pressures`, `position_control`): given target fingertip positions,
the five pressures are found by gradient through the trained SGPN (a feed-forward network of the
pressures), bounded to 0-13 psi by ``p = p_max sigmoid(z)``, then applied open loop to
`jaxglove.plant.pneumatic.simulate`; the error is reported per finger.

References:
  SATA-LSTM paper, section IV.G (PID force control, O2 at 4 N and O5 at 6 N for 8 s, time to 90 %,
  RMSE and MAPE after reaching the target); BT-LSTM paper, section IV.G (PID on a 5 s step, 125 Hz);
  the SGPN paper (position estimation for position control of the pneumatic glove).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxglove._plot import pyplot, save_png
from jaxglove.errors import JaxgloveError
from jaxglove.realtime import make_step, window_init

#: Protocol input channels computed in the loop (the order of the protocol modules' ``INPUTS``).
SATA_INPUTS = (
    "ext_tension_middle",
    "ext_tension_index",
    "flex_tension",
    "encoder",
    "current",
    "d_encoder",
    "d_current",
)
BT_INPUTS = (
    "grasp_state",
    "moving_state",
    "cmd_position",
    "position",
    "flex_tension",
    "ext_tension",
    "flex_bending",
    "ext_bending",
)
INPUTS = {"sata": SATA_INPUTS, "bt": BT_INPUTS}
#: Below this change of the flexion command per sample (m) the BT movement state is "static".
MOVING_THRESHOLD = 2e-5
#: Extension wire released per metre of flexion wire pulled (SATA: 2 cm per 9.4 cm; BT: 0.8).
EXT_RATIO = {"sata": 0.02 / 0.094, "bt": 0.8}


# ----------------------------------------------------------------------------------------------------
# Protocol channels from plant signals


def channels(
    variant: str, sig: dict, prev: dict | None, cmd: jax.Array, prev_cmd: jax.Array | None, grasping: jax.Array
) -> jax.Array:
    """The protocol's input channels of one sample from the plant's sensor signals. Elementwise.

    SATA (Table II): the extension tensions of middle and index finger, the flexion tension (N), the
    flexion encoder (m of wire) and motor current (A), and their differences to the previous sample
    (``d_encoder``, ``d_current``; 0 at a trial's first sample, ``prev is None``). BT (section
    III.C.1): grasping/releasing state (1 while grasping or holding, 0 while releasing or at rest),
    movement state (1 while the flexion command changes by more than `MOVING_THRESHOLD` per sample),
    commanded and measured flexion position (m), flexion and extension tension (N), flexion and
    extension sheath bending (rad).

    Every operation is elementwise, so the same function computes one loop sample (scalars) or a
    whole trial (``[S]`` arrays with ``prev`` the signals shifted by one sample).

    Args:
      variant: ``"sata"`` or ``"bt"``.
      sig: the plant's signals of this sample (`jaxglove.plant.glove.sample_step`).
      prev: the previous sample's signals, or None at the first sample.
      cmd: ``[..., 2]`` drive command applied over this sample (m).
      prev_cmd: the previous sample's command, or None at the first sample.
      grasping: ``[...]`` 1 while the operator grasps (BT state x^(1)), else 0.

    Returns:
      ``[..., F]`` channels in `INPUTS` ``[variant]`` order (physical units).

    References:
      SATA-LSTM paper, Table II; BT-LSTM paper, section III.C.1 (x^(1)..x^(8)).
    """
    if variant == "sata":
        d_enc = 0.0 * sig["encoder"] if prev is None else sig["encoder"] - prev["encoder"]
        d_cur = 0.0 * sig["current"] if prev is None else sig["current"] - prev["current"]
        cols = [
            sig["ext_tension_middle"],
            sig["ext_tension_index"],
            sig["flex_tension"],
            sig["encoder"],
            sig["current"],
            d_enc,
            d_cur,
        ]
    elif variant == "bt":
        c = cmd[..., 0]
        dc = 0.0 * c if prev_cmd is None else c - prev_cmd[..., 0]
        moving = (jnp.abs(dc) > MOVING_THRESHOLD).astype(jnp.float32)
        cols = [
            jnp.asarray(grasping, jnp.float32) + 0.0 * c,
            moving,
            c,
            sig["position"],
            sig["flex_tension"],
            sig["ext_tension"],
            sig["flex_bending"],
            sig["ext_bending"],
        ]
    else:
        raise JaxgloveError(f"unknown glove variant {variant!r}")
    return jnp.stack([jnp.asarray(v, jnp.float32) for v in cols], axis=-1)


def trial_channels(variant: str, traj: dict, cmd: jax.Array, grasping: jax.Array) -> jax.Array:
    """`channels` of a whole trial ``traj`` (channel -> ``[S]``) and its ``cmd [S, 2]``: ``[S, F]``."""
    prev = {k: jnp.concatenate([v[:1], v[:-1]]) for k, v in traj.items()}
    prev_cmd = jnp.concatenate([cmd[:1], cmd[:-1]])
    return channels(variant, traj, prev, cmd, prev_cmd, grasping)


# ----------------------------------------------------------------------------------------------------
# Objects of the control experiments


def object_params(variant: str, obj: str, base=None):
    """Plant parameters with object ``obj``: SATA ``O1``..``O7`` (Table I stiffness, 5 cm cylinder),
    ``letter_cup``, ``tennis_ball``; BT ``S1``..``S5`` (dynamometer spans 68-88 mm).

    Raises:
      JaxgloveError: an object unknown for the variant.
    """
    from jaxglove.plant import glove, objects

    p = glove.default_params(variant) if base is None else base
    if variant == "sata":
        if obj not in objects.SATA_OBJECTS:
            raise JaxgloveError(f"unknown sata object '{obj}' (objects: {', '.join(objects.SATA_OBJECTS)})")
        spec = objects.SATA_OBJECTS[obj]
        k, c = (spec, None) if np.ndim(spec) == 0 else (spec[0], spec[1] if len(spec) > 1 else None)
        p = p.replace(object_stiffness=jnp.float32(k))
        return p if c is None else p.replace(object_damping=jnp.float32(c))
    key = obj[1:] if obj.upper().startswith("S") else obj
    if key not in objects.BT_SPANS:
        raise JaxgloveError(f"unknown bt object '{obj}' (objects: {', '.join('S' + k for k in objects.BT_SPANS)})")
    return p.replace(object_span=jnp.float32(objects.BT_SPANS[key]))


def _smooth_step(t, t0, dur):
    x = np.clip((t - t0) / max(dur, 1e-9), 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * x)


def grasp_commands(
    variant: str, n: int, seed: int, rate_hz: float, duration_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random grasp-hold-release commands covering the regimes of closed-loop control.

    Each trial ramps the flexion drive to a random level along a raised cosine of random duration
    (0.3-1.6 s), holds it with two random level changes (as a force controller would correct it),
    and releases. The extension drive follows at `EXT_RATIO`.

    Returns:
      ``(cmd [n, S, 2] m, grasping [n, S] 0/1, theta [n, S, 2] rad)``.
    """
    rng = np.random.default_rng(seed)
    s = int(round(duration_s * rate_hz))
    t = np.arange(s) / rate_hz
    cmds, grasps, thetas = [], [], []
    for _ in range(n):
        if variant == "sata":
            level = rng.uniform(0.055, 0.11)
        else:
            level = rng.uniform(0.02, 0.06)
        t0 = rng.uniform(0.1, 0.5)
        up = rng.uniform(0.3, 1.6)
        rel = duration_s - rng.uniform(0.9, 1.6)
        prof = _smooth_step(t, t0, up) * level
        for _k in range(2):
            tc = rng.uniform(t0 + up, rel - 0.3)
            prof = prof + _smooth_step(t, tc, rng.uniform(0.05, 0.4)) * level * rng.uniform(-0.12, 0.08) * (t < rel)
        prof = prof * (1.0 - _smooth_step(t, rel, rng.uniform(0.5, 1.0)))
        grasps.append(((t >= t0) & (t < rel)).astype(np.float32))
        cmds.append(np.stack([prof, -EXT_RATIO[variant] * prof], -1))
        if variant == "bt":
            th = rng.uniform(0.0, 2 * np.pi, 2)
            thetas.append(np.broadcast_to(th, (s, 2)))
        else:
            thetas.append(np.zeros((s, 2)))
    return np.asarray(cmds, np.float32), np.asarray(grasps, np.float32), np.asarray(thetas, np.float32)


def hold_trials(
    variant: str,
    plant_params,
    n: int,
    seed: int,
    duration_s: float,
    targets: tuple[float, float] = (2.0, 7.0),
    preload: tuple[float, float] = (0.0, 0.0),
    gains=None,
    run: ForceRun | None = None,
    dither: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Closed-loop trials for training: the PID holds a random target for ``duration_s - 1`` s, then
    releases; the feedback is the plant's true force (``run=None``) or ``run``'s estimate.

    Without ``run`` the estimator is not in these loops (a zero stand-in). With ``dither`` > 0 the
    flexion command carries white noise of a standard deviation drawn per trial from
    ``[0, dither]`` m (`closed_loop`): small command reversals like those that the estimate's noise
    makes in the deployed loop, which move the sheath friction from the pulling branch into its
    stick band while the force is held (the capstan ratio, and so the load cell's tension at a
    given force, drifts). With ``run`` (a trained
    estimator, `load_force_run`) the loop is the deployed one, so the trials cover the states that
    the estimator's own errors drive the loop into (data aggregation, Ross et al., AISTATS 2011); the
    labels are still the force sensor's. The channels are the loop's own (`channels`). Gains are
    ``gains`` (default the variant's `HAND_GAINS`) scaled by a random factor in [0.6, 1.4] per trial,
    so that the approach to the target varies. With a ``preload`` the trials start like the case
    (`case_pid`, `step_target`).

    Returns:
      ``(x [n, S, F] channels, force [n, S] the sensor reading)``.
    """
    from jaxglove.plant.glove import DEFAULT_RATE_HZ

    rate = DEFAULT_RATE_HZ[variant]
    th = jnp.asarray((0.0, 0.0) if variant == "sata" else BT_THETA, jnp.float32)
    pid = case_pid(variant, plant_params, th, preload)
    if run is None:
        spec = LoopSpec(variant, _zero_estimate, _identity_normalizer(len(INPUTS[variant])), 1, pid=pid)
        est_params, feedback = (), "true"
    else:
        spec = LoopSpec(variant, run.model.predict, run.normalizer, run.window, pid=pid)
        est_params, feedback = run.params, "estimate"
    fn = _loop_fn(spec)
    rng = np.random.default_rng(seed)
    gains = HAND_GAINS[variant] if gains is None else gains
    xs, fs = [], []
    for i in range(n):
        tgt = step_target(float(rng.uniform(*targets)), duration_s, rate, hold_s=duration_s - 1.0, preload=preload)
        scale = rng.uniform(0.6, 1.4)
        sd = rng.uniform(0.0, dither) if dither > 0 else 0.0
        out = fn(
            plant_params,
            est_params,
            _as_gains(tuple(scale * g for g in gains)),
            tgt,
            th,
            jax.random.key(seed * 7919 + i),
            feedback,
            sd,
        )
        xs.append(np.asarray(out["channels"]))
        fs.append(np.asarray(out["force"]))
    return np.stack(xs), np.stack(fs)


@functools.cache
def _identity_normalizer(num_inputs: int):
    # One object per size: the compiled loops are cached by the normaliser's identity (`_loop_fn`).
    from jaxglove.data.windows import Normalizer

    return Normalizer(
        np.zeros(num_inputs, np.float32),
        np.ones(num_inputs, np.float32),
        np.zeros(1, np.float32),
        np.ones(1, np.float32),
    )


def _zero_estimate(params, x):
    return jnp.zeros((1,), jnp.float32)


def training_dataset(
    variant: str = "sata",
    objects_: Sequence[str] | None = None,
    train_per_object: int = 6,
    test_per_object: int = 1,
    duration_s: float = 6.0,
    seed: int = 0,
    progress: bool = False,
    holds_per_object: int = 0,
    hold_targets: tuple[float, float] = (2.0, 7.0),
    hold_preload: tuple[float, float] = (0.0, 0.0),
    hold_gains=None,
    hold_runs: Sequence[ForceRun] = (),
    dither_holds_per_object: int = 0,
    hold_dither: float = 1e-4,
):
    """A dataset of random grasps on the glove plant whose inputs are `channels` (for control runs).

    Its channels are computed by the same function as the closed loop's, so an estimator trained on it
    sees in the loop exactly the inputs it was trained on. Until the protocol modules
    (`jaxglove.data.protocols.sata` / ``bt``) simulate their data sets, this is how the control
    experiments get a trained estimator; thereafter use ``jaxglove reproduce``'s runs.

    Args:
      variant: ``"sata"`` (objects ``O1``..``O7``) or ``"bt"`` (``S1``..``S5``).
      objects_: subset of objects.
      train_per_object, test_per_object: trials per object and split.
      duration_s: seconds per trial.
      seed: commands and sensor noise.
      progress: print one line per object.
      holds_per_object: additional training trials per object from the closed loop itself
        (`hold_trials`): a PID on the plant's true force holds a random target drawn uniformly from
        ``hold_targets`` (N) for ``duration_s - 1`` s, then releases. Open-loop ramps alone hold a
        fixed command; the loop holds a force with a slowly creeping command, the regime the
        estimator then works in.
      hold_targets: range of the hold trials' targets (N).
      hold_preload, hold_gains: the hold trials' pre-load and gains (`hold_trials`): those of the
        case the estimator will run in.
      hold_runs: trained estimators (`load_force_run`); for each, another ``holds_per_object``
        trials per object with its estimate as the feedback (`hold_trials` with ``run``), so that
        the next estimator also learns the states a deployed estimator drives the loop into.
      dither_holds_per_object: further true-feedback hold trials per object whose flexion command
        carries white noise of up to ``hold_dither`` m (`hold_trials` with ``dither``): the small
        command reversals of a deployed loop move the sheath friction into its stick band at the
        held force, where an estimator that only knows the pulling branch under-reads the force.
      hold_dither: the largest dither standard deviation (m; per trial uniform in ``[0, hold_dither]``).

    Returns:
      A `jaxglove.data.Dataset` of protocol ``variant``.
    """
    from jaxglove.data.dataset import Dataset, Trial
    from jaxglove.plant import glove
    from jaxglove.plant import objects as plant_objects

    if objects_ is None:
        objects_ = (
            ["O1", "O2", "O3", "O4", "O5", "O6", "O7"]
            if variant == "sata"
            else [f"S{k}" for k in plant_objects.BT_SPANS]
        )
    model = glove.make_model(variant)
    rate = model.rate_hz
    n = train_per_object + test_per_object

    @jax.jit
    def sim(params, cmd, theta, grasping, keys):
        def one(c, th, g, k):
            _, traj = glove.rollout(model, params, c, th, k)
            return trial_channels(variant, traj, c, g), traj["force"], traj["force_true"]

        return jax.vmap(one)(cmd, theta, grasping, keys)

    xs, ys, trials = [], [], []
    for j, obj in enumerate(objects_):
        params = object_params(variant, obj)
        cmd, grasping, theta = grasp_commands(variant, n, seed * 1000 + j, rate, duration_s)
        keys = jax.random.split(jax.random.fold_in(jax.random.key(seed), j), n)
        x, f, _ = sim(params, cmd, theta, grasping, keys)
        x, f = np.asarray(x), np.asarray(f)
        k = float(params.object_stiffness)
        for i in range(n):
            target = [f[i]] if variant == "bt" else [f[i], np.full_like(f[i], k)]
            xs.append(x[i])
            ys.append(np.stack(target, -1))
            trials.append(
                Trial(
                    obj,
                    "train" if i < train_per_object else "test",
                    {"stiffness": k, "command_max": float(cmd[i, :, 0].max())},
                )
            )
        # (trials, index of the fed-back estimator in [true force, *hold_runs], that estimator, dither, seed offset)
        loops = [
            (holds_per_object, r, run, 0.0, 101 * r)
            for r, run in enumerate([None, *hold_runs] if holds_per_object else [])
        ]
        loops += [(dither_holds_per_object, 0, None, hold_dither, 50)] if dither_holds_per_object else []
        for count, r, run, dither, offset in loops:
            hx, hf = hold_trials(
                variant,
                params,
                count,
                seed * 1000 + j + offset,
                duration_s,
                hold_targets,
                hold_preload,
                hold_gains,
                run,
                dither,
            )
            for i in range(count):
                target = [hf[i]] if variant == "bt" else [hf[i], np.full_like(hf[i], k)]
                xs.append(hx[i])
                ys.append(np.stack(target, -1))
                trials.append(
                    Trial(obj, "train", {"stiffness": k, "closed_loop": True, "estimator_loop": r, "dither": dither})
                )
        if progress:
            print(
                f"[training_dataset] {variant} {obj}: {n} + {holds_per_object} x {1 + len(hold_runs)} + "
                f"{dither_holds_per_object} trials",
                flush=True,
            )
    lengths = [a.shape[0] for a in xs]
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    targets = ("force",) if variant == "bt" else ("force", "stiffness")
    inputs = INPUTS[variant]
    units = {
        "sata": {
            "ext_tension_middle": "N",
            "ext_tension_index": "N",
            "flex_tension": "N",
            "encoder": "m",
            "current": "A",
            "d_encoder": "m",
            "d_current": "A",
        },
        "bt": {
            "grasp_state": "1",
            "moving_state": "1",
            "cmd_position": "m",
            "position": "m",
            "flex_tension": "N",
            "ext_tension": "N",
            "flex_bending": "rad",
            "ext_bending": "rad",
        },
    }[variant]
    units = {**units, "force": "N", "stiffness": "N/m"}
    return Dataset(
        protocol=variant,
        rate_hz=float(rate),
        input_names=inputs,
        target_names=targets,
        units=units,
        x=np.concatenate(xs).astype(np.float32),
        y=np.concatenate(ys).astype(np.float32),
        time=np.concatenate([np.arange(l) / rate for l in lengths]).astype(np.float64),
        offsets=offsets,
        trials=tuple(trials),
        meta={"source": "simulated", "generator": "jaxglove.control.training_dataset", "seed": seed},
    )


# ----------------------------------------------------------------------------------------------------
# PID


class PIDGains(NamedTuple):
    """PID gains on the force error (traced; tune them by gradient).

    Attributes:
      kp: proportional gain, m of wire per N.
      ki: integral gain, m per (N s).
      kd: derivative gain, m s per N (on the filtered measurement).
    """

    kp: jax.Array
    ki: jax.Array
    kd: jax.Array


@dataclasses.dataclass(frozen=True)
class PIDConfig:
    """Static settings of the PID: command offset and limits, rate limit, derivative filter.

    Attributes:
      u0: command offset (m of wire) added to the PID terms (0: the integrator does all the work).
      u_min, u_max: command limits (m of flexion wire).
      rate_limit: maximum command change (m/s).
      deriv_tau: time constant of the first-order filter of the measurement for the D term (s).
      deadband: error deadband (N): the P and I terms act on ``e - clip(e, -deadband, deadband)``, so
        the command rests while the fed-back force is within ``deadband`` of the target.
    """

    u0: float = 0.0
    u_min: float = 0.0
    u_max: float = 0.12
    rate_limit: float = 0.3
    deriv_tau: float = 0.03
    deadband: float = 0.0


#: Hand-tuned gains per glove variant (tuned on true-force feedback, object O2 / S3).
HAND_GAINS = {"sata": (0.004, 0.04, 0.0), "bt": (0.002, 0.03, 0.0)}
#: Command limits per variant (m): SATA up to 12 cm of flexion wire at up to 0.3 m/s; BT linear
#: actuators up to 8 cm at their own speed limit (0.02 m/s: a faster command only runs ahead of the
#: non-backdrivable actuator and overshoots). SATA's 0.05 N deadband is twice the standard deviation
#: of the estimate over a settled hold (0.026 N): without it the estimate's noise (times K_p) makes
#: the command reverse every few samples, which moves the sheath friction from the pulling branch
#: into its stick band; there the load cell reads up to exp(-mu theta) less tension at the same
#: fingertip force and the estimators under-read the force (docs/control.md, set F).
PID_CONFIGS = {
    "sata": PIDConfig(u_max=0.12, rate_limit=0.3, deadband=0.05),
    "bt": PIDConfig(u_max=0.08, rate_limit=0.02),
}


class PIDState(NamedTuple):
    """PID memory: error integral (N s), filtered measurement (N), last command (m)."""

    integral: jax.Array
    measure: jax.Array
    command: jax.Array


def pid_init(measurement: jax.Array = 0.0, command: jax.Array = 0.0) -> PIDState:
    """A PID with an empty integrator at the given measurement and command."""
    z = jnp.zeros((), jnp.float32)
    return PIDState(z, z + measurement, z + command)


def pid_step(
    gains: PIDGains, cfg: PIDConfig, state: PIDState, target: jax.Array, measurement: jax.Array, dt: float
) -> tuple[PIDState, jax.Array]:
    """One PID update; returns the new state and the command for the next sample (m).

    ``u = u_0 + K_p e + K_i I + K_d d(-y_f)/dt``, clipped to ``[u_min, u_max]`` and rate-limited to
    ``rate_limit`` m/s; ``e = F* - y`` (N); ``y_f`` is the measurement through a first-order filter of
    time constant ``deriv_tau`` (derivative on measurement: no kick when the target steps). Anti-windup
    by conditional integration: the integral is held while the command is limited (by the range or
    by the rate limit) and the error would drive it further out. With a ``deadband`` the P and I
    terms act on ``e - clip(e, -deadband, deadband)``: within the band the command rests, so the
    estimate's noise does not make the small command reversals that walk the sheath friction off
    the pulling branch (see `PID_CONFIGS`).

    Args:
      gains: `PIDGains`.
      cfg: `PIDConfig` (static).
      state: `PIDState`.
      target: ``F*`` (N).
      measurement: the fed-back force ``y`` (N), estimated or true.
      dt: sample period (s).

    Returns:
      ``(state, u)``.

    References:
      Astrom and Hagglund, Advanced PID Control, ISA 2006 (derivative on measurement, conditional
      integration, deadband); SATA-LSTM paper IV.G and BT-LSTM paper IV.G (PID force control).
    """
    e = target - measurement
    e = e - jnp.clip(e, -cfg.deadband, cfg.deadband)
    a = dt / (cfg.deriv_tau + dt)
    y_f = state.measure + a * (measurement - state.measure)
    d = -(y_f - state.measure) / dt
    step = cfg.rate_limit * dt

    def output(integral):
        raw = cfg.u0 + gains.kp * e + gains.ki * integral + gains.kd * d
        u = state.command + jnp.clip(raw - state.command, -step, step)
        return raw, jnp.clip(u, cfg.u_min, cfg.u_max)

    # The output is already limited (range or rate) without this step's integration and the error
    # would push it further: hold the integral.
    raw0, u0 = output(state.integral)
    held = ((raw0 > u0) & (e > 0)) | ((raw0 < u0) & (e < 0))
    integral = jnp.where(held, state.integral, state.integral + e * dt)
    raw, u = output(integral)
    return PIDState(integral, y_f, u), u


# ----------------------------------------------------------------------------------------------------
# The closed loop


@dataclasses.dataclass(frozen=True)
class LoopSpec:
    """Static description of a closed loop: glove variant, estimator and feedback.

    Attributes:
      variant: ``"sata"`` or ``"bt"``.
      predict: the estimator's ``predict(params, x [T, F]) -> y [Y]`` (normalised in and out).
      normalizer: the run's normalisation.
      window: ``T``.
      feedback: ``"estimate"`` (the estimator's first output), ``"true"`` (the plant's
        ``force_true``) or ``"sensor"`` (the noisy FSR / dynamometer reading ``force``).
      pid: `PIDConfig`.
      rate_hz: loop (= sensor) rate; default the variant's.
    """

    variant: str
    predict: Callable
    normalizer: Any
    window: int
    feedback: str = "estimate"
    pid: PIDConfig = PIDConfig()
    rate_hz: float | None = None

    def __hash__(self):
        return hash(
            (self.variant, id(self.predict), id(self.normalizer), self.window, self.feedback, self.pid, self.rate_hz)
        )


FEEDBACKS = ("estimate", "true", "sensor")


def closed_loop(
    spec: LoopSpec,
    plant_params,
    est_params,
    gains: PIDGains,
    target: jax.Array,
    theta: jax.Array,
    key: jax.Array,
    feedback: jax.Array | None = None,
    dither: jax.Array = 0.0,
) -> dict[str, jax.Array]:
    """Runs the force-control loop for ``S`` samples; one ``lax.scan`` (jit it, `make_closed_loop`).

    Per sample: `jaxglove.plant.glove.sample_step` with the held command, `channels` of the readings,
    `jaxglove.realtime.window_push` and the estimator (`jaxglove.realtime.make_step`), `pid_step` on
    the chosen feedback. The estimator runs in every mode, so ``estimate`` is always recorded.

    Args:
      spec: `LoopSpec` (static).
      plant_params: `jaxglove.plant.glove.GloveParams` (object included, see `object_params`).
      est_params: the estimator's parameters.
      gains: `PIDGains`.
      target: ``[S]`` target force per sample (N); the BT grasp state is ``target > 0``.
      theta: ``[2]`` sheath bending (flexion, extension), rad, held.
      key: sensor noise.
      feedback: traced index into `FEEDBACKS` overriding ``spec.feedback`` (one compiled loop for
        every feedback).
      dither: standard deviation (m) of white noise added to the flexion command while the target is
        positive (within the command limits; the PID keeps its own command): training trials
        (`hold_trials`), 0 in the experiments.

    Returns:
      ``[S]`` arrays: ``time`` (s, end of each sample), ``target``, ``force_true``, ``force``
      (sensor), ``estimate``, ``feedback``, ``command`` (flexion drive command applied over the
      sample, m), ``encoder`` / drive position (m), ``flex_tension`` (N); ``channels`` ``[S, F]``
      (the estimator's inputs, physical units).
    """
    from jaxglove.plant import glove

    model = glove.make_model(spec.variant, spec.rate_hz)
    dt = 1.0 / model.rate_hz
    est_step = make_step(spec.predict, spec.normalizer)
    nf = len(INPUTS[spec.variant])
    buf, cnt = window_init(spec.window, nf)
    state0 = glove.init_state(model, plant_params)
    target = jnp.asarray(target, jnp.float32)
    theta = jnp.asarray(theta, jnp.float32)
    s = target.shape[0]
    keys = jax.random.split(key, s)
    ratio = EXT_RATIO[spec.variant]
    cmd0 = jnp.zeros(2, jnp.float32)
    # Signals whose previous value the channels need (differences); a first sample differs by 0.
    _, sig0 = glove.sample_step(model, plant_params, state0, cmd0, theta, keys[0])
    prev0 = jax.tree.map(jnp.zeros_like, sig0)

    def body(carry, inp):
        plant, prev, prev_cmd, cmd, buf, cnt, pid, k = carry
        f_star, key_k = inp
        plant, sig = glove.sample_step(model, plant_params, plant, cmd, theta, key_k)
        first = k == 0
        prev = jax.tree.map(lambda p, c: jnp.where(first, c, p), prev, sig)
        prev_cmd = jnp.where(first, cmd, prev_cmd)
        x = channels(spec.variant, sig, prev, cmd, prev_cmd, (f_star > 0).astype(jnp.float32))
        buf, cnt, y = est_step(est_params, buf, cnt, x)
        est = y[0]
        fb_idx = FEEDBACKS.index(spec.feedback) if feedback is None else feedback
        fb = jnp.stack([est, sig["force_true"], sig["force"]])[fb_idx]
        grasp = f_star > 0
        new, u = pid_step(gains, spec.pid, pid, f_star, fb, dt)
        u = jnp.where(grasp, u, jnp.maximum(pid.command - spec.pid.rate_limit * dt, spec.pid.u_min))
        pid = new._replace(command=u, integral=jnp.where(grasp, new.integral, 0.0))
        noise = jnp.where(grasp, dither * jax.random.normal(jax.random.fold_in(key_k, 1)), 0.0)
        u_applied = jnp.clip(u + noise, spec.pid.u_min, spec.pid.u_max)
        new_cmd = jnp.stack([u_applied, -ratio * u_applied])
        enc = sig["encoder"] if spec.variant == "sata" else sig["position"]
        out = dict(
            target=f_star,
            force_true=sig["force_true"],
            force=sig["force"],
            estimate=est,
            feedback=fb,
            command=cmd[0],
            encoder=enc,
            flex_tension=sig["flex_tension"],
            channels=x,
        )
        return (plant, sig, cmd, new_cmd, buf, cnt, pid, k + 1), out

    carry = (state0, prev0, cmd0, cmd0, buf, cnt, pid_init(), jnp.zeros((), jnp.int32))
    _, out = jax.lax.scan(body, carry, (target, keys))
    out["time"] = (jnp.arange(s, dtype=jnp.float32) + 1.0) * dt
    return out


def make_closed_loop(spec: LoopSpec) -> Callable:
    """``jax.jit`` of `closed_loop` for one `LoopSpec`:
    ``fn(plant_params, est_params, gains, target [S], theta [2], key, feedback=index, dither=0.0) -> dict``;
    the feedback (an index into `FEEDBACKS`, default ``spec.feedback``) and the dither are traced, so
    one compilation serves estimated, true and sensor feedback."""
    jitted = jax.jit(lambda pp, ep, g, tgt, th, k, fb, dz: closed_loop(spec, pp, ep, g, tgt, th, k, fb, dz))

    def fn(pp, ep, g, tgt, th, k, feedback=None, dither=0.0):
        idx = FEEDBACKS.index(spec.feedback) if feedback is None else feedback
        return jitted(
            pp, ep, g, tgt, th, k, jnp.int32(FEEDBACKS.index(idx) if isinstance(idx, str) else idx), jnp.float32(dither)
        )

    return fn


def step_target(
    value: float,
    duration_s: float,
    rate_hz: float,
    hold_s: float | None = None,
    total_s: float | None = None,
    preload: tuple[float, float] = (0.0, 0.0),
) -> np.ndarray:
    """A target step of ``value`` N for ``hold_s`` (default ``duration_s``) seconds, then 0 (release)
    until ``total_s`` (default ``duration_s``) after the step's start. ``preload = (F_0, t_0)``
    prepends ``t_0`` seconds at ``F_0`` N (``0 <= F_0 < value``): the approach, in which the glove
    closes onto the object and holds a small pre-load before the step. Returns
    ``[round((t_0 + total_s) rate_hz)]``."""
    hold_s = duration_s if hold_s is None else hold_s
    total_s = duration_s if total_s is None else total_s
    f0, t0 = preload
    if not 0.0 <= f0 < value:
        raise JaxgloveError(f"the pre-load ({f0:g} N) must be at least 0 and below the target ({value:g} N)")
    n0 = int(round(t0 * rate_hz))
    t = np.arange(int(round(total_s * rate_hz))) / rate_hz
    return np.concatenate([np.full(n0, f0), np.where(t < hold_s, value, 0.0)]).astype(np.float32)


# ----------------------------------------------------------------------------------------------------
# Metrics


def control_metrics(out: dict, reach: float = 0.9, signal: str = "force_true") -> dict:
    """The SATA paper's IV.G numbers of one run: time to 90 % of the target, RMSE and MAPE after.

    Over the step, the samples where the target is at its (positive) maximum, after any pre-load
    (`step_target`): ``t90`` is the first time the applied force ``signal`` (default the plant's true
    fingertip force; the papers used their FSR / dynamometer) reaches ``reach * target`` (seconds from
    the step's start; None if never); ``rmse`` (N) and ``mape`` (%) of ``signal - target`` from that
    sample to the end of the step. Also ``step_mae`` (N, over the whole step, rise included: the BT
    paper's 0.72 N), ``start_force`` (N, the force when the step starts; None without a pre-load),
    ``overshoot`` (N, max above target), and the estimator's RMSE against the true force over the
    step (``estimate_rmse``).

    Returns:
      A JSON-ready dict.
    """
    tgt = np.asarray(out["target"], np.float64)
    f = np.asarray(out[signal], np.float64)
    t = np.asarray(out["time"], np.float64)
    if tgt.size == 0 or tgt.max() <= 0:
        raise JaxgloveError("the target has no positive step")
    on = np.flatnonzero(tgt == tgt.max())
    start, stop = on[0], on[-1] + 1
    value = float(tgt[start])
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0
    seg = slice(start, stop)
    hit = np.flatnonzero(f[seg] >= reach * value)
    res: dict[str, Any] = {
        "target": value,
        "reach": reach,
        "signal": signal,
        "step_mae": float(np.mean(np.abs(f[seg] - value))),
        "start_force": float(f[start - 1]) if start > 0 else None,
    }
    if hit.size == 0:
        res.update(t90_s=None, rmse=None, mape=None)
    else:
        i = start + hit[0]
        err = f[i:stop] - tgt[i:stop]
        res["t90_s"] = float(t[i] - t[start] + dt)
        res["rmse"] = float(np.sqrt(np.mean(err**2)))
        res["mape"] = float(100.0 * np.mean(np.abs(err) / tgt[i:stop]))
    res["overshoot"] = float(max(0.0, np.max(f[seg]) - value))
    est, ft = np.asarray(out["estimate"], np.float64), np.asarray(out["force_true"], np.float64)
    res["estimate_rmse"] = float(np.sqrt(np.mean((est[seg] - ft[seg]) ** 2)))
    res["final_force"] = float(np.mean(f[max(stop - int(0.5 / dt) if dt else start, start) : stop]))
    return res


# ----------------------------------------------------------------------------------------------------
# Differentiable tuning


def control_loss(
    out: dict, settle_s: float = 0.3, overshoot_weight: float = 10.0, rate_weight: float = 1e-3, width: float = 0.05
) -> jax.Array:
    """Smooth tuning loss of a rollout: mean squared relative error of the true force after the
    first ``settle_s`` of the step (the samples at the target's maximum, `control_metrics`), plus
    ``overshoot_weight`` times the mean squared softplus of the relative force above the target
    (width ``width``), plus ``rate_weight`` times the mean squared command change (mm per sample).
    Errors are relative to the step's value. Dimensionless."""
    tgt, f, t = out["target"], out["force_true"], out["time"]
    value = jnp.max(tgt)
    on = (tgt == value).astype(jnp.float32)
    t_step = t[jnp.argmax(on)] - (t[1] - t[0])
    w = on * (t - t_step >= settle_s)
    rel = (f - tgt) / jnp.maximum(value, 1e-3)
    ise = jnp.sum(w * rel**2) / jnp.maximum(jnp.sum(w), 1.0)
    over = width * jax.nn.softplus((rel - 0.02) / width)
    ovr = jnp.sum(on * over**2) / jnp.maximum(jnp.sum(on), 1.0)
    du = jnp.diff(out["command"]) * 1e3
    return ise + overshoot_weight * ovr + rate_weight * jnp.mean(du**2)


def tune_gains(
    spec: LoopSpec,
    plant_params,
    est_params,
    gains0: PIDGains,
    target,
    theta,
    key,
    steps: int = 20,
    learning_rate: float = 0.1,
    progress: Callable | None = None,
    mode: str = "reverse",
    **loss_kw,
) -> tuple[PIDGains, list[float]]:
    """Tunes the PID gains by gradient through the closed-loop rollout (optax Adam on log-gains).

    ``kd`` is tuned from at least 1e-5 (a log-gain cannot start at 0). The loss is `control_loss`
    of the rollout; the gradient is ``jax.grad`` (``mode="reverse"``: the glove has no constraint
    rows, so reverse mode works through MJX) or ``jax.jacfwd`` (``mode="forward"``, three tangents).

    Args:
      spec: the loop (`LoopSpec`; typically ``feedback="estimate"``, the deployed loop).
      plant_params, est_params, target, theta, key: as `closed_loop`.
      gains0: starting gains (e.g. `HAND_GAINS`).
      steps: Adam steps.
      learning_rate: Adam step on log-gains.
      progress: called as ``progress(i, loss, gains)``.
      mode: ``"reverse"`` or ``"forward"``.
      **loss_kw: `control_loss` options.

    Returns:
      ``(best gains, loss history)`` (the gains with the lowest loss seen).
    """
    import optax

    z0 = jnp.log(jnp.maximum(jnp.stack([jnp.asarray(g, jnp.float32) for g in gains0]), 1e-5))

    def loss_fn(z):
        g = jnp.exp(z)
        out = closed_loop(spec, plant_params, est_params, PIDGains(g[0], g[1], g[2]), target, theta, key)
        return control_loss(out, **loss_kw)

    if mode == "reverse":
        vg = jax.jit(jax.value_and_grad(loss_fn))
    elif mode == "forward":
        vg = jax.jit(lambda z: (loss_fn(z), jax.jacfwd(loss_fn)(z)))
    else:
        raise JaxgloveError(f"mode must be 'reverse' or 'forward', got {mode!r}")
    tx = optax.adam(learning_rate)
    opt = tx.init(z0)
    z = z0
    best, best_z, hist = math.inf, z0, []
    for i in range(steps):
        loss, g = vg(z)
        loss = float(loss)
        hist.append(loss)
        if math.isfinite(loss) and loss < best:
            best, best_z = loss, z
        if progress is not None:
            progress(i, loss, np.exp(np.asarray(z)))
        if not np.all(np.isfinite(np.asarray(g))):
            break
        upd, opt = tx.update(g, opt, z)
        z = optax.apply_updates(z, upd)
    g = np.exp(np.asarray(best_z))
    return PIDGains(*(jnp.float32(v) for v in g)), hist


# ----------------------------------------------------------------------------------------------------
# Force-control experiments (host drivers)


class Case(NamedTuple):
    """A force-control experiment: object, target step (N for ``hold_s`` s, run ``total_s`` s from
    the step's start) and pre-load ``(F_0 N, t_0 s)`` before it (`step_target`)."""

    variant: str
    object: str
    target: float
    hold_s: float
    total_s: float
    preload: tuple[float, float] = (0.0, 0.0)


#: The papers' cases. SATA IV.G: hold O2 at 4 N and O5 at 6 N for 8 s, from the open hand. BT IV.G:
#: a 5 s step (8 N: the 0.31 N = 3.69 % after reaching give 8.4 N), then release; the step starts
#: with the glove closed on the dynamometer (a 0.5 N pre-load reached in a 2 s approach, see
#: docs/control.md: the paper reaches the force in 1.2 s and releases in 1.4 s, while its grasps from
#: the fully extended glove take 2-3 s).
CASES = {
    "sata_o2": Case("sata", "O2", 4.0, 8.0, 8.0),
    "sata_o5": Case("sata", "O5", 6.0, 8.0, 8.0),
    "bt_s3": Case("bt", "S3", 8.0, 5.0, 7.0, (0.5, 2.0)),
}
#: The case each variant's ``jaxglove control`` runs by default.
DEFAULT_CASE = {"sata": "sata_o2", "bt": "bt_s3"}
#: Sheath bending held during BT control runs (rad): a quarter turn on each sheath.
BT_THETA = (math.pi / 2, math.pi / 2)


def contact_command(variant: str, plant_params, theta, threshold: float = 0.05, speed: float = 0.002) -> float:
    """The flexion command (m) at which the fingertip first presses the object with ``threshold`` N:
    the glove's free closing stroke on this object, from the plant itself (its kinematics), like the
    hardware's wire-length adjusters and calibrated end-points.

    An open-loop ramp of the flexion drive at ``speed`` m/s (slow: the drive's lag is
    ``speed / K``, 0.1 mm for the BT servo) up to the variant's command limit, the extension drive
    following at `EXT_RATIO`; the first command whose true fingertip force reaches ``threshold``.

    Args:
      variant: ``"sata"`` or ``"bt"``.
      plant_params: `jaxglove.plant.glove.GloveParams` with the object (`object_params`).
      theta: ``[2]`` sheath bending (rad).
      threshold: contact force (N).
      speed: ramp speed (m/s).

    Raises:
      JaxgloveError: the ramp never reaches ``threshold``.
    """
    from jaxglove.plant.glove import DEFAULT_RATE_HZ

    u_max = PID_CONFIGS[variant].u_max
    u = np.linspace(0.0, u_max, int(round(u_max / speed * DEFAULT_RATE_HZ[variant])), dtype=np.float32)
    cmd = jnp.asarray(np.stack([u, -EXT_RATIO[variant] * u], -1))
    th = jnp.broadcast_to(jnp.asarray(theta, jnp.float32), cmd.shape)
    traj = _simulate_jit()(variant, plant_params, cmd, th, jax.random.key(0))
    hit = np.flatnonzero(np.asarray(traj["force_true"]) >= threshold)
    if hit.size == 0:
        raise JaxgloveError(
            f"the {variant} glove never presses the object with {threshold:g} N (command up to {u_max:g} m)"
        )
    return float(u[hit[0]])


@functools.cache
def _simulate_jit() -> Callable:
    from jaxglove.plant import glove

    return jax.jit(glove.simulate, static_argnums=0)


def case_setup(
    variant: str,
    obj: str,
    target: float,
    hold_s: float,
    total_s: float | None = None,
    preload: tuple[float, float] = (0.0, 0.0),
    theta=None,
    plant_params=None,
):
    """Plant, target, sheath bending and PID settings of one force-control case.

    With a pre-load (``preload[1] > 0``) the PID's command offset ``u_0`` is the object's
    `contact_command` (`case_pid`; feed-forward of the glove's free closing stroke): the approach
    runs at the drive's rate limit to the object and the PID only adds the force-producing stroke.

    Returns:
      ``(plant_params, target [S] N, theta [2] rad, PIDConfig)``.
    """
    from jaxglove.plant.glove import DEFAULT_RATE_HZ

    pp = object_params(variant, obj) if plant_params is None else plant_params
    tgt = step_target(target, hold_s, DEFAULT_RATE_HZ[variant], hold_s, total_s, preload)
    th = jnp.asarray((BT_THETA if variant == "bt" else (0.0, 0.0)) if theta is None else theta, jnp.float32)
    return pp, tgt, th, case_pid(variant, pp, th, preload)


def case_pid(variant: str, plant_params, theta, preload: tuple[float, float] = (0.0, 0.0)) -> PIDConfig:
    """The variant's `PID_CONFIGS`, with the `contact_command` as command offset ``u_0`` when the
    case has a pre-load (``preload[1] > 0``)."""
    pid = PID_CONFIGS[variant]
    if preload[1] > 0:
        pid = dataclasses.replace(pid, u0=contact_command(variant, plant_params, theta))
    return pid


def _as_gains(g) -> PIDGains:
    return PIDGains(*(jnp.float32(v) for v in g))


def gains_dict(g) -> dict:
    return {"kp": float(g[0]), "ki": float(g[1]), "kd": float(g[2])}


class ForceRun(NamedTuple):
    """A loaded estimator run prepared for the loop (see `load_force_run`)."""

    variant: str
    model: Any
    params: Any
    normalizer: Any
    window: int
    inputs: tuple[str, ...]


def load_force_run(run_dir) -> ForceRun:
    """Loads a force-estimator run for the loop and checks that its channels are the loop's.

    Raises:
      JaxgloveError: not a run, a position (sgpn) run, or inputs other than `INPUTS` of its protocol.
    """
    from jaxglove.train import load_run

    model, params, normalizer, config = load_run(run_dir)
    variant = config.protocol
    if variant not in INPUTS:
        raise JaxgloveError(f"{run_dir}: a '{variant}' run cannot close a force loop (need a sata or bt run)")
    inputs = tuple(config.inputs)
    if inputs != INPUTS[variant]:
        raise JaxgloveError(
            f"{run_dir}: the run's inputs ({', '.join(inputs)}) are not the {variant} loop's "
            f"({', '.join(INPUTS[variant])})"
        )
    if model.targets[0] != "force":
        raise JaxgloveError(f"{run_dir}: the run's first target is '{model.targets[0]}', not 'force'")
    window = int(getattr(model.config, "window", 1) or 1)
    return ForceRun(variant, model, params, normalizer, window, inputs)


def force_control(
    run: ForceRun,
    obj: str,
    target: float,
    hold_s: float,
    total_s: float | None = None,
    gains=None,
    seed: int = 0,
    feedbacks: Sequence[str] = ("estimate", "true"),
    theta=None,
    preload: tuple[float, float] = (0.0, 0.0),
    deadband: float | None = None,
) -> dict:
    """Runs one force-control case with each feedback; returns metrics and the traces.

    Args:
      run: `load_force_run`.
      obj: object (`object_params`).
      target: target force (N), a step from t = 0, or from the end of the pre-load.
      hold_s: step length (s); the target is 0 (release) after it.
      total_s: run length from the step's start (s, default ``hold_s``).
      gains: ``(kp, ki, kd)`` (default `HAND_GAINS` of the variant).
      seed: sensor noise.
      feedbacks: loops to run (``estimate``, ``true``, ``sensor``).
      theta: ``[2]`` sheath bending (rad); default 0 (SATA) or `BT_THETA`.
      preload: ``(F_0 N, t_0 s)`` approach before the step (`case_setup`; default none).
      deadband: the PID's error deadband (N; default the variant's `PID_CONFIGS`).

    Returns:
      ``{"metrics": {feedback: control_metrics}, "traces": {feedback: {name: [S] numpy}}, ...}``.
    """
    from jaxglove.plant.glove import DEFAULT_RATE_HZ

    variant = run.variant
    gains = HAND_GAINS[variant] if gains is None else tuple(gains)
    pp, tgt, th, pid = case_setup(variant, obj, target, hold_s, total_s, preload, theta)
    pid = pid if deadband is None else dataclasses.replace(pid, deadband=float(deadband))
    rate = DEFAULT_RATE_HZ[variant]
    res = {
        "variant": variant,
        "object": obj,
        "target": target,
        "hold_s": hold_s,
        "total_s": float(tgt.shape[0] / rate) - preload[1],
        "rate_hz": rate,
        "preload": {"force": preload[0], "time_s": preload[1]},
        "command_offset_m": pid.u0,
        "deadband_n": pid.deadband,
        "gains": gains_dict(gains),
        "theta": [float(v) for v in th],
        "metrics": {},
        "traces": {},
    }
    spec = LoopSpec(variant, run.model.predict, run.normalizer, run.window, pid=pid)
    fn = _loop_fn(spec)
    for fb in feedbacks:
        out = jax.tree.map(np.asarray, fn(pp, run.params, _as_gains(gains), tgt, th, jax.random.key(seed), fb))
        res["metrics"][fb] = control_metrics(out)
        res["traces"][fb] = out
    return res


_LOOPS: dict = {}


def _loop_fn(spec: LoopSpec) -> Callable:
    key = (spec.variant, id(spec.predict), id(spec.normalizer), spec.window, spec.feedback, spec.pid)
    if key not in _LOOPS:
        _LOOPS[key] = make_closed_loop(spec)
    return _LOOPS[key]


def plot_control(res: dict, path: str | Path, title: str | None = None) -> Path:
    """Force vs time (target, estimate, true force; estimated and true feedback) and the command.

    Impure (writes an image; matplotlib's Agg backend).
    """
    plt = pyplot()
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True, gridspec_kw={"height_ratios": [2.2, 1]})
    tr = res["traces"]
    base = tr.get("estimate") or next(iter(tr.values()))
    t = base["time"]
    ax.plot(t, base["target"], "k--", lw=1.2, label="target")
    colors = {"estimate": "tab:blue", "true": "tab:green", "sensor": "tab:purple"}
    for fb, out in tr.items():
        m = res["metrics"][fb]
        lab = f"{fb} feedback: true force (t90 {_fmt(m['t90_s'], 2)} s, MAPE {_fmt(m['mape'], 1)} %)"
        ax.plot(t, out["force_true"], color=colors.get(fb, None), lw=1.6, label=lab)
        if fb == "estimate":
            ax.plot(t, out["estimate"], color="tab:orange", lw=1.0, alpha=0.9, label="estimate (in the loop)")
        ax2.plot(t, 1e3 * out["command"], color=colors.get(fb, None), lw=1.2, label=f"{fb} feedback")
    ax.set_ylabel("fingertip force (N)")
    ax.legend(loc="lower right", fontsize=8)
    ax.grid(alpha=0.3)
    ax2.set_ylabel("flexion command (mm)")
    ax2.set_xlabel("time (s)")
    ax2.grid(alpha=0.3)
    ax2.legend(loc="lower right", fontsize=8)
    g = res["gains"]
    pre = res["preload"]
    after = f" after {pre['force']:g} N pre-load" if pre["time_s"] > 0 else ""
    ax.set_title(
        title
        or f"{res['variant']} {res['object']}: {res['target']:g} N step{after}; PID kp {g['kp']:.3g} m/N, "
        f"ki {g['ki']:.3g} m/(N s), kd {g['kd']:.3g} m s/N",
        fontsize=10,
    )
    return save_png(fig, path)


def _fmt(v, nd):
    return "-" if v is None else f"{v:.{nd}f}"


# ----------------------------------------------------------------------------------------------------
# SGPN position control

FINGERS = ("thumb", "index", "middle", "ring", "pinky")
PSI = 6894.757293168361
PRESSURE_MAX = 13.0 * PSI  # 89.63 kPa


def tip_columns(targets: Sequence[str], fingers: Sequence[str] = FINGERS) -> np.ndarray:
    """``[len(fingers), 3]`` columns of each finger's tip (x, y, z) among a model's targets."""
    try:
        return np.array([[list(targets).index(f"{f}_tip_{c}") for c in "xyz"] for f in fingers])
    except ValueError:
        raise JaxgloveError("the run does not estimate fingertip positions (<finger>_tip_x/y/z)") from None


def solve_pressures(
    predict: Callable,
    params,
    normalizer,
    targets: jax.Array,
    columns: np.ndarray,
    mask: jax.Array | None = None,
    steps: int = 300,
    learning_rate: float = 0.1,
    z0: jax.Array | None = None,
    p_max: float = PRESSURE_MAX,
) -> tuple[jax.Array, jax.Array]:
    """Pressures whose SGPN-estimated fingertip positions match the targets (gradient, Adam).

    ``p = p_max sigmoid(z)`` keeps every pressure in ``(0, p_max)`` (0-13 psi); the loss is the sum of
    squared fingertip position errors (mm^2) of the fingers in ``mask``; ``steps`` Adam steps on ``z``
    in one jitted ``lax.scan``.

    Args:
      predict: the SGPN's ``predict(params, x [1, 5]) -> y [78]`` (normalised in and out).
      params: its parameters.
      normalizer: the run's normalisation (pressures in Pa, positions in m).
      targets: ``[5, 3]`` target fingertip positions (m, palm frame), `FINGERS` order.
      columns: ``[5, 3]`` `tip_columns` of the model's targets.
      mask: ``[5]`` 1 for fingers with a target (default all).
      steps, learning_rate: Adam.
      z0: ``[5]`` starting logits (default 0: half of ``p_max``).
      p_max: upper pressure bound (Pa).

    Returns:
      ``(pressures [5] Pa, estimated tips [5, 3] m)``.

    References:
      The SGPN paper (position estimation from pressures for the glove's position control).
    """
    import optax

    cols = jnp.asarray(columns)
    mask = jnp.ones(cols.shape[0]) if mask is None else jnp.asarray(mask, jnp.float32)
    targets = jnp.asarray(targets, jnp.float32)

    def tips_of(z):
        p = p_max * jax.nn.sigmoid(z)
        y = normalizer.y_inverse(predict(params, normalizer.x(p)[None, :]))
        return p, y[cols]

    def loss(z):
        _, tips = tips_of(z)
        return jnp.sum(mask[:, None] * (1e3 * (tips - targets)) ** 2)

    tx = optax.adam(learning_rate)

    @jax.jit
    def run(z):
        def body(carry, _):
            z, opt = carry
            g = jax.grad(loss)(z)
            upd, opt = tx.update(g, opt, z)
            return (optax.apply_updates(z, upd), opt), None

        (z, _), _ = jax.lax.scan(body, (z, tx.init(z)), None, length=steps)
        return tips_of(z)

    z0 = jnp.zeros(cols.shape[0], jnp.float32) if z0 is None else jnp.asarray(z0, jnp.float32)
    return run(z0)


def read_positions(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Reads target fingertip positions from a CSV or JSON file (metres, palm frame).

    CSV: a header ``finger,x,y,z`` and one row per finger (``thumb``, ``index``, ``middle``, ``ring``,
    ``pinky``; any subset). JSON: ``{"thumb": [x, y, z], ...}`` (any subset), or
    ``{"positions": {...}}``.

    Returns:
      ``(targets [5, 3], mask [5])`` in `FINGERS` order (0 / unused rows where a finger has no target).

    Raises:
      JaxgloveError: missing or malformed file (naming the row or key), unknown finger, no finger.
    """
    import csv

    path = Path(path)
    if not path.is_file():
        raise JaxgloveError(f"{path}: no such positions file")
    rows: dict[str, list] = {}
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(path.read_text())
            data = data.get("positions", data) if isinstance(data, dict) else data
            if not isinstance(data, dict):
                raise JaxgloveError(f"{path}: expected a JSON object finger -> [x, y, z]")
            rows = {str(k): v for k, v in data.items()}
        else:
            with open(path, newline="") as f:
                reader = csv.DictReader(f)
                if reader.fieldnames is None or [c.strip() for c in reader.fieldnames] != ["finger", "x", "y", "z"]:
                    raise JaxgloveError(f"{path}: the header must be 'finger,x,y,z'")
                for _i, r in enumerate(reader, start=2):
                    rows[r["finger"].strip()] = [r["x"], r["y"], r["z"]]
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise JaxgloveError(f"{path}: unreadable positions file ({err})") from None
    targets = np.zeros((5, 3))
    mask = np.zeros(5)
    for name, xyz in rows.items():
        if name not in FINGERS:
            raise JaxgloveError(f"{path}: unknown finger '{name}' (fingers: {', '.join(FINGERS)})")
        try:
            v = np.asarray([float(c) for c in xyz], np.float64)
        except (TypeError, ValueError):
            raise JaxgloveError(f"{path}: finger '{name}': x, y, z must be numbers (m)") from None
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            raise JaxgloveError(f"{path}: finger '{name}': expected three finite numbers (m)")
        targets[FINGERS.index(name)] = v
        mask[FINGERS.index(name)] = 1.0
    if not mask.any():
        raise JaxgloveError(f"{path}: no finger positions")
    return targets, mask


def positions_from_trial(dataset, trial: int | None = None, sample: int | None = None) -> tuple[np.ndarray, int, int]:
    """Target fingertip positions ``[5, 3]`` from a test trial of SGPN data (default: the first test
    trial, at its sample of highest mean pressure). Returns ``(targets, trial, sample)``; the
    trial's measured pressures at that sample are ``dataset.x[dataset.trial_slice(trial)][sample]``."""
    ids = dataset.trial_indices("test")
    if trial is None:
        if len(ids) == 0:
            raise JaxgloveError("the dataset has no test trials")
        trial = int(ids[0])
    if not 0 <= trial < dataset.num_trials:
        raise JaxgloveError(f"trial {trial} is not in the dataset (0..{dataset.num_trials - 1})")
    sl = dataset.trial_slice(trial)
    x = dataset.x[sl]
    if sample is None:
        sample = int(np.argmax(x.mean(axis=1)))
    if not 0 <= sample < x.shape[0]:
        raise JaxgloveError(f"sample {sample} is not in trial {trial} (0..{x.shape[0] - 1})")
    cols = tip_columns(dataset.target_names)
    return np.asarray(dataset.y[sl][sample][cols], np.float64), trial, sample


def position_control(
    run_dir,
    targets: np.ndarray,
    mask: np.ndarray | None = None,
    hold_s: float = 3.0,
    seed: int = 0,
    steps: int = 300,
    reference_pressures: np.ndarray | None = None,
) -> dict:
    """SGPN position control: solve the pressures, apply them open loop to the pneumatic glove.

    The pressures from `solve_pressures` are held for ``hold_s`` on `jaxglove.plant.pneumatic.simulate`
    (after its settling at zero pressure); the reached fingertip positions are the mean of the
    noise-free positions over the last 0.5 s.

    Returns:
      A JSON-ready dict: ``pressures_pa``, ``pressures_psi``, per finger ``target``, ``estimated``
      (SGPN at the solved pressures), ``reached`` (m) and ``error_mm`` (|reached - target|) and
      ``model_error_mm`` (|estimated - target|, the solver's residual); ``mean_error_mm``. With
      ``reference_pressures`` (``[5]`` Pa, e.g. the pressures that produced the targets in a trial)
      also ``reference``: the same open-loop run with those pressures, per finger ``error_mm`` (what
      holding the recorded pressures gives: the plant's dynamics, hysteresis and wrist wander, with
      no estimator error).
    """
    from jaxglove.plant import pneumatic
    from jaxglove.train import load_run

    model, params, normalizer, config = load_run(run_dir)
    if config.protocol != "sgpn":
        raise JaxgloveError(f"{run_dir}: position control needs an sgpn run, this is a '{config.protocol}' run")
    if tuple(config.inputs) != tuple(f"p_{f}" for f in FINGERS):
        raise JaxgloveError(f"{run_dir}: the run's inputs are not the five pressures")
    cols = tip_columns(model.targets)
    mask = np.ones(5) if mask is None else np.asarray(mask, np.float64)
    p, est = solve_pressures(model.predict, params, normalizer, targets, cols, mask, steps=steps)
    p = np.asarray(p, np.float64)
    n = int(round(hold_s * pneumatic.RATE_HZ))
    last = max(1, int(round(0.5 * pneumatic.RATE_HZ)))

    def hold(pressures):
        cmd = np.broadcast_to(np.asarray(pressures, np.float32), (n, 5))
        out = pneumatic.simulate_jit(pneumatic.default_params(), cmd, jax.random.key(seed))
        return np.asarray(out["positions_clean"], np.float64)[-last:].mean(axis=0)[cols]

    reached = hold(p)
    est = np.asarray(est, np.float64)
    fingers = {}
    for i, f in enumerate(FINGERS):
        if not mask[i]:
            continue
        fingers[f] = {
            "target": targets[i].tolist(),
            "estimated": est[i].tolist(),
            "reached": reached[i].tolist(),
            "error_mm": float(1e3 * np.linalg.norm(reached[i] - targets[i])),
            "model_error_mm": float(1e3 * np.linalg.norm(est[i] - targets[i])),
        }
    errs = [v["error_mm"] for v in fingers.values()]
    res = {
        "pressures_pa": p.tolist(),
        "pressures_psi": (p / PSI).tolist(),
        "fingers": fingers,
        "mean_error_mm": float(np.mean(errs)),
        "max_error_mm": float(np.max(errs)),
        "hold_s": hold_s,
    }
    if reference_pressures is not None:
        ref = hold(np.clip(np.asarray(reference_pressures, np.float64), 0.0, PRESSURE_MAX))
        per = {f: float(1e3 * np.linalg.norm(ref[i] - targets[i])) for i, f in enumerate(FINGERS) if mask[i]}
        res["reference"] = {
            "pressures_psi": (np.asarray(reference_pressures) / PSI).tolist(),
            "error_mm": per,
            "mean_error_mm": float(np.mean(list(per.values()))),
        }
    return res
