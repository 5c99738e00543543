"""Streaming forward: one sample in, its window's estimate out, the recurrent layers of the ``T``
windows in flight advanced together (`pipeline_advance`, `make_stream`)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from jaxglove.nn import (
    LSTMState,
    bending_term,
    bt_lstm_cell,
    dense,
    lstm_cell,
    stiffness_aware_lstm,
    temporal_attention,
)
from jaxglove.nn.bt import rho
from jaxglove.realtime._window import window_init, window_push


class StreamState(NamedTuple):
    """State of `make_stream`'s step.

    Attributes:
      window: ``[T, F]`` the normalised window, oldest first (`window_push`).
      count: ``[]`` int32 samples pushed so far.
      pipe: per pipelined layer an `jaxglove.nn.LSTMState` of ``[T, H]`` arrays: row ``j`` is the
        state of the window that has consumed ``j`` of its ``T`` samples (row 0: the zero state of the
        window that starts with the next sample); ``()`` for a model without a pipelined form.
    """

    window: Any
    count: Any
    pipe: Any


def pipeline_advance(cell: Callable, layers: Sequence, states: Sequence, x, extras: Sequence | None = None):
    """Feeds one sample to the ``T`` windows in flight of a stacked recurrence.

    Every window of ``T`` samples runs its layers from the zero state (`jaxglove.nn.stacked_lstm`),
    so the window ending at sample ``k`` started at ``k - T + 1``; at sample ``k`` the windows
    ending at ``k .. k + T - 1`` have consumed ``T .. 1`` samples. Row ``j`` of each layer's state
    steps with ``x_k`` (one batched cell, ``[T, H] x [H, 4H]``: the weights are read once for all
    windows instead of once per time step); row ``T - 1`` has then consumed its ``T``-th sample and
    its top-layer output is the completed window's; the rows shift by one and a zero state enters
    row 0. Layer 1's input projection ``W_ih x_k`` is computed once for all rows. Each window sees
    exactly the cell updates of the whole-window forward, so the result equals it to float32
    round-off.

    Args:
      cell: ``cell(layer, state, x[, extra]) -> (state, h)`` of one unbatched step
        (`jaxglove.nn.lstm_cell`, `jaxglove.nn.bt_lstm_cell`).
      layers: the stacked layers' parameters, bottom first.
      states: per layer the in-flight `jaxglove.nn.LSTMState` (``[T, H]`` each).
      x: ``[F]`` the new sample (layer 1's input, shared by all rows).
      extras: per layer a ``[T]`` per-row extra cell input (the BT term), or None.

    Returns:
      ``(states, h)``: the states for the next sample and ``h [H]``, the top layer's last hidden
      state of the window that ends with ``x``.
    """
    new_states = []
    inp, axis = x, None
    for i, (layer, state) in enumerate(zip(layers, states)):
        args, axes = (layer, state, inp), (None, 0, axis)
        if extras is not None:
            args, axes = args + (extras[i],), axes + (0,)
        new, inp = jax.vmap(cell, in_axes=axes)(*args)
        new_states.append(new)
        axis = 0
    shifted = tuple(jax.tree.map(lambda a: jnp.concatenate([jnp.zeros_like(a[:1]), a[:-1]]), s) for s in new_states)
    return shifted, inp[-1]


def _pipe_lstm(cfg):
    def forward(params, pipe, window):
        pipe, h = pipeline_advance(lstm_cell, params.lstm, pipe, window[-1])
        return pipe, dense(params.head, h)

    return (lambda params: params.lstm), forward


def _pipe_sata(cfg):
    def forward(params, pipe, window):
        # The stiffness branch streams; the force LSTM reads s_hat of the whole window at every step,
        # so it runs over the window once s_hat is known (jaxglove.nn.sata_lstm).
        pipe, h = pipeline_advance(lstm_cell, params.stiffness.lstm, pipe, window[-1])
        s_hat = dense(params.stiffness.head, h)
        H_hat = stiffness_aware_lstm(params.force_lstm, window, s_hat, cfg.unroll, cfg.schedule)
        enhanced, _ = temporal_attention(params.attention, H_hat)
        return pipe, jnp.concatenate([dense(params.head, enhanced), s_hat])

    return (lambda params: params.stiffness.lstm), forward


def _pipe_bt(cfg):
    def forward(params, pipe, window):
        # jaxglove.nn.bending_gradient per row: the window in row j takes its step j + 1, whose base
        # is (x_k - x_{k-1}) * (j + 1) / T, 0 at a window's first step.
        t, b = window.shape[0], cfg.bending_index
        steps = jnp.arange(1, t + 1, dtype=window.dtype)
        grad = jnp.where(steps == 1, 0.0, window[-1, b] - window[max(t - 2, 0), b])
        g = grad * steps / t
        bts = [bending_term(g, rho(layer), cfg.eps) for layer in params.layers]
        pipe, h = pipeline_advance(bt_lstm_cell, params.layers, pipe, window[-1], bts)
        return pipe, dense(params.head, h)

    return (lambda params: params.layers), forward


#: Models whose recurrent layers stream (`pipeline_advance`): name -> builder of
#: ``(layers(params), forward(params, pipe, window) -> (pipe, y))``.
PIPELINED = {"lstm": _pipe_lstm, "lstm_boa": _pipe_lstm, "sata_lstm": _pipe_sata, "bt_lstm": _pipe_bt}


class Stream(NamedTuple):
    """`make_stream`'s pure pair: ``init(params) -> StreamState`` and
    ``step(params, state, sample [F]) -> (state, y [Y])`` (``sample`` and ``y`` physical)."""

    init: Callable
    step: Callable


def make_stream(model, normalizer) -> Stream:
    """The streaming estimator of a model: one sample in, its window's estimate out.

    For the models of `PIPELINED` (``lstm``, ``lstm_boa``, ``sata_lstm``, ``bt_lstm``) the state
    also holds the recurrent layers of the ``T`` windows in flight (`pipeline_advance`), so each
    sample costs one batched cell step per layer instead of ``T`` sequential ones (SATA-LSTM: the
    stiffness branch; its force LSTM depends on the window's ``s_hat`` and runs over the window).
    Other models evaluate ``model.predict`` on the window. Warm-up as `window_push` (the first
    sample fills the window): the first step also fills the in-flight states as if the first sample
    had been repeated (``T - 1`` advances, once). The output equals ``model.predict`` on
    `StreamState.window` to float32 round-off.

    Args:
      model: a `jaxglove.nn.Model` (its ``config.window`` is ``T``).
      normalizer: the run's `jaxglove.data.windows.Normalizer`.

    Returns:
      A `Stream`.
    """
    cfg = model.config
    t = int(getattr(cfg, "window", 1) or 1)
    nf = int(cfg.num_features)
    x_mean, x_std, y_mean, y_std = (
        jnp.asarray(v, jnp.float32) for v in (normalizer.x_mean, normalizer.x_std, normalizer.y_mean, normalizer.y_std)
    )
    if model.name in PIPELINED:
        layers_of, forward = PIPELINED[model.name](cfg)
    else:
        layers_of, forward = (lambda params: ()), (lambda params, pipe, window: (pipe, model.predict(params, window)))

    def zeros(params):
        return tuple(
            LSTMState(*(jnp.zeros((t, l.w_hh.shape[1]), jnp.float32) for _ in "hc")) for l in layers_of(params)
        )

    def init(params) -> StreamState:
        window, count = window_init(t, nf)
        return StreamState(window, count, zeros(params))

    def step(params, state: StreamState, sample):
        xn = (jnp.asarray(sample, jnp.float32) - x_mean) / x_std
        window, count = window_push(state.window, state.count, xn)

        def fill():
            return jax.lax.fori_loop(0, t - 1, lambda _, p: forward(params, p, window)[0], zeros(params))

        pipe = jax.lax.cond(state.count == 0, fill, lambda: state.pipe)
        pipe, y = forward(params, pipe, window)
        return StreamState(window, count, pipe), y * y_std + y_mean

    return Stream(init, step)
