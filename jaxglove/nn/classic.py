"""The fitted baselines of the SATA paper: linear regression (``lr``) and random forest (``rf``).

Both work on the flattened window ``x.reshape(T * F)`` and are *fitted*, not trained by gradient:
their `Model` has ``trainable=False`` and a ``fit(x [N, T, F], y [N, Y]) -> params``. ``lr`` is
solved in closed form in JAX and its ``apply`` is jit-able and vmappable; ``rf`` is scikit-learn's
``RandomForestRegressor`` on host numpy, and its ``apply`` is neither jit-able nor differentiable.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxglove.config import ConfigError
from jaxglove.errors import JaxgloveError
from jaxglove.nn.core import Const, Dense, Model, check_positive, default_float, dense, sample


@dataclasses.dataclass(frozen=True)
class LRConfig:
    """Hyperparameters of ``lr``: least squares with a bias on the flattened window.

    Attributes:
      num_features: input channels per step, ``F``.
      window: time steps per window, ``T``.
      ridge: Tikhonov term ``lambda`` of ``mean_i ||y_i - W x_i - b||^2 + lambda ||W||^2`` (the bias
        is not penalised); a small value only conditions the solve of the strongly collinear
        flattened windows.
      targets: target channels.
    """

    num_features: int = 7
    window: int = 40
    ridge: float = 1e-6
    targets: tuple[str, ...] = ("force",)


@functools.partial(jax.jit, static_argnames="ridge")
def lstsq_fit(x: Float[Array, "n d"], y: Float[Array, "n y"], ridge: float = 0.0) -> Dense:
    """Closed-form ridge least squares with an unpenalised bias.

    Solves ``min_{W, b} mean_i ||y_i - W x_i - b||^2 + ridge ||W||^2`` by centring ``x`` and ``y``
    and a least-squares solve (SVD, minimum norm if rank deficient) of the ridge-augmented system
    ``[X_c; sqrt(ridge N) I] W^T = [Y_c; 0]``; ``b = mean(y) - W mean(x)``.

    Args:
      x: inputs, ``[N, D]``.
      y: targets, ``[N, Y]``.
      ridge: ``lambda >= 0``.

    Returns:
      `Dense` with ``w [Y, D]`` and ``b [Y]``.
    """
    n, d = x.shape
    mx, my = jnp.mean(x, 0), jnp.mean(y, 0)
    a, rhs = x - mx, y - my
    if ridge > 0:
        a = jnp.concatenate([a, jnp.sqrt(ridge * n) * jnp.eye(d, dtype=x.dtype)])
        rhs = jnp.concatenate([rhs, jnp.zeros((d, y.shape[1]), y.dtype)])
    w, *_ = jnp.linalg.lstsq(a, rhs)
    return Dense(w.T, my - mx @ w)


def build_lr(cfg: LRConfig) -> Model:
    """Builds the ``lr`` `Model`; ``init`` gives zero weights, ``fit`` the least-squares solution.

    References:
      SATA-LSTM paper, section IV (LR baseline).
    """
    check_positive(cfg, "num_features", "window")
    if cfg.ridge < 0:
        raise ConfigError(f"model.ridge: must be >= 0, got {cfg.ridge}")
    if not cfg.targets:
        raise ConfigError("model.targets: must name at least one target")
    d, k = cfg.num_features * cfg.window, len(cfg.targets)

    spec = Dense(Const((k, d), 0.0), Const((k,), 0.0))

    def init(key: Array) -> Dense:
        return sample(key, spec)

    def fit(x: Any, y: Any) -> Dense:
        x = jnp.asarray(x, default_float())
        y = jnp.asarray(y, default_float()).reshape(x.shape[0], -1)
        if x.shape[1:] != (cfg.window, cfg.num_features) or y.shape[1] != k:
            raise JaxgloveError(
                f"lr.fit: expected x [N, {cfg.window}, {cfg.num_features}] and y [N, {k}], "
                f"got {tuple(x.shape)} and {tuple(y.shape)}"
            )
        return lstsq_fit(x.reshape(x.shape[0], -1), y, ridge=cfg.ridge)

    def apply(params: Dense, x: Float[Array, "t f"]) -> Float[Array, " y"]:
        return dense(params, x.reshape(-1))

    return Model("lr", cfg, tuple(cfg.targets), (1.0,) * k, init, apply, apply, trainable=False, fit=fit)


@dataclasses.dataclass(frozen=True)
class RFConfig:
    """Hyperparameters of ``rf``: scikit-learn ``RandomForestRegressor`` on the flattened window.

    The SATA paper gives no forest settings; these are scikit-learn's defaults.

    Attributes:
      num_features: input channels per step, ``F``.
      window: time steps per window, ``T``.
      n_estimators: trees.
      max_depth: maximum tree depth (``None``: unlimited).
      min_samples_leaf: minimum samples per leaf.
      max_features: fraction of features tried per split.
      seed: ``random_state`` of the forest.
      n_jobs: worker processes for fit and predict.
      targets: target channels.
    """

    num_features: int = 7
    window: int = 40
    n_estimators: int = 100
    max_depth: int | None = None
    min_samples_leaf: int = 1
    max_features: float = 1.0
    seed: int = 0
    n_jobs: int = 1
    targets: tuple[str, ...] = ("force",)


def build_rf(cfg: RFConfig) -> Model:
    """Builds the ``rf`` `Model` (host numpy, not jit-able).

    ``init(key)`` returns an unfitted forest, ``fit(x, y)`` the fitted ``RandomForestRegressor``, which
    is the model's params. ``apply(params, x)`` takes one window ``[T, F]`` (returns ``[Y]``) or a
    batch ``[N, T, F]`` (returns ``[N, Y]``) as numpy or jax arrays and returns numpy.

    References:
      SATA-LSTM paper, section IV (RF baseline).
    """
    check_positive(cfg, "num_features", "window", "n_estimators", "min_samples_leaf")
    if cfg.max_depth is not None and cfg.max_depth < 1:
        raise ConfigError(f"model.max_depth: must be >= 1, got {cfg.max_depth}")
    if not 0 < cfg.max_features <= 1:
        raise ConfigError(f"model.max_features: must be in (0, 1], got {cfg.max_features}")
    if not cfg.targets:
        raise ConfigError("model.targets: must name at least one target")
    k = len(cfg.targets)

    def init(key: Array) -> Any:
        from sklearn.ensemble import RandomForestRegressor

        del key
        return RandomForestRegressor(
            n_estimators=cfg.n_estimators,
            max_depth=cfg.max_depth,
            min_samples_leaf=cfg.min_samples_leaf,
            max_features=cfg.max_features,
            random_state=cfg.seed,
            n_jobs=cfg.n_jobs,
        )

    def fit(x: Any, y: Any) -> Any:
        x = np.asarray(x)
        y = np.asarray(y).reshape(x.shape[0], -1)
        if x.shape[1:] != (cfg.window, cfg.num_features) or y.shape[1] != k:
            raise JaxgloveError(
                f"rf.fit: expected x [N, {cfg.window}, {cfg.num_features}] and y [N, {k}], got {x.shape} and {y.shape}"
            )
        est = init(None)
        est.fit(x.reshape(x.shape[0], -1), y[:, 0] if k == 1 else y)
        return est

    def apply(params: Any, x: Any) -> np.ndarray:
        if not hasattr(params, "estimators_"):
            raise JaxgloveError("rf: the forest is not fitted; call model.fit(x, y) first")
        x = np.asarray(x)
        batched = x.ndim == 3
        flat = x.reshape(x.shape[0] if batched else 1, -1)
        out = np.asarray(params.predict(flat)).reshape(flat.shape[0], k)
        if np.issubdtype(x.dtype, np.floating):
            out = out.astype(x.dtype)
        return out if batched else out[0]

    return Model("rf", cfg, tuple(cfg.targets), (1.0,) * k, init, apply, apply, trainable=False, fit=fit)
