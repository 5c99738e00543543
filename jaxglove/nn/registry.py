"""``get_model``: the nine estimators by name, built from their frozen hyperparameter dataclasses."""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import Any

from jaxglove.config import ConfigError, from_dict, to_dict
from jaxglove.errors import JaxgloveError
from jaxglove.nn.core import Model

# name -> (module, config class, builder)
_REGISTRY: dict[str, tuple[str, str, str]] = {
    "lstm": ("jaxglove.nn.lstm", "LSTMConfig", "build_lstm"),
    "lstm_stiffness": ("jaxglove.nn.sata", "LSTMStiffnessConfig", "build_lstm_stiffness"),
    "sata_lstm": ("jaxglove.nn.sata", "SATAConfig", "build_sata_lstm"),
    "fc": ("jaxglove.nn.mlp", "FCConfig", "build_fc"),
    "lr": ("jaxglove.nn.classic", "LRConfig", "build_lr"),
    "rf": ("jaxglove.nn.classic", "RFConfig", "build_rf"),
    "bt_lstm": ("jaxglove.nn.bt", "BTLSTMConfig", "build_bt_lstm"),
    "lstm_boa": ("jaxglove.nn.lstm", "LSTMBoAConfig", "build_lstm_boa"),
    "sgpn": ("jaxglove.nn.mlp", "SGPNConfig", "build_sgpn"),
}

MODELS: tuple[str, ...] = tuple(_REGISTRY)


def _entry(name: str) -> tuple[type, Any]:
    if name not in _REGISTRY:
        raise JaxgloveError(f"unknown model '{name}' (known: {', '.join(MODELS)})")
    module, cls, builder = _REGISTRY[name]
    mod = importlib.import_module(module)
    return getattr(mod, cls), getattr(mod, builder)


def model_config_class(name: str) -> type:
    """The frozen hyperparameter dataclass of model ``name``; unknown names raise `JaxgloveError`."""
    return _entry(name)[0]


def get_model(name: str, config: Any = None, **overrides: Any) -> Model:
    """Builds estimator ``name`` with the paper's defaults, ``config`` and keyword ``overrides``.

    Args:
      name: one of `MODELS`: ``lstm``, ``lstm_stiffness``, ``sata_lstm``, ``fc``, ``lr``, ``rf``,
        ``bt_lstm``, ``lstm_boa``, ``sgpn``.
      config: an instance of ``model_config_class(name)`` (default: the paper's defaults).
      **overrides: config fields to replace, e.g. ``hidden_size=64``; values are checked and coerced
        like a TOML ``[model]`` table.

    Returns:
      The `Model`.

    Raises:
      JaxgloveError: unknown model name, unknown override (the message names it) or invalid value.

    Examples:
      >>> import jax, jax.numpy as jnp
      >>> from jaxglove.nn import get_model
      >>> model = get_model("lstm", hidden_size=16, window=10)
      >>> params = model.init(jax.random.key(0))
      >>> jax.vmap(model.apply, (None, 0))(params, jnp.zeros((32, 10, 7))).shape
      (32, 1)
    """
    cls, builder = _entry(name)
    if config is None:
        data: dict[str, Any] = {}
    elif isinstance(config, cls):
        data = to_dict(config)
    else:
        raise JaxgloveError(f"model '{name}': config must be a {cls.__name__}, got {type(config).__name__}")
    unknown = [k for k in overrides if k not in cls.__dataclass_fields__]
    if unknown:
        raise ConfigError(
            f"model '{name}': unknown config key '{unknown[0]}' (known: {', '.join(sorted(cls.__dataclass_fields__))})"
        )
    cfg = from_dict(cls, {**data, **overrides}, prefix="model.")
    return builder(cfg)


def build_model(table: Mapping[str, Any]) -> Model:
    """Builds a model from a TOML ``[model]`` table: ``name`` plus config overrides."""
    table = dict(table)
    if "name" not in table:
        raise ConfigError("model: missing key 'name'")
    return get_model(table.pop("name"), **table)
