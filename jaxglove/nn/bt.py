"""BT-LSTM: the LSTM with a bending time-gradient residual (the BT paper, section III.C.2)."""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from jaxglove.config import ConfigError
from jaxglove.nn.core import Const, Dense, Model, check_choice, check_positive, dense, dense_spec, sample
from jaxglove.nn.lstm import SCHEDULES, LSTMState, lstm_layer_spec, wavefront_system


class BTLSTMLayer(NamedTuple):
    """One BT-LSTM layer: LSTM weights in PyTorch layout (gates i, f, g, o) and the power ``rho``.

    Attributes:
      w_ih: input weights, ``[4H, F]``.
      w_hh: recurrent weights, ``[4H, H]``.
      b_ih: input bias, ``[4H]``.
      b_hh: recurrent bias, ``[4H]``.
      rho_raw: unconstrained scalar; ``rho = softplus(rho_raw) > 0``.
    """

    w_ih: Float[Array, "4h f"]
    w_hh: Float[Array, "4h h"]
    b_ih: Float[Array, " 4h"]
    b_hh: Float[Array, " 4h"]
    rho_raw: Float[Array, ""]


def rho(layer: BTLSTMLayer) -> Float[Array, ""]:
    """The layer's power ``rho = softplus(rho_raw)``, positive for every ``rho_raw``."""
    return jax.nn.softplus(layer.rho_raw)


def rho_to_raw(value: float) -> float:
    """Inverse of softplus: the ``rho_raw`` for which `rho` equals ``value`` (> 0)."""
    return float(value + math.log(-math.expm1(-value)))


def bending_gradient(x: Float[Array, "t f"], bending_index: int = 6) -> Float[Array, " t"]:
    """The base of the BT term: ``g_t = grad x_t^(7) * t_i / T`` for ``t_i = 1..T``.

    ``grad x_t = x_t - x_{t-1}`` with ``grad x_1 = 0``; ``T`` is the window length ``x.shape[0]``.

    Args:
      x: the window, ``[T, F]``.
      bending_index: column of the flexion sheath bending angle (0-based; the paper's 7th input).

    Returns:
      ``g``, ``[T]``.
    """
    b = x[:, bending_index]
    grad = jnp.concatenate([jnp.zeros_like(b[:1]), b[1:] - b[:-1]])
    t = x.shape[0]
    return grad * jnp.arange(1, t + 1, dtype=x.dtype) / t


def bending_term(g: Float[Array, ...], rho: Float[Array, ""], eps: float = 1e-3) -> Float[Array, ...]:
    """The BT term ``BT = g^rho``, made real and smooth for negative ``g``.

    The paper's ``(grad x_t^(7) * t_i / T)^rho`` is undefined for a negative base and a non-integer
    ``rho``. This computes the sign-preserving smooth power

        ``BT = g * (g^2 + eps^2)^((rho - 1) / 2)``,

    which equals ``sign(g) |g|^rho`` up to ``O(eps^2 / g^2)``, is exactly ``g`` for ``rho = 1``,
    is 0 at ``g = 0``, odd in ``g``, and infinitely differentiable in ``g`` and ``rho`` (the base
    ``g^2 + eps^2`` is at least ``eps^2 > 0``); ``dBT/dg`` at 0 is ``eps^(rho - 1)``.

    Args:
      g: the base `bending_gradient`, any shape.
      rho: the positive power.
      eps: smoothing scale, in the units of ``g`` (normalised bending angle).

    Returns:
      ``BT``, the shape of ``g``.

    References:
      BT-LSTM: "Learning-Based Fingertip Force Estimation for Soft Wearable Hand Robot With
      Tendon-Sheath Mechanism", section III.C.2.
    """
    return g * (g * g + eps * eps) ** ((rho - 1) / 2)


def _bt_gates(z: Array, bt: Array, c_prev: Array) -> LSTMState:
    i, f, g, o = jnp.split(z, 4)
    c1 = jax.nn.sigmoid(f) * c_prev + jax.nn.sigmoid(i) * jnp.tanh(g)
    h1 = jax.nn.sigmoid(o) * jnp.tanh(c1)
    return LSTMState(h1 + bt * c_prev, c1 + bt * c_prev)


