"""The LSTM cell, the stacked LSTM over a window, and the ``lstm`` / ``lstm_boa`` force estimators.

Parameters follow PyTorch ``nn.LSTM``: per layer ``w_ih [4H, F]``, ``w_hh [4H, H]``, ``b_ih [4H]``,
``b_hh [4H]`` with the gates stacked in the order (i, f, g, o), so that `jaxglove.interop` ports a
trained ``nn.LSTM`` by renaming keys.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from jaxglove.config import ConfigError
from jaxglove.nn.core import Dense, Model, Uniform, check_positive, dense, dense_spec, sample


class LSTMLayer(NamedTuple):
    """One LSTM layer in PyTorch layout, gates stacked (i, f, g, o).

    Attributes:
      w_ih: input weights, ``[4H, F]``.
      w_hh: recurrent weights, ``[4H, H]``.
      b_ih: input bias, ``[4H]``.
      b_hh: recurrent bias, ``[4H]``.
    """

    w_ih: Float[Array, "4h f"]
    w_hh: Float[Array, "4h h"]
    b_ih: Float[Array, " 4h"]
    b_hh: Float[Array, " 4h"]


class LSTMState(NamedTuple):
    """The carry of an LSTM cell: hidden state ``h [H]`` and cell state ``c [H]``."""

    h: Float[Array, " h"]
    c: Float[Array, " h"]


def lstm_layer_spec(input_size: int, hidden_size: int) -> LSTMLayer:
    """PyTorch ``nn.LSTM`` initialisation: every weight and both biases ``U(-1/sqrt(H), 1/sqrt(H))``."""
    bound = 1.0 / math.sqrt(hidden_size)
    g = 4 * hidden_size
    return LSTMLayer(
        Uniform((g, input_size), bound), Uniform((g, hidden_size), bound), Uniform((g,), bound), Uniform((g,), bound)
    )


def stacked_lstm_spec(input_size: int, hidden_size: int, num_layers: int, extra: int = 0) -> tuple[LSTMLayer, ...]:
    """Specs of ``num_layers`` layers; layer 1 reads ``input_size + extra``, the others ``hidden_size + extra``."""
    sizes = [input_size] + [hidden_size] * (num_layers - 1)
    return tuple(lstm_layer_spec(s + extra, hidden_size) for s in sizes)


def stacked_lstm_init(
    key: Array, input_size: int, hidden_size: int, num_layers: int, extra: int = 0, dtype: Any = None
) -> tuple[LSTMLayer, ...]:
    """Initialises a stacked LSTM like PyTorch ``nn.LSTM`` (see `lstm_layer_spec`).

    Args:
      key: PRNG key.
      input_size: features of the first layer's input, ``F``.
      hidden_size: ``H``.
      num_layers: number of stacked layers.
      extra: features appended to every layer's input (``sata_lstm`` appends ``s_hat``: 1).
      dtype: parameter dtype (default float32, float64 under x64).

    Returns:
      One `LSTMLayer` per layer.
    """
    return sample(key, stacked_lstm_spec(input_size, hidden_size, num_layers, extra), dtype)


def lstm_zero_state(layer: LSTMLayer, dtype: Any = None) -> LSTMState:
    """Zero ``h`` and ``c`` for ``layer`` (PyTorch's default initial state)."""
    h = layer.w_hh.shape[1]
    dtype = layer.w_hh.dtype if dtype is None else dtype
    return LSTMState(jnp.zeros((h,), dtype), jnp.zeros((h,), dtype))


def _lstm_gates(z: Array, c: Array) -> LSTMState:
    i, f, g, o = jnp.split(z, 4)
    c = jax.nn.sigmoid(f) * c + jax.nn.sigmoid(i) * jnp.tanh(g)
    return LSTMState(jax.nn.sigmoid(o) * jnp.tanh(c), c)


def lstm_cell(
    params: LSTMLayer, state: LSTMState, x: Float[Array, " f"]
) -> tuple[LSTMState, Float[Array, " h"]]:
    """One unbatched LSTM step (``jax.vmap`` over a batch, `lstm_layer` scans over time).

    ``i, f, g, o = split(W_ih x_t + b_ih + W_hh h_{t-1} + b_hh)``,
    ``c_t = sigmoid(f) * c_{t-1} + sigmoid(i) * tanh(g)``, ``h_t = sigmoid(o) * tanh(c_t)``.

    Args:
      params: the layer's weights.
      state: ``(h_{t-1}, c_{t-1})``, each ``[H]``.
      x: input ``x_t``, ``[F]``.

    Returns:
      ``(state_t, h_t)``.

    References:
      Hochreiter and Schmidhuber, Long short-term memory, Neural Computation 9(8), 1997; gate order
      and biases as PyTorch ``torch.nn.LSTM``.
    """
    z = params.w_ih @ x + params.b_ih + params.w_hh @ state.h + params.b_hh
    new = _lstm_gates(z, state.c)
    return new, new.h


def lstm_layer(
    params: LSTMLayer, xs: Float[Array, "t f"], state: LSTMState | None = None, unroll: int | bool = 1
) -> tuple[Float[Array, "t h"], LSTMState]:
    """Runs `lstm_cell` over a sequence by ``jax.lax.scan``, the input projection hoisted.

    ``W_ih x_t + b_ih + b_hh`` is one ``[T, F] x [F, 4H]`` matmul for all steps before the scan; the
    scan body does only the recurrent ``h_{t-1} W_hh^T`` matmul (``[B, H] x [H, 4H]`` under ``vmap``,
    ``W_hh^T`` transposed once outside the loop) and the gates.

    Args:
      params: the layer's weights.
      xs: the inputs, ``[T, F]``.
      state: initial state (default zeros).
      unroll: ``jax.lax.scan`` unroll factor.

    Returns:
      ``(hs [T, H], final state)``.
    """
    if state is None:
        state = lstm_zero_state(params, xs.dtype)
    zx = xs @ params.w_ih.T + (params.b_ih + params.b_hh)
    w_hh_t = params.w_hh.T

    def step(carry: LSTMState, z: Array) -> tuple[LSTMState, Array]:
        new = _lstm_gates(z + carry.h @ w_hh_t, carry.c)
        return new, new.h

    final, hs = jax.lax.scan(step, state, zx, unroll=unroll)
    return hs, final


def stacked_lstm(
    params: tuple[LSTMLayer, ...], xs: Float[Array, "t f"], unroll: int | bool = 1
) -> Float[Array, "t h"]:
    """A stacked LSTM (``torch.nn.LSTM(F, H, num_layers)``) over one unbatched sequence.

    Args:
      params: one `LSTMLayer` per layer, as `jaxglove.interop.from_torch_lstm` returns.
      xs: the sequence, ``[T, F]``.
      unroll: ``jax.lax.scan`` unroll factor.

    Returns:
      Hidden states of the top layer, ``[T, H]``, from a zero initial state.

    Examples:
      >>> import jax, jax.numpy as jnp
      >>> from jaxglove.nn import stacked_lstm, stacked_lstm_init
      >>> params = stacked_lstm_init(jax.random.key(0), 7, 16, 2)
      >>> stacked_lstm(params, jnp.ones((40, 7))).shape
      (40, 16)
    """
    for layer in params:
        xs, _ = lstm_layer(layer, xs, unroll=unroll)
    return xs


class LSTMRegressor(NamedTuple):
    """Parameters of a stacked LSTM with a fully connected head on its last hidden state."""

    lstm: tuple[LSTMLayer, ...]
    head: Dense


def lstm_regressor_spec(num_features: int, hidden_size: int, num_layers: int, num_outputs: int) -> LSTMRegressor:
    """Spec of an `LSTMRegressor` (PyTorch initialisation for the LSTM and the head)."""
    return LSTMRegressor(
        stacked_lstm_spec(num_features, hidden_size, num_layers), dense_spec(hidden_size, num_outputs)
    )


def lstm_regressor(params: LSTMRegressor, xs: Float[Array, "t f"], unroll: int | bool = 1) -> Array:
    """``FC(h^top_T)``: the head applied to the top layer's hidden state at the last step."""
    return dense(params.head, stacked_lstm(params.lstm, xs, unroll)[-1])


@dataclasses.dataclass(frozen=True)
class LSTMConfig:
    """Hyperparameters of ``lstm``: the SATA paper's 2-layer LSTM baseline.

    The BT paper's plain LSTM is ``get_model("lstm", num_layers=3, hidden_size=128, num_features=6)``.

    Attributes:
      num_features: input channels per step, ``F`` (SATA: 7).
      window: time steps per window, ``T``.
      hidden_size: LSTM units per layer, ``H``.
      num_layers: stacked LSTM layers.
      targets: target channels; the head has ``len(targets)`` outputs.
      unroll: ``jax.lax.scan`` unroll factor (a speed knob; results are identical).
    """

    num_features: int = 7
    window: int = 40
    hidden_size: int = 100
    num_layers: int = 2
    targets: tuple[str, ...] = ("force",)
    unroll: int = 1


@dataclasses.dataclass(frozen=True)
class LSTMBoAConfig(LSTMConfig):
    """Hyperparameters of ``lstm_boa``: the BT paper's 3 x 128 LSTM on all 8 inputs, bending included."""

    num_features: int = 8
    window: int = 40
    hidden_size: int = 128
    num_layers: int = 3


def build_lstm(cfg: LSTMConfig, name: str = "lstm") -> Model:
    """Builds the ``lstm`` (or ``lstm_boa``) `Model` from its config."""
    check_positive(cfg, "num_features", "window", "hidden_size", "num_layers", "unroll")

    spec = lstm_regressor_spec(cfg.num_features, cfg.hidden_size, cfg.num_layers, len(cfg.targets))

    def init(key: Array) -> LSTMRegressor:
        return sample(key, spec)

    def apply(params: LSTMRegressor, x: Float[Array, "t f"]) -> Float[Array, " y"]:
        return lstm_regressor(params, x, cfg.unroll)

    if not cfg.targets:
        raise ConfigError("model.targets: must name at least one target")
    return Model(
        name=name,
        config=cfg,
        targets=tuple(cfg.targets),
        loss_weights=(1.0,) * len(cfg.targets),
        init=init,
        apply=apply,
        predict=apply,
    )


def build_lstm_boa(cfg: LSTMBoAConfig) -> Model:
    """Builds ``lstm_boa``: `build_lstm` with the BT paper's LSTM+BoA defaults."""
    return build_lstm(cfg, "lstm_boa")
