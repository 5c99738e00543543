"""Force-control experiments: the papers' cases, their objects and setup, and the host driver.

`force_control` runs one case (object, target step, pre-load) with each feedback (estimated, true,
sensor force) on a loaded estimator (`load_force_run`) and returns the metrics and traces
(`jaxglove.control.control_metrics`). Impure host drivers (files, compiled loops).

References:
  SATA-LSTM paper, section IV.G (O2 at 4 N and O5 at 6 N for 8 s); BT-LSTM paper, section IV.G.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxglove import gloves
from jaxglove.control._loop import LoopSpec, control_metrics, loop_fn, step_target
from jaxglove.control._pid import HAND_GAINS, PID_CONFIGS, PIDConfig, as_gains, gains_dict
from jaxglove.errors import JaxgloveError
from jaxglove.plant import glove, objects
from jaxglove.train import load_run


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
BT_THETA = gloves.BT.loop_theta


def contact_command(variant: str, plant_params, theta, threshold: float = 0.05, speed: float = 0.002) -> float:
    """The flexion command (m) at which the fingertip first presses the object with ``threshold`` N:
    the glove's free closing stroke on this object, from the plant itself (its kinematics), like the
    hardware's wire-length adjusters and calibrated end-points.

    An open-loop ramp of the flexion drive at ``speed`` m/s (slow: the drive's lag is
    ``speed / K``, 0.1 mm for the BT servo) up to the variant's command limit, the extension drive
    following at the glove's ``ext_ratio``; the first command whose true fingertip force reaches
    ``threshold``.

    Args:
      variant: ``"sata"`` or ``"bt"``.
      plant_params: `jaxglove.plant.glove.GloveParams` with the object (`object_params`).
      theta: ``[2]`` sheath bending (rad).
      threshold: contact force (N).
      speed: ramp speed (m/s).

    Raises:
      JaxgloveError: the ramp never reaches ``threshold``.
    """
    g = gloves.get(variant)
    u_max = PID_CONFIGS[variant].u_max
    u = np.linspace(0.0, u_max, int(round(u_max / speed * g.rate_hz)), dtype=np.float32)
    cmd = jnp.asarray(np.stack([u, -g.ext_ratio * u], -1))
    th = jnp.broadcast_to(jnp.asarray(theta, jnp.float32), cmd.shape)
    traj = compiled_simulate()(variant, plant_params, cmd, th, jax.random.key(0))
    hit = np.flatnonzero(np.asarray(traj["force_true"]) >= threshold)
    if hit.size == 0:
        raise JaxgloveError(
            f"the {variant} glove never presses the object with {threshold:g} N (command up to {u_max:g} m)"
        )
    return float(u[hit[0]])


@functools.cache
def compiled_simulate() -> Callable:
    """``jax.jit(jaxglove.plant.glove.simulate)`` (variant static), shared by the control experiments."""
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
    g = gloves.get(variant)
    pp = object_params(variant, obj) if plant_params is None else plant_params
    tgt = step_target(target, hold_s, g.rate_hz, hold_s, total_s, preload)
    th = jnp.asarray(g.loop_theta if theta is None else theta, jnp.float32)
    return pp, tgt, th, case_pid(variant, pp, th, preload)


def case_pid(variant: str, plant_params, theta, preload: tuple[float, float] = (0.0, 0.0)) -> PIDConfig:
    """The variant's `PID_CONFIGS`, with the `contact_command` as command offset ``u_0`` when the
    case has a pre-load (``preload[1] > 0``)."""
    pid = PID_CONFIGS[variant]
    if preload[1] > 0:
        pid = dataclasses.replace(pid, u0=contact_command(variant, plant_params, theta))
    return pid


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
      JaxgloveError: not a run, a position (sgpn) run, or inputs other than its glove's.
    """
    model, params, normalizer, config = load_run(run_dir)
    variant = config.protocol
    g = gloves.GLOVES.get(variant)
    if g is None or not g.drive_position:
        raise JaxgloveError(f"{run_dir}: a '{variant}' run cannot close a force loop (need a sata or bt run)")
    inputs = tuple(config.inputs)
    if inputs != g.inputs:
        raise JaxgloveError(
            f"{run_dir}: the run's inputs ({', '.join(inputs)}) are not the {variant} loop's ({', '.join(g.inputs)})"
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
    variant = run.variant
    gains = HAND_GAINS[variant] if gains is None else tuple(gains)
    pp, tgt, th, pid = case_setup(variant, obj, target, hold_s, total_s, preload, theta)
    pid = pid if deadband is None else dataclasses.replace(pid, deadband=float(deadband))
    rate = gloves.get(variant).rate_hz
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
    fn = loop_fn(spec)
    for fb in feedbacks:
        out = jax.tree.map(np.asarray, fn(pp, run.params, as_gains(gains), tgt, th, jax.random.key(seed), fb))
        res["metrics"][fb] = control_metrics(out)
        res["traces"][fb] = out
    return res


def object_params(variant: str, obj: str, base=None):
    """Plant parameters with object ``obj``: SATA ``O1``..``O7`` (Table I stiffness, 5 cm cylinder),
    ``letter_cup``, ``tennis_ball``; BT ``S1``..``S5`` (dynamometer spans 68-88 mm).

    Raises:
      JaxgloveError: an object unknown for the variant.
    """
    g = gloves.get(variant)
    p = glove.default_params(variant) if base is None else base
    # "S3" also as "s3" or "3"
    name = next((n for n in (obj, obj.upper(), f"S{obj}") if n in g.objects), None)
    if name is None:
        raise JaxgloveError(f"unknown {variant} object '{obj}' (objects: {', '.join(g.objects)})")
    spec = g.objects[name]
    if "size" in spec:  # a dynamometer: its span
        return p.replace(object_span=jnp.float32(spec["size"]))
    # The plant's contact stiffness (a rigid object's label is not its stiffness) and damping.
    k = spec.get("contact_stiffness", spec["stiffness_mean"])
    c = objects.RIGID_DAMPING if spec["rigid"] else objects.SILICONE_DAMPING
    return p.replace(object_stiffness=jnp.float32(k), object_damping=jnp.float32(c))
