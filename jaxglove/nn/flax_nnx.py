"""flax.nnx wrappers of the gradient-trained estimators.

Each module holds the pure-function params of its `Model` as a pytree of ``nnx.Param`` and calls the
pure ``apply`` in ``__call__``, so that nnx users (``nnx.Optimizer``, ``nnx.jit``) get exactly the
functions of `jaxglove.nn`. ``__call__`` is unbatched like ``apply``; use ``nnx.vmap`` or
``jax.vmap`` over ``x`` for a batch.

Examples:
  >>> import jax.numpy as jnp
  >>> from flax import nnx
  >>> from jaxglove.nn.flax_nnx import LSTM
  >>> net = LSTM(rngs=nnx.Rngs(0), hidden_size=16, window=10)
  >>> net(jnp.zeros((10, 7))).shape
  (1,)
"""

from __future__ import annotations

from typing import Any

import jax
from flax import nnx

from jaxglove.nn.core import Model
from jaxglove.nn.registry import get_model


def _is_variable(v: Any) -> bool:
    return isinstance(v, nnx.Variable)


class Estimator(nnx.Module):
    """A `Model` as an nnx module: ``params`` is the model's params pytree with ``nnx.Param`` leaves.

    Args:
      name: model name (subclasses fix it).
      rngs: ``nnx.Rngs``; ``rngs.params()`` seeds ``model.init``.
      params: pure params to wrap instead of a fresh ``init`` (e.g. from `jaxglove.interop`).
      **overrides: config overrides passed to `get_model`.
    """

    model_name: str = ""

    def __init__(self, name: str | None = None, *, rngs: nnx.Rngs | None = None, params: Any = None, **overrides: Any):
        self.model: Model = get_model(name or self.model_name, **overrides)
        if params is None:
            if rngs is None:
                raise TypeError("pass rngs=nnx.Rngs(seed) or params=...")
            params = self.model.init(rngs.params())
        self.params = nnx.data(jax.tree.map(nnx.Param, params))

    def pure_params(self) -> Any:
        """The current params as the plain pytree that ``self.model.apply`` takes."""
        return jax.tree.map(lambda v: v[...], self.params, is_leaf=_is_variable)

    def __call__(self, x: jax.Array) -> Any:
        """``self.model.apply(params, x)`` for one window ``x [T, F]``."""
        return self.model.apply(self.pure_params(), x)

    def predict(self, x: jax.Array) -> jax.Array:
        """``self.model.predict(params, x)``: the outputs as one vector in target order."""
        return self.model.predict(self.pure_params(), x)


class LSTM(Estimator):
    """``lstm`` as an nnx module."""

    model_name = "lstm"


class LSTMStiffness(Estimator):
    """``lstm_stiffness`` as an nnx module; ``__call__`` returns ``ForceStiffness``."""

    model_name = "lstm_stiffness"


class SATALSTM(Estimator):
    """``sata_lstm`` as an nnx module; ``__call__`` returns ``ForceStiffness``."""

    model_name = "sata_lstm"


class FC(Estimator):
    """``fc`` as an nnx module."""

    model_name = "fc"


class BTLSTM(Estimator):
    """``bt_lstm`` as an nnx module."""

    model_name = "bt_lstm"


class LSTMBoA(Estimator):
    """``lstm_boa`` as an nnx module."""

    model_name = "lstm_boa"


class SGPN(Estimator):
    """``sgpn`` as an nnx module (``x [1, 5] -> [78]``)."""

    model_name = "sgpn"


MODULES: dict[str, type[Estimator]] = {
    cls.model_name: cls for cls in (LSTM, LSTMStiffness, SATALSTM, FC, BTLSTM, LSTMBoA, SGPN)
}
