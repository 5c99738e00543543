"""PyTorch reference implementations of jaxglove's estimators, the peers of the benchmarks.

Written the way a PyTorch user would: ``torch.nn.LSTM`` (cuDNN on GPU) wherever the architecture
allows, batch-first ``[B, T, F]`` inputs, ``Adam(lr=1e-3, weight_decay=1e-5)``. ``from_jax`` ports
a jaxglove parameter pytree into each module, so that the tests check that both compute the same
function.

- `TorchLSTM`: ``lstm`` / ``lstm_boa``, one ``nn.LSTM(F, H, L)`` + ``nn.Linear(H, Y)`` on ``h_T``.
- `TorchSATA`: ``sata_lstm`` (the SATA paper, section III.C): stiffness ``nn.LSTM(F, 100, 2)`` +
  FC; the force LSTM as single-layer ``nn.LSTM`` stacked by hand because ``s_hat`` is concatenated to
  every layer's input; temporal attention eqs. (1)-(2) with query size 10; FC on
  ``(1 + alpha_T) * H_hat_T``.
- `TorchBT`: ``bt_lstm`` (the BT paper, section III.C.2): a cell loop in Python (``nn.LSTM`` cannot
  take the bending-time-gradient residual); optionally ``torch.jit.script``-ed.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch import nn


def _t(a: Any) -> torch.Tensor:
    return torch.from_numpy(np.array(a, dtype=np.float32, copy=True))


def _load_lstm(mod: nn.LSTM, layers: Any, offset: int = 0) -> None:
    """Copies jaxglove `LSTMLayer`s (already in PyTorch layout) into ``nn.LSTM`` layers ``offset..``."""
    with torch.no_grad():
        for k, layer in enumerate(layers):
            getattr(mod, f"weight_ih_l{k + offset}").copy_(_t(layer.w_ih))
            getattr(mod, f"weight_hh_l{k + offset}").copy_(_t(layer.w_hh))
            getattr(mod, f"bias_ih_l{k + offset}").copy_(_t(layer.b_ih))
            getattr(mod, f"bias_hh_l{k + offset}").copy_(_t(layer.b_hh))


def _load_linear(mod: nn.Linear, dense: Any) -> None:
    with torch.no_grad():
        mod.weight.copy_(_t(dense.w))
        mod.bias.copy_(_t(dense.b))


# ---------------------------------------------------------------------------------------------- LSTM


class TorchLSTM(nn.Module):
    """``lstm``: ``nn.LSTM(F, H, L, batch_first=True)`` and ``nn.Linear(H, Y)`` on the last step."""

    def __init__(self, num_features: int = 7, hidden_size: int = 100, num_layers: int = 2, num_outputs: int = 1):
        super().__init__()
        self.lstm = nn.LSTM(num_features, hidden_size, num_layers, batch_first=True)
        self.head = nn.Linear(hidden_size, num_outputs)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        hs, _ = self.lstm(x)
        return self.head(hs[:, -1])

    def from_jax(self, params: Any) -> TorchLSTM:
        """Loads a jaxglove `LSTMRegressor`."""
        _load_lstm(self.lstm, params.lstm)
        _load_linear(self.head, params.head)
        return self


# ----------------------------------------------------------------------------------------- SATA-LSTM


class TemporalAttention(nn.Module):
    """Eqs. (1)-(2): ``q = ReLU(W sum_t H_hat_t + b)``, ``alpha = Sig(W_h H_hat_T + W_q q + b_h + b_q)``."""

    def __init__(self, features: int, query_size: int = 10):
        super().__init__()
        self.query = nn.Linear(features, query_size)
        self.w_h = nn.Linear(features, features)
        self.w_q = nn.Linear(query_size, features)

    def forward(self, H_hat: torch.Tensor) -> torch.Tensor:
        last = H_hat[:, -1]
        q = torch.relu(self.query(H_hat.sum(1)))
        alpha = torch.sigmoid(self.w_h(last) + self.w_q(q))
        return (1 + alpha) * last


class TorchSATA(nn.Module):
    """``sata_lstm``; ``forward`` returns ``(force [B, 1], stiffness [B, 1])``."""

    def __init__(
        self,
        num_features: int = 7,
        hidden_size: int = 100,
        num_layers: int = 2,
        stiffness_hidden_size: int = 100,
        stiffness_num_layers: int = 2,
        query_size: int = 10,
    ):
        super().__init__()
        self.stiffness = TorchLSTM(num_features, stiffness_hidden_size, stiffness_num_layers, 1)
        sizes = [num_features] + [hidden_size] * (num_layers - 1)
        self.force = nn.ModuleList(nn.LSTM(s + 1, hidden_size, 1, batch_first=True) for s in sizes)
        self.attention = TemporalAttention(hidden_size + 1, query_size)
        self.head = nn.Linear(hidden_size + 1, 1)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        s_hat = self.stiffness(x)
        s_seq = s_hat[:, None, :].expand(-1, x.shape[1], -1)
        h = x
        for lstm in self.force:
            h, _ = lstm(torch.cat([h, s_seq], -1))
        enhanced = self.attention(torch.cat([h, s_seq], -1))
        return self.head(enhanced), s_hat

    def from_jax(self, params: Any) -> TorchSATA:
        """Loads jaxglove `SATAParams`."""
        self.stiffness.from_jax(params.stiffness)
        for lstm, layer in zip(self.force, params.force_lstm):
            _load_lstm(lstm, [layer])
        a = params.attention
        with torch.no_grad():
            self.attention.query.weight.copy_(_t(a.w))
            self.attention.query.bias.copy_(_t(a.b))
            self.attention.w_h.weight.copy_(_t(a.w_h))
            self.attention.w_h.bias.copy_(_t(a.b_h))
            self.attention.w_q.weight.copy_(_t(a.w_q))
            self.attention.w_q.bias.copy_(_t(a.b_q))
        _load_linear(self.head, params.head)
        return self


# ------------------------------------------------------------------------------------------- BT-LSTM


def bt_term(x: torch.Tensor, channel: int, rho: torch.Tensor, eps: float = 1e-3) -> torch.Tensor:
    """``BT_t = g_t ** rho`` with ``g_t = grad x_t^(7) * t / T``, ``[B, T]`` (``jaxglove.nn.bt``'s form).

    ``grad x_1 = 0``, ``t`` runs 1..T; the power is jaxglove's smooth sign-preserving
    ``g * (g^2 + eps^2) ** ((rho - 1) / 2)``.
    """
    t = x.shape[1]
    bend = x[:, :, channel]
    grad = torch.cat([torch.zeros_like(bend[:, :1]), bend[:, 1:] - bend[:, :-1]], 1)
    g = grad * (torch.arange(1, t + 1, dtype=x.dtype, device=x.device) / t)
    return g * (g * g + eps * eps) ** ((rho - 1) / 2)


class BTLayer(nn.Module):
    """One BT-LSTM layer: an LSTM cell whose ``c_t`` and ``h_t`` get the residual ``BT_t * c_{t-1}``."""

    def __init__(self, input_size: int, hidden_size: int):
        super().__init__()
        self.hidden_size = hidden_size
        bound = 1.0 / math.sqrt(hidden_size)
        self.w_ih = nn.Parameter(torch.empty(4 * hidden_size, input_size).uniform_(-bound, bound))
        self.w_hh = nn.Parameter(torch.empty(4 * hidden_size, hidden_size).uniform_(-bound, bound))
        self.b_ih = nn.Parameter(torch.empty(4 * hidden_size).uniform_(-bound, bound))
        self.b_hh = nn.Parameter(torch.empty(4 * hidden_size).uniform_(-bound, bound))
        self.rho_raw = nn.Parameter(torch.full((), math.log(math.expm1(1.0))))  # softplus(rho_raw) = 1

    def forward(self, xs: torch.Tensor, bt: torch.Tensor) -> torch.Tensor:
        return bt_layer(xs, bt, self.w_ih, self.w_hh, self.b_ih + self.b_hh)


def bt_layer(
    xs: torch.Tensor, bt: torch.Tensor, w_ih: torch.Tensor, w_hh: torch.Tensor, b: torch.Tensor
) -> torch.Tensor:
    """The BT-LSTM recurrence over ``xs [B, T, F]`` with ``bt [B, T]``; input projection hoisted."""
    bsz, t = xs.shape[0], xs.shape[1]
    hidden = w_hh.shape[1]
    zx = torch.matmul(xs, w_ih.t()) + b
    h = torch.zeros(bsz, hidden, dtype=xs.dtype, device=xs.device)
    c = torch.zeros(bsz, hidden, dtype=xs.dtype, device=xs.device)
    out = []
    for k in range(t):
        z = zx[:, k] + torch.matmul(h, w_hh.t())
        i, f, g, o = z.chunk(4, 1)
        c_new = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        h_new = torch.sigmoid(o) * torch.tanh(c_new)
        r = bt[:, k : k + 1] * c
        c = c_new + r
        h = h_new + r
        out.append(h)
    return torch.stack(out, 1)


class TorchBT(nn.Module):
    """``bt_lstm``: ``L`` stacked `BTLayer` (the BT term from input column ``bend_channel``) + FC."""

    def __init__(
        self,
        num_features: int = 8,
        hidden_size: int = 128,
        num_layers: int = 3,
        bend_channel: int = 6,
        eps: float = 1e-3,
    ):
        super().__init__()
        self.bend_channel = bend_channel
        self.eps = eps
        sizes = [num_features] + [hidden_size] * (num_layers - 1)
        self.layers = nn.ModuleList(BTLayer(s, hidden_size) for s in sizes)
        self.head = nn.Linear(hidden_size, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = x
        for layer in self.layers:
            h = layer(h, bt_term(x, self.bend_channel, nn.functional.softplus(layer.rho_raw), self.eps))
        return self.head(h[:, -1])

    def from_jax(self, params: Any) -> TorchBT:
        """Loads jaxglove `BTLSTMParams` (layers ``w_ih, w_hh, b_ih, b_hh, rho_raw``, then the head)."""
        with torch.no_grad():
            for mod, layer in zip(self.layers, params.layers):
                for name in ("w_ih", "w_hh", "b_ih", "b_hh", "rho_raw"):
                    getattr(mod, name).copy_(_t(getattr(layer, name)).reshape(getattr(mod, name).shape))
        _load_linear(self.head, params.head)
        return self


# ---------------------------------------------------------------------------------------------- build


def build(name: str, config: Any = None) -> nn.Module:
    """The PyTorch peer of jaxglove model ``name`` with the hyperparameters of ``config`` (a jaxglove
    config dataclass; default: the paper's)."""
    g = (lambda k, d: getattr(config, k, d)) if config is not None else (lambda k, d: d)
    if name in ("lstm", "lstm_boa"):
        f, h, n = (8, 128, 3) if name == "lstm_boa" else (7, 100, 2)
        return TorchLSTM(g("num_features", f), g("hidden_size", h), g("num_layers", n), len(g("targets", ("force",))))
    if name == "sata_lstm":
        return TorchSATA(
            g("num_features", 7),
            g("hidden_size", 100),
            g("num_layers", 2),
            g("stiffness_hidden_size", 100),
            g("stiffness_num_layers", 2),
            g("query_size", 10),
        )
    if name == "bt_lstm":
        return TorchBT(
            g("num_features", 8), g("hidden_size", 128), g("num_layers", 3), g("bending_index", 6), g("eps", 1e-3)
        )
    raise KeyError(f"no PyTorch reference for model '{name}'")


def outputs(name: str, out: Any) -> torch.Tensor:
    """The model's outputs as ``[B, Y]`` in jaxglove target order (``sata_lstm``: force, stiffness)."""
    if isinstance(out, tuple):
        return torch.cat(out, -1)
    return out
