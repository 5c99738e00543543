"""Training data for the control experiments: random open-loop grasps and closed-loop PID holds.

`training_dataset` simulates random grasp-hold-release commands (`grasp_commands`) and, optionally,
closed-loop holds (`hold_trials`, with the true force or a trained estimator in the loop) on the
glove plant; its channels are the glove's own (`jaxglove.gloves.Glove.channels`), as in the loop.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxglove import gloves
from jaxglove.control._cases import ForceRun, case_pid, object_params
from jaxglove.control._loop import LoopSpec, loop_fn, step_target
from jaxglove.control._pid import HAND_GAINS, as_gains
from jaxglove.data.dataset import Dataset, Trial
from jaxglove.data.windows import Normalizer
from jaxglove.plant import glove


def _smooth_step(t, t0, dur):
    x = np.clip((t - t0) / max(dur, 1e-9), 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * x)


def grasp_commands(
    variant: str, n: int, seed: int, rate_hz: float, duration_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random grasp-hold-release commands covering the regimes of closed-loop control.

    Each trial ramps the flexion drive to a random level along a raised cosine of random duration
    (0.3-1.6 s), holds it with two random level changes (as a force controller would correct it),
    and releases, to a level in the glove's ``grasp_levels``. The extension drive follows at the
    glove's ``ext_ratio``; the sheath bending is held at a random angle per trial where the glove's
    sheaths are relocated (``random_bending``), else 0.

    Returns:
      ``(cmd [n, S, 2] m, grasping [n, S] 0/1, theta [n, S, 2] rad)``.
    """
    g = gloves.get(variant)
    rng = np.random.default_rng(seed)
    s = int(round(duration_s * rate_hz))
    t = np.arange(s) / rate_hz
    cmds, grasps, thetas = [], [], []
    for _ in range(n):
        level = rng.uniform(*g.grasp_levels)
        t0 = rng.uniform(0.1, 0.5)
        up = rng.uniform(0.3, 1.6)
        rel = duration_s - rng.uniform(0.9, 1.6)
        prof = _smooth_step(t, t0, up) * level
        for _k in range(2):
            tc = rng.uniform(t0 + up, rel - 0.3)
            prof = prof + _smooth_step(t, tc, rng.uniform(0.05, 0.4)) * level * rng.uniform(-0.12, 0.08) * (t < rel)
        prof = prof * (1.0 - _smooth_step(t, rel, rng.uniform(0.5, 1.0)))
        grasps.append(((t >= t0) & (t < rel)).astype(np.float32))
        cmds.append(np.stack([prof, -g.ext_ratio * prof], -1))
        if g.random_bending:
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
    g = gloves.get(variant)
    rate = g.rate_hz
    th = jnp.asarray(g.loop_theta, jnp.float32)
    pid = case_pid(variant, plant_params, th, preload)
    if run is None:
        spec = LoopSpec(variant, _zero_estimate, _identity_normalizer(len(g.inputs)), 1, pid=pid)
        est_params, feedback = (), "true"
    else:
        spec = LoopSpec(variant, run.model.predict, run.normalizer, run.window, pid=pid)
        est_params, feedback = run.params, "estimate"
    fn = loop_fn(spec)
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
            as_gains(tuple(scale * v for v in gains)),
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
    # One object per size: the compiled loops are cached by the normaliser's identity (`loop_fn`).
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
    """A dataset of random grasps on the glove plant (for control runs).

    Its channels are the glove's (`jaxglove.gloves.Glove.channels`, as the closed loop's and the
    protocols'), so an estimator trained on it sees in the loop exactly the inputs it was trained on. Until the protocol modules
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
    g = gloves.get(variant)
    if objects_ is None:
        objects_ = list(g.main_objects)
    model = glove.make_model(variant)
    rate = model.rate_hz
    n = train_per_object + test_per_object

    @jax.jit
    def sim(params, cmd, theta, grasping, keys):
        def one(c, th, grasp, k):
            _, traj = glove.rollout(model, params, c, th, k)
            return g.trial_channels(traj, c, grasp), traj["force"], traj["force_true"]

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
            target = [f[i], np.full_like(f[i], k)] if g.has_stiffness else [f[i]]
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
                target = [hf[i], np.full_like(hf[i], k)] if g.has_stiffness else [hf[i]]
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
    return Dataset(
        protocol=variant,
        rate_hz=float(rate),
        input_names=g.inputs,
        target_names=g.targets,
        units=dict(g.units),
        x=np.concatenate(xs).astype(np.float32),
        y=np.concatenate(ys).astype(np.float32),
        time=np.concatenate([np.arange(l) / rate for l in lengths]).astype(np.float64),
        offsets=offsets,
        trials=tuple(trials),
        meta={"source": "simulated", "generator": "jaxglove.control.training_dataset", "seed": seed},
    )
