"""The plant-fit driver: `fit` (trials -> problem -> solver -> `FitResult`), its statistics and report.

``starts = K`` starting points (the given initial values and ``K - 1`` random perturbations of
them, `start_points`) are fitted in one vmapped program; the start of lowest cost is kept.
Standard errors come from the Gauss-Newton covariance at the optimum in physical units
(`covariance`; per-channel variances: `sandwich_covariance`). Impure host driver (files, plots).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxglove._plot import pyplot, save_png
from jaxglove.errors import JaxgloveError
from jaxglove.plant import glove
from jaxglove.sysid._problem import (
    JACOBIANS,
    Problem,
    build_problem,
    jacobian_program,
    residual_jacobian_program,
    residual_program,
    simulate_problem,
    to_physical,
    to_unconstrained,
)
from jaxglove.sysid._solvers import METHODS, SolveTrace, solve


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
    fn = functools.partial(residual_jacobian_program(jacobian), fd_step=fd_step)

    def programs(prob):
        if not lazy_jacobian:
            return {}
        jac = jacobian_program(jacobian)
        return dict(
            residual_fn=lambda z: residual_program()(prob, jnp.asarray(z)),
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
