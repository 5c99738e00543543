"""configs/<model>.toml: the nine paper configurations build through get_model."""

from pathlib import Path

import pytest

from jaxglove.config import CONFIG_DIR, read_toml
from jaxglove.nn import build_model

NAMES = ("sata_lstm", "lstm", "lstm_stiffness", "fc", "lr", "rf", "bt_lstm", "lstm_boa", "lstm_bt", "sgpn")
TOP = {"protocol", "epochs", "batch_size", "learning_rate", "weight_decay", "seed", "inputs", "val_weights", "model"}
EPOCHS = {"sata": 500, "bt": 2000, "sgpn": 100}
BT_INPUTS = (
    "grasp_state",
    "moving_state",
    "cmd_position",
    "position",
    "flex_tension",
    "ext_tension",
    "flex_bending",
    "ext_bending",
)


@pytest.mark.parametrize("name", NAMES)
def test_config_builds_through_get_model(name):
    data = read_toml(Path(CONFIG_DIR) / f"{name}.toml")
    assert set(data) <= TOP and {"protocol", "epochs", "batch_size", "learning_rate", "model"} <= set(data)
    assert data["epochs"] == EPOCHS[data["protocol"]] and data["batch_size"] == 32
    assert data["learning_rate"] == 1e-3
    model = build_model(data["model"])
    assert model.name == data["model"]["name"]
    for key, value in data["model"].items():
        if key != "name":
            got = getattr(model.config, key)
            assert got == (tuple(value) if isinstance(value, list) else value), key
    n_inputs = len(data.get("inputs", BT_INPUTS if data["protocol"] == "bt" else ())) or model.config.num_features
    assert model.config.num_features == n_inputs, name


def test_lstm_bt_drops_the_bending_channels():
    data = read_toml(Path(CONFIG_DIR) / "lstm_bt.toml")
    assert tuple(data["inputs"]) == BT_INPUTS[:6]
    m = data["model"]
    assert (m["name"], m["num_layers"], m["hidden_size"], m["num_features"]) == ("lstm", 3, 128, 6)
