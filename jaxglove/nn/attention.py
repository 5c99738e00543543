"""Temporal attention of SATA-LSTM (the SATA paper, section III.C.2, eqs. 1-2)."""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from jaxglove.nn.core import dense_spec, sample


class TemporalAttention(NamedTuple):
    """Weights of `temporal_attention` for features of size ``D`` and a query of size ``Q``.

    Attributes:
      w: query weights ``W`` of eq. (1), ``[Q, D]``.
      b: query bias ``b`` of eq. (1), ``[Q]``.
      w_h: ``W_h`` of eq. (2), ``[D, D]``.
      b_h: ``b_h`` of eq. (2), ``[D]``.
      w_q: ``W_q`` of eq. (2), ``[D, Q]``.
      b_q: ``b_q`` of eq. (2), ``[D]``.
    """

    w: Float[Array, "q d"]
    b: Float[Array, " q"]
    w_h: Float[Array, "d d"]
    b_h: Float[Array, " d"]
    w_q: Float[Array, "d q"]
    b_q: Float[Array, " d"]


def temporal_attention_spec(features: int, query_size: int = 10) -> TemporalAttention:
    """Each of the three linear maps initialised like PyTorch ``nn.Linear``: ``U(-1/sqrt(in), 1/sqrt(in))``.

    Args:
      features: ``D``, the size of ``H_hat_t`` (``hidden_size + 1`` in SATA-LSTM).
      query_size: ``Q``; the paper fixes it at 10.
    """
    q = dense_spec(features, query_size)
    h = dense_spec(features, features)
    qq = dense_spec(query_size, features)
    return TemporalAttention(q.w, q.b, h.w, h.b, qq.w, qq.b)


def temporal_attention_init(key: Array, features: int, query_size: int = 10, dtype: Any = None) -> TemporalAttention:
    """Initialises `TemporalAttention` (see `temporal_attention_spec`); ``dtype`` defaults to float32/64."""
    return sample(key, temporal_attention_spec(features, query_size), dtype)


def temporal_attention(
    params: TemporalAttention, H_hat: Float[Array, "t d"]
) -> tuple[Float[Array, " d"], Float[Array, " d"]]:
    """Temporal attention over one unbatched sequence of stiffness-augmented hidden states.

    Eq. (1): ``q_T = ReLU(sum_{t=1}^T W H_hat_t + b)`` (``b`` added once, ``W`` applied to the sum).
    Eq. (2): ``alpha_T = Sig(W_h H_T + W_q q_T + b_h + b_q)``.
    Output: ``(1 + alpha_T) * H_hat_T``, elementwise.

    The paper writes ``H_T`` in eq. (2) but multiplies ``(1 + alpha_T)`` with ``H_hat_T``; here
    ``H_T`` is taken as ``H_hat_T`` (the last row of ``H_hat``), so that ``alpha_T`` has the size of
    ``H_hat_T`` and the product is elementwise.

    Args:
      params: the attention weights.
      H_hat: ``[T, D]``, row ``t`` is ``H_hat_t = [H^top_t, s_hat]``.

    Returns:
      ``(enhanced [D], alpha [D])``: ``(1 + alpha_T) * H_hat_T`` and the weights ``alpha_T``, each in
      (0, 1).

    References:
      SATA-LSTM: "Learning Fingertip Force to Grasp Deformable Objects for Soft Wearable Robotic Glove
      With TSM", section III.C.2, eqs. (1)-(2).
    """
    last = H_hat[-1]
    q = jax.nn.relu(params.w @ jnp.sum(H_hat, axis=0) + params.b)
    alpha = jax.nn.sigmoid(params.w_h @ last + params.w_q @ q + params.b_h + params.b_q)
    return (1 + alpha) * last, alpha
