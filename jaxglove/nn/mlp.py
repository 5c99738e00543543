"""Feed-forward estimators: ``fc`` (the SATA paper's 3-layer FC baseline) and ``sgpn`` (the SGPN paper)."""

from __future__ import annotations

import dataclasses

from jaxtyping import Array, Float

from jaxglove.config import ConfigError
from jaxglove.nn.core import Dense, Model, check_positive, mlp, mlp_spec, sample

FINGERS = ("thumb", "index", "middle", "ring", "pinky")
JOINTS = ("metacarpal", "proximal", "intermediate", "distal", "tip")

#: The 78 hand-position channels (5 fingers x 5 joints x xyz + palm centre xyz), in the order of
#: ``jaxglove.data.protocols.sgpn.TARGETS``.
SGPN_TARGETS: tuple[str, ...] = tuple(f"{f}_{j}_{a}" for f in FINGERS for j in JOINTS for a in "xyz") + (
    "palm_x",
    "palm_y",
    "palm_z",
)


@dataclasses.dataclass(frozen=True)
class FCConfig:
    """Hyperparameters of ``fc``: 3 fully connected layers on the flattened window.

    The SATA paper says only "3 fully connected layers"; the hidden widths (128, 64) with ReLU are
    this library's choice (``T * F = 280 -> 128 -> 64 -> 1`` at the paper's sizes).

    Attributes:
      num_features: input channels per step, ``F``.
      window: time steps per window, ``T``.
      hidden_sizes: widths of the hidden layers (two for the paper's 3 layers).
      targets: target channels; the last layer has ``len(targets)`` outputs.
    """

    num_features: int = 7
    window: int = 40
    hidden_sizes: tuple[int, ...] = (128, 64)
    targets: tuple[str, ...] = ("force",)


def build_fc(cfg: FCConfig) -> Model:
    """Builds the ``fc`` `Model`: ``apply(params, x [T, F]) = MLP(x.reshape(T * F))``.

    References:
      SATA-LSTM paper, section IV ("a model composed of 3 fully connected layers (FC)").
    """
    check_positive(cfg, "num_features", "window", "hidden_sizes")
    if not cfg.targets:
        raise ConfigError("model.targets: must name at least one target")
    sizes = (cfg.num_features * cfg.window, *cfg.hidden_sizes, len(cfg.targets))

    spec = mlp_spec(sizes)

    def init(key: Array) -> tuple[Dense, ...]:
        return sample(key, spec)

    def apply(params: tuple[Dense, ...], x: Float[Array, "t f"]) -> Float[Array, " y"]:
        return mlp(params, x.reshape(-1))

    return Model("fc", cfg, tuple(cfg.targets), (1.0,) * len(cfg.targets), init, apply, apply)


@dataclasses.dataclass(frozen=True)
class SGPNConfig:
    """Hyperparameters of ``sgpn``, the Soft Glove Position Network (the SGPN paper, section 3.2).

    Attributes:
      num_features: actuator pressures, 5.
      window: 1 (the network maps one pressure sample to one hand pose).
      hidden_size: units per hidden layer (128).
      num_layers: hidden ReLU layers (6).
      targets: the position channels (`SGPN_TARGETS`, 78).
    """

    num_features: int = 5
    window: int = 1
    hidden_size: int = 128
    num_layers: int = 6
    targets: tuple[str, ...] = SGPN_TARGETS


def build_sgpn(cfg: SGPNConfig) -> Model:
    """Builds the ``sgpn`` `Model`: ``5 -> 6 x 128 ReLU -> 78`` on ``x [1, 5]``.

    The loss weights are ``1 / 78`` per channel, i.e. PyTorch's ``MSELoss`` (mean over channels).

    References:
      "Use of Deep Learning for Position Estimation and Control of Soft Glove", section 3.2, Fig. 4.
    """
    check_positive(cfg, "num_features", "window", "hidden_size", "num_layers")
    targets = tuple(cfg.targets)
    if not targets:
        raise ConfigError("model.targets: must name at least one target")
    sizes = (cfg.num_features * cfg.window, *([cfg.hidden_size] * cfg.num_layers), len(targets))

    spec = mlp_spec(sizes)

    def init(key: Array) -> tuple[Dense, ...]:
        return sample(key, spec)

    def apply(params: tuple[Dense, ...], x: Float[Array, "t f"]) -> Float[Array, " y"]:
        return mlp(params, x.reshape(-1))

    return Model("sgpn", cfg, targets, (1.0 / len(targets),) * len(targets), init, apply, apply)