def bt_lstm_cell(
    params: BTLSTMLayer, state: LSTMState, x: Float[Array, " f"], bt: Float[Array, ""]
) -> tuple[LSTMState, Float[Array, " h"]]:
    """One unbatched BT-LSTM step.

    ``f_t = sig(W_f x_t + U_f h_{t-1} + b_f)``, ``i_t = sig(W_i x_t + U_i h_{t-1} + b_i)``,
    ``o_t = sig(W_o x_t + U_o h_{t-1} + b_o)``,
    ``c'_t = f_t * c_{t-1} + i_t * tanh(W_c x_t + U_c h_{t-1} + b_c)``,
    ``h'_t = o_t * tanh(c'_t)``,
    ``c_t = c'_t + BT * c_{t-1}``, ``h_t = h'_t + BT * c_{t-1}``.

    Two readings of the paper's text: its candidate line reuses ``W_o, U_o, b_o``; this uses separate
    candidate weights ``W_c, U_c, b_c`` as in a standard LSTM (the ``g`` block of PyTorch's fused
    gates, each bias the sum of PyTorch's two). The paper writes ``h'_t = o_t * tanh(c_t)``; this uses
    ``c'_t``, the LSTM cell before the residual, so that ``h'_t`` is the plain LSTM output and the BT
    residual enters ``h_t`` once.

    Args:
      params: the layer's weights.
      state: ``(h_{t-1}, c_{t-1})``, each ``[H]``.
      x: input ``x_t``, ``[F]``.
      bt: the scalar BT term of this step (`bending_term`).

    Returns:
      ``(state_t, h_t)``.

    References:
      BT-LSTM: "Learning-Based Fingertip Force Estimation for Soft Wearable Hand Robot With
      Tendon-Sheath Mechanism", section III.C.2.
    """
    z = params.w_ih @ x + params.b_ih + params.w_hh @ state.h + params.b_hh
    new = _bt_gates(z, bt, state.c)
    return new, new.h


def bt_lstm_layer(
    params: BTLSTMLayer,
    xs: Float[Array, "t f"],
    g: Float[Array, " t"],
    eps: float = 1e-3,
    unroll: int | bool = 1,
) -> Float[Array, "t h"]:
    """Runs `bt_lstm_cell` over a sequence by ``jax.lax.scan``, the input projection hoisted.

    Args:
      params: the layer's weights.
      xs: the layer's inputs, ``[T, F]``.
      g: the BT base of each step, ``[T]`` (`bending_gradient` of the model's input window).
      eps: `bending_term` smoothing.
      unroll: ``jax.lax.scan`` unroll factor.

    Returns:
      Hidden states ``[T, H]`` from a zero initial state.
    """
    zx = xs @ params.w_ih.T + (params.b_ih + params.b_hh)
    return _bt_recurrence(params.w_hh, zx, bending_term(g, rho(params), eps)[:, None], unroll)


def _bt_recurrence(w_hh: Array, zx: Array, bts: Array, unroll: int | bool) -> Array:
    """``hs [T, H]`` of the BT-LSTM recurrence from the zero state; ``bts [T, 1]`` or one per unit ``[T, H]``."""
    zero = jnp.zeros((w_hh.shape[1],), zx.dtype)
    w_hh_t = w_hh.T

    def step(carry: LSTMState, inp: tuple[Array, Array]) -> tuple[LSTMState, Array]:
        z, bt = inp
        new = _bt_gates(z + carry.h @ w_hh_t, bt, carry.c)
        return new, new.h

    _, hs = jax.lax.scan(step, LSTMState(zero, zero), (zx, bts), unroll=unroll)
    return hs


class BTLSTMParams(NamedTuple):
    """Parameters of ``bt_lstm``: the BT-LSTM layers and the FC head on the last hidden state."""

    layers: tuple[BTLSTMLayer, ...]
    head: Dense


@dataclasses.dataclass(frozen=True)
class BTLSTMConfig:
    """Hyperparameters of ``bt_lstm`` (the BT paper, section III.C.3).

    Attributes:
      num_features: input channels per step, ``F`` (8: states, command, position, tensions, bendings).
      window: time steps per window, ``T``.
      hidden_size: units per layer.
      num_layers: stacked BT-LSTM layers (each gets the same BT term from the input window).
      bending_index: 0-based input column of the flexion sheath bending angle (the paper's 7th).
      rho_init: initial power ``rho`` of every layer (1: BT is linear in the bending gradient).
      eps: `bending_term` smoothing scale (normalised bending units).
      targets: target channels; the head has ``len(targets)`` outputs.
      unroll: ``jax.lax.scan`` unroll factor.
      schedule: ``"layers"`` or ``"wavefront"`` (`jaxglove.nn.lstm.SCHEDULES`, see `bt_lstm`).
    """

    num_features: int = 8
    window: int = 40
    hidden_size: int = 128
    num_layers: int = 3
    bending_index: int = 6
    rho_init: float = 1.0
    eps: float = 1e-3
    targets: tuple[str, ...] = ("force",)
    unroll: int = 1
    schedule: str = "layers"


