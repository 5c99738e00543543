r"""Differentiable system identification of the tendon-glove plant from recorded trials.

Given recorded trials (a `jaxglove.data.Dataset` of the ``sata`` or ``bt`` protocol), fit plant
parameters (``jaxglove.plant.glove.PARAMS``) so that the noise-free simulated sensor signals match the
recorded ones under the recorded commands:

.. math::
   \min_\theta\; C(\theta) = \tfrac12 \sum_{i,t,c} m_{it}
      \Big(\frac{\hat y_c(\theta; u_i)_t - y_{itc}}{s_{itc}}\Big)^2 = \tfrac12 \lVert r(\theta)\rVert^2

over trials ``i`` (vmapped), samples ``t`` (mask ``m`` for padding) and channels ``c`` (tensions,
encoder or potentiometer, current, fingertip force) with a scale ``s_itc`` per sample:
by default the sensor's noise std from the plant's noise model (weighted least squares, the
maximum-likelihood weights), after a prefit with the channel's standard deviation (equal weight per
channel, robust far from the optimum; see `fit`). ``u_i`` are the recorded command and sheath bending of trial ``i``
(`trial_inputs`). The simulator runs with every sensor-noise parameter set to zero and the encoder
read without quantisation (a deterministic model).

Bounds are enforced by reparameterisation: each fitted parameter is a scaled logistic of an
unconstrained coordinate ``z``, ``theta = lo + (hi - lo) sigmoid(z)`` between its ``PARAMS`` bounds.

The residual Jacobian ``J = dr/dz`` ``[m, n]`` is exact, by forward-mode automatic differentiation
through the MJX rollout (`jax.jacfwd`; n parameters are few and residuals many, so forward mode is
also the cheap direction, and it needs no reverse pass through MJX). Solvers:

* ``"lm"``: Levenberg-Marquardt with Marquardt's diagonal scaling ``D = diag(J^T J)`` and Nielsen's
  damping update; each iteration costs one residual-and-Jacobian evaluation (the Jacobian of an
  accepted trial point is reused for the next step);
* ``"gn"``: Gauss-Newton with step halving;
* ``"adam"``: gradient descent with `optax.adam` on ``g = J^T r``.

``starts = K`` starting points (the given initial values and ``K - 1`` random perturbations of them)
are fitted in one vmapped program; the start of lowest cost is kept. Standard errors come from the
Gauss-Newton covariance at the optimum in physical units.

Object parameters (``object_stiffness``, ``object_damping``, ``object_radius``, ``object_span``) belong
to an object, not to the glove: when the fitted trials hold several objects, each object gets its
own entry, labelled ``object_stiffness[O4]``; trials of one object give one plain entry. Parameters
not fitted keep the value the data record (``dataset.meta["plant"]``, the object table
``dataset.meta["objects"]`` and per-trial metadata) or else the variant's defaults.

Examples:
  >>> from jaxglove import sysid
  >>> res = sysid.fit(ds, ["mu", "tendon_stiffness"], trials=4)  # doctest: +SKIP
  >>> res.params["mu"], res.stderr["mu"]  # doctest: +SKIP

References:
  K. Levenberg, "A method for the solution of certain non-linear problems in least squares",
  Q. Appl. Math. 2, 1944. D. W. Marquardt, "An algorithm for least-squares estimation of nonlinear
  parameters", J. SIAM 11, 1963. H. B. Nielsen, "Damping parameter in Marquardt's method", IMM
  DTU report IMM-REP-1999-05, 1999. J. Nocedal and S. J. Wright, "Numerical Optimization", 2nd ed.,
  Springer 2006, ch. 10 (nonlinear least squares).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxglove._plot import pyplot, save_png
from jaxglove.errors import JaxgloveError

#: Sensor-noise parameters: zero while fitting (deterministic model), never fitted.
NOISE_PARAMS = ("loadcell_noise", "current_noise", "force_noise", "force_noise_rel", "bending_noise", "position_noise")
#: Parameters that are not fitted: the noise levels and the encoder quantisation step.
FIXED_PARAMS = NOISE_PARAMS + ("encoder_resolution",)
#: Parameters of the grasped object: one value per object (see the module docstring).
OBJECT_PARAMS = ("object_stiffness", "object_damping", "object_span")
#: Object-table / trial-metadata keys that give object parameters (SATA: ``stiffness``, ``span``,
#: ``diameter``; BT: ``size``).
_OBJECT_KEYS = {
    "stiffness": "object_stiffness",
    "damping": "object_damping",
    "span": "object_span",
    "size": "object_span",
    "diameter": "object_span",
    **{n: n for n in OBJECT_PARAMS},
}
#: Keys of the plant's own contact stiffness where it differs from the labelled ``stiffness``.
_CONTACT_KEYS = {"contact_stiffness": "object_stiffness"}
#: Residual channels per glove variant (sensor channels the plant simulates; BoA bending is an input).
RESIDUAL_CHANNELS = {
    "sata": ("ext_tension_middle", "ext_tension_index", "flex_tension", "encoder", "current", "force"),
    "bt": ("position", "flex_tension", "ext_tension", "force"),
}
#: Glove variant of each tendon-glove protocol.
VARIANT = {"sata": "sata", "bt": "bt"}
#: SATA grasp-command keywords that a trial's metadata may carry.
_SATA_COMMAND_KEYS = ("pull", "ext_release", "start_s", "grasp_s", "hold_s", "release_s", "rest_s")
_BT_COMMAND_KEYS = ("ext_ratio",)
METHODS = ("lm", "gn", "adam")


def fittable_params() -> tuple[str, ...]:
    """Names that ``fit`` accepts: every ``glove.PARAMS`` name except ``FIXED_PARAMS``."""
    from jaxglove.plant import glove

    return tuple(n for n in glove.PARAMS if n not in FIXED_PARAMS)


def list_params() -> list[dict]:
    """The fittable parameters with unit, bounds and description (for ``jaxglove sysid --list-params``).

    Returns:
      One dict per name: ``name``, ``unit``, ``lower``, ``upper``, ``description``, ``per_object``.
    """
    from jaxglove.plant import glove

    out = []
    for name in fittable_params():
        unit, (lo, hi), desc = glove.PARAMS[name]
        out.append(
            {
                "name": name,
                "unit": unit,
                "lower": lo,
                "upper": hi,
                "description": desc,
                "per_object": name in OBJECT_PARAMS,
            }
        )
    return out


# ----------------------------------------------------------------------------------------------
# Recorded trials -> simulator inputs
# ----------------------------------------------------------------------------------------------


def _variant(dataset) -> str:
    if dataset.protocol not in VARIANT:
        raise JaxgloveError(f"sysid fits the tendon gloves (protocols sata, bt); this dataset is '{dataset.protocol}'")
    return VARIANT[dataset.protocol]


def _fit_length(a: np.ndarray, n: int) -> np.ndarray:
    """Truncate ``a [S, ...]`` to ``n`` rows, or pad by holding its last row."""
    if a.shape[0] >= n:
        return a[:n]
    return np.concatenate([a, np.repeat(a[-1:], n - a.shape[0], axis=0)], axis=0)


def _pair(v: Any) -> np.ndarray:
    a = np.asarray(v, np.float64).reshape(-1)
    if a.size == 1:
        return np.array([a[0], a[0]])
    if a.size != 2:
        raise JaxgloveError(f"trial theta must be a number or [flexion, extension], got {v!r}")
    return a


def trial_inputs(dataset, i: int) -> tuple[np.ndarray, np.ndarray]:
    """The command and sheath bending that drove trial ``i``, reconstructed from the dataset.

    SATA: the standard grasp command `jaxglove.plant.drives.sata_grasp_command` at the dataset rate,
    with its phase durations from ``dataset.meta["trial_timing_s"]``, ``pull`` / ``ext_release`` from
    ``dataset.meta["command"]`` (``pull_m``, ``ext_release_m``), any keyword (``pull``, ``ext_release``,
    ``start_s``, ``grasp_s``, ``hold_s``, ``release_s``, ``rest_s``) overridden by the trial metadata,
    cut or held to the trial length. The sheaths are fixed (SATA Sec. III.A): theta from channels
    ``theta_flex``/``theta_ext`` if the data have them, else the trial metadata ``theta`` (a number or
    [flexion, extension], rad) or ``theta_flex``/``theta_ext``, else 0 (the protocol simulates 0 and
    leaves the routing to the plant's ``theta_offset``).

    BT: the flexion command is the input channel ``cmd_position`` (m); the extension command is
    ``-ext_ratio * cmd_position`` (channel ``cmd_ext`` if present; ``ext_ratio`` from the trial metadata
    or ``dataset.meta["command"]``, default 0.8 as `drives.bt_grasp_command`). Theta: constant
    ``[theta, theta_ext]`` from the trial metadata for trials with a fixed sheath (the protocol records
    the bending it simulated), else the BoA channels ``flex_bending``, ``ext_bending`` (rad; measured,
    so with the sensor's noise), e.g. for ``dynamic`` trials (metadata ``theta_amplitude``).

    Args:
      dataset: A ``sata`` or ``bt`` `Dataset`.
      i: Trial index.

    Returns:
      ``(command [S, 2] m, theta [S, 2] rad)`` as float32 numpy arrays, S the trial length.

    Raises:
      JaxgloveError: a protocol other than sata/bt, or a BT dataset without the channels needed.
    """
    from jaxglove.plant import drives

    variant = _variant(dataset)
    sl = dataset.trial_slice(i)
    n = sl.stop - sl.start
    meta = dataset.trials[i].meta
    names = set(dataset.input_names) | set(dataset.target_names)
    dmeta = dataset.meta
    cmd_meta = dmeta.get("command") if isinstance(dmeta.get("command"), dict) else {}
    if variant == "sata":
        kw = {}
        timing = dmeta.get("trial_timing_s")
        if isinstance(timing, dict):
            kw.update({k: float(v) for k, v in timing.items() if k in _SATA_COMMAND_KEYS})
        for k in ("pull", "ext_release"):
            if f"{k}_m" in cmd_meta:
                kw[k] = float(cmd_meta[f"{k}_m"])
        kw.update({k: float(meta[k]) for k in _SATA_COMMAND_KEYS if k in meta})
        cmd = _fit_length(np.asarray(drives.sata_grasp_command(float(dataset.rate_hz), **kw)), n)
        if {"theta_flex", "theta_ext"} <= names:
            theta = np.stack([dataset.channel("theta_flex")[sl], dataset.channel("theta_ext")[sl]], -1)
        else:
            if "theta" in meta:
                pair = _pair(meta["theta"])
            else:
                pair = np.array([float(meta.get("theta_flex", 0.0)), float(meta.get("theta_ext", 0.0))])
            theta = np.broadcast_to(pair, (n, 2))
    else:
        missing = [c for c in ("cmd_position", "flex_bending", "ext_bending") if c not in names]
        if missing:
            raise JaxgloveError(f"BT data need channels {', '.join(missing)} to re-simulate a trial")
        flex = dataset.channel("cmd_position")[sl]
        if "cmd_ext" in names:
            ext = dataset.channel("cmd_ext")[sl]
        else:
            ext = -float(meta.get("ext_ratio", cmd_meta.get("ext_ratio", 0.8))) * flex
        cmd = np.stack([flex, ext], -1)
        if "theta" in meta and "theta_amplitude" not in meta:
            pair = np.array([float(meta["theta"]), float(meta.get("theta_ext", meta["theta"]))])
            theta = np.broadcast_to(pair, (n, 2))
        else:
            theta = np.stack([dataset.channel("flex_bending")[sl], dataset.channel("ext_bending")[sl]], -1)
    return np.asarray(cmd, np.float32), np.asarray(theta, np.float32)


def trial_plant(dataset, i: int) -> dict[str, float]:
    """The plant parameters trial ``i`` was recorded with, as far as the data say.

    Defaults of the variant, updated by ``dataset.meta["plant"]``, by the object table
    ``dataset.meta["objects"][object]`` (``stiffness``, ``damping``, ``radius``, ``span`` or the full
    parameter names; ``contact_stiffness``, where a rigid object's labelled stiffness is not the
    plant's, wins over ``stiffness``), and by the trial's metadata (the same object keys, any plant
    parameter by its name, e.g. the SATA protocol's per-trial ``hand_stiffness``, and a ``plant`` dict).

    Returns:
      name -> value for every ``glove.PARAMS`` name (SI units).
    """
    from jaxglove.plant import glove

    variant = _variant(dataset)
    base = glove.default_params(variant)
    values = {k: float(getattr(base, k)) for k in glove.PARAMS}

    def take(src: Any, keys: dict | None = None):
        if not isinstance(src, dict):
            return
        for k, v in src.items():
            name = (keys or {}).get(k, k if keys is None else None)
            if name in values and isinstance(v, (int, float)) and not isinstance(v, bool):
                values[name] = float(v)

    trial = dataset.trials[i]
    take(dataset.meta.get("plant"))
    objects = dataset.meta.get("objects")
    for src in (objects.get(trial.object) if isinstance(objects, dict) else None, trial.meta):
        take(src, _OBJECT_KEYS)
        take(src, _CONTACT_KEYS)  # after ``stiffness``: a rigid object's label is not its contact stiffness
    take(trial.meta)
    take(trial.meta.get("plant"))
    return values


# ----------------------------------------------------------------------------------------------
# The least-squares problem (a pytree) and its residual
# ----------------------------------------------------------------------------------------------


@struct.dataclass
class Problem:
    """A fitting problem over ``N`` trials padded to ``S`` samples, ``C`` channels, ``n`` unknowns.

    Attributes:
      command: [N, S, 2] drive targets (m of wire).
      theta: [N, S, 2] sheath bending (rad).
      measured: [N, S, C] recorded channels (their units).
      mask: [N, S] 1 on recorded samples, 0 on padding.
      scale: [N, S, C] residual scale of every sample (channel units).
      base: ``GloveParams`` with fields [N]: each trial's plant, sensor noise zeroed.
      sel: [N, P] index into the unknowns of each fitted physical name, per trial.
      lower, upper: [n] bounds of the unknowns (SI units).
      variant, rate_hz, channels, names, labels, encoder_rad: static: glove variant, rate (Hz), the C
        channel names, the P fitted physical names, the n labels of the unknowns, whether the recorded
        encoder is in rad of spool (else m of wire).
    """

    command: jax.Array
    theta: jax.Array
    measured: jax.Array
    mask: jax.Array
    scale: jax.Array
    base: Any
    sel: jax.Array
    lower: jax.Array
    upper: jax.Array
    variant: str = struct.field(pytree_node=False, default="sata")
    rate_hz: float = struct.field(pytree_node=False, default=100.0)
    channels: tuple = struct.field(pytree_node=False, default=())
    names: tuple = struct.field(pytree_node=False, default=())
    labels: tuple = struct.field(pytree_node=False, default=())
    encoder_rad: bool = struct.field(pytree_node=False, default=False)

    @property
    def num_residuals(self) -> int:
        return int(np.asarray(self.mask).sum()) * len(self.channels)


def _sensor_noise(channel: str, y: np.ndarray, plant: dict, encoder_rad: bool) -> np.ndarray:
    r"""Noise std of a recorded channel from the plant's sensor-noise model, per sample ``[S]``.

    Load cells ``loadcell_noise``, current ``current_noise``, potentiometer ``position_noise``, encoder
    the uniform quantisation error ``resolution / sqrt(12)``, force sensor
    ``force_noise + force_noise_rel |F|`` (`jaxglove.plant.sensors.fsr`) with ``|F|`` the recorded
    reading averaged over 5 samples (so that the weight hardly correlates with the sample's own noise).
    """
    if channel == "force":
        mag = np.convolve(np.abs(y), np.ones(5) / 5.0, mode="same")
        return plant["force_noise"] + plant["force_noise_rel"] * mag
    if channel == "encoder":
        res = plant["encoder_resolution"] / (plant["spool_radius"] if encoder_rad else 1.0)
        value = res / math.sqrt(12.0)
    elif channel == "current":
        value = plant["current_noise"]
    elif channel == "position":
        value = plant["position_noise"]
    else:
        value = plant["loadcell_noise"]
    return np.full(y.shape, value)


def _robust_noise(y: np.ndarray) -> float:
    """Noise std of a smooth signal from its second differences: 1.4826 MAD(diff2) / sqrt(6)."""
    d2 = np.diff(y, 2)
    if d2.size == 0:
        return 0.0
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / math.sqrt(6.0))


def build_problem(
    dataset,
    names: Sequence[str],
    trial_ids: Sequence[int],
    *,
    channels: Sequence[str] | None = None,
    scale: str | dict = "sensor",
) -> Problem:
    """Assemble the least-squares problem of some trials (host; numpy in, pytree out).

    Args:
      dataset: ``sata`` or ``bt`` `Dataset`.
      names: Physical parameter names to fit (``fittable_params``).
      trial_ids: Trials to fit (indices into the dataset).
      channels: Residual channels (default: every ``RESIDUAL_CHANNELS`` entry in the data).
      scale: ``"sensor"`` (default: each sample's noise std from the plant's sensor-noise parameters,
        `_sensor_noise`, floored at 1e-3 of the channel's std: weighted least squares, the maximum-
        likelihood weights for the plant's noise model), ``"std"`` (each channel's standard deviation
        over the fitted samples: equal weight per channel; robust far from the optimum, but it gives
        the noisy force sensor as much weight as the precise load cells), ``"noise"`` (a robust noise
        estimate per channel from second differences, floored at 1 % of the std, for data without a
        noise model) or a dict channel -> scale.

    Returns:
      A `Problem`.

    Raises:
      JaxgloveError: unknown or fixed parameter names, no trials, missing channels.
    """
    from jaxglove.plant import glove

    variant = _variant(dataset)
    names = tuple(dict.fromkeys(names))
    if not names:
        raise JaxgloveError("no parameters to fit (--fit NAME,NAME,...)")
    for n in names:
        if n in FIXED_PARAMS and n in glove.PARAMS:
            raise JaxgloveError(f"parameter '{n}' is a noise level / quantisation step and is not fitted")
        if n not in glove.PARAMS:
            raise JaxgloveError(f"unknown plant parameter '{n}' (see jaxglove sysid --list-params)")
    trial_ids = [int(i) for i in trial_ids]
    if not trial_ids:
        raise JaxgloveError("no trials to fit")
    for i in trial_ids:
        if not 0 <= i < dataset.num_trials:
            raise JaxgloveError(f"trial {i} is out of range (the dataset has {dataset.num_trials} trials)")
    avail = set(dataset.input_names) | set(dataset.target_names)
    if channels is None:
        channels = tuple(c for c in RESIDUAL_CHANNELS[variant] if c in avail)
    channels = tuple(channels)
    for c in channels:
        if c not in RESIDUAL_CHANNELS[variant]:
            raise JaxgloveError(
                f"channel '{c}' is not a simulated {variant} sensor ({', '.join(RESIDUAL_CHANNELS[variant])})"
            )
        if c not in avail:
            raise JaxgloveError(f"channel '{c}' is not in this dataset")
    if not channels:
        raise JaxgloveError("the dataset has none of the sensor channels to fit")

    # Unknowns: one per glove parameter, one per (object parameter, object) when objects differ.
    objects = sorted({dataset.trials[i].object for i in trial_ids})
    labels: list[str] = []
    lower, upper = [], []
    index: dict[tuple[str, str], int] = {}
    for n in names:
        lo, hi = glove.PARAMS[n][1]
        keys = objects if (n in OBJECT_PARAMS and len(objects) > 1) else [""]
        for o in keys:
            index[(n, o)] = len(labels)
            labels.append(f"{n}[{o}]" if o else n)
            lower.append(lo)
            upper.append(hi)
    sel = np.zeros((len(trial_ids), len(names)), np.int32)
    for t, i in enumerate(trial_ids):
        for j, n in enumerate(names):
            o = dataset.trials[i].object if (n, dataset.trials[i].object) in index else ""
            sel[t, j] = index[(n, o)]

    lengths = [dataset.trial_slice(i).stop - dataset.trial_slice(i).start for i in trial_ids]
    s_max = max(lengths)
    cmds, thetas, ys, masks, bases, noise = [], [], [], [], [], []
    for i, n_i in zip(trial_ids, lengths):
        cmd, th = trial_inputs(dataset, i)
        sl = dataset.trial_slice(i)
        y = np.stack([dataset.channel(c)[sl] for c in channels], -1).astype(np.float32)
        cmds.append(_fit_length(cmd, s_max))
        thetas.append(_fit_length(th, s_max))
        ys.append(_fit_length(y, s_max))
        masks.append((np.arange(s_max) < n_i).astype(np.float32))
        plant = trial_plant(dataset, i)
        noise.append({k: plant[k] for k in FIXED_PARAMS + ("spool_radius",)})
        plant.update({k: 0.0 for k in NOISE_PARAMS})
        bases.append(plant)
    measured = np.stack(ys)
    mask = np.stack(masks)
    valid = mask.astype(bool)
    if isinstance(scale, dict):
        missing = [c for c in channels if c not in scale]
        if missing:
            raise JaxgloveError(f"scale: no value for channel(s) {', '.join(missing)}")
        sc = np.array([float(scale[c]) for c in channels])
    elif scale == "sensor":
        sc = np.stack(
            [
                np.stack(
                    [
                        _sensor_noise(c, measured[t, :, k], noise[t], dataset.units.get("encoder", "m") == "rad")
                        for k, c in enumerate(channels)
                    ],
                    -1,
                )
                for t in range(len(trial_ids))
            ]
        )
        stds = np.array([np.std(measured[..., k][valid]) for k in range(len(channels))])
        sc = np.maximum(sc, 1e-3 * stds)
    elif scale in ("std", "noise"):
        sc = []
        for k in range(len(channels)):
            std = float(np.std(measured[..., k][valid]))
            if scale == "noise":
                robust = np.median([_robust_noise(measured[t, : lengths[t], k]) for t in range(len(trial_ids))])
                sc.append(max(robust, 0.01 * std))
            else:
                sc.append(std)
        sc = np.array(sc)
    else:
        raise JaxgloveError(f"scale must be 'sensor', 'std', 'noise' or a dict, got {scale!r}")
    sc = np.broadcast_to(np.where(np.isfinite(sc) & (sc > 0), sc, 1.0), measured.shape)
    base = glove.GloveParams(**{k: jnp.asarray([b[k] for b in bases], jnp.float32) for k in glove.PARAMS})
    return Problem(
        command=jnp.asarray(np.stack(cmds)),
        theta=jnp.asarray(np.stack(thetas)),
        measured=jnp.asarray(measured),
        mask=jnp.asarray(mask),
        scale=jnp.asarray(sc, jnp.float32),
        base=base,
        sel=jnp.asarray(sel),
        lower=jnp.asarray(lower, jnp.float32),
        upper=jnp.asarray(upper, jnp.float32),
        variant=variant,
        rate_hz=float(dataset.rate_hz),
        channels=channels,
        names=names,
        labels=tuple(labels),
        encoder_rad=dataset.units.get("encoder", "m") == "rad",
    )


def to_physical(problem: Problem, z: jax.Array) -> jax.Array:
    r"""Unconstrained coordinates to parameters: ``theta = lo + (hi - lo) sigmoid(z)`` ([..., n])."""
    return problem.lower + (problem.upper - problem.lower) * jax.nn.sigmoid(z)


def to_unconstrained(problem: Problem, theta: np.ndarray) -> np.ndarray:
    r"""Inverse of `to_physical`: ``z = logit((theta - lo) / (hi - lo))``, theta clipped 1e-4 inside."""
    lo = np.asarray(problem.lower, np.float64)
    hi = np.asarray(problem.upper, np.float64)
    f = np.clip((np.asarray(theta, np.float64) - lo) / (hi - lo), 1e-4, 1 - 1e-4)
    return np.log(f) - np.log1p(-f)


def _sim_channel(traj: dict, name: str, params, encoder_rad: bool) -> jax.Array:
    if name == "encoder":  # unquantised: the staircase carries no information and breaks differences
        pos = traj["drive_flex_true"]
        return pos / params.spool_radius if encoder_rad else pos
    return traj[name]


def simulate_problem(problem: Problem, theta: jax.Array) -> jax.Array:
    """Noise-free simulated channels of every trial for parameters ``theta [n]``: ``[N, S, C]``.

    One ``glove.simulate`` per trial, vmapped over trials; pure, jit/vmap/jacfwd-able.
    """
    from jaxglove.plant import glove

    key = jax.random.key(0)  # noise parameters are zero; the draws do not matter

    def one(base, sel, cmd, th):
        vals = theta[sel]
        params = base.replace(**{n: vals[j] for j, n in enumerate(problem.names)})
        traj = glove.simulate(problem.variant, params, cmd, th, key, problem.rate_hz)
        return jnp.stack([_sim_channel(traj, c, params, problem.encoder_rad) for c in problem.channels], -1)

    return jax.vmap(one)(problem.base, problem.sel, problem.command, problem.theta)


def residual(problem: Problem, z: jax.Array) -> jax.Array:
    r"""Scaled residual vector ``r(z) [m]``, ``r = mask (y_sim(theta(z)) - y) / s`` flattened.

    ``m = N S C`` (padded samples contribute zeros).
    """
    sim = simulate_problem(problem, to_physical(problem, z))
    r = (sim - problem.measured) / problem.scale * problem.mask[..., None]
    return r.reshape(-1)


def residual_and_jacobian(problem: Problem, z: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(r [m], J [m, n])`` with the exact Jacobian ``J = dr/dz`` by forward mode (`jax.jacfwd`)."""

    def f(z):
        r = residual(problem, z)
        return r, r

    jac, r = jax.jacfwd(f, has_aux=True)(z)
    return r, jac


def residual_and_fd_jacobian(
    problem: Problem, z: jax.Array, step: float = 1e-2, scheme: str = "central"
) -> tuple[jax.Array, jax.Array]:
    r"""``(r, J)`` with a finite-difference Jacobian, all residual evaluations in one vmapped program.

    ``scheme="central"``: ``J_j = (r(z + h e_j) - r(z - h e_j)) / 2h`` (2n + 1 evaluations).
    ``scheme="forward"``: ``J_j = (r(z + h_j e_j) - r(z)) / h_j``, ``h_j = h max(1, |z_j|)``
    (n + 1 evaluations): MuJoCo's ``python/mujoco/sysid`` toolbox (``mujoco.minimize.jacobian_fd``,
    its default for ``scipy.optimize.least_squares`` too; there ``h = sqrt(eps_float64)`` and the
    step points away from the nearer bound: here the coordinates are unbounded). These are the peers
    of the benchmark: what a black-box simulator offers.
    """
    pts, combine = _fd_points(z, step, scheme)
    rs = jax.vmap(lambda p: residual(problem, p))(jnp.concatenate([z[None], pts], 0))
    return rs[0], combine(rs[1:], rs[0])


def fd_jacobian(problem: Problem, z: jax.Array, r: jax.Array, step: float = 1e-2, scheme: str = "central") -> jax.Array:
    """The finite-difference ``J [m, n]`` of `residual_and_fd_jacobian` given ``r = r(z)``: n or 2n residuals."""
    pts, combine = _fd_points(z, step, scheme)
    return combine(jax.vmap(lambda p: residual(problem, p))(pts), r)


def _fd_points(z: jax.Array, step, scheme: str) -> tuple[jax.Array, Callable]:
    """The perturbed points of a difference scheme and ``combine(r at them, r(z)) -> J [m, n]``."""
    n = z.shape[0]
    if scheme == "forward":
        hs = step * jnp.maximum(1.0, jnp.abs(z))
        return z[None] + jnp.diag(hs), lambda rs, r: ((rs - r) / hs[:, None]).T
    eye = jnp.eye(n, dtype=z.dtype) * step
    return (jnp.concatenate([z[None] + eye, z[None] - eye], 0), lambda rs, r: ((rs[:n] - rs[n:]) / (2 * step)).T)


#: Jacobians of `fit`: exact forward mode, central or forward (MuJoCo's) differences.
JACOBIANS = ("exact", "fd", "fd_forward")


@functools.lru_cache(maxsize=16)
def _compiled(kind: str) -> Callable:
    """``(problem, z [K, n], fd_step=1e-2) -> (r [K, m], J [K, m, n])``, jitted, vmapped over K starts.

    The step is traced (one program per kind for every step); the exact Jacobian ignores it.
    """
    if kind == "exact":
        fn = lambda problem, z, step: residual_and_jacobian(problem, z)
    else:
        fn = functools.partial(residual_and_fd_jacobian, scheme="forward" if kind == "fd_forward" else "central")
    batched = jax.jit(jax.vmap(fn, in_axes=(None, 0, None)))
    return lambda problem, z, fd_step=1e-2: batched(problem, z, jnp.float32(fd_step))


@functools.lru_cache(maxsize=1)
def _compiled_residual() -> Callable:
    """Jitted ``(problem, z [K, n]) -> r [K, m]``."""
    return jax.jit(jax.vmap(residual, in_axes=(None, 0)))


@functools.lru_cache(maxsize=16)
def _compiled_jacobian(kind: str) -> Callable:
    """``(problem, z [K, n], r [K, m], fd_step=1e-2) -> J [K, m, n]`` (exact: the `_compiled` program)."""
    if kind == "exact":
        return lambda problem, z, r, fd_step=1e-2: _compiled("exact")(problem, z)[1]
    fn = functools.partial(fd_jacobian, scheme="forward" if kind == "fd_forward" else "central")
    batched = jax.jit(jax.vmap(fn, in_axes=(None, 0, 0, None)))
    return lambda problem, z, r, fd_step=1e-2: batched(problem, z, r, jnp.float32(fd_step))


# ----------------------------------------------------------------------------------------------
# Solvers (host loops over one batched residual-and-Jacobian program; float64 linear algebra)
# ----------------------------------------------------------------------------------------------


@dataclasses.dataclass
class SolveTrace:
    """What a solver did: per-start final z and cost, cost history of the best start, counts."""

    z: np.ndarray  # [K, n]
    cost: np.ndarray  # [K]
    r: np.ndarray  # [K, m]
    jac: np.ndarray  # [K, m, n]
    history: list  # best cost after each iteration
    iterations: int
    evaluations: int
    converged: np.ndarray  # [K] bool
    time_s: float
    jacobians: int = 0  # Jacobian evaluations (= evaluations unless lazy)


def lm_step(jtj: np.ndarray, g: np.ndarray, lam: float) -> np.ndarray:
    r"""Levenberg-Marquardt step: ``(J^T J + lam D) delta = -J^T r`` with ``D = diag(J^T J)``.

    Marquardt's scaling ``D`` makes the step invariant to the units of the unknowns; ``D`` is floored
    at ``1e-9 max(D)`` (and ``lam = 0`` gets the same tiny ridge) so that a flat direction gives a
    finite step.

    Args:
      jtj: ``[n, n]`` Gauss-Newton matrix ``J^T J``.
      g: ``[n]`` gradient ``J^T r``.
      lam: damping ``lambda >= 0``.

    Returns:
      ``delta [n]``.
    """
    d = np.diag(jtj).copy()
    floor = 1e-9 * max(float(d.max()), 1e-30)
    d = np.maximum(d, floor)
    a = jtj + np.diag(lam * d + floor)
    try:
        return np.linalg.solve(a, -g)
    except np.linalg.LinAlgError:
        return -np.linalg.pinv(a) @ g


def solve(
    rj: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    z0: np.ndarray,
    *,
    method: str = "lm",
    max_iter: int = 30,
    ftol: float = 1e-6,
    xtol: float = 1e-6,
    gtol: float = 1e-8,
    lam0: float = 1e-3,
    learning_rate: float = 0.05,
    target_cost: float | None = None,
    callback: Callable[[int, float], None] | None = None,
    residual_fn: Callable[[np.ndarray], np.ndarray] | None = None,
    jacobian_fn: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
) -> SolveTrace:
    r"""Minimise ``C(z) = 1/2 |r(z)|^2`` from K starts at once with a batched ``rj``.

    ``"lm"`` (Levenberg 1944, Marquardt 1963; Nielsen's damping update): with ``A = J^T J``,
    ``g = J^T r``, the step solves ``(A + lambda D) delta = -g`` (`lm_step`); the gain ratio

    .. math:: \rho = \frac{C(z) - C(z + \delta)}{\tfrac12\,\delta^T(\lambda D \delta - g)}

    accepts the step if ``rho > 0`` and then sets ``lambda <- lambda max(1/3, 1 - (2 rho - 1)^3)``,
    ``nu <- 2``; a rejected step sets ``lambda <- nu lambda``, ``nu <- 2 nu``. ``"gn"``: Gauss-Newton
    (``lambda = 0``) whose step is halved until the cost decreases. ``"adam"``: `optax.adam` on ``g``.

    Every iteration makes exactly one call of ``rj`` (the trial point's Jacobian is kept for the
    next step when accepted); with ``residual_fn`` and ``jacobian_fn`` (LM and GN) a trial point gets
    only its residual and an accepted one then its Jacobian, as MINPACK's ``lmder`` and MuJoCo's
    ``mujoco.minimize.least_squares`` do (a rejected step costs one residual). A start stops when an accepted step lowers the cost by less than
    ``ftol`` relative, a rejected LM step's predicted decrease is below ``ftol`` relative (the
    quadratic model sees no more progress; each further rejection would cost an evaluation), the
    step is below ``xtol (|z| + xtol)``, the gradient's max-norm is below ``gtol``, its cost reaches
    ``target_cost`` or the damping exceeds 1e12.

    Args:
      rj: ``z [K, n] -> (r [K, m], J [K, m, n])``.
      z0: ``[K, n]`` starting points.
      method: ``"lm"``, ``"gn"`` or ``"adam"``.
      max_iter: Iterations (calls of ``rj`` after the first).
      ftol, xtol, gtol: Stopping tolerances.
      lam0: Initial damping (relative to ``D``).
      learning_rate: Adam step size in z units.
      target_cost: Stop a start once its cost is at or below this (benchmarks: "to the same cost").
      callback: ``callback(iteration, best_cost)`` after each iteration.
      residual_fn: ``z [K, n] -> r [K, m]`` for trial points (lazy Jacobians; with ``jacobian_fn``).
      jacobian_fn: ``(z [K, n], r [K, m]) -> J [K, m, n]`` at accepted points.

    Returns:
      `SolveTrace`.
    """
    if method not in METHODS:
        raise JaxgloveError(f"unknown method '{method}' (choose from {', '.join(METHODS)})")
    t0 = time.perf_counter()
    z = np.array(z0, np.float64)  # a copy: the loop updates z in place
    k, n = z.shape

    def evaluate(zz):
        r, j = rj(zz.astype(np.float32))
        r = np.asarray(r, np.float64)
        j = np.asarray(j, np.float64)
        bad = ~np.isfinite(r).all(axis=1) | ~np.isfinite(j).all(axis=(1, 2))
        return r, j, np.where(bad, np.inf, 0.5 * np.sum(np.where(np.isfinite(r), r, 0.0) ** 2, axis=1))

    def residuals(zz):
        r = np.asarray(residual_fn(zz.astype(np.float32)), np.float64)
        return r, np.where(
            np.isfinite(r).all(axis=1), 0.5 * np.sum(np.where(np.isfinite(r), r, 0.0) ** 2, axis=1), np.inf
        )

    lazy = residual_fn is not None and jacobian_fn is not None and method != "adam"
    if lazy:
        r, cost = residuals(z)
        jac = np.asarray(jacobian_fn(z.astype(np.float32), r.astype(np.float32)), np.float64)
        cost = np.where(np.isfinite(jac).all(axis=(1, 2)), cost, np.inf)
    else:
        r, jac, cost = evaluate(z)
    evals = jacs = 1
    lam = np.full(k, lam0)
    nu = np.full(k, 2.0)
    alpha = np.ones(k)
    done = ~np.isfinite(cost)
    if target_cost is not None:
        done |= cost <= target_cost
    history = [float(np.min(cost))]
    if method == "adam":
        import optax

        tx = optax.adam(learning_rate)
        opt = tx.init(jnp.asarray(z))
        best_z, best_cost, best_r, best_j = z.copy(), cost.copy(), r.copy(), jac.copy()
    it = 0
    for it in range(1, max_iter + 1):
        if done.all():
            it -= 1
            break
        g = np.einsum("kmn,km->kn", jac, r)
        if method == "adam":
            upd, opt = tx.update(jnp.asarray(g), opt)
            z = np.where(done[:, None], z, z + np.asarray(upd, np.float64))
            r, jac, cost = evaluate(z)
            evals += 1
            jacs += 1
            better = cost < best_cost
            best_z[better], best_cost[better], best_r[better], best_j[better] = (
                z[better],
                cost[better],
                r[better],
                jac[better],
            )
            if target_cost is not None:
                done |= best_cost <= target_cost
            history.append(float(np.min(best_cost)))
            if callback:
                callback(it, history[-1])
            continue
        jtj = np.einsum("kmi,kmj->kij", jac, jac)
        delta = np.zeros_like(z)
        for s in range(k):
            if done[s]:
                continue
            delta[s] = lm_step(jtj[s], g[s], 0.0 if method == "gn" else lam[s]) * alpha[s]
            if not np.all(np.isfinite(g[s])) or np.max(np.abs(g[s])) <= gtol:
                done[s] = True
                delta[s] = 0.0
        z_try = z + delta
        if lazy:
            r2, c2 = residuals(z_try)
            j2 = jac
        else:
            r2, j2, c2 = evaluate(z_try)
            jacs += 1
        evals += 1
        accepted = np.zeros(k, bool)
        for s in range(k):
            if done[s]:
                continue
            d = delta[s]
            lam_d = lam[s] * np.maximum(np.diag(jtj[s]), 1e-9 * max(np.diag(jtj[s]).max(), 1e-30)) * d
            pred = 0.5 * float(d @ (lam_d - g[s])) if method == "lm" else -float(d @ g[s]) - 0.5 * float(d @ jtj[s] @ d)
            gain = (cost[s] - c2[s]) / pred if pred > 0 else -1.0
            small_step = np.linalg.norm(d) <= xtol * (np.linalg.norm(z[s]) + xtol)
            if np.isfinite(c2[s]) and c2[s] < cost[s] and (method == "gn" or gain > 0):
                rel = (cost[s] - c2[s]) / max(cost[s], 1e-300)
                z[s], r[s], jac[s], cost[s] = z_try[s], r2[s], j2[s], c2[s]
                accepted[s] = True
                lam[s] *= max(1.0 / 3.0, 1.0 - (2.0 * gain - 1.0) ** 3) if method == "lm" else 1.0
                nu[s], alpha[s] = 2.0, 1.0
                if rel <= ftol or small_step:
                    done[s] = True
            else:
                if method == "lm":
                    lam[s] *= nu[s]
                    nu[s] *= 2.0
                    done[s] |= lam[s] > 1e12 or pred <= ftol * cost[s]
                else:
                    alpha[s] *= 0.5
                    done[s] |= alpha[s] < 1e-6
                done[s] |= small_step
            if target_cost is not None and cost[s] <= target_cost:
                done[s] = True
        if lazy and accepted.any():
            j2 = np.asarray(jacobian_fn(z.astype(np.float32), r.astype(np.float32)), np.float64)
            jacs += 1
            jac[accepted] = j2[accepted]
            bad = accepted & ~np.isfinite(j2).all(axis=(1, 2))
            done |= bad
        history.append(float(np.min(cost)))
        if callback:
            callback(it, history[-1])
    if method == "adam":
        z, cost, r, jac = best_z, best_cost, best_r, best_j
        conv = np.zeros(k, bool) if target_cost is None else best_cost <= target_cost
    else:
        conv = done.copy()
    return SolveTrace(
        z=z,
        cost=cost,
        r=r,
        jac=jac,
        history=history,
        iterations=it,
        evaluations=evals,
        converged=conv,
        time_s=time.perf_counter() - t0,
        jacobians=jacs,
    )


def covariance(jac_z: np.ndarray, r: np.ndarray, dtheta_dz: np.ndarray) -> tuple[np.ndarray, float]:
    r"""Gauss-Newton covariance of the fitted parameters in physical units.

    .. math:: \Sigma = \sigma^2 (J_\theta^T J_\theta)^{-1}, \quad J_\theta = J_z\,
       \mathrm{diag}(d\theta/dz)^{-1}, \quad \sigma^2 = \frac{|r|^2}{m - n}

    (pseudo-inverse for a rank-deficient ``J``). Standard errors are ``sqrt(diag(Sigma))``; they are
    local (linearised) and assume independent residuals of common variance after scaling.

    Args:
      jac_z: ``[m, n]`` Jacobian w.r.t. the unconstrained coordinates (rows of padding are zero).
      r: ``[m]`` residual at the optimum.
      dtheta_dz: ``[n]`` derivative of the reparameterisation at the optimum.

    Returns:
      ``(Sigma [n, n], sigma^2)``.
    """
    m_eff = int(np.count_nonzero(np.any(jac_z != 0, axis=1) | (r != 0)))
    n = jac_z.shape[1]
    sigma2 = float(r @ r) / max(m_eff - n, 1)
    jt = jac_z / dtheta_dz[None, :]
    cov = sigma2 * np.linalg.pinv(jt.T @ jt)
    return cov, sigma2


def sandwich_covariance(
    jac_z: np.ndarray, r: np.ndarray, dtheta_dz: np.ndarray, channel: np.ndarray, valid: np.ndarray
) -> np.ndarray:
    r"""Covariance allowing a different residual variance per channel (heteroscedastic sandwich).

    .. math:: \Sigma = (J^T J)^{-1} J^T \mathrm{diag}(\sigma_c^2) J (J^T J)^{-1}, \quad
       \sigma_c^2 = \frac{\sum_{t \in c} r_t^2}{m_c - n m_c / m}

    The plain `covariance` pools one ``sigma^2`` over channels whose scaled noise may differ by orders
    of magnitude (e.g. load cells vs the FSR with ``--scale std``); this estimate does not.

    Args:
      jac_z: ``[m, n]``; r: ``[m]``; dtheta_dz: ``[n]``.
      channel: ``[m]`` channel index of each residual.
      valid: ``[m]`` bool, recorded (not padded) residuals.

    Returns:
      ``Sigma [n, n]``.
    """
    n = jac_z.shape[1]
    jt = jac_z / dtheta_dz[None, :]
    m = max(int(valid.sum()), 1)
    var = np.zeros_like(r)
    for c in np.unique(channel):
        sel = (channel == c) & valid
        mc = int(sel.sum())
        if mc:
            var[channel == c] = float(np.sum(r[sel] ** 2)) / max(mc - n * mc / m, 1.0)
    inv = np.linalg.pinv(jt.T @ jt)
    meat = jt.T @ (jt * var[:, None])
    return inv @ meat @ inv


# ----------------------------------------------------------------------------------------------
# The public driver
# ----------------------------------------------------------------------------------------------


@dataclasses.dataclass
class FitResult:
    """A plant fit.

    Attributes:
      params: label -> fitted value (SI units); labels are parameter names, or ``name[object]``.
      stderr: label -> standard error (same units), from `covariance` (pooled sigma^2 (J^T J)^-1).
      stderr_sandwich: label -> standard error from `sandwich_covariance` (per-channel variance).
      init: label -> value of the first starting point.
      cost: ``1/2 |r|^2`` at the optimum (scaled residuals, dimensionless).
      sigma2: residual variance estimate ``|r|^2 / (m - n)``.
      rms: channel -> residual RMS in the channel's unit (recorded samples only).
      scales: channel -> residual scale used.
      correlation: ``[n, n]`` parameter correlation matrix (list of lists).
      information: label -> channel -> share of the parameter's Fisher information
        ``diag(J_theta^T J_theta)`` that the channel carries (which signals identify it).
      method, starts, iterations, evaluations, converged, time_s: solver facts (evaluations: residuals).
      jacobians: Jacobian evaluations.
      start_costs: final cost of every start.
      history: best cost after each iteration (of the fit with ``scale``).
      prefit_history: the same for the prefit with ``prefit_scale`` (empty without one).
      trials: fitted trial indices; objects: their objects.
      channels: residual channels.
      variant: glove variant.
      problem: the `Problem` (not serialised); z: optimum in unconstrained coordinates; sim: the
        fitted signals ``[N, S, C]`` (recorded samples; from the final residual, ``y + s r``).
    """

    params: dict
    stderr: dict
    stderr_sandwich: dict
    init: dict
    cost: float
    sigma2: float
    rms: dict
    scales: dict
    correlation: list
    information: dict
    method: str
    starts: int
    iterations: int
    evaluations: int
    converged: bool
    time_s: float
    start_costs: list
    history: list
    prefit_history: list
    trials: list
    objects: list
    channels: tuple
    variant: str
    problem: Any = None
    z: Any = None
    sim: Any = None
    jacobians: int = 0

    def to_json(self) -> dict:
        """JSON-ready summary: ``params``, ``stderr``, ``cost`` first, then the rest."""
        d = {k: v for k, v in dataclasses.asdict(self).items() if k not in ("problem", "z", "sim")}
        d["channels"] = list(self.channels)
        return _jsonable({"params": d.pop("params"), "stderr": d.pop("stderr"), "cost": d.pop("cost"), **d})

    def plant_overrides(self) -> dict[str, float]:
        """Fitted glove parameters as ``plant_overrides`` (``name[object]`` entries are left out)."""
        return {k: float(v) for k, v in self.params.items() if "[" not in k}


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    return x


def select_trials(
    dataset, trials: int | Sequence[int] | None = None, split: str | None = None, objects: Sequence[str] | None = None
) -> list[int]:
    """Trial indices to fit: all of a split (and objects), ``trials`` of them evenly spaced, or a list.

    Raises:
      JaxgloveError: no trial matches, or ``trials`` is not positive.
    """
    if trials is not None and not isinstance(trials, (int, np.integer)):
        return [int(i) for i in trials]
    ids = dataset.trial_indices(split, objects).tolist()
    if not ids:
        raise JaxgloveError(
            f"no trials of split '{split}'" + (f" and objects {list(objects)}" if objects else "")
            if split
            else "no trials match"
        )
    if trials is None:
        return ids
    if trials < 1:
        raise JaxgloveError(f"--trials must be >= 1, got {trials}")
    if trials >= len(ids):
        return ids
    pick = np.round(np.linspace(0, len(ids) - 1, int(trials))).astype(int)
    return [ids[p] for p in pick]


def start_points(problem: Problem, init: np.ndarray, starts: int, spread: float, seed: int) -> np.ndarray:
    """``[K, n]`` unconstrained starting points: ``init``, then K - 1 perturbations of it.

    A perturbed start multiplies each parameter by ``1 + spread U(-1, 1)`` (parameters near zero move
    by ``spread 5 % (hi - lo) U(-1, 1)`` instead), clipped inside the bounds.
    """
    lo = np.asarray(problem.lower, np.float64)
    hi = np.asarray(problem.upper, np.float64)
    rng = np.random.default_rng(seed)
    pts = [init]
    for _ in range(starts - 1):
        u = rng.uniform(-1, 1, init.shape)
        near0 = np.abs(init) < 0.05 * (hi - lo)
        p = np.where(near0, init + spread * 0.05 * (hi - lo) * u, init * (1 + spread * u))
        pts.append(np.clip(p, lo + 1e-3 * (hi - lo), hi - 1e-3 * (hi - lo)))
    return to_unconstrained(problem, np.stack(pts))


def fit(
    dataset,
    names: Sequence[str],
    trials: int | Sequence[int] | None = None,
    *,
    method: str = "lm",
    starts: int = 1,
    split: str | None = None,
    objects: Sequence[str] | None = None,
    channels: Sequence[str] | None = None,
    scale: str | dict = "sensor",
    prefit_scale: str | None = "std",
    init: dict[str, float] | None = None,
    spread: float = 0.3,
    seed: int = 0,
    max_iter: int = 30,
    ftol: float = 1e-6,
    jacobian: str = "exact",
    fd_step: float = 1e-2,
    target_cost: float | None = None,
    progress_fn: Callable[[int, float], None] | None = None,
    lazy_jacobian: bool = True,
) -> FitResult:
    """Fit plant parameters to recorded trials (host driver around the jitted residual-Jacobian).

    Args:
      dataset: ``sata`` or ``bt`` `Dataset` of recorded trials.
      names: Physical parameter names to fit (`fittable_params`).
      trials: How many trials (evenly spaced over the candidates), explicit indices, or None (all).
      method: ``"lm"`` (default), ``"gn"`` or ``"adam"`` (see `solve`).
      starts: Number K of starting points, fitted in one vmapped program; the best is kept.
      split: Only trials of this split (None: all).
      objects: Only trials of these objects.
      channels: Residual channels (default: all simulated sensor channels in the data).
      scale: Residual scale (``"sensor"``, ``"std"``, ``"noise"`` or dict; see `build_problem`).
      prefit_scale: Scale of a first fit from the starting points (default ``"std"``), whose optimum
        starts the fit with ``scale``; None or equal to ``scale``: one fit. The noise-weighted cost
        is rough far from the optimum (the precise channels' sharp transitions), the equal-weight
        one is not; so the weighted fit only refines.
      init: label or name -> first starting value (default: the variant's ``default_params``).
      spread: Relative perturbation of the other starts.
      seed: Seed of the perturbed starts.
      max_iter: Solver iterations.
      ftol: Relative cost-decrease tolerance.
      jacobian: ``"exact"`` (forward-mode AD), ``"fd"`` (central differences) or ``"fd_forward"``
        (forward differences as MuJoCo's sysid toolbox; both for comparison).
      fd_step: Finite-difference step in unconstrained coordinates.
      target_cost: Stop at this cost (benchmarks).
      progress_fn: ``progress_fn(iteration, best_cost)``.
      lazy_jacobian: Trial points get only their residual, accepted ones then their Jacobian (`solve`).

    Returns:
      `FitResult`.

    Raises:
      JaxgloveError: bad names, trials, channels or method.
    """
    from jaxglove.plant import glove

    if starts < 1:
        raise JaxgloveError(f"starts must be >= 1, got {starts}")
    if jacobian not in JACOBIANS:
        raise JaxgloveError(f"jacobian must be one of {JACOBIANS}, got {jacobian!r}")
    if method not in METHODS:
        raise JaxgloveError(f"unknown method '{method}' (choose from {', '.join(METHODS)})")
    ids = select_trials(dataset, trials, split, objects)
    problem = build_problem(dataset, names, ids, channels=channels, scale=scale)
    defaults = glove.default_params(problem.variant)
    init = dict(init or {})
    unknown = [k for k in init if k not in problem.labels and k not in problem.names]
    if unknown:
        raise JaxgloveError(f"init: {', '.join(unknown)} not among the fitted parameters")
    theta0 = np.array(
        [
            float(init.get(lab, init.get(lab.split("[")[0], getattr(defaults, lab.split("[")[0]))))
            for lab in problem.labels
        ]
    )
    z0 = start_points(problem, theta0, starts, spread, seed)
    fn = functools.partial(_compiled(jacobian), fd_step=fd_step)

    def programs(prob):
        if not lazy_jacobian:
            return {}
        jac = _compiled_jacobian(jacobian)
        return dict(
            residual_fn=lambda z: _compiled_residual()(prob, jnp.asarray(z)),
            jacobian_fn=lambda z, r: jac(prob, jnp.asarray(z), jnp.asarray(r), fd_step),
        )

    prefit = None
    if prefit_scale is not None and not (isinstance(scale, str) and scale == prefit_scale):
        coarse = build_problem(dataset, names, ids, channels=channels, scale=prefit_scale)
        prefit = solve(
            lambda z: fn(coarse, jnp.asarray(z)),
            z0,
            method=method,
            max_iter=max_iter,
            ftol=ftol,
            callback=progress_fn,
            **programs(coarse),
        )
        z0 = prefit.z
    trace = solve(
        lambda z: fn(problem, jnp.asarray(z)),
        z0,
        method=method,
        max_iter=max_iter,
        ftol=ftol,
        target_cost=target_cost,
        callback=progress_fn,
        **programs(problem),
    )
    if prefit is not None:
        trace = dataclasses.replace(
            trace,
            iterations=prefit.iterations + trace.iterations,
            evaluations=prefit.evaluations + trace.evaluations,
            jacobians=prefit.jacobians + trace.jacobians,
            time_s=prefit.time_s + trace.time_s,
        )
    return _result(problem, trace, ids, dataset, method, starts, theta0, prefit)


def _result(
    problem: Problem, trace: SolveTrace, ids, dataset, method, starts, theta0, prefit: SolveTrace | None = None
) -> FitResult:
    best = int(np.argmin(trace.cost))
    z = trace.z[best]
    theta = np.asarray(to_physical(problem, jnp.asarray(z, jnp.float32)), np.float64)
    lo = np.asarray(problem.lower, np.float64)
    hi = np.asarray(problem.upper, np.float64)
    s = 1.0 / (1.0 + np.exp(-z))
    dtheta = (hi - lo) * s * (1 - s)
    cov, sigma2 = covariance(trace.jac[best], trace.r[best], dtheta)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    shape = np.asarray(problem.measured).shape
    chan = np.broadcast_to(np.arange(shape[-1]), shape).reshape(-1)
    valid = np.broadcast_to(np.asarray(problem.mask, bool)[..., None], shape).reshape(-1)
    cov_h = sandwich_covariance(trace.jac[best], trace.r[best], dtheta, chan, valid)
    se_h = np.sqrt(np.maximum(np.diag(cov_h), 0.0))
    dn = np.where(se > 0, se, 1.0)
    corr = cov / dn[:, None] / dn[None, :]
    r = trace.r[best].reshape(np.asarray(problem.measured).shape)
    mask = np.asarray(problem.mask, bool)
    sc = np.broadcast_to(np.asarray(problem.scale, np.float64), shape)
    rms = {c: float(np.sqrt(np.mean((r[..., k] * sc[..., k])[mask] ** 2))) for k, c in enumerate(problem.channels)}
    labels = problem.labels
    jt = trace.jac[best] / dtheta[None, :]
    info = (jt**2).reshape(shape[:-1] + (shape[-1], -1)).sum(axis=tuple(range(len(shape) - 1)))  # [C, n]
    share = info / np.maximum(info.sum(axis=0, keepdims=True), 1e-300)
    return FitResult(
        params={l: float(v) for l, v in zip(labels, theta)},
        stderr={l: float(v) for l, v in zip(labels, se)},
        stderr_sandwich={l: float(v) for l, v in zip(labels, se_h)},
        init={l: float(v) for l, v in zip(labels, theta0)},
        cost=float(trace.cost[best]),
        sigma2=sigma2,
        rms=rms,
        scales={c: float(np.median(sc[..., k][mask])) for k, c in enumerate(problem.channels)},
        correlation=np.round(corr, 4).tolist(),
        information={l: {c: float(share[k, j]) for k, c in enumerate(problem.channels)} for j, l in enumerate(labels)},
        method=method,
        starts=int(starts),
        iterations=int(trace.iterations),
        evaluations=int(trace.evaluations),
        jacobians=int(trace.jacobians),
        converged=bool(trace.converged[best]),
        time_s=float(trace.time_s),
        start_costs=[float(c) for c in trace.cost],
        history=[float(h) for h in trace.history],
        prefit_history=[] if prefit is None else [float(h) for h in prefit.history],
        trials=[int(i) for i in ids],
        objects=sorted({dataset.trials[i].object for i in ids}),
        channels=problem.channels,
        variant=problem.variant,
        problem=problem,
        z=z,
        sim=np.asarray(problem.measured) + r * sc,
    )


def fitted_signals(result: FitResult) -> np.ndarray:
    """Noise-free simulated channels ``[N, S, C]`` at the fitted parameters (for plots)."""
    p = result.problem
    theta = to_physical(p, jnp.asarray(result.z, jnp.float32))
    return np.asarray(jax.jit(simulate_problem)(p, theta))


def plot_fit(result: FitResult, path: str | Path, sim: np.ndarray | None = None, max_trials: int = 3) -> Path:
    """Measured (grey) vs fitted (colour) signals of up to ``max_trials`` trials, one row per channel.

    Args:
      result: A `FitResult` (with its problem).
      path: PNG to write.
      sim: ``[N, S, C]`` fitted signals (default: `fitted_signals`).
      max_trials: Trials drawn (columns).

    Returns:
      The path.
    """
    plt = pyplot()
    p = result.problem
    if sim is None:
        sim = result.sim if result.sim is not None else fitted_signals(result)
    y = np.asarray(p.measured)
    mask = np.asarray(p.mask, bool)
    nt = min(max_trials, y.shape[0])
    nc = len(p.channels)
    fig, axes = plt.subplots(nc, nt, figsize=(3.6 * nt, 1.7 * nc + 0.6), squeeze=False, sharex="col")
    for t in range(nt):
        n = int(mask[t].sum())
        time_s = np.arange(n) / p.rate_hz
        for k, c in enumerate(p.channels):
            ax = axes[k, t]
            ax.plot(time_s, y[t, :n, k], color="0.55", lw=1.4, label="measured")
            ax.plot(time_s, sim[t, :n, k], color="C3", lw=1.0, label="fitted")
            if t == 0:
                ax.set_ylabel(c, fontsize=8)
            ax.tick_params(labelsize=7)
        axes[0, t].set_title(f"trial {result.trials[t]}", fontsize=8)
        axes[-1, t].set_xlabel("time (s)", fontsize=8)
    axes[0, 0].legend(fontsize=7, loc="upper right")
    items = [f"{k}={v:.4g}±{result.stderr[k]:.2g}" for k, v in result.params.items()]
    lines = [", ".join(items[i : i + 3]) for i in range(0, len(items), 3)]
    fig.suptitle(
        f"sysid ({result.variant}, {result.method}, objects {', '.join(result.objects)}): measured (grey) "
        f"vs fitted (red)\n" + "\n".join(lines),
        fontsize=8,
    )
    return save_png(fig, path)


def write_report(result: FitResult, out: str | Path, plot: bool = True) -> dict:
    """Write ``OUT/result.json`` (and ``OUT/fit.png``); return the JSON dict."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    d = result.to_json()
    (out / "result.json").write_text(json.dumps(d, indent=1) + "\n")
    if plot:
        plot_fit(result, out / "fit.png")
    return d


# ----------------------------------------------------------------------------------------------
# Recalibration: fit the plant on a few repeat trials, re-simulate, fine-tune the estimator
# ----------------------------------------------------------------------------------------------

#: Parameters a re-assembly changes (SATA Sec. IV.F, BT Sec. IV.F): sheath routing, wire slack,
#: load-cell and force-sensor calibration. Used when the protocol module has no REPEAT_PERTURBATION.
RECALIBRATION_PARAMS = (
    "theta_offset",
    "flex_slack",
    "ext_slack",
    "flex_tension_offset",
    "ext_tension_offset",
    "flex_tension_gain",
    "ext_tension_gain",
    "force_offset",
)


#: Sensor calibrations: they scale or shift a reading and leave the plant's motion alone.
SENSOR_CALIBRATION = (
    "flex_tension_gain",
    "flex_tension_offset",
    "ext_tension_gain",
    "ext_tension_offset",
    "force_gain",
    "force_offset",
    "force_nonlinearity",
)


def fit_stages(names: Sequence[str]) -> list[tuple[str, ...]]:
    """The stages of a staged fit: the plant's own parameters first, then all of ``names``.

    Fitted together from a distant start, the sensor calibrations absorb the plant's errors (a low
    sheath angle against a load-cell offset, say) and lead LM into a wrong valley (docs/sysid.md, BT
    recalibration: cost 4535 against 2097 at the truth). With the calibrations held at their start
    the plant's motion parameters are fitted first; the second stage then refines everything.
    A single stage when ``names`` hold only one kind.
    """
    names = tuple(names)
    plant = tuple(n for n in names if n not in SENSOR_CALIBRATION)
    return [plant, names] if 0 < len(plant) < len(names) else [names]


def recalibration_params(protocol: str) -> tuple[str, ...]:
    """The parameters ``recalibrate`` fits by default: the protocol's ``REPEAT_PERTURBATION`` names."""
    from jaxglove.data import protocols
    from jaxglove.plant import glove

    names = tuple(getattr(protocols.get_protocol(protocol), "REPEAT_PERTURBATION", RECALIBRATION_PARAMS))
    return tuple(n for n in names if n in glove.PARAMS and n not in FIXED_PARAMS)


#: Default fine-tuning step size as a fraction of the run's: a freshly initialised Adam at the full
#: rate moves a trained estimator away from its optimum before it adapts (docs/sysid.md,
#: recalibration: held-out repeat RMSE 0.221 N at the run's rate, 0.195 N at 0.3x, 3 epochs).
FINETUNE_LR_SCALE = 0.3


def finetune(
    run,
    dataset,
    *,
    epochs: int = 10,
    learning_rate: float | None = None,
    seed: int = 0,
    progress_fn: Callable[[int, dict], None] | None = None,
):
    """Continue training a loaded run on the ``train`` split of ``dataset`` (impure host loop).

    The run's normaliser is kept (the fine-tuned model reads inputs as before); the optimiser is the
    run's Adam + L2 (`jaxglove.train.optimizer`), freshly initialised, at ``learning_rate`` (default
    ``FINETUNE_LR_SCALE`` x the run's); one jitted ``lax.scan`` per epoch (`jaxglove.train.make_epoch_fn`); the parameters of
    the epoch of lowest validation loss (by-trial split of the training trials) are returned.

    Args:
      run: `jaxglove.train.Run` (``load_run``).
      dataset: data with the run's channels and a ``train`` split.
      epochs: fine-tuning epochs.
      learning_rate: Adam step size (default ``FINETUNE_LR_SCALE`` x the run's).
      seed: shuffling seed.
      progress_fn: ``progress_fn(epoch, record)``.

    Returns:
      ``(params, history)``.
    """
    from jaxglove.data import windows
    from jaxglove.train import loop

    model, params, normalizer, config = run
    if not model.trainable:
        raise JaxgloveError(f"model '{model.name}' is fitted, not trained: recalibrate needs a trainable model")
    window = loop.window_of(model)
    x, y = loop.select_channels(dataset, config.inputs, model.targets)
    xn = jnp.asarray(normalizer.x(x), jnp.float32)
    yn = jnp.asarray(normalizer.y(y), jnp.float32)
    train_all = dataset.trial_indices("train")
    if len(train_all) == 0:
        raise JaxgloveError("the re-simulated data have no 'train' trials")
    objects = [t.object for t in dataset.trials]
    tr, va = windows.split_train_val(objects, train_all, config.val_fraction, seed)
    ends = jnp.asarray(windows.window_ends(dataset.offsets, tr, window, config.stride), jnp.int32)
    weights = tuple(float(w) for w in (config.loss_weights or model.loss_weights))
    tx = loop.optimizer(learning_rate or FINETUNE_LR_SCALE * config.learning_rate, config.weight_decay)
    epoch_fn = loop.make_epoch_fn(model, tx, config.batch_size, window, config.noise_std, weights)
    loss_fn, _ = loop.make_eval_fn(model, window, weights)
    vb, vm = loop.pad_batches(windows.window_ends(dataset.offsets, va, window, 1), config.eval_batch_size)
    params = jax.tree.map(jnp.array, params)  # copies: the epoch function donates its inputs
    opt = tx.init(params)
    best, best_val, history = jax.tree.map(jnp.array, params), math.inf, []
    for e in range(epochs):
        t0 = time.perf_counter()
        params, opt, loss = epoch_fn(params, opt, loop.epoch_key(seed + 7919, e), xn, yn, ends)
        val = float(loss_fn(params, xn, yn, jnp.asarray(vb), jnp.asarray(vm))) if vb.shape[0] else float(loss)
        rec = {"epoch": e, "train_loss": float(loss), "val_loss": val, "time_s": round(time.perf_counter() - t0, 3)}
        history.append(rec)
        if val < best_val:
            best, best_val = jax.tree.map(jnp.array, params), val
        if progress_fn:
            progress_fn(e, rec)
    return best, history


def check_recalibrate_out(out: str | Path | None) -> None:
    """Raise before any work if ``out/run`` (where `recalibrate` writes the fine-tuned run) is taken."""
    if out is None:
        return
    target = Path(out) / "run"
    if target.exists() and (not target.is_dir() or any(target.iterdir())):
        raise JaxgloveError(f"{target}: already exists (the fine-tuned run goes there); choose another --out")


def recalibrate(
    run_dir: str | Path,
    dataset,
    *,
    trials: int = 3,
    names: Sequence[str] | None = None,
    epochs: int = 10,
    learning_rate: float | None = None,
    max_iter: int = 30,
    starts: int = 1,
    scale: str = "sensor",
    staged: bool = True,
    seed: int = 0,
    quick: bool | None = None,
    objects: Sequence[str] | None = None,
    out: str | Path | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict:
    """Recalibrate a trained estimator to a re-assembled glove (impure driver: files, simulation).

    1. Fit the plant (`fit`, ``names`` default `recalibration_params`) to ``trials`` trials of the
       ``repeat`` split (evenly spaced over its objects), in the stages of `fit_stages` (``staged``);
    2. re-simulate the training protocol (``protocols.<p>.simulate``) with the fitted glove parameters
       as ``plant_overrides`` (``quick`` and ``objects`` default to the dataset's);
    3. fine-tune the run's estimator on the re-simulated ``train`` split (`finetune`);
    4. evaluate before and after (`jaxglove.train.evaluate`) on the repeat trials *not* used in step 1
       (SATA Table V, BT Table II: RMSE, MAE, MAPE of the force).

    Args:
      run_dir: trained run directory (``jaxglove train``).
      dataset: data with a ``repeat`` split, of the run's protocol.
      trials: repeat trials used for the plant fit.
      names: plant parameters to fit.
      epochs, learning_rate: fine-tuning.
      max_iter, starts: plant fit (per stage; ``starts`` of the first stage).
      staged: fit the plant's own parameters first, then all (`fit_stages`).
      scale: residual scale of the plant fit (`build_problem`; ``"sensor"``: the data's sensor-noise
        model, ``dataset.meta["plant"]``; ``"std"`` or ``"noise"`` for data without one).
      seed: seed of the fine-tuning; the re-simulation uses the data's protocol seed + 1 + ``seed``.
      quick, objects: of the re-simulation.
      out: directory for ``result.json``, ``fit.png`` and ``run/`` (the fine-tuned run).
      progress: ``progress(message)``.

    Returns:
      JSON-ready dict: ``before``, ``after`` (metrics on the held-out repeat trials), ``plant`` (the
      last stage's fit), ``stages`` (names, cost, iterations of each), ``overrides``, ``fit_trials``,
      ``eval_trials``, ``finetune`` (history), ``time_s``.
    """
    from jaxglove.data import protocols
    from jaxglove.train import evaluate, load_run
    from jaxglove.train.evaluation import Run

    t0 = time.perf_counter()
    check_recalibrate_out(out)
    say = progress or (lambda m: None)
    run = load_run(run_dir)
    if run.config.protocol != dataset.protocol:
        raise JaxgloveError(f"run {run_dir} is for protocol '{run.config.protocol}', the data are '{dataset.protocol}'")
    repeat = dataset.trial_indices("repeat").tolist()
    if len(repeat) < 2:
        raise JaxgloveError("recalibrate needs at least 2 trials of the 'repeat' split (one to fit, one to test)")
    if trials >= len(repeat):
        raise JaxgloveError(
            f"--trials {trials}: the repeat split has only {len(repeat)} trials (keep some to evaluate)"
        )
    fit_ids = select_trials(dataset, trials, split="repeat")
    eval_ids = [i for i in repeat if i not in set(fit_ids)]
    held_out = dataset.select(eval_ids)
    say(f"evaluating the run on {len(eval_ids)} held-out repeat trials")
    before = evaluate(run, held_out, "repeat")
    names = tuple(names or recalibration_params(dataset.protocol))
    say(f"fitting {', '.join(names)} on repeat trials {fit_ids}")
    init, stages = None, []
    for stage in fit_stages(names) if staged else [names]:
        say(f"  stage {len(stages) + 1}: {', '.join(stage)}")
        res = fit(
            dataset,
            stage,
            fit_ids,
            max_iter=max_iter,
            starts=starts if not stages else 1,
            seed=seed,
            scale=scale,
            init=init,
        )
        init = dict(res.params)
        stages.append({"names": list(stage), "cost": res.cost, "iterations": res.iterations})
    overrides = res.plant_overrides()
    mod = protocols.get_protocol(dataset.protocol)
    if quick is None:
        quick = bool(dataset.meta.get("quick", False))
    if objects is None:
        known = dataset.meta.get("objects")
        objects = list(known) if isinstance(known, dict) else None
    say(f"re-simulating the {dataset.protocol} protocol (quick={quick}) with the fitted plant")
    # other draws than the recorded data's (hand stiffness, placement, noise): new trials, not a replay
    sim_seed = int(dataset.meta.get("seed", 0)) + 1 + seed
    sim = mod.simulate(seed=sim_seed, quick=quick, objects=objects, plant_overrides=overrides)
    say(f"fine-tuning {run.model.name} for {epochs} epochs")
    params, history = finetune(
        run,
        sim,
        epochs=epochs,
        learning_rate=learning_rate,
        seed=seed,
        progress_fn=lambda e, r: say(f"  epoch {e}: train {r['train_loss']:.4g}, val {r['val_loss']:.4g}"),
    )
    tuned = Run(run.model, params, run.normalizer, run.config)
    after = evaluate(tuned, held_out, "repeat")
    keys = ("rmse", "mae", "mape", "n_windows", "n_trials")
    result = {
        "before": {k: before[k] for k in keys},
        "after": {k: after[k] for k in keys},
        "plant": res.to_json(),
        "stages": stages,
        "overrides": overrides,
        "fit_trials": fit_ids,
        "eval_trials": eval_ids,
        "finetune": history,
        "model": run.model.name,
        "time_s": time.perf_counter() - t0,
    }
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        plot_fit(res, out / "fit.png")
        _save_run(out / "run", tuned, sim, history)
        (out / "result.json").write_text(json.dumps(_jsonable(result), indent=1) + "\n")
    return _jsonable(result)


def _save_run(path: Path, run, dataset, history) -> None:
    """Write the fine-tuned estimator as a run directory (loadable by ``load_run``)."""
    import dataclasses as dc

    from jaxglove.train import checkpoint as ckpt
    from jaxglove.train import loop

    model, params, normalizer, config = run
    cfg = dc.replace(config, epochs=max(len(history), 1))
    writer = ckpt.RunWriter(
        path,
        cfg,
        normalizer,
        input_names=config.inputs,
        target_names=model.targets,
        units={n: dataset.units.get(n, "") for n in (*config.inputs, *model.targets)},
        dataset_info={"protocol": dataset.protocol, "rate_hz": dataset.rate_hz, "recalibrated": True},
    )
    tx = loop.optimizer(cfg.learning_rate, cfg.weight_decay)
    rec = dict(history[-1]) if history else {"epoch": 0, "train_loss": math.nan, "val_loss": math.nan}
    rec.update(
        best_val_loss=min(h["val_loss"] for h in history) if history else math.nan,
        best_epoch=int(np.argmin([h["val_loss"] for h in history])) if history else 0,
    )
    writer.log(rec)
    writer.save(int(rec["epoch"]), params, tx.init(params), loop.init_key(cfg.seed), rec)
    writer.close()
