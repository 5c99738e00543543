import dataclasses

import pytest

from jaxglove import config


@dataclasses.dataclass(frozen=True)
class Inner:
    size: int = 3
    rate: float = 1.0


@dataclasses.dataclass(frozen=True)
class Outer:
    name: str = "x"
    inner: Inner = Inner()
    sizes: tuple[int, ...] = (1, 2)
    maybe: float | None = None


def test_from_dict_builds_nested_frozen():
    cfg = config.from_dict(Outer, {"name": "y", "inner": {"size": 5}, "sizes": [4]})
    assert cfg == Outer(name="y", inner=Inner(size=5), sizes=(4,))
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.name = "z"


def test_unknown_key_is_named():
    with pytest.raises(config.ConfigError, match="inner.bogus"):
        config.from_dict(Outer, {"inner": {"bogus": 1}})
    with pytest.raises(config.ConfigError, match="'typo'"):
        config.from_dict(Outer, {"typo": 1})


def test_type_errors_name_the_key():
    with pytest.raises(config.ConfigError, match="inner.size"):
        config.from_dict(Outer, {"inner": {"size": "big"}})
    with pytest.raises(config.ConfigError, match="inner.rate"):
        config.from_dict(Outer, {"inner": {"rate": float("nan")}})


def test_overrides_and_toml_roundtrip(tmp_path):
    data = config.apply_overrides(
        {"epochs": 500, "model": {"name": "lstm"}}, ["epochs=8", "model.hidden_size=64", "model.name=bt_lstm"]
    )
    assert data == {"epochs": 8, "model": {"name": "bt_lstm", "hidden_size": 64}}
    path = tmp_path / "c.toml"
    path.write_text(config.dumps_toml({"a": 1.5, "b": [1, 2], "s": 'q"t', "t": {"u": True, "v": {"w": "x"}}}))
    assert config.read_toml(path) == {"a": 1.5, "b": [1, 2], "s": 'q"t', "t": {"u": True, "v": {"w": "x"}}}
    with pytest.raises(config.ConfigError, match="key=value"):
        config.apply_overrides({}, ["epochs"])


def test_missing_and_bad_files(tmp_path):
    with pytest.raises(config.ConfigError, match="no such config"):
        config.read_toml(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("a = = 1")
    with pytest.raises(config.ConfigError, match="invalid TOML"):
        config.read_toml(bad)
