"""`TrainConfig`: the frozen training configuration read from ``configs/<model>.toml``.

A training config is a TOML file whose top-level keys are the options below and whose ``[model]``
table names an estimator (``name = "sata_lstm"``) and overrides its paper defaults. Unknown keys, at
the top level or in ``[model]``, are an error naming the key. ``--set key=value`` overrides use dotted
keys (``epochs=8``, ``seed=3``, ``model.hidden_size=64``).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from jaxglove.config import ConfigError, apply_overrides, config_file, dumps_toml, from_dict, read_toml, to_dict
from jaxglove.nn import get_model, model_config_class

# Keys that may change between a run and its ``--resume`` (everything else must match exactly).
RESUMABLE_CHANGES = ("epochs", "learning_rate", "checkpoint_every", "eval_batch_size")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Everything a training run needs besides the data.

    Attributes:
      protocol: dataset protocol the run expects (``sata``, ``bt``, ``sgpn``); checked against the data.
      epochs: passes over the training windows (SATA 500, BT 2000, SGPN 100).
      batch_size: minibatch size (32 in all three papers).
      learning_rate: Adam step size (1e-3).
      weight_decay: L2 coefficient added to the gradient before Adam's moments (PyTorch ``Adam``'s
        ``weight_decay``; 1e-5).
      seed: seeds parameter initialisation, the train/validation split and every epoch's shuffle.
      inputs: input channels, by name, in model order (default: every input of the dataset).
      model: the ``[model]`` table, resolved: ``name`` plus every field of the model's config class.
      val_fraction: share of each object's training trials held out for validation (by trial).
      stride: step between consecutive training windows of a trial (1: every window).
      noise_std: std of Gaussian noise added to the normalised training inputs (augmentation; 0: off).
      loss_weights: per-target loss weights replacing the model's ``loss_weights`` (default: model's).
      val_weights: per-target weights of the validation loss that picks the best checkpoint (default:
        the loss weights). ``[1, 0]`` for ``sata_lstm`` and ``lstm_stiffness`` keeps the epoch with the
        lowest validation *force* error: they train on the joint loss of eq. (3), but they are force
        estimators, and on standardised targets the stiffness term is ~98 % of the joint loss.
      eval_batch_size: windows per batch for validation and evaluation.
      checkpoint_every: epochs between checkpoints; each writes the latest state and, if a better
        epoch came since the last one, that epoch's state (kept in device memory until then), so the
        best epoch is never lost. The last epoch is always written.
      fit_max_windows: non-gradient models (``lr``, ``rf``) are fitted on at most this many training
        windows, drawn uniformly at random (seeded) when there are more.
    """

    protocol: str
    epochs: int
    model: dict
    batch_size: int = 32
    learning_rate: float = 1e-3
    weight_decay: float = 1e-5
    seed: int = 0
    inputs: tuple[str, ...] | None = None
    val_fraction: float = 0.1
    stride: int = 1
    noise_std: float = 0.0
    loss_weights: tuple[float, ...] | None = None
    val_weights: tuple[float, ...] | None = None
    eval_batch_size: int = 1024
    checkpoint_every: int = 1
    fit_max_windows: int = 50_000

    def __post_init__(self):
        for name in ("epochs", "batch_size", "stride", "eval_batch_size", "checkpoint_every", "fit_max_windows"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name}: must be >= 1, got {getattr(self, name)!r}")
        if self.learning_rate <= 0:
            raise ConfigError(f"learning_rate: must be > 0, got {self.learning_rate!r}")
        if self.weight_decay < 0 or self.noise_std < 0:
            raise ConfigError("weight_decay and noise_std must be >= 0")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ConfigError(f"val_fraction: must be in [0, 1), got {self.val_fraction!r}")
        object.__setattr__(self, "model", resolve_model_table(self.model))

    @property
    def model_name(self) -> str:
        return self.model["name"]

    def model_overrides(self) -> dict:
        """The ``[model]`` table without ``name``, as keyword overrides for ``get_model``."""
        return {k: v for k, v in self.model.items() if k != "name"}

    def build_model(self):
        """The `jaxglove.nn.Model` this config describes."""
        return get_model(self.model_name, **self.model_overrides())

    def to_dict(self) -> dict:
        return to_dict(self)


def resolve_model_table(table: Any) -> dict:
    """Checks a ``[model]`` table against the model's config class and fills in every default.

    Raises:
      ConfigError: no table, no ``name``, an unknown model or an unknown key (named).
    """
    if not isinstance(table, Mapping):
        raise ConfigError("model: expected a [model] table with at least 'name'")
    table = dict(table)
    if "name" not in table:
        raise ConfigError("model: missing key 'name'")
    name = table.pop("name")
    if not isinstance(name, str):
        raise ConfigError(f"model.name: expected a string, got {name!r}")
    cls = model_config_class(name)
    cfg = from_dict(cls, table, prefix="model.")
    return {"name": name, **to_dict(cfg)}


def config_from_dict(data: Mapping[str, Any]) -> TrainConfig:
    """Builds a `TrainConfig` from a parsed TOML document; unknown keys raise `ConfigError`."""
    return from_dict(TrainConfig, data)


def load_config(
    path: str | Path | None = None, overrides: Sequence[str] = (), base: Mapping | None = None
) -> TrainConfig:
    """Reads ``path`` (or starts from ``base``), applies ``--set`` overrides, returns the config.

    Args:
      path: a TOML training config, or the name of a shipped one (``sata_lstm``, `config_file`).
      overrides: ``key=value`` strings with dotted keys (``model.hidden_size=64``).
      base: a parsed config used instead of ``path`` (e.g. a run's saved ``config.json``).

    Raises:
      ConfigError: missing or malformed file, unknown key, bad value.
    """
    if path is not None:
        data = read_toml(config_file(path))
    elif base is not None:
        data = dict(base)
    else:
        raise ConfigError("no config given (--config FILE)")
    return config_from_dict(apply_overrides(data, list(overrides)))


def write_config(cfg: TrainConfig, run_dir: Path) -> None:
    """Writes the resolved config as ``config.toml`` and ``config.json`` into ``run_dir``."""
    d = cfg.to_dict()
    (run_dir / "config.toml").write_text(dumps_toml(d))
    (run_dir / "config.json").write_text(json.dumps(d, indent=1) + "\n")


def config_differences(old: TrainConfig, new: TrainConfig) -> list[str]:
    """Top-level keys (``model.KEY`` for the model table) whose values differ between two configs."""
    a, b = old.to_dict(), new.to_dict()
    diffs = []
    for k in a:
        if k == "model":
            diffs += [f"model.{m}" for m in sorted(set(a[k]) | set(b[k])) if a[k].get(m) != b[k].get(m)]
        elif a[k] != b.get(k):
            diffs.append(k)
    return diffs
