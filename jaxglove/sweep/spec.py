"""Sweep configuration files: a base training config, a ``[sweep]`` table of lists, a ``[plant]`` grid.

A sweep config is a training config (the keys of ``configs/<model>.toml``, or ``base = "PATH"``
naming one, plus overrides) with a ``[sweep]`` table whose values are lists::

    base = "../lstm.toml"          # relative to this file, else to the working directory or the repo
    epochs = 3
    [model]
    hidden_size = 16
    [sweep]
    seed = [0, 1, 2, 3]
    learning_rate = [1e-3, 3e-3]
    model.window = [20, 40, 60]    # dotted keys reach into [model]
    mode = "grid"                  # "grid" (product, default) or "zip" (lists of equal length)
    vmap_width = 4                 # optional: members vmapped together (default: automatic)

and/or a ``[plant]`` table for a plant sweep (see `jaxglove.sweep.plant`). Everything here is plain
host code on dicts.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from jaxglove.config import CONFIG_DIR, ConfigError, apply_overrides, config_file, read_toml

MODES = ("grid", "zip")
REPO_DIR = CONFIG_DIR.parent


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep config.

    Attributes:
      path: the file (None when built from a dict).
      base: the training config every member starts from (a TOML document as a dict; ``[sweep]``,
        ``[plant]`` and ``base`` removed).
      axes: swept dotted key -> list of values, in file order.
      mode: ``"grid"`` or ``"zip"``.
      plant: the ``[plant]`` table (empty: no plant sweep).
      vmap_width: members vmapped together (``[sweep] vmap_width``; None: automatic, see
        `jaxglove.sweep.models.default_width`).
    """

    path: Path | None
    base: dict
    axes: dict
    mode: str = "grid"
    plant: dict = dataclasses.field(default_factory=dict)
    vmap_width: int | None = None

    def points(self) -> list[dict]:
        """Each member's overrides (dotted key -> value), in member order (last axis fastest)."""
        keys = list(self.axes)
        if not keys:
            return [{}]
        if self.mode == "zip":
            return [dict(zip(keys, vals)) for vals in zip(*(self.axes[k] for k in keys))]
        return [dict(zip(keys, vals)) for vals in itertools.product(*(self.axes[k] for k in keys))]

    def member_dicts(self, overrides: Sequence[str] = ()) -> list[tuple[dict, dict]]:
        """``(overrides, config dict)`` of every member; ``--set`` ``overrides`` apply to the base first."""
        base = apply_overrides(self.base, list(overrides))
        return [(pt, set_dotted(base, pt)) for pt in self.points()]


def flatten(table: Mapping[str, Any], prefix: str = "") -> dict:
    """Nested tables to dotted keys (TOML's ``model.window = [...]`` is a nested table)."""
    out = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten(v, f"{key}."))
        else:
            out[key] = v
    return out


def set_dotted(data: Mapping, values: Mapping[str, Any]) -> dict:
    """A deep copy of ``data`` with dotted ``key.sub`` -> value set (tables created as needed)."""
    out = _deepcopy(data)
    for key, value in values.items():
        node = out
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"sweep.{key}: '{part}' is not a table")
        node[parts[-1]] = _deepcopy(value)
    return out


def merge(base: Mapping, over: Mapping) -> dict:
    """``over`` merged into ``base``; tables merge key by key, other values replace."""
    out = _deepcopy(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), dict):
            out[k] = merge(out[k], v)
        else:
            out[k] = _deepcopy(v)
    return out


def _deepcopy(d: Any) -> Any:
    if isinstance(d, Mapping):
        return {k: _deepcopy(v) for k, v in d.items()}
    if isinstance(d, list):
        return [_deepcopy(v) for v in d]
    return d


def resolve_base(name: str, here: Path | None) -> Path:
    """Finds ``base = NAME``: absolute, else beside the sweep file, the working directory, the repo."""
    p = Path(name)
    if p.is_absolute():
        return p
    for root in ([here] if here is not None else []) + [Path.cwd(), REPO_DIR]:
        if (root / p).is_file():
            return root / p
    raise ConfigError(f"base: no such config file '{name}' (looked beside the sweep config, in . and in {REPO_DIR})")


def from_document(doc: Mapping[str, Any], path: Path | None = None, _depth: int = 0) -> SweepSpec:
    """Parses a sweep config document (see the module docstring).

    Raises:
      ConfigError: a swept value that is not a non-empty list, an unknown mode, ``zip`` lists of
        different lengths, a missing ``base`` file, a base chain deeper than 8.
    """
    doc = dict(doc)
    sweep = doc.pop("sweep", {}) or {}
    plant = doc.pop("plant", {}) or {}
    base_name = doc.pop("base", None)
    if not isinstance(sweep, Mapping):
        raise ConfigError("sweep: expected a table of lists ([sweep] seed = [0, 1])")
    if not isinstance(plant, Mapping):
        raise ConfigError("plant: expected a table ([plant] with [plant.grid])")
    if base_name is not None:
        if not isinstance(base_name, str):
            raise ConfigError(f"base: expected a path string, got {base_name!r}")
        if _depth > 8:
            raise ConfigError("base: configs refer to each other too deeply (a cycle?)")
        bpath = resolve_base(base_name, None if path is None else path.parent)
        parent = from_document(read_toml(bpath), bpath, _depth + 1)
        doc = merge(parent.base, doc)
    sweep = dict(sweep)
    mode = sweep.pop("mode", "grid")
    width = sweep.pop("vmap_width", None)
    if width is not None and (isinstance(width, bool) or not isinstance(width, int) or width < 1):
        raise ConfigError(f"sweep.vmap_width: expected an integer >= 1, got {width!r}")
    if mode not in MODES:
        raise ConfigError(f"sweep.mode: expected one of {', '.join(MODES)}, got {mode!r}")
    axes = flatten(sweep)
    for k, v in axes.items():
        if not isinstance(v, list) or not v:
            raise ConfigError(f"sweep.{k}: expected a non-empty list of values, got {v!r}")
    if mode == "zip" and len({len(v) for v in axes.values()}) > 1:
        lens = ", ".join(f"{k}: {len(v)}" for k, v in axes.items())
        raise ConfigError(f"sweep: mode 'zip' needs lists of one length ({lens})")
    return SweepSpec(path=path, base=doc, axes=axes, mode=mode, plant=dict(plant), vmap_width=width)


def load_spec(path: str | Path) -> SweepSpec:
    """Reads a sweep config file, or a shipped one by name (``quick_seeds``; `from_document`)."""
    path = config_file(path, "sweeps")
    return from_document(read_toml(path), path)
