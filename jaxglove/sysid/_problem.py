r"""The least-squares problem of a plant fit (a pytree) and its residual, Jacobian and programs.

.. math::
   C(\theta) = \tfrac12 \sum_{i,t,c} m_{it}
      \Big(\frac{\hat y_c(\theta; u_i)_t - y_{itc}}{s_{itc}}\Big)^2 = \tfrac12 \lVert r(\theta)\rVert^2

over trials ``i`` (vmapped), samples ``t`` (mask ``m`` for padding) and channels ``c`` with a scale
``s_itc`` per sample (`build_problem`). Bounds are enforced by reparameterisation,
``theta = lo + (hi - lo) sigmoid(z)`` (`to_physical`). The Jacobian ``J = dr/dz`` is exact, by
forward mode through the MJX rollout (`residual_and_jacobian`), or by finite differences for
comparison (`residual_and_fd_jacobian`).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxglove.errors import JaxgloveError
from jaxglove.plant import glove
from jaxglove.sysid._data import (
    FIXED_PARAMS,
    NOISE_PARAMS,
    OBJECT_PARAMS,
    RESIDUAL_CHANNELS,
    _fit_length,
    glove_of,
    trial_inputs,
    trial_plant,
)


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
    variant = glove_of(dataset).name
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
def residual_jacobian_program(kind: str) -> Callable:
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
def residual_program() -> Callable:
    """Jitted ``(problem, z [K, n]) -> r [K, m]``."""
    return jax.jit(jax.vmap(residual, in_axes=(None, 0)))


@functools.lru_cache(maxsize=16)
def jacobian_program(kind: str) -> Callable:
    """``(problem, z [K, n], r [K, m], fd_step=1e-2) -> J [K, m, n]`` (exact: `residual_jacobian_program`'s)."""
    if kind == "exact":
        return lambda problem, z, r, fd_step=1e-2: residual_jacobian_program("exact")(problem, z)[1]
    fn = functools.partial(fd_jacobian, scheme="forward" if kind == "fd_forward" else "central")
    batched = jax.jit(jax.vmap(fn, in_axes=(None, 0, 0, None)))
    return lambda problem, z, r, fd_step=1e-2: batched(problem, z, r, jnp.float32(fd_step))
