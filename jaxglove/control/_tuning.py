"""Differentiable tuning of the PID gains by gradient through the closed-loop rollout.

The glove model has no constraint rows (MuJoCo contacts and limits are off, see
`jaxglove.plant.glove`), so reverse mode works through the rollout; `tune_gains` takes ``jax.grad``
(or ``jax.jacfwd``) of a smooth loss (`control_loss`: integrated squared error after the first
``settle_s``, a softplus overshoot penalty and a small command-rate penalty) over log-gains and
optimises it with optax Adam.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxglove.control._loop import LoopSpec, closed_loop
from jaxglove.control._pid import PIDGains
from jaxglove.errors import JaxgloveError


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
