"""The `Model` record every estimator is built as, and the dense layer the estimators share.

See ``docs/CONTRACTS.md`` (Estimators) for the contract that training, evaluation and export rely on.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from typing import Any, NamedTuple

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

    force: Float[Array, 1]
    stiffness: Float[Array, 1]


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


@dataclasses.dataclass(frozen=True)
class Uniform:
    """Spec of a parameter array drawn from ``U(-bound, bound)`` (a leaf of a params spec)."""

    shape: tuple[int, ...]
    bound: float


@dataclasses.dataclass(frozen=True)
class Const:
    """Spec of a parameter array filled with ``value`` (a leaf of a params spec)."""

    shape: tuple[int, ...]
    value: float


@functools.partial(jax.jit, static_argnums=(1, 2))
def _sample(key: Array, spec: Any, dtype: Any) -> Any:
    leaves, treedef = jax.tree.flatten(spec)
    sizes = [math.prod(leaf.shape) if isinstance(leaf, Uniform) else 0 for leaf in leaves]
    u = jax.random.uniform(key, (max(sum(sizes), 1),), dtype, -1.0, 1.0)
    out, start = [], 0
    for leaf, n in zip(leaves, sizes):
        if isinstance(leaf, Uniform):
            out.append(u[start : start + n].reshape(leaf.shape) * jnp.asarray(leaf.bound, dtype))
        else:
            out.append(jnp.full(leaf.shape, leaf.value, dtype))
        start += n
    return jax.tree.unflatten(treedef, out)


def sample(key: Array, spec: Any, dtype: Any = None) -> Any:
    """Draws params from a spec pytree whose leaves are `Uniform` and `Const`.

    All `Uniform` leaves come from one ``jax.random.uniform`` draw (sliced and scaled), so that
    initialising a model compiles one random kernel instead of one per array.

    Args:
      key: PRNG key.
      spec: pytree (NamedTuples, tuples) with `Uniform` / `Const` leaves.
      dtype: parameter dtype (default: `default_float`).

    Returns:
      The params: ``spec`` with each leaf replaced by an array.
    """
    return _sample(key, spec, default_float() if dtype is None else jnp.dtype(dtype))


def dense_spec(in_size: int, out_size: int) -> Dense:
    """PyTorch ``nn.Linear`` initialisation: weight and bias ``U(-1/sqrt(in), 1/sqrt(in))``."""
    bound = 1.0 / math.sqrt(in_size)
    return Dense(Uniform((out_size, in_size), bound), Uniform((out_size,), bound))


def dense_init(key: Array, in_size: int, out_size: int, dtype: Any = None) -> Dense:
    """Initialises a `Dense` layer like PyTorch ``nn.Linear`` (see `dense_spec`)."""
    return sample(key, dense_spec(in_size, out_size), dtype)


def dense(params: Dense, x: Float[Array, " inp"]) -> Float[Array, " out"]:
    """Applies a `Dense` layer to one unbatched vector ``x [in] -> [out]``."""
    return params.w @ x + params.b


def mlp(layers: tuple[Dense, ...], x: Float[Array, " inp"]) -> Float[Array, " out"]:
    """Dense layers with ReLU between them (none after the last)."""
    for layer in layers[:-1]:
        x = jax.nn.relu(dense(layer, x))
    return dense(layers[-1], x)


def mlp_spec(sizes: tuple[int, ...]) -> tuple[Dense, ...]:
    """`dense_spec` for each consecutive pair of ``sizes`` (input first, output last)."""
    return tuple(dense_spec(a, b) for a, b in zip(sizes[:-1], sizes[1:]))


def mlp_init(key: Array, sizes: tuple[int, ...], dtype: Any = None) -> tuple[Dense, ...]:
    """Initialises the layers of `mlp` like PyTorch ``nn.Linear``."""
    return sample(key, mlp_spec(sizes), dtype)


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


def check_choice(cfg: Any, name: str, choices: tuple[str, ...]) -> None:
    """Raises `ConfigError` if field ``name`` of ``cfg`` is not one of ``choices``."""
    value = getattr(cfg, name)
    if value not in choices:
        raise ConfigError(f"model.{name}: must be one of {', '.join(map(repr, choices))}, got {value!r}")
