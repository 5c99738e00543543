r"""Nonlinear least-squares solvers as ``init`` / ``update`` pairs over K starts at once (host, float64).

A solver is a `Solver` of pure host functions, optax-style: ``init(z0, oracle) -> state`` evaluates
the starting points, ``update(state, oracle) -> state`` takes one iteration, ``finish(state)`` gives
the `Solution`; hyperparameters are captured by the factory (`levenberg_marquardt`, `gauss_newton`,
`adam`), the state is the solver's own NamedTuple. The `Oracle` holds the batched residual programs
(``z [K, n] -> r [K, m], J [K, m, n]``); every iteration makes exactly one residual evaluation.
`solve` runs a solver to convergence and returns a `SolveTrace`.

``"lm"`` (Levenberg 1944, Marquardt 1963; Nielsen's damping update): with ``A = J^T J``,
``g = J^T r``, the step solves ``(A + lambda D) delta = -g`` (`lm_step`); the gain ratio

.. math:: \rho = \frac{C(z) - C(z + \delta)}{\tfrac12\,\delta^T(\lambda D \delta - g)}

accepts the step if ``rho > 0`` and then sets ``lambda <- lambda max(1/3, 1 - (2 rho - 1)^3)``,
``nu <- 2``; a rejected step sets ``lambda <- nu lambda``, ``nu <- 2 nu``. ``"gn"``: Gauss-Newton
(``lambda = 0``) whose step is halved until the cost decreases. ``"adam"``: `optax.adam` on ``g``.

References:
  K. Levenberg, Q. Appl. Math. 2, 1944. D. W. Marquardt, J. SIAM 11, 1963. H. B. Nielsen, "Damping
  parameter in Marquardt's method", IMM-REP-1999-05, 1999. J. Nocedal and S. J. Wright, "Numerical
  Optimization", 2nd ed., Springer 2006, ch. 10.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np
import optax

from jaxglove.errors import JaxgloveError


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


class Oracle(NamedTuple):
    """The residual programs a solver calls, on ``z [K, n]`` (float64 in and out).

    Attributes:
      evaluate: ``z -> (r [K, m], J [K, m, n], cost [K])`` (``cost`` inf where not finite).
      residuals: ``z -> (r, cost)`` for trial points (lazy Jacobians), or None.
      jacobian: ``(z, r) -> J`` at accepted points, or None.
    """

    evaluate: Callable
    residuals: Callable | None = None
    jacobian: Callable | None = None

    @property
    def lazy(self) -> bool:
        return self.residuals is not None and self.jacobian is not None


class Solution(NamedTuple):
    """A solver's final per-start ``z [K, n]``, ``cost [K]``, ``r [K, m]``, ``jac [K, m, n]``, ``converged [K]``."""

    z: np.ndarray
    cost: np.ndarray
    r: np.ndarray
    jac: np.ndarray
    converged: np.ndarray


class Solver(NamedTuple):
    """A least-squares solver: ``init(z0, oracle) -> state``, ``update(state, oracle) -> state``,
    ``finish(state) -> Solution``; ``state.done [K]`` marks stopped starts, ``best_cost(state)`` the
    lowest cost so far."""

    init: Callable
    update: Callable
    finish: Callable
    best_cost: Callable


class DampedState(NamedTuple):
    """State of `levenberg_marquardt` and `gauss_newton` (per start: ``[K]``, ``[K, n]``, ...).

    Attributes:
      z, r, jac, cost: the current point, its residual, Jacobian and cost.
      lam, nu: LM damping and its growth factor.
      alpha: GN step scale (halved on a rejected step).
      done: stopped starts.
      evaluations, jacobians: residual and Jacobian evaluations so far.
    """

    z: np.ndarray
    r: np.ndarray
    jac: np.ndarray
    cost: np.ndarray
    lam: np.ndarray
    nu: np.ndarray
    alpha: np.ndarray
    done: np.ndarray
    evaluations: int
    jacobians: int


