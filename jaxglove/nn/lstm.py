"""The LSTM cell, the stacked LSTM over a window, and the ``lstm`` / ``lstm_boa`` force estimators.

Parameters follow PyTorch ``nn.LSTM``: per layer ``w_ih [4H, F]``, ``w_hh [4H, H]``, ``b_ih [4H]``,
``b_hh [4H]`` with the gates stacked in the order (i, f, g, o), so that `jaxglove.interop` ports a
trained ``nn.LSTM`` by renaming keys.

A stack of ``L`` layers over ``T`` steps runs in one of two schedules (`SCHEDULES`, the configs'
``schedule`` key), with the same results up to round-off: ``"layers"`` runs the layers one after
another (``L T`` sequential steps), ``"wavefront"`` runs layer ``l`` at time ``t`` in step
``t + l - 1`` of one LSTM recurrence of width ``L H`` (``T + L - 1`` sequential steps, `wavefront_lstm`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from jaxglove.config import ConfigError
from jaxglove.nn.core import Dense, Model, Uniform, check_choice, check_positive, dense, dense_spec, sample

#: The schedules of a stacked LSTM: layer after layer, or all layers in one wavefront recurrence.
SCHEDULES = ("layers", "wavefront")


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


def lstm_cell(params: LSTMLayer, state: LSTMState, x: Float[Array, " f"]) -> tuple[LSTMState, Float[Array, " h"]]:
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


def _gate_scale(hidden: int, dtype: Any) -> tuple[Array, Array]:
    """``(s, off)`` with ``act(z) = tanh(s z) s + off`` the (i, f, g, o) activations of stacked gates.

    ``sigmoid(z) = tanh(z / 2) / 2 + 1/2`` (i, f, o: ``s = 1/2``, ``off = 1/2``), ``tanh`` (g: ``s = 1``,
    ``off = 0``): one ``tanh`` over the ``4H`` pre-activations instead of four sliced activations, and
    ``act'(z) = s^2 - (act(z) - off)^2`` from the activation alone.
    """
    s = jnp.concatenate([jnp.full((2 * hidden,), 0.5), jnp.ones((hidden,)), jnp.full((hidden,), 0.5)]).astype(dtype)
    return s, jnp.where(s == 1, 0.0, 0.5).astype(dtype)


def _cell(z: Array, c_prev: Array, s: Array, off: Array):
    """``(a, (i, f, g, o), c, tanh(c))`` of one step from the pre-activations ``z [.., 4H]``."""
    a = jnp.tanh(z * s) * s + off
    i, f, g, o = jnp.split(a, 4, -1)
    c = f * c_prev + i * g
    return a, (i, f, g, o), c, jnp.tanh(c)


def _kd_in_place() -> bool:
    """Whether `_recurrence_scan` writes ``kd`` over ``zx`` (static: the default backend is the CPU)."""
    return jax.default_backend() == "cpu"


def _kd(a: Array, i: Array, g: Array, c_prev: Array, tc: Array, s: Array, off: Array) -> Array:
    # d[i f g o] -> dc, dh of this step: dc = f dc_prev + sum_k (dz * kd)_k (k = i, f, g), dh = amp dc + (dz * kd)_o.
    return jnp.concatenate([g, c_prev, i, tc], -1) * (s * s - (a - off) ** 2)


def _recurrence_scan(w_hh: Array, zx: Array, h0: Array, c0: Array, unroll: int | bool, tangent_terms: bool):
    """The LSTM recurrence over ``zx [T, 4H]``: ``((h_T, c_T), hs)``, or with ``tangent_terms`` also the
    terms of `_recurrence_jvp`, ``((h_T, c_T, kd), (hs, f, amp))``. On the CPU ``kd [T, 4H]`` overwrites
    ``zx`` step by step (``zx_t`` is dead once read), so XLA:CPU fills no ``[T, 4H]`` output buffer with
    zeros (a 10 % faster train step there); on a GPU ``kd`` is a scan output (7.6 % faster sata_lstm
    train step on an H100 than in place)."""
    s, off = _gate_scale(w_hh.shape[1], zx.dtype)
    w_hh_t = w_hh.T

    if not (tangent_terms and _kd_in_place()):

        def step(carry, z):
            h_prev, c_prev = carry
            a, (i, f, g, o), c, tc = _cell(z + h_prev @ w_hh_t, c_prev, s, off)
            if not tangent_terms:
                return (o * tc, c), o * tc
            return (o * tc, c), (o * tc, _kd(a, i, g, c_prev, tc, s, off), f, o * (1 - tc * tc))

        (h, c), out = jax.lax.scan(step, (h0, c0), zx, unroll=unroll)
        if not tangent_terms:
            return (h, c), out
        hs, kd, f, amp = out
        return (h, c, kd), (hs, f, amp)

    def step_terms(carry, t):
        h_prev, c_prev, buf = carry
        z = jax.lax.dynamic_index_in_dim(buf, t, keepdims=False) + h_prev @ w_hh_t
        a, (i, f, g, o), c, tc = _cell(z, c_prev, s, off)
        buf = jax.lax.dynamic_update_index_in_dim(buf, _kd(a, i, g, c_prev, tc, s, off), t, 0)
        return (o * tc, c, buf), (o * tc, f, o * (1 - tc * tc))

    return jax.lax.scan(step_terms, (h0, c0, zx), jnp.arange(zx.shape[0]), unroll=unroll)


@functools.partial(jax.custom_jvp, nondiff_argnums=(4,))
def _recurrence(w_hh: Array, zx: Array, h0: Array, c0: Array, unroll: int | bool) -> tuple[Array, Array]:
    """``(hs [T, H], c_T [H])`` of the LSTM recurrence from the input pre-activations ``zx [T, 4H]``."""
    (_, c_last), hs = _recurrence_scan(w_hh, zx, h0, c0, unroll, False)
    return hs, c_last


@_recurrence.defjvp
def _recurrence_jvp(unroll, primals, tangents):
    # The tangent recurrence, written so that its transpose (the backward pass) is a scan of one
    # [4H] x [4H, H] product and two elementwise fusions per step over three saved [T, .] arrays;
    # the recurrent weights' tangent enters as one [T, H] x [H, 4H] product outside the scan.
    w_hh, zx, h0, c0 = primals
    dw_hh, dzx, dh0, dc0 = tangents
    (_, c_last, kd), (hs, f, amp) = _recurrence_scan(w_hh, zx, h0, c0, unroll, True)
    dz_in = dzx + jnp.concatenate([h0[None], hs[:-1]]) @ dw_hh.T
    w_hh_t = w_hh.T

    def step(carry, inp):
        dh, dc = carry
        dz, kd_t, f_t, amp_t = inp
        # split, not slices or masks: its transpose is one concatenate, which XLA:CPU vectorises
        # (pads or a [4, H] mask broadcast cost 3x as much per backward step).
        p_i, p_f, p_g, p_o = jnp.split((dz + dh @ w_hh_t) * kd_t, 4, -1)
        dc = f_t * dc + (p_i + p_f + p_g)
        dh = amp_t * dc + p_o
        return (dh, dc), dh

    (_, dc_last), dhs = jax.lax.scan(step, (dh0, dc0), (dz_in, kd, f, amp), unroll=unroll)
    return (hs, c_last), (dhs, dc_last)


@functools.partial(jax.custom_jvp, nondiff_argnums=(5,))
def _recurrence_in(w: Array, us: Array, bias: Array, h0: Array, c0: Array, unroll: int | bool) -> tuple[Array, Array]:
    """`_recurrence` with the input projection inside the step: ``z_t = W [h_{t-1}, u_t] + bias_t``.

    ``w [4H, H + K]`` (the recurrent columns first), ``us [T, K]``, ``bias [T, 4H]``. The forward pass
    never forms the ``[T, 4H]`` pre-activations: under ``vmap`` at a large batch the step is
    memory-bound, and reading them back each step (and building them in time-major order) costs
    more than the ``K`` extra columns of the step's matmul. Derivatives go through `_recurrence`'s
    JVP with ``zx = us W_u^T + bias``, as hoisted.
    """
    hidden = h0.shape[-1]
    s, off = _gate_scale(hidden, us.dtype)
    w_t = w.T

    def step(carry, inp):
        h_prev, c_prev = carry
        u, b = inp
        _, (_, _, _, o), c, tc = _cell(jnp.concatenate([h_prev, u], -1) @ w_t + b, c_prev, s, off)
        return (o * tc, c), o * tc

    (_, c_last), hs = jax.lax.scan(step, (h0, c0), (us, bias), unroll=unroll)
    return hs, c_last


@_recurrence_in.defjvp
def _recurrence_in_jvp(unroll, primals, tangents):
    w, us, bias, h0, c0 = primals
    dw, dus, dbias, dh0, dc0 = tangents
    n = h0.shape[-1]
    zx = us @ w[:, n:].T + bias
    dzx = dus @ w[:, n:].T + us @ dw[:, n:].T + dbias
    return _recurrence_jvp(unroll, (w[:, :n], zx, h0, c0), (dw[:, :n], dzx, dh0, dc0))


def lstm_layer(
    params: LSTMLayer,
    xs: Float[Array, "t f"],
    state: LSTMState | None = None,
    unroll: int | bool = 1,
    extra: Float[Array, " e"] | None = None,
) -> tuple[Float[Array, "t h"], LSTMState]:
    """Runs `lstm_cell` over a sequence by ``jax.lax.scan``, the input projection hoisted.

    ``W_ih x_t + b_ih + b_hh`` is one ``[T, F] x [F, 4H]`` matmul for all steps before the scan; the
    scan body does only the recurrent ``h_{t-1} W_hh^T`` matmul (``[B, H] x [H, 4H]`` under ``vmap``)
    and one ``tanh`` over the four gates. The recurrence has a custom JVP (forward and reverse mode,
    ``vmap``): the backward pass keeps three arrays per step instead of autodiff's dozen, and the
    gradient of ``W_hh`` is one ``[4H, T B] x [T B, H]`` matmul after the scan.

    Args:
      params: the layer's weights.
      xs: the inputs, ``[T, F]``.
      state: initial state (default zeros).
      unroll: ``jax.lax.scan`` unroll factor.
      extra: constant features ``e [E]`` appended to every step's input (the layer reads ``[x_t, e]``,
        ``F`` counting both), or None; projected once, ``W_ih [x_t, e] = U x_t + V e``.

    Returns:
      ``(hs [T, H], final state)``.
    """
    if state is None:
        state = lstm_zero_state(params, xs.dtype)
    bias = params.b_ih + params.b_hh
    if extra is None:
        zx = xs @ params.w_ih.T + bias
    else:
        f = xs.shape[-1]
        zx = xs @ params.w_ih[:, :f].T + (params.w_ih[:, f:] @ extra + bias)
    hs, c_last = _recurrence(params.w_hh, zx, state.h, state.c, unroll)
    return hs, LSTMState(hs[-1], c_last)


def append_constant(xs: Float[Array, "t f"], e: Float[Array, " e"]) -> Float[Array, "t f+e"]:
    """``[x_t, e]`` for every step: the constant features ``e`` appended to each row of ``xs``."""
    return jnp.concatenate([xs, jnp.broadcast_to(e, (xs.shape[0],) + e.shape)], axis=-1)


def wavefront_inputs(
    params: tuple[LSTMLayer, ...], xs: Array, extra: Array | None
) -> tuple[Float[Array, "4lh lh+k"], Float[Array, "t+l-1 k"], Float[Array, "t+l-1 4lh"]]:
    """The weights, step inputs and biases of `wavefront_lstm`'s recurrence.

    Args:
      params: one `LSTMLayer` (or a layer with the same four weights, `jaxglove.nn.BTLSTMLayer`) per layer.
      xs: the sequence, ``[T, F]``.
      extra: constant features ``[E]`` appended to every layer's input, or None.

    Returns:
      ``(W [4 L H, L H + K], us [T + L - 1, K], bias [T + L - 1, 4 L H])`` with ``K = F + E``, the gates
      laid out ``[4, L, H]`` (gate, layer, unit) and the state ``[L, H]``: ``z_tau = W [h_{tau-1},
      u_tau] + bias_tau``; ``us`` is ``[x_tau, e]`` with ``x_tau = 0`` after ``T``, ``bias`` includes
      both biases and the closed input gates.
    """
    n, t, h = len(params), xs.shape[0], params[0].w_hh.shape[1]
    us = jnp.pad(xs, ((0, n - 1), (0, 0)))
    us = us if extra is None else append_constant(us, extra)
    k = us.shape[1]
    step = jnp.arange(t + n - 1)[:, None]
    is_input_gate = jnp.arange(4 * h) < h
    zero = jnp.zeros((4, h, h), xs.dtype)
    rows, w_u, bias = [], [], []
    for l, layer in enumerate(params):
        blocks = [zero] * n
        blocks[l] = layer.w_hh.reshape(4, h, h)
        b = jnp.broadcast_to(layer.b_ih + layer.b_hh, (t + n - 1, 4 * h))
        if l == 0:
            u = layer.w_ih
        else:
            blocks[l - 1] = layer.w_ih[:, :h].reshape(4, h, h)
            u = jnp.zeros((4 * h, k), xs.dtype).at[:, xs.shape[1] :].set(layer.w_ih[:, h:])
            # tanh(z / 2) is exactly -1 there: i = 0 exactly, so (h, c) stay exactly 0 and so do their tangents.
            closed = jnp.asarray(jnp.finfo(b.dtype).min / 4, b.dtype)
            b = jnp.where((step < l) & is_input_gate, closed, b)
        rows.append(jnp.concatenate(blocks, -1))
        w_u.append(u.reshape(4, h, k))
        bias.append(b.reshape(t + n - 1, 4, h))
    w = jnp.concatenate([jnp.stack(rows, 1).reshape(4 * n * h, n * h), jnp.stack(w_u, 1).reshape(4 * n * h, k)], 1)
    return w, us, jnp.stack(bias, 2).reshape(t + n - 1, 4 * n * h)


def wavefront_system(
    params: tuple[LSTMLayer, ...], xs: Array, extra: Array | None
) -> tuple[Float[Array, "4lh lh"], Float[Array, "t+l-1 4lh"]]:
    """`wavefront_inputs` with the input projection hoisted: ``(W [4 L H, L H], zx [T + L - 1, 4 L H])``.

    ``z_tau = W h_{tau-1} + zx_tau``, the form of `_recurrence` (and of `jaxglove.nn.bt`'s recurrence).
    """
    w, us, bias = wavefront_inputs(params, xs, extra)
    nh = len(params) * params[0].w_hh.shape[1]
    return w[:, :nh], us @ w[:, nh:].T + bias


def wavefront_lstm(
    params: tuple[LSTMLayer, ...],
    xs: Float[Array, "t f"],
    extra: Float[Array, " e"] | None = None,
    unroll: int | bool = 1,
) -> Float[Array, "l t h"]:
    """A stacked LSTM as one LSTM recurrence of width ``L H`` over ``T + L - 1`` steps (wavefront).

    Layer ``l`` (1-based) takes its time step ``t`` in step ``tau = t + l - 1``: every step advances all
    layers at once, each on the output its lower layer produced one step before. With the state
    ``h_tau = [h^1_tau, h^2_{tau-1}, ..., h^L_{tau-L+1}]`` (and ``c`` alike) this is the LSTM recurrence
    of `lstm_layer` (the same custom JVP, ``vmap`` and ``unroll``)

        ``z_tau = zx_tau + W h_{tau-1}``, per gate ``k`` in (i, f, g, o):
        ``W_k = [[W^1_hh,k, 0, ...], [U^2_k, W^2_hh,k, 0, ...], ..., [..., U^L_k, W^L_hh,k]]``,
        ``zx_tau = [W^1_ih [x_tau, e] + b^1, b^2 + V^2 e, ..., b^L + V^L e]``,

    ``W_ih^l = [U^l, V^l]`` split into the columns reading ``h^{l-1}`` and ``e``, ``b^l = b_ih^l + b_hh^l``,
    ``x_tau`` zero after ``T``. Before its first step (``tau < l``) layer ``l``'s input gate gets a
    large negative pre-activation, so ``i = 0`` exactly and its ``(h, c)`` stay exactly at the zero
    initial state (the gate's derivative is exactly 0 too). Layer ``l``'s outputs are its block of
    ``h_tau`` at ``tau = l .. T + l - 1``.

    The sequential depth is ``T + L - 1`` steps instead of ``L T`` (launch-bound on a GPU), for
    ``L^2`` instead of ``2 L - 1`` ``[H, 4H]`` blocks of recurrent matmul per step (the zero blocks).
    The forward pass computes ``zx_tau`` inside each step's matmul (`wavefront_inputs`): at a large
    batch the step is memory-bound and a stored ``zx`` is read back every step.

    Args:
      params: one `LSTMLayer` per layer; layer 1 reads ``F + E``, the others ``H + E``.
      xs: the sequence, ``[T, F]``.
      extra: constant features ``e [E]`` appended to every layer's input (``sata_lstm``'s ``s_hat``),
        or None.
      unroll: ``jax.lax.scan`` unroll factor.

    Returns:
      Hidden states of every layer, ``[L, T, H]``, from a zero initial state; equal to the layers run
      one after another (``stacked_lstm(..., schedule="layers")``) up to round-off.
    """
    n, t, h = len(params), xs.shape[0], params[0].w_hh.shape[1]
    w, us, bias = wavefront_inputs(params, xs, extra)
    zero = jnp.zeros((n * h,), xs.dtype)
    hs, _ = _recurrence_in(w, us, bias, zero, zero, unroll)
    return jnp.stack([hs[l : l + t, l * h : (l + 1) * h] for l in range(n)])


def stacked_lstm(
    params: tuple[LSTMLayer, ...],
    xs: Float[Array, "t f"],
    unroll: int | bool = 1,
    schedule: str = "layers",
    extra: Float[Array, " e"] | None = None,
) -> Float[Array, "t h"]:
    """A stacked LSTM (``torch.nn.LSTM(F, H, num_layers)``) over one unbatched sequence.

    Args:
      params: one `LSTMLayer` per layer, as `jaxglove.interop.from_torch_lstm` returns.
      xs: the sequence, ``[T, F]``.
      unroll: ``jax.lax.scan`` unroll factor.
      schedule: ``"layers"`` (`lstm_layer` per layer) or ``"wavefront"`` (`wavefront_lstm`).
      extra: constant features ``e [E]`` appended to every layer's input, or None.

    Returns:
      Hidden states of the top layer, ``[T, H]``, from a zero initial state.

    Examples:
      >>> import jax, jax.numpy as jnp
      >>> from jaxglove.nn import stacked_lstm, stacked_lstm_init
      >>> params = stacked_lstm_init(jax.random.key(0), 7, 16, 2)
      >>> stacked_lstm(params, jnp.ones((40, 7))).shape
      (40, 16)
    """
    if schedule == "wavefront":
        return wavefront_lstm(params, xs, extra, unroll)[-1]
    if schedule != "layers":
        raise ValueError(f"schedule must be one of {SCHEDULES}, got {schedule!r}")
    for layer in params:
        xs, _ = lstm_layer(layer, xs, unroll=unroll, extra=extra)
    return xs


class LSTMRegressor(NamedTuple):
    """Parameters of a stacked LSTM with a fully connected head on its last hidden state."""

    lstm: tuple[LSTMLayer, ...]
    head: Dense


def lstm_regressor_spec(num_features: int, hidden_size: int, num_layers: int, num_outputs: int) -> LSTMRegressor:
    """Spec of an `LSTMRegressor` (PyTorch initialisation for the LSTM and the head)."""
    return LSTMRegressor(stacked_lstm_spec(num_features, hidden_size, num_layers), dense_spec(hidden_size, num_outputs))


def lstm_regressor(
    params: LSTMRegressor, xs: Float[Array, "t f"], unroll: int | bool = 1, schedule: str = "layers"
) -> Array:
    """``FC(h^top_T)``: the head applied to the top layer's hidden state at the last step."""
    return dense(params.head, stacked_lstm(params.lstm, xs, unroll, schedule)[-1])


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
      schedule: `SCHEDULES`: ``"layers"`` or ``"wavefront"`` (`wavefront_lstm`; a speed knob, results
        equal up to round-off).
    """

    num_features: int = 7
    window: int = 40
    hidden_size: int = 100
    num_layers: int = 2
    targets: tuple[str, ...] = ("force",)
    unroll: int = 1
    schedule: str = "layers"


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
    check_choice(cfg, "schedule", SCHEDULES)

    spec = lstm_regressor_spec(cfg.num_features, cfg.hidden_size, cfg.num_layers, len(cfg.targets))

    def init(key: Array) -> LSTMRegressor:
        return sample(key, spec)

    def apply(params: LSTMRegressor, x: Float[Array, "t f"]) -> Float[Array, " y"]:
        return lstm_regressor(params, x, cfg.unroll, cfg.schedule)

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
