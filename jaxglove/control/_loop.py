"""The closed force-control loop: plant, channels, window, estimator and PID in one ``lax.scan``.

A PID on the *estimated* fingertip force writes the flexion drive's position command; the trained
estimator runs in the loop at the sensor rate on the window of the protocol's input channels,
computed from the plant's sensor signals by the glove's own channel map
(`jaxglove.gloves.Glove.channels`, the one the protocols use). The whole loop (plant
`jaxglove.plant.glove.sample_step`, channels, window update `jaxglove.realtime.window_push`,
estimator, PID) is one jitted ``lax.scan`` (`closed_loop`). The same loop with the plant's
``force_true`` as feedback separates estimator error from loop tuning.

Timing of one loop sample ``k`` (period ``1 / rate``): the command ``u_k`` is applied over
``[k, k + 1)``; at the end the sensors are read, the channels of sample ``k`` computed and pushed into
the window, the estimator gives ``F_hat_k`` and the PID computes ``u_{k+1}``.

References:
  SATA-LSTM paper, section IV.G (PID force control, time to 90 %, RMSE and MAPE after reaching the
  target); BT-LSTM paper, section IV.G (PID on a 5 s step, 125 Hz).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxglove import gloves
from jaxglove.control._pid import PIDConfig, PIDGains, pid_init, pid_step
from jaxglove.errors import JaxgloveError
from jaxglove.plant import glove
from jaxglove.realtime import make_step, window_init

#: The force-controlled gloves' input channels (`jaxglove.gloves.Glove.inputs`).
INPUTS = {g.name: g.inputs for g in (gloves.SATA, gloves.BT)}
SATA_INPUTS = gloves.SATA.inputs
BT_INPUTS = gloves.BT.inputs
#: Extension wire released per metre of flexion wire pulled (`jaxglove.gloves.Glove.ext_ratio`).
EXT_RATIO = {g.name: g.ext_ratio for g in (gloves.SATA, gloves.BT)}
MOVING_THRESHOLD = gloves.MOVING_THRESHOLD


def channels(variant: str, sig: dict, prev: dict | None, cmd, prev_cmd, grasping) -> jax.Array:
    """The glove's input channels of one sample (`jaxglove.gloves.Glove.channels`): ``[..., F]``."""
    return gloves.get(variant).channels(sig, prev, cmd, prev_cmd, grasping)


def trial_channels(variant: str, traj: dict, cmd, grasping) -> jax.Array:
    """The glove's channels of a whole trial (`jaxglove.gloves.Glove.trial_channels`): ``[S, F]``."""
    return gloves.get(variant).trial_channels(traj, cmd, grasping)


@dataclasses.dataclass(frozen=True)
class LoopSpec:
    """Static description of a closed loop: glove variant, estimator and feedback.

    Attributes:
      variant: ``"sata"`` or ``"bt"`` (`jaxglove.gloves`).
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

    Per sample: `jaxglove.plant.glove.sample_step` with the held command, the glove's channels of
    the readings (`jaxglove.gloves.Glove.channels`, as the protocols compute them),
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
    g = gloves.get(spec.variant)
    model = glove.make_model(spec.variant, spec.rate_hz)
    dt = 1.0 / model.rate_hz
    est_step = make_step(spec.predict, spec.normalizer)
    nf = len(g.inputs)
    buf, cnt = window_init(spec.window, nf)
    state0 = glove.init_state(model, plant_params)
    target = jnp.asarray(target, jnp.float32)
    theta = jnp.asarray(theta, jnp.float32)
    s = target.shape[0]
    keys = jax.random.split(key, s)
    ratio = g.ext_ratio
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
        x = g.channels(sig, prev, cmd, prev_cmd, (f_star > 0).astype(jnp.float32))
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
        enc = sig[g.drive_position]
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


_LOOPS: dict = {}


def loop_fn(spec: LoopSpec) -> Callable:
    """`make_closed_loop` of ``spec``, compiled once per estimator, normaliser, window, feedback and PID."""
    key = (spec.variant, id(spec.predict), id(spec.normalizer), spec.window, spec.feedback, spec.pid)
    if key not in _LOOPS:
        _LOOPS[key] = make_closed_loop(spec)
    return _LOOPS[key]