class AdamState(NamedTuple):
    """State of `adam`: the current point and its evaluation, the optax state, the best point so far."""

    z: np.ndarray
    r: np.ndarray
    jac: np.ndarray
    cost: np.ndarray
    opt: Any
    best_z: np.ndarray
    best_cost: np.ndarray
    best_r: np.ndarray
    best_j: np.ndarray
    done: np.ndarray
    evaluations: int
    jacobians: int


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


def _start(z0: np.ndarray, oracle: Oracle, lazy: bool, target_cost: float | None):
    """The starting points' evaluation: ``(z, r, jac, cost, done)``."""
    z = np.array(z0, np.float64)  # a copy: the solvers update z in place
    if lazy:
        r, cost = oracle.residuals(z)
        jac = oracle.jacobian(z, r)
        cost = np.where(np.isfinite(jac).all(axis=(1, 2)), cost, np.inf)
    else:
        r, jac, cost = oracle.evaluate(z)
    done = ~np.isfinite(cost)
    if target_cost is not None:
        done |= cost <= target_cost
    return z, r, jac, cost, done


def _damped(
    gauss_newton: bool, lam0: float, ftol: float, xtol: float, gtol: float, target_cost: float | None
) -> Solver:
    """LM (``gauss_newton=False``) or Gauss-Newton with step halving, as one `Solver`."""

    def init(z0, oracle: Oracle) -> DampedState:
        z, r, jac, cost, done = _start(z0, oracle, oracle.lazy, target_cost)
        k = z.shape[0]
        return DampedState(z, r, jac, cost, np.full(k, lam0), np.full(k, 2.0), np.ones(k), done, 1, 1)

    def update(state: DampedState, oracle: Oracle) -> DampedState:
        z, r, jac, cost = state.z.copy(), state.r.copy(), state.jac.copy(), state.cost.copy()
        lam, nu, alpha, done = state.lam.copy(), state.nu.copy(), state.alpha.copy(), state.done.copy()
        evals, jacs = state.evaluations, state.jacobians
        k = z.shape[0]
        g = np.einsum("kmn,km->kn", jac, r)
        jtj = np.einsum("kmi,kmj->kij", jac, jac)
        delta = np.zeros_like(z)
        for s in range(k):
            if done[s]:
                continue
            delta[s] = lm_step(jtj[s], g[s], 0.0 if gauss_newton else lam[s]) * alpha[s]
            if not np.all(np.isfinite(g[s])) or np.max(np.abs(g[s])) <= gtol:
                done[s] = True
                delta[s] = 0.0
        z_try = z + delta
        if oracle.lazy:
            r2, c2 = oracle.residuals(z_try)
            j2 = jac
        else:
            r2, j2, c2 = oracle.evaluate(z_try)
            jacs += 1
        evals += 1
        accepted = np.zeros(k, bool)
        for s in range(k):
            if done[s]:
                continue
            d = delta[s]
            lam_d = lam[s] * np.maximum(np.diag(jtj[s]), 1e-9 * max(np.diag(jtj[s]).max(), 1e-30)) * d
            if gauss_newton:
                pred = -float(d @ g[s]) - 0.5 * float(d @ jtj[s] @ d)
            else:
                pred = 0.5 * float(d @ (lam_d - g[s]))
            gain = (cost[s] - c2[s]) / pred if pred > 0 else -1.0
            small_step = np.linalg.norm(d) <= xtol * (np.linalg.norm(z[s]) + xtol)
            if np.isfinite(c2[s]) and c2[s] < cost[s] and (gauss_newton or gain > 0):
                rel = (cost[s] - c2[s]) / max(cost[s], 1e-300)
                z[s], r[s], jac[s], cost[s] = z_try[s], r2[s], j2[s], c2[s]
                accepted[s] = True
                lam[s] *= 1.0 if gauss_newton else max(1.0 / 3.0, 1.0 - (2.0 * gain - 1.0) ** 3)
                nu[s], alpha[s] = 2.0, 1.0
                if rel <= ftol or small_step:
                    done[s] = True
            else:
                if gauss_newton:
                    alpha[s] *= 0.5
                    done[s] |= alpha[s] < 1e-6
                else:
                    lam[s] *= nu[s]
                    nu[s] *= 2.0
                    done[s] |= lam[s] > 1e12 or pred <= ftol * cost[s]
                done[s] |= small_step
            if target_cost is not None and cost[s] <= target_cost:
                done[s] = True
        if oracle.lazy and accepted.any():
            j2 = oracle.jacobian(z, r)
            jacs += 1
            jac[accepted] = j2[accepted]
            done |= accepted & ~np.isfinite(j2).all(axis=(1, 2))
        return DampedState(z, r, jac, cost, lam, nu, alpha, done, evals, jacs)

    def finish(state: DampedState) -> Solution:
        return Solution(state.z, state.cost, state.r, state.jac, state.done.copy())

    return Solver(init, update, finish, lambda state: float(np.min(state.cost)))


