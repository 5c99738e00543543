"""The `Model` record every estimator is built as, and the dense layer the estimators share.

See ``docs/CONTRACTS.md`` (Estimators) for the contract that training, evaluation and export rely on.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from jaxglove.config import ConfigError

Params = Any


@dataclasses.dataclass(frozen=True)
class Model:
    """An estimator: pure ``init``/``apply`` functions and the facts training needs about them.

    Attributes:
      name: registry name (``"lstm"``, ``"sata_lstm"``, ...).
      config: the frozen hyperparameter dataclass the model was built from.
      targets: dataset target channels that ``predict`` returns, in order.
      loss_weights: one weight per target; the training loss is
        ``mean_batch sum_j w_j (pred_j - y_j)^2``.
      init: ``init(key) -> params``, a plain pytree.
      apply: ``apply(params, x [T, F]) -> y``, unbatched (``jax.vmap`` over a batch); force models
        return ``[num_outputs]``, ``sata_lstm`` and ``lstm_stiffness`` a `ForceStiffness`.
      predict: ``predict(params, x [T, F]) -> y [len(targets)]``, the outputs as one vector.
      trainable: ``False`` for ``lr`` and ``rf``, which are fitted in closed form / by scikit-learn.
      fit: for ``lr`` and ``rf``: ``fit(x [N, T, F], y [N, Y]) -> params``.
    """

    name: str
    config: Any
    targets: tuple[str, ...]
    loss_weights: tuple[float, ...]
    init: Callable[[Array], Params]
    apply: Callable[[Params, Array], Any]
    predict: Callable[[Params, Array], Array]
    trainable: bool = True
    fit: Callable[[Any, Any], Params] | None = None


class ForceStiffness(NamedTuple):
    """Outputs of the stiffness-aware models, in normalised target units.

    Attributes:
      force: fingertip force at the window's last step, ``[1]``.
      stiffness: estimated object stiffness ``s_hat``, ``[1]``.
    """

    force: Float[Array, "1"]
    stiffness: Float[Array, "1"]


class Dense(NamedTuple):
    """A fully connected layer in PyTorch ``nn.Linear`` layout: ``y = w @ x + b``.

    Attributes:
      w: weight, ``[out, in]``.
      b: bias, ``[out]``.
    """

    w: Float[Array, "out inp"]
    b: Float[Array, " out"]


def default_float() -> Any:
    """float32, or float64 when ``jax_enable_x64`` is on."""
    return jnp.asarray(0.0).dtype


def uniform(key: Array, shape: tuple[int, ...], bound: float, dtype: Any = None) -> Array:
    """Samples ``U(-bound, bound)`` in ``dtype`` (default: `default_float`)."""
    dtype = default_float() if dtype is None else dtype
    return jax.random.uniform(key, shape, dtype, -bound, bound)


def dense_init(key: Array, in_size: int, out_size: int, dtype: Any = None) -> Dense:
    """PyTorch ``nn.Linear`` initialisation: weight and bias ``U(-1/sqrt(in), 1/sqrt(in))``."""
    kw, kb = jax.random.split(key)
    bound = 1.0 / math.sqrt(in_size)
    return Dense(uniform(kw, (out_size, in_size), bound, dtype), uniform(kb, (out_size,), bound, dtype))


def dense(params: Dense, x: Float[Array, " inp"]) -> Float[Array, " out"]:
    """Applies a `Dense` layer to one unbatched vector ``x [in] -> [out]``."""
    return params.w @ x + params.b


def mlp(layers: tuple[Dense, ...], x: Float[Array, " inp"]) -> Float[Array, " out"]:
    """Dense layers with ReLU between them (none after the last)."""
    for layer in layers[:-1]:
        x = jax.nn.relu(dense(layer, x))
    return dense(layers[-1], x)


def mlp_init(key: Array, sizes: tuple[int, ...], dtype: Any = None) -> tuple[Dense, ...]:
    """`dense_init` for each consecutive pair of ``sizes`` (input first, output last)."""
    keys = jax.random.split(key, len(sizes) - 1)
    return tuple(dense_init(k, a, b, dtype) for k, a, b in zip(keys, sizes[:-1], sizes[1:]))


def num_params(params: Params) -> int:
    """Number of scalars in the array leaves of ``params`` (0 for a fitted scikit-learn estimator)."""
    return int(sum(getattr(leaf, "size", 0) for leaf in jax.tree.leaves(params) if hasattr(leaf, "shape")))


def check_positive(cfg: Any, *names: str) -> None:
    """Raises `ConfigError` naming the first field of ``cfg`` in ``names`` that is not >= 1."""
    for name in names:
        value = getattr(cfg, name)
        if isinstance(value, tuple):
            bad = any(v < 1 for v in value)
        else:
            bad = value < 1
        if bad:
            raise ConfigError(f"model.{name}: must be >= 1, got {value!r}")
