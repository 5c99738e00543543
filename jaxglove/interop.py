"""PyTorch interop: port ``nn.LSTM`` and ``nn.Linear`` weights to jaxglove params and back.

jaxglove keeps PyTorch's layout (``w_ih [4H, F]``, gates i, f, g, o; ``nn.Linear`` weight
``[out, in]``), so porting is renaming keys and checking shapes. torch itself is not imported: state
dicts may hold tensors (anything with ``.detach()``) or numpy arrays, and the ``to_torch_*`` functions
return numpy arrays, loadable after ``torch.from_numpy``.

Examples:
  Port a trained ``torch`` force model with an ``lstm`` LSTM and an ``fc`` head::

      model = get_model("lstm", num_features=7, hidden_size=100, num_layers=2)
      params = from_torch_lstm_model(net.state_dict(), lstm="lstm", head="fc")

  and back::

      net.load_state_dict({k: torch.from_numpy(v) for k, v in to_torch_lstm_model(params).items()})
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

import jax.numpy as jnp
import numpy as np

from jaxglove.errors import JaxgloveError
from jaxglove.nn.core import Dense
from jaxglove.nn.lstm import LSTMLayer, LSTMRegressor

_LSTM_KEY = re.compile(r"^(weight_ih|weight_hh|bias_ih|bias_hh)_l(\d+)(.*)$")


def _numpy(value: Any, key: str) -> np.ndarray:
    if hasattr(value, "detach"):
        value = value.detach().cpu().numpy()
    try:
        return np.asarray(value)
    except Exception as err:  # noqa: BLE001
        raise JaxgloveError(f"state dict entry '{key}' is not an array: {err}") from None


def _prefix(name: str) -> str:
    return f"{name}." if name and not name.endswith(".") else name


def from_torch_lstm(state_dict: Mapping[str, Any], prefix: str = "") -> tuple[LSTMLayer, ...]:
    """Converts a ``torch.nn.LSTM`` state dict to `jaxglove.nn.stacked_lstm` params.

    Args:
      state_dict: ``weight_ih_l{k}``, ``weight_hh_l{k}``, ``bias_ih_l{k}``, ``bias_hh_l{k}`` for
        ``k = 0..L-1`` (tensors or numpy arrays), unidirectional, without projections; keys of other
        modules are ignored when ``prefix`` is given.
      prefix: key prefix of the LSTM inside a larger module's state dict, e.g. ``"lstm."``.

    Returns:
      One `LSTMLayer` per layer, arrays in the state dict's dtype.

    Raises:
      JaxgloveError: a missing key, an unexpected key (bidirectional, projections), or a shape that
        does not fit ``[4H, F]``, ``[4H, H]``, ``[4H]``; the message names the key.
    """
    prefix = _prefix(prefix)
    entries: dict[int, dict[str, np.ndarray]] = {}
    for key, value in state_dict.items():
        if not key.startswith(prefix):
            continue
        m = _LSTM_KEY.match(key[len(prefix) :])
        if m is None or m.group(3):
            if prefix:
                raise JaxgloveError(f"unsupported LSTM state dict key '{key}' (only unidirectional, no proj_size)")
            raise JaxgloveError(f"unexpected key '{key}' in an nn.LSTM state dict")
        entries.setdefault(int(m.group(2)), {})[m.group(1)] = _numpy(value, key)
    if not entries:
        raise JaxgloveError(f"missing key '{prefix}weight_ih_l0': not an nn.LSTM state dict")
    layers = []
    hidden = None
    for k in range(max(entries) + 1):
        got = entries.get(k, {})
        for name in ("weight_ih", "weight_hh", "bias_ih", "bias_hh"):
            if name not in got:
                raise JaxgloveError(f"missing key '{prefix}{name}_l{k}' in the LSTM state dict")
        w_ih, w_hh, b_ih, b_hh = got["weight_ih"], got["weight_hh"], got["bias_ih"], got["bias_hh"]
        if w_hh.ndim != 2 or w_hh.shape[0] != 4 * w_hh.shape[1]:
            raise JaxgloveError(f"'{prefix}weight_hh_l{k}' has shape {w_hh.shape}, expected [4H, H]")
        h = w_hh.shape[1]
        if hidden is not None and h != hidden:
            raise JaxgloveError(f"'{prefix}weight_hh_l{k}' has hidden size {h}, layer 0 has {hidden}")
        hidden = h
        if w_ih.ndim != 2 or w_ih.shape[0] != 4 * h or (k > 0 and w_ih.shape[1] != h):
            want = f"[{4 * h}, F]" if k == 0 else f"[{4 * h}, {h}]"
            raise JaxgloveError(f"'{prefix}weight_ih_l{k}' has shape {w_ih.shape}, expected {want}")
        for name, b in (("bias_ih", b_ih), ("bias_hh", b_hh)):
            if b.shape != (4 * h,):
                raise JaxgloveError(f"'{prefix}{name}_l{k}' has shape {b.shape}, expected ({4 * h},)")
        layers.append(LSTMLayer(*(jnp.asarray(a) for a in (w_ih, w_hh, b_ih, b_hh))))
    return tuple(layers)


def to_torch_lstm(params: tuple[LSTMLayer, ...], prefix: str = "") -> dict[str, np.ndarray]:
    """Converts `stacked_lstm` params to an ``nn.LSTM`` state dict of numpy arrays.

    Args:
      params: one `LSTMLayer` per layer.
      prefix: key prefix, e.g. ``"lstm."``.

    Returns:
      ``{prefix + "weight_ih_l0": ..., ...}``; load with
      ``lstm.load_state_dict({k: torch.from_numpy(v) for k, v in sd.items()})``.
    """
    prefix = _prefix(prefix)
    out = {}
    for k, layer in enumerate(params):
        for name, value in zip(("weight_ih", "weight_hh", "bias_ih", "bias_hh"), layer):
            out[f"{prefix}{name}_l{k}"] = np.array(value)
    return out


def from_torch_linear(state_dict: Mapping[str, Any], prefix: str = "") -> Dense:
    """Converts a ``torch.nn.Linear`` state dict (``weight [out, in]``, ``bias [out]``) to `Dense`.

    Raises:
      JaxgloveError: a missing key or mismatched shapes, naming the key.
    """
    prefix = _prefix(prefix)
    for name in ("weight", "bias"):
        if prefix + name not in state_dict:
            raise JaxgloveError(f"missing key '{prefix}{name}' in the Linear state dict")
    w = _numpy(state_dict[prefix + "weight"], prefix + "weight")
    b = _numpy(state_dict[prefix + "bias"], prefix + "bias")
    if w.ndim != 2:
        raise JaxgloveError(f"'{prefix}weight' has shape {w.shape}, expected [out, in]")
    if b.shape != (w.shape[0],):
        raise JaxgloveError(f"'{prefix}bias' has shape {b.shape}, expected ({w.shape[0]},)")
    return Dense(jnp.asarray(w), jnp.asarray(b))


def to_torch_linear(params: Dense, prefix: str = "") -> dict[str, np.ndarray]:
    """Converts `Dense` to an ``nn.Linear`` state dict of numpy arrays."""
    prefix = _prefix(prefix)
    return {prefix + "weight": np.array(params.w), prefix + "bias": np.array(params.b)}


def from_torch_lstm_model(state_dict: Mapping[str, Any], lstm: str = "lstm", head: str = "fc") -> LSTMRegressor:
    """Ports a torch force model ``LSTM -> Linear(last hidden state)`` to ``lstm`` model params.

    Args:
      state_dict: the torch module's state dict, the LSTM under ``lstm.``, the head under ``head.``.
      lstm: attribute name of the ``nn.LSTM``.
      head: attribute name of the ``nn.Linear``.

    Returns:
      `LSTMRegressor` params for ``get_model("lstm", ...)`` with matching sizes.

    Examples:
      >>> model = get_model("lstm", num_features=7, hidden_size=100, num_layers=2)  # doctest: +SKIP
      >>> params = from_torch_lstm_model(net.state_dict(), lstm="lstm", head="fc")  # doctest: +SKIP
    """
    p, h = _prefix(lstm), _prefix(head)
    lstm_sd = {k: v for k, v in state_dict.items() if k.startswith(p)}
    layers = from_torch_lstm(lstm_sd, p)
    dense = from_torch_linear(state_dict, h)
    hidden = layers[-1].w_hh.shape[1]
    if dense.w.shape[1] != hidden:
        raise JaxgloveError(f"'{h}weight' has shape {tuple(dense.w.shape)}, expected [out, {hidden}]")
    return LSTMRegressor(layers, dense)


def to_torch_lstm_model(params: LSTMRegressor, lstm: str = "lstm", head: str = "fc") -> dict[str, np.ndarray]:
    """The inverse of `from_torch_lstm_model`: a numpy state dict for the torch module."""
    return {**to_torch_lstm(params.lstm, lstm), **to_torch_linear(params.head, head)}
