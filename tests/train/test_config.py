import dataclasses

import pytest

from jaxglove.config import ConfigError
from jaxglove.train.config import TrainConfig, config_differences, load_config, resolve_model_table


def test_load_config_applies_dotted_overrides_and_fills_defaults(tiny_toml):
    cfg = load_config(tiny_toml, ["epochs=8", "seed=3", "model.hidden_size=64", "inputs=['x0', 'x1']"])
    assert isinstance(cfg, TrainConfig)
    assert (cfg.epochs, cfg.seed, cfg.model["hidden_size"]) == (8, 3, 64)
    assert cfg.inputs == ("x0", "x1")
    # defaults of the brief and of the model's config class are filled in
    assert (cfg.batch_size, cfg.learning_rate, cfg.weight_decay) == (16, 1e-3, 1e-5)
    assert cfg.model["num_layers"] == 2 and cfg.model_name == "lstm"
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.epochs = 1


def test_unknown_keys_are_errors_naming_the_key(tiny_toml):
    with pytest.raises(ConfigError, match="unknown config key 'epoch'"):
        load_config(tiny_toml, ["epoch=8"])
    with pytest.raises(ConfigError, match="unknown config key 'model.hiden_size'"):
        load_config(tiny_toml, ["model.hiden_size=8"])
    with pytest.raises(ConfigError, match="epochs"):
        load_config(tiny_toml, ["epochs=0"])
    with pytest.raises(ConfigError, match="model: missing key 'name'"):
        resolve_model_table({"hidden_size": 3})
    with pytest.raises(ConfigError, match="learning_rate"):
        load_config(tiny_toml, ["learning_rate=fast"])


def test_config_differences_names_model_keys(tiny_toml):
    a = load_config(tiny_toml)
    b = load_config(tiny_toml, ["model.hidden_size=9", "seed=1"])
    assert sorted(config_differences(a, b)) == ["model.hidden_size", "seed"]
    assert config_differences(a, load_config(base=a.to_dict())) == []
