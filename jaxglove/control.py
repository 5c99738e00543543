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
(the integrator is frozen while the unclipped command is beyond a limit in the error's direction)
plus a rate limit on the command. Gains are in m/N, m/(N s), m s/N.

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
import math
from pathlib import Path
from typing import Any, Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxglove.errors import JaxgloveError
from jaxglove.realtime import make_step, window_init, window_push

#: Protocol input channels computed in the loop (the order of the protocol modules' ``INPUTS``).
SATA_INPUTS = ("ext_tension_middle", "ext_tension_index", "flex_tension", "encoder", "current", "d_encoder",
               "d_current")
BT_INPUTS = ("grasp_state", "moving_state", "cmd_position", "position", "flex_tension", "ext_tension",
             "flex_bending", "ext_bending")
INPUTS = {"sata": SATA_INPUTS, "bt": BT_INPUTS}
#: Below this change of the flexion command per sample (m) the BT movement state is "static".
MOVING_THRESHOLD = 2e-5
#: Extension wire released per metre of flexion wire pulled (SATA: 2 cm per 9.4 cm; BT: 0.8).
EXT_RATIO = {"sata": 0.02 / 0.094, "bt": 0.8}


# ----------------------------------------------------------------------------------------------------
# Protocol channels from plant signals


def channels(variant: str, sig: dict, prev: dict | None, cmd: jax.Array, prev_cmd: jax.Array | None,
             grasping: jax.Array) -> jax.Array:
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
        cols = [sig["ext_tension_middle"], sig["ext_tension_index"], sig["flex_tension"], sig["encoder"],
                sig["current"], d_enc, d_cur]
    elif variant == "bt":
        c = cmd[..., 0]
        dc = 0.0 * c if prev_cmd is None else c - prev_cmd[..., 0]
        moving = (jnp.abs(dc) > MOVING_THRESHOLD).astype(jnp.float32)
        cols = [jnp.asarray(grasping, jnp.float32) + 0.0 * c, moving, c, sig["position"], sig["flex_tension"],
                sig["ext_tension"], sig["flex_bending"], sig["ext_bending"]]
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


def grasp_commands(variant: str, n: int, seed: int, rate_hz: float, duration_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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


def training_dataset(variant: str = "sata", objects_: Sequence[str] | None = None, train_per_object: int = 6,
                     test_per_object: int = 1, duration_s: float = 6.0, seed: int = 0, progress: bool = False):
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

    Returns:
      A `jaxglove.data.Dataset` of protocol ``variant``.
    """
    from jaxglove.data.dataset import Dataset, Trial
    from jaxglove.plant import glove
    from jaxglove.plant import objects as plant_objects

    if objects_ is None:
        objects_ = ["O1", "O2", "O3", "O4", "O5", "O6", "O7"] if variant == "sata" else [f"S{k}" for k in plant_objects.BT_SPANS]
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
            trials.append(Trial(obj, "train" if i < train_per_object else "test",
                                {"stiffness": k, "command_max": float(cmd[i, :, 0].max())}))
        if progress:
            print(f"[training_dataset] {variant} {obj}: {n} trials", flush=True)
    lengths = [a.shape[0] for a in xs]
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    targets = ("force",) if variant == "bt" else ("force", "stiffness")
    inputs = INPUTS[variant]
    units = {"sata": {"ext_tension_middle": "N", "ext_tension_index": "N", "flex_tension": "N", "encoder": "m",
                      "current": "A", "d_encoder": "m", "d_current": "A"},
             "bt": {"grasp_state": "1", "moving_state": "1", "cmd_position": "m", "position": "m",
                    "flex_tension": "N", "ext_tension": "N", "flex_bending": "rad", "ext_bending": "rad"}}[variant]
    units = {**units, "force": "N", "stiffness": "N/m"}
    return Dataset(
        protocol=variant, rate_hz=float(rate), input_names=inputs, target_names=targets, units=units,
        x=np.concatenate(xs).astype(np.float32), y=np.concatenate(ys).astype(np.float32),
        time=np.concatenate([np.arange(l) / rate for l in lengths]).astype(np.float64), offsets=offsets,
        trials=tuple(trials), meta={"source": "simulated", "generator": "jaxglove.control.training_dataset",
                                    "seed": seed},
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
    """

    u0: float = 0.0
    u_min: float = 0.0
    u_max: float = 0.12
    rate_limit: float = 0.3
    deriv_tau: float = 0.03


#: Hand-tuned gains per glove variant (tuned on true-force feedback, object O2 / S3).
HAND_GAINS = {"sata": (0.004, 0.04, 0.0), "bt": (0.003, 0.01, 0.0)}
#: Command limits per variant (m): SATA up to 12 cm of flexion wire, BT linear actuators 8 cm.
PID_CONFIGS = {"sata": PIDConfig(u_max=0.12, rate_limit=0.3), "bt": PIDConfig(u_max=0.08, rate_limit=0.05)}


class PIDState(NamedTuple):
    """PID memory: error integral (N s), filtered measurement (N), last command (m)."""

    integral: jax.Array
    measure: jax.Array
    command: jax.Array


def pid_init(measurement: jax.Array = 0.0, command: jax.Array = 0.0) -> PIDState:
    """A PID with an empty integrator at the given measurement and command."""
    z = jnp.zeros((), jnp.float32)
    return PIDState(z, z + measurement, z + command)


def pid_step(gains: PIDGains, cfg: PIDConfig, state: PIDState, target: jax.Array, measurement: jax.Array,
             dt: float) -> tuple[PIDState, jax.Array]:
    """One PID update; returns the new state and the command for the next sample (m).

    ``u = u_0 + K_p e + K_i I + K_d d(-y_f)/dt``, clipped to ``[u_min, u_max]`` and rate-limited to
    ``rate_limit`` m/s; ``e = F* - y`` (N); ``y_f`` is the measurement through a first-order filter of
    time constant ``deriv_tau`` (derivative on measurement: no kick when the target steps). Anti-windup
    by conditional integration: the integral is held while the command is at a limit and the error
    would drive it further out.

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
      integration); SATA-LSTM paper IV.G and BT-LSTM paper IV.G (PID force control).
    """
    e = target - measurement
    a = dt / (cfg.deriv_tau + dt)
    y_f = state.measure + a * (measurement - state.measure)
    d = -(y_f - state.measure) / dt
    integral = state.integral + e * dt
    raw = cfg.u0 + gains.kp * e + gains.ki * integral + gains.kd * d
    high = (raw > cfg.u_max) & (e > 0)
    low = (raw < cfg.u_min) & (e < 0)
    integral = jnp.where(high | low, state.integral, integral)
    raw = cfg.u0 + gains.kp * e + gains.ki * integral + gains.kd * d
    step = cfg.rate_limit * dt
    u = state.command + jnp.clip(raw - state.command, -step, step)
    u = jnp.clip(u, cfg.u_min, cfg.u_max)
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
        return hash((self.variant, id(self.predict), id(self.normalizer), self.window, self.feedback, self.pid,
                     self.rate_hz))


def closed_loop(spec: LoopSpec, plant_params, est_params, gains: PIDGains, target: jax.Array, theta: jax.Array,
                key: jax.Array) -> dict[str, jax.Array]:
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

    Returns:
      ``[S]`` arrays: ``time`` (s, end of each sample), ``target``, ``force_true``, ``force``
      (sensor), ``estimate``, ``feedback``, ``command`` (flexion drive command applied over the
      sample, m), ``encoder`` / drive position (m), ``flex_tension`` (N).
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
        fb = {"estimate": est, "true": sig["force_true"], "sensor": sig["force"]}[spec.feedback]
        pid, u = pid_step(gains, spec.pid, pid, f_star, fb, dt)
        u = jnp.where(f_star > 0, u, jnp.maximum(pid.command - spec.pid.rate_limit * dt, spec.pid.u_min))
        pid = pid._replace(command=u, integral=jnp.where(f_star > 0, pid.integral, 0.0))
        new_cmd = jnp.stack([u, -ratio * u])
        enc = sig["encoder"] if spec.variant == "sata" else sig["position"]
        out = dict(target=f_star, force_true=sig["force_true"], force=sig["force"], estimate=est, feedback=fb,
                   command=cmd[0], encoder=enc, flex_tension=sig["flex_tension"])
        return (plant, sig, cmd, new_cmd, buf, cnt, pid, k + 1), out

    carry = (state0, prev0, cmd0, cmd0, buf, cnt, pid_init(), jnp.zeros((), jnp.int32))
    _, out = jax.lax.scan(body, carry, (target, keys))
    out["time"] = (jnp.arange(s, dtype=jnp.float32) + 1.0) * dt
    return out


def make_closed_loop(spec: LoopSpec) -> Callable:
    """``jax.jit`` of `closed_loop` for one `LoopSpec`:
    ``fn(plant_params, est_params, gains, target [S], theta [2], key) -> dict``."""
    return jax.jit(lambda pp, ep, g, tgt, th, k: closed_loop(spec, pp, ep, g, tgt, th, k))


def step_target(value: float, duration_s: float, rate_hz: float, hold_s: float | None = None,
                total_s: float | None = None) -> np.ndarray:
    """A target step of ``value`` N from t = 0 for ``hold_s`` (default ``duration_s``) seconds,
    then 0 (release) until ``total_s`` (default ``duration_s``). Returns ``[S]``."""
    hold_s = duration_s if hold_s is None else hold_s
    total_s = duration_s if total_s is None else total_s
    s = int(round(total_s * rate_hz))
    t = np.arange(s) / rate_hz
    return np.where(t < hold_s, value, 0.0).astype(np.float32)


# ----------------------------------------------------------------------------------------------------
# Metrics


def control_metrics(out: dict, reach: float = 0.9, signal: str = "force_true") -> dict:
    """The SATA paper's IV.G numbers of one run: time to 90 % of the target, RMSE and MAPE after.

    Over the samples where the target is constant and positive (the step): ``t90`` is the first time
    the applied force ``signal`` (default the plant's true fingertip force; the papers used their
    FSR / dynamometer) reaches ``reach * target`` (seconds from the step's start; None if never);
    ``rmse`` (N) and ``mape`` (%) of ``signal - target`` from that sample to the end of the step.
    Also ``overshoot`` (N, max above target), and the estimator's RMSE against the true force over the
    same samples (``estimate_rmse``).

    Returns:
      A JSON-ready dict.
    """
    tgt = np.asarray(out["target"], np.float64)
    f = np.asarray(out[signal], np.float64)
    t = np.asarray(out["time"], np.float64)
    on = np.flatnonzero(tgt > 0)
    if on.size == 0:
        raise JaxgloveError("the target has no positive step")
    start, stop = on[0], on[-1] + 1
    value = float(tgt[start])
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0
    seg = slice(start, stop)
    hit = np.flatnonzero(f[seg] >= reach * value)
    res: dict[str, Any] = {"target": value, "reach": reach, "signal": signal}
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
    res["final_force"] = float(np.mean(f[max(stop - int(0.5 / dt) if dt else start, start):stop]))
    return res


# ----------------------------------------------------------------------------------------------------
# Differentiable tuning


def control_loss(out: dict, settle_s: float = 0.3, overshoot_weight: float = 10.0, rate_weight: float = 1e-3,
                 width: float = 0.05) -> jax.Array:
    """Smooth tuning loss of a rollout: mean squared relative error of the true force after
    ``settle_s`` of each step, plus ``overshoot_weight`` times the mean squared softplus of the
    relative force above the target (width ``width``), plus ``rate_weight`` times the mean squared
    command change (mm per sample). Dimensionless."""
    tgt, f, t = out["target"], out["force_true"], out["time"]
    on = (tgt > 0).astype(jnp.float32)
    ref = jnp.maximum(tgt, 1e-3)
    w = on * (t >= settle_s)
    rel = (f - tgt) / ref
    ise = jnp.sum(w * rel**2) / jnp.maximum(jnp.sum(w), 1.0)
    over = width * jax.nn.softplus((rel - 0.02) / width)
    ovr = jnp.sum(on * over**2) / jnp.maximum(jnp.sum(on), 1.0)
    du = jnp.diff(out["command"]) * 1e3
    return ise + overshoot_weight * ovr + rate_weight * jnp.mean(du**2)


def tune_gains(spec: LoopSpec, plant_params, est_params, gains0: PIDGains, target, theta, key, steps: int = 20,
               learning_rate: float = 0.1, progress: Callable | None = None, mode: str = "reverse",
               **loss_kw) -> tuple[PIDGains, list[float]]:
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
