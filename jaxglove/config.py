"""Frozen-dataclass configurations loaded from TOML files.

A training configuration is a TOML file whose top-level keys are training options and whose
``[model]`` table names an estimator and overrides its paper defaults::

    epochs = 500
    seed = 0
    [model]
    name = "sata_lstm"
    hidden_size = 100

Unknown keys are an error naming the key. ``--set key=value`` overrides use dotted keys
(``epochs=8``, ``model.hidden_size=64``); values are parsed as TOML literals, falling back to strings.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from jaxglove.errors import JaxgloveError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def _config_dir() -> Path:
    # Installed, the shipped configs are the package data ``jaxglove/configs``; in a source tree (or
    # an editable install) they are the repository's top-level ``configs/``.
    here = Path(__file__).resolve().parent
    return here / "configs" if (here / "configs").is_dir() else here.parent / "configs"


#: The shipped configs: ``<model>.toml`` training configs and ``sweeps/<name>.toml`` sweep configs.
CONFIG_DIR = _config_dir()


class ConfigError(JaxgloveError, ValueError):
    """A configuration file or override is invalid; the message names the key."""


def _coerce(value: Any, hint: Any, key: str) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if hint is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        last = None
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(value, arg, key)
            except ConfigError as err:
                last = err
        raise last or ConfigError(f"{key}: invalid value {value!r}")
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: expected a list, got {value!r}")
        inner = args[0] if args else Any
        return tuple(_coerce(v, inner, f"{key}[{i}]") for i, v in enumerate(value))
    if origin in (dict, Mapping) or hint is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key}: expected a table, got {value!r}")
        return dict(value)
    if dataclasses.is_dataclass(hint):
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key}: expected a table, got {value!r}")
        return from_dict(hint, value, prefix=f"{key}.")
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise ConfigError(f"{key}: expected an integer, got {value!r}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: expected a number, got {value!r}")
        if not math.isfinite(float(value)):
            raise ConfigError(f"{key}: expected a finite number, got {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
        return value
    return value


def from_dict(cls: type, data: Mapping[str, Any], prefix: str = "") -> Any:
    """Builds the frozen dataclass ``cls`` from ``data``; unknown keys raise ``ConfigError``."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for key in data:
        if key not in fields:
            raise ConfigError(f"unknown config key '{prefix}{key}' (known: {', '.join(sorted(fields))})")
    kwargs = {}
    for name in fields:
        if name in data:
            kwargs[name] = _coerce(data[name], hints[name], f"{prefix}{name}")
    try:
        return cls(**kwargs)
    except TypeError as err:
        raise ConfigError(f"{prefix or 'config'}: {err}") from None


def to_dict(obj: Any) -> Any:
    """Turns a (nested) dataclass into plain dicts, lists and scalars."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        return {k: to_dict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    return obj


def parse_value(text: str) -> Any:
    """Parses a ``--set`` value as a TOML literal (``8``, ``1e-3``, ``true``, ``[20, 40]``)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(data: dict, overrides: list[str] | tuple[str, ...]) -> dict:
    """Returns a copy of ``data`` with ``key.sub=value`` overrides applied."""
    out = _deepcopy(data)
    for item in overrides or ():
        if "=" not in item:
            raise ConfigError(f"override '{item}' is not of the form key=value")
        key, text = item.split("=", 1)
        key = key.strip()
        if not key:
            raise ConfigError(f"override '{item}' has an empty key")
        node = out
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"override '{item}': '{part}' is not a table")
        node[parts[-1]] = parse_value(text.strip())
    return out


def _deepcopy(d: Any) -> Any:
    if isinstance(d, dict):
        return {k: _deepcopy(v) for k, v in d.items()}
    if isinstance(d, list):
        return [_deepcopy(v) for v in d]
    return d


def shipped_configs(folder: str = "") -> tuple[str, ...]:
    """The names of the configs shipped in ``CONFIG_DIR / folder`` (``sata_lstm``, ...)."""
    return tuple(sorted(p.stem for p in (CONFIG_DIR / folder).glob("*.toml")))


def config_file(name: str | Path, folder: str = "") -> Path:
    """A config file: ``name`` itself if it exists, else the shipped config of that name.

    ``jaxglove train --config sata_lstm`` and ``--config configs/sata_lstm.toml`` (outside a source
    tree too) name the same shipped file; sweep configs are looked up in ``folder = "sweeps"``.

    Raises:
      ConfigError: neither a file nor a shipped config (the shipped names listed).
    """
    path = Path(name)
    if path.exists():
        return path
    shipped = CONFIG_DIR / folder / (path.name if path.suffix == ".toml" else f"{path.name}.toml")
    if path.parent in (Path("."), Path("configs"), Path("configs") / folder) and shipped.is_file():
        return shipped
    names = ", ".join(shipped_configs(folder))
    raise ConfigError(f"{path}: no such config file (shipped configs: {names})")


def read_toml(path: str | Path) -> dict:
    """Reads a TOML file; a missing or malformed file raises ``ConfigError`` naming it."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such config file") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: invalid TOML: {err}") from None


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v) or math.isinf(v):
            raise ConfigError(f"cannot write non-finite float {v} to TOML")
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise ConfigError(f"cannot write {type(v).__name__} to TOML")


def dumps_toml(data: Mapping[str, Any]) -> str:
    """Writes nested dicts of scalars and lists as TOML (``None`` values are left out)."""
    lines: list[str] = []
    tables: list[tuple[str, Mapping]] = []
    for k, v in data.items():
        if v is None:
            continue
        if isinstance(v, Mapping):
            tables.append((k, v))
        else:
            lines.append(f"{k} = {_toml_value(v)}")

    def emit(name: str, table: Mapping) -> None:
        lines.append("")
        lines.append(f"[{name}]")
        sub = []
        for k, v in table.items():
            if v is None:
                continue
            if isinstance(v, Mapping):
                sub.append((f"{name}.{k}", v))
            else:
                lines.append(f"{k} = {_toml_value(v)}")
        for n, t in sub:
            emit(n, t)

    for name, table in tables:
        emit(name, table)
    return "\n".join(lines).lstrip("\n") + "\n"