def bt_lstm(
    params: BTLSTMParams,
    x: Float[Array, "t f"],
    bending_index: int = 6,
    eps: float = 1e-3,
    unroll: int | bool = 1,
    schedule: str = "layers",
) -> Float[Array, " y"]:
    """BT-LSTM on one unbatched window: stacked BT-LSTM layers, FC on the last hidden state.

    The ``"wavefront"`` schedule runs the ``L`` layers as one BT-LSTM recurrence of width ``L H``
    over ``T + L - 1`` steps, the weights and inputs of `jaxglove.nn.lstm.wavefront_lstm`
    (`jaxglove.nn.lstm.wavefront_system`) and a BT term per unit: layer ``l``'s ``BT^l_t`` in its
    block at step ``t + l - 1``, 0 elsewhere (its ``c_{t-1}`` is 0 there).

    Args:
      params: `BTLSTMParams`.
      x: the window, ``[T, F]``.
      bending_index: column of the flexion bending angle.
      eps: `bending_term` smoothing.
      unroll: ``jax.lax.scan`` unroll factor.
      schedule: ``"layers"`` (`bt_lstm_layer` per layer) or ``"wavefront"``.

    Returns:
      The force, ``[num_outputs]``.

    References:
      BT-LSTM paper, section III.C, Fig. 4.
    """
    g = bending_gradient(x, bending_index)
    if schedule == "wavefront":
        n, h = len(params.layers), params.layers[0].w_hh.shape[1]
        w, zx = wavefront_system(params.layers, x, None)
        bts = jnp.stack(
            [jnp.pad(bending_term(g, rho(layer), eps), (l, n - 1 - l)) for l, layer in enumerate(params.layers)], 1
        )
        return dense(params.head, _bt_recurrence(w, zx, jnp.repeat(bts, h, 1), unroll)[-1, (n - 1) * h :])
    if schedule != "layers":
        raise ValueError(f"schedule must be one of {SCHEDULES}, got {schedule!r}")
    hs = x
    for layer in params.layers:
        hs = bt_lstm_layer(layer, hs, g, eps, unroll)
    return dense(params.head, hs[-1])


def bt_lstm_spec(cfg: BTLSTMConfig) -> BTLSTMParams:
    """PyTorch LSTM initialisation for the gates, ``rho = rho_init``, PyTorch ``nn.Linear`` head."""
    sizes = [cfg.num_features] + [cfg.hidden_size] * (cfg.num_layers - 1)
    raw = Const((), rho_to_raw(cfg.rho_init))
    layers = tuple(BTLSTMLayer(*lstm_layer_spec(s, cfg.hidden_size), raw) for s in sizes)
    return BTLSTMParams(layers, dense_spec(cfg.hidden_size, len(cfg.targets)))


def build_bt_lstm(cfg: BTLSTMConfig) -> Model:
    """Builds the ``bt_lstm`` `Model`."""
    check_positive(cfg, "num_features", "window", "hidden_size", "num_layers", "unroll")
    check_choice(cfg, "schedule", SCHEDULES)
    if not 0 <= cfg.bending_index < cfg.num_features:
        raise ConfigError(f"model.bending_index: {cfg.bending_index} is not a column of {cfg.num_features} inputs")
    if not cfg.rho_init > 0:
        raise ConfigError(f"model.rho_init: must be > 0, got {cfg.rho_init}")
    if not cfg.eps > 0:
        raise ConfigError(f"model.eps: must be > 0, got {cfg.eps}")
    if not cfg.targets:
        raise ConfigError("model.targets: must name at least one target")

    spec = bt_lstm_spec(cfg)

    def init(key: Array) -> BTLSTMParams:
        return sample(key, spec)

    def apply(params: BTLSTMParams, x: Float[Array, "t f"]) -> Float[Array, " y"]:
        return bt_lstm(params, x, cfg.bending_index, cfg.eps, cfg.unroll, cfg.schedule)

    return Model("bt_lstm", cfg, tuple(cfg.targets), (1.0,) * len(cfg.targets), init, apply, apply)
