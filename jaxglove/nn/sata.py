"""SATA-LSTM and the LSTM+Stiffness prototype (the SATA paper, section III.C and section IV).

Both estimate the object's stiffness ``s_hat`` from the window with a 2 x 100 LSTM + FC, and feed it
to a force LSTM; both are trained on the joint loss of eq. (3) (`joint_loss`), gradients of the force
error flowing into the stiffness model as well (the paper trains the two "simultaneously").
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax.numpy as jnp
from jaxtyping import Array, Float

from jaxglove.nn.attention import TemporalAttention, temporal_attention, temporal_attention_spec
from jaxglove.nn.core import Dense, ForceStiffness, Model, check_choice, check_positive, dense, dense_spec, sample
from jaxglove.nn.lstm import (
    SCHEDULES,
    LSTMLayer,
    LSTMRegressor,
    append_constant,
    lstm_regressor,
    lstm_regressor_spec,
    stacked_lstm,
    stacked_lstm_spec,
)

TARGETS = ("force", "stiffness")


def joint_loss(
    pred: ForceStiffness, force: Float[Array, "n ..."], stiffness: Float[Array, "n ..."]
) -> Float[Array, ""]:
    """The SATA-LSTM training loss, eq. (3): the sum of the force and the stiffness MSE.

    ``L = 1/N sum_i (y_i - y_hat_i)^2 + 1/N sum_i (s_i - s_hat_i)^2``.

    Args:
      pred: batched model outputs, ``force [N, 1]`` and ``stiffness [N, 1]``.
      force: ground-truth forces, ``[N]`` or ``[N, 1]`` (normalised units).
      stiffness: ground-truth stiffness, ``[N]`` or ``[N, 1]`` (normalised units).

    Returns:
      The scalar loss.

    References:
      SATA-LSTM: "Learning Fingertip Force to Grasp Deformable Objects for Soft Wearable Robotic Glove
      With TSM", section III.C.2, eq. (3).
    """
    f = pred.force.reshape(pred.force.shape[0], -1)
    s = pred.stiffness.reshape(pred.stiffness.shape[0], -1)
    return jnp.mean(jnp.sum((f - force.reshape(f.shape)) ** 2, -1)) + jnp.mean(
        jnp.sum((s - stiffness.reshape(s.shape)) ** 2, -1)
    )


def _predict(apply):
    def predict(params, x):
        out = apply(params, x)
        return jnp.concatenate([out.force, out.stiffness])

    return predict


# ----------------------------------------------------------------------------------------- SATA-LSTM


class SATAParams(NamedTuple):
    """Parameters of ``sata_lstm``.

    Attributes:
      stiffness: the stiffness model, LSTM + FC -> ``s_hat [1]``.
      force_lstm: the force LSTM; layer 1 reads ``[x_t, s_hat]`` (``F + 1``), layer ``l + 1`` reads
        ``[H^l_t, s_hat]`` (``H + 1``).
      attention: `TemporalAttention` over ``H_hat_t = [H^top_t, s_hat]`` (``D = H + 1``).
      head: FC ``[1, H + 1]`` on the attention-enhanced ``H_hat_T``.
    """

    stiffness: LSTMRegressor
    force_lstm: tuple[LSTMLayer, ...]
    attention: TemporalAttention
    head: Dense


def stiffness_aware_lstm(
    layers: tuple[LSTMLayer, ...],
    xs: Float[Array, "t f"],
    s_hat: Float[Array, " 1"],
    unroll: int | bool = 1,
    schedule: str = "layers",
) -> Float[Array, "t h1"]:
    """The SATA force LSTM: ``s_hat`` appended to the input of every layer and to the top output.

    ``x_hat_t = [x_t, s_hat]`` feeds layer 1, ``[H^l_t, s_hat]`` feeds layer ``l + 1``, and the
    result is ``H_hat_t = [H^top_t, s_hat]``.

    Args:
      layers: the force LSTM's layers (inputs ``F + 1``, then ``H + 1``).
      xs: the window, ``[T, F]``.
      s_hat: the estimated stiffness, ``[1]``.
      unroll: ``jax.lax.scan`` unroll factor.
      schedule: ``"layers"`` or ``"wavefront"`` (`jaxglove.nn.lstm.wavefront_lstm`, ``e = s_hat``).

    Returns:
      ``H_hat``, ``[T, H + 1]``.

    References:
      SATA-LSTM, section III.C.2 ("concatenated with the LSTM input x_{1:T} and hidden layer features
      H_{1:T} to form x_hat_{1:T} and H_hat_{1:T}").
    """
    return append_constant(stacked_lstm(layers, xs, unroll, schedule, extra=s_hat), s_hat)


@dataclasses.dataclass(frozen=True)
class SATAConfig:
    """Hyperparameters of ``sata_lstm`` (the SATA paper's Implementation Details).

    Attributes:
      num_features: input channels per step, ``F`` (7, Table II).
      window: time steps per window, ``T``.
      hidden_size: force LSTM units per layer.
      num_layers: force LSTM layers.
      stiffness_hidden_size: stiffness LSTM units per layer.
      stiffness_num_layers: stiffness LSTM layers.
      query_size: size of the attention query ``q_T`` (the paper: 10).
      unroll: ``jax.lax.scan`` unroll factor.
      schedule: ``"layers"`` or ``"wavefront"`` for both LSTMs (`jaxglove.nn.lstm.SCHEDULES`).
    """

    num_features: int = 7
    window: int = 40
    hidden_size: int = 100
    num_layers: int = 2
    stiffness_hidden_size: int = 100
    stiffness_num_layers: int = 2
    query_size: int = 10
    unroll: int = 1
    schedule: str = "layers"


def sata_lstm(
    params: SATAParams, x: Float[Array, "t f"], unroll: int | bool = 1, schedule: str = "layers"
) -> ForceStiffness:
    """SATA-LSTM on one unbatched window: stiffness, stiffness-aware LSTM, temporal attention, FC.

    ``s_hat = FC_s(LSTM_s(x)_T)``; ``H_hat = stiffness_aware_lstm(x, s_hat)``;
    ``(1 + alpha_T) * H_hat_T = temporal_attention(H_hat)``; ``force = FC((1 + alpha_T) * H_hat_T)``.

    Args:
      params: `SATAParams`.
      x: the window, ``[T, F]``.
      unroll: ``jax.lax.scan`` unroll factor.
      schedule: ``"layers"`` or ``"wavefront"`` for both LSTMs.

    Returns:
      ``ForceStiffness(force [1], stiffness [1])``.

    References:
      SATA-LSTM: "Learning Fingertip Force to Grasp Deformable Objects for Soft Wearable Robotic Glove
      With TSM", section III.C, Fig. 4.
    """
    s_hat = lstm_regressor(params.stiffness, x, unroll, schedule)
    H_hat = stiffness_aware_lstm(params.force_lstm, x, s_hat, unroll, schedule)
    enhanced, _ = temporal_attention(params.attention, H_hat)
    return ForceStiffness(dense(params.head, enhanced), s_hat)


def build_sata_lstm(cfg: SATAConfig) -> Model:
    """Builds the ``sata_lstm`` `Model`."""
    check_positive(
        cfg,
        "num_features",
        "window",
        "hidden_size",
        "num_layers",
        "stiffness_hidden_size",
        "stiffness_num_layers",
        "query_size",
        "unroll",
    )
    check_choice(cfg, "schedule", SCHEDULES)

    d = cfg.hidden_size + 1
    spec = SATAParams(
        lstm_regressor_spec(cfg.num_features, cfg.stiffness_hidden_size, cfg.stiffness_num_layers, 1),
        stacked_lstm_spec(cfg.num_features, cfg.hidden_size, cfg.num_layers, extra=1),
        temporal_attention_spec(d, cfg.query_size),
        dense_spec(d, 1),
    )

    def init(key: Array) -> SATAParams:
        return sample(key, spec)

    def apply(params: SATAParams, x: Float[Array, "t f"]) -> ForceStiffness:
        return sata_lstm(params, x, cfg.unroll, cfg.schedule)

    return Model("sata_lstm", cfg, TARGETS, (1.0, 1.0), init, apply, _predict(apply))


# ------------------------------------------------------------------------------------ LSTM+Stiffness


class LSTMStiffnessParams(NamedTuple):
    """Parameters of ``lstm_stiffness``: the stiffness model and a force LSTM reading ``[x_t, s_hat]``."""

    stiffness: LSTMRegressor
    force: LSTMRegressor


@dataclasses.dataclass(frozen=True)
class LSTMStiffnessConfig:
    """Hyperparameters of ``lstm_stiffness``, the SATA paper's LSTM+Stiffness prototype.

    Attributes:
      num_features: input channels per step, ``F``.
      window: time steps per window, ``T``.
      hidden_size: force LSTM units per layer.
      num_layers: force LSTM layers.
      stiffness_hidden_size: stiffness LSTM units per layer.
      stiffness_num_layers: stiffness LSTM layers.
      unroll: ``jax.lax.scan`` unroll factor.
      schedule: ``"layers"`` or ``"wavefront"`` for both LSTMs (`jaxglove.nn.lstm.SCHEDULES`).
    """

    num_features: int = 7
    window: int = 40
    hidden_size: int = 100
    num_layers: int = 2
    stiffness_hidden_size: int = 100
    stiffness_num_layers: int = 2
    unroll: int = 1
    schedule: str = "layers"


def lstm_stiffness(
    params: LSTMStiffnessParams, x: Float[Array, "t f"], unroll: int | bool = 1, schedule: str = "layers"
) -> ForceStiffness:
    """LSTM+Stiffness: ``s_hat`` appended to the input of the first layer only.

    ``s_hat = FC_s(LSTM_s(x)_T)``; ``force = FC(LSTM([x_t, s_hat])_T)``.

    Args:
      params: `LSTMStiffnessParams`.
      x: the window, ``[T, F]``.
      unroll: ``jax.lax.scan`` unroll factor.
      schedule: ``"layers"`` or ``"wavefront"`` for both LSTMs.

    Returns:
      ``ForceStiffness(force [1], stiffness [1])``.

    References:
      SATA-LSTM paper, section IV ("LSTM model in which the estimated stiffness is appended to the
      initial input data").
    """
    s_hat = lstm_regressor(params.stiffness, x, unroll, schedule)
    return ForceStiffness(lstm_regressor(params.force, append_constant(x, s_hat), unroll, schedule), s_hat)


def build_lstm_stiffness(cfg: LSTMStiffnessConfig) -> Model:
    """Builds the ``lstm_stiffness`` `Model`."""
    check_positive(
        cfg,
        "num_features",
        "window",
        "hidden_size",
        "num_layers",
        "stiffness_hidden_size",
        "stiffness_num_layers",
        "unroll",
    )
    check_choice(cfg, "schedule", SCHEDULES)

    spec = LSTMStiffnessParams(
        lstm_regressor_spec(cfg.num_features, cfg.stiffness_hidden_size, cfg.stiffness_num_layers, 1),
        lstm_regressor_spec(cfg.num_features + 1, cfg.hidden_size, cfg.num_layers, 1),
    )

    def init(key: Array) -> LSTMStiffnessParams:
        return sample(key, spec)

    def apply(params: LSTMStiffnessParams, x: Float[Array, "t f"]) -> ForceStiffness:
        return lstm_stiffness(params, x, cfg.unroll, cfg.schedule)

    return Model("lstm_stiffness", cfg, TARGETS, (1.0, 1.0), init, apply, _predict(apply))