def levenberg_marquardt(
    lam0: float = 1e-3,
    ftol: float = 1e-6,
    xtol: float = 1e-6,
    gtol: float = 1e-8,
    target_cost: float | None = None,
) -> Solver:
    """Levenberg-Marquardt with Marquardt's scaling and Nielsen's damping update (module docstring).

    A start stops when an accepted step lowers the cost by less than ``ftol`` relative, a rejected
    step's predicted decrease is below ``ftol`` relative, the step is below ``xtol (|z| + xtol)``,
    the gradient's max-norm is below ``gtol``, its cost reaches ``target_cost`` or the damping
    exceeds 1e12. With a lazy `Oracle` a trial point gets only its residual and an accepted one then
    its Jacobian (as MINPACK's ``lmder``): a rejected step costs one residual.

    Args:
      lam0: initial damping (relative to ``D``).
      ftol, xtol, gtol: stopping tolerances.
      target_cost: stop a start once its cost is at or below this.

    References:
      Levenberg 1944; Marquardt 1963; Nielsen 1999.
    """
    return _damped(False, lam0, ftol, xtol, gtol, target_cost)


def gauss_newton(
    ftol: float = 1e-6, xtol: float = 1e-6, gtol: float = 1e-8, target_cost: float | None = None
) -> Solver:
    """Gauss-Newton whose step is halved until the cost decreases (stops as `levenberg_marquardt`)."""
    return _damped(True, 0.0, ftol, xtol, gtol, target_cost)


def adam(learning_rate: float = 0.05, target_cost: float | None = None) -> Solver:
    """Gradient descent with `optax.adam` on ``g = J^T r`` (step ``learning_rate`` in z units).

    Keeps the best point seen; converged only where ``target_cost`` is given and reached.
    """
    tx = optax.adam(learning_rate)

    def init(z0, oracle: Oracle) -> AdamState:
        z, r, jac, cost, done = _start(z0, oracle, False, target_cost)
        return AdamState(
            z, r, jac, cost, tx.init(jnp.asarray(z)), z.copy(), cost.copy(), r.copy(), jac.copy(), done, 1, 1
        )

    def update(state: AdamState, oracle: Oracle) -> AdamState:
        g = np.einsum("kmn,km->kn", state.jac, state.r)
        upd, opt = tx.update(jnp.asarray(g), state.opt)
        z = np.where(state.done[:, None], state.z, state.z + np.asarray(upd, np.float64))
        r, jac, cost = oracle.evaluate(z)
        best_z, best_cost, best_r, best_j = (
            state.best_z.copy(),
            state.best_cost.copy(),
            state.best_r.copy(),
            state.best_j.copy(),
        )
        better = cost < best_cost
        best_z[better], best_cost[better], best_r[better], best_j[better] = (
            z[better],
            cost[better],
            r[better],
            jac[better],
        )
        done = state.done.copy()
        if target_cost is not None:
            done |= best_cost <= target_cost
        return AdamState(
            z, r, jac, cost, opt, best_z, best_cost, best_r, best_j, done, state.evaluations + 1, state.jacobians + 1
        )

    def finish(state: AdamState) -> Solution:
        conv = np.zeros(state.z.shape[0], bool) if target_cost is None else state.best_cost <= target_cost
        return Solution(state.best_z, state.best_cost, state.best_r, state.best_j, conv)

    return Solver(init, update, finish, lambda state: float(np.min(state.best_cost)))


#: Solver factories by name (`solve`'s ``method``).
SOLVERS = {"lm": levenberg_marquardt, "gn": gauss_newton, "adam": adam}
METHODS = tuple(SOLVERS)


def make_solver(
    method: str = "lm",
    *,
    ftol: float = 1e-6,
    xtol: float = 1e-6,
    gtol: float = 1e-8,
    lam0: float = 1e-3,
    learning_rate: float = 0.05,
    target_cost: float | None = None,
) -> Solver:
    """The `Solver` named ``method`` with these settings (each takes the ones it uses).

    Raises:
      JaxgloveError: an unknown method.
    """
    if method not in SOLVERS:
        raise JaxgloveError(f"unknown method '{method}' (choose from {', '.join(METHODS)})")
    settings = {
        "lm": dict(lam0=lam0, ftol=ftol, xtol=xtol, gtol=gtol),
        "gn": dict(ftol=ftol, xtol=xtol, gtol=gtol),
        "adam": dict(learning_rate=learning_rate),
    }[method]
    return SOLVERS[method](target_cost=target_cost, **settings)


def make_oracle(
    rj: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    residual_fn: Callable[[np.ndarray], np.ndarray] | None = None,
    jacobian_fn: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
) -> Oracle:
    """An `Oracle` of float32 residual programs: their results in float64, non-finite costs inf."""

    def evaluate(zz):
        r, j = rj(zz.astype(np.float32))
        r = np.asarray(r, np.float64)
        j = np.asarray(j, np.float64)
        bad = ~np.isfinite(r).all(axis=1) | ~np.isfinite(j).all(axis=(1, 2))
        return r, j, np.where(bad, np.inf, 0.5 * np.sum(np.where(np.isfinite(r), r, 0.0) ** 2, axis=1))

    if residual_fn is None or jacobian_fn is None:
        return Oracle(evaluate)

    def residuals(zz):
        r = np.asarray(residual_fn(zz.astype(np.float32)), np.float64)
        return r, np.where(
            np.isfinite(r).all(axis=1), 0.5 * np.sum(np.where(np.isfinite(r), r, 0.0) ** 2, axis=1), np.inf
        )

    def jacobian(zz, r):
        return np.asarray(jacobian_fn(zz.astype(np.float32), r.astype(np.float32)), np.float64)

    return Oracle(evaluate, residuals, jacobian)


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
    r"""Minimise ``C(z) = 1/2 |r(z)|^2`` from K starts at once with a batched ``rj`` (host loop).

    Runs `make_solver` ``(method, ...)``'s ``update`` until every start is done or ``max_iter``
    iterations; every iteration makes exactly one call of ``rj`` (the trial point's Jacobian is kept
    for the next step when accepted); with ``residual_fn`` and ``jacobian_fn`` (LM and GN) a trial
    point gets only its residual and an accepted one then its Jacobian, as MINPACK's ``lmder`` and
    MuJoCo's ``mujoco.minimize.least_squares`` do.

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
    solver = make_solver(
        method, ftol=ftol, xtol=xtol, gtol=gtol, lam0=lam0, learning_rate=learning_rate, target_cost=target_cost
    )
    t0 = time.perf_counter()
    oracle = make_oracle(rj, residual_fn, jacobian_fn)
    state = solver.init(z0, oracle)
    history = [solver.best_cost(state)]
    it = 0
    for it in range(1, max_iter + 1):
        if state.done.all():
            it -= 1
            break
        state = solver.update(state, oracle)
        history.append(solver.best_cost(state))
        if callback:
            callback(it, history[-1])
    sol = solver.finish(state)
    return SolveTrace(
        z=sol.z,
        cost=sol.cost,
        r=sol.r,
        jac=sol.jac,
        history=history,
        iterations=it,
        evaluations=state.evaluations,
        converged=sol.converged,
        time_s=time.perf_counter() - t0,
        jacobians=state.jacobians,
    )
