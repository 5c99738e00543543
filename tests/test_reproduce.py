"""A tiny end-to-end ``reproduce``: the real pipeline on a tiny synthetic SATA-like dataset."""

import json

import pytest

from jaxglove.data import save
from jaxglove.train.reproduce import reproduce, tables_markdown
from jaxglove.train.synthetic import synthetic_dataset

SATA_INPUTS = (
    "ext_tension_middle",
    "ext_tension_index",
    "flex_tension",
    "encoder",
    "current",
    "d_encoder",
    "d_current",
)


@pytest.fixture(scope="module")
def tiny_sata(tmp_path_factory):
    root = tmp_path_factory.mktemp("repro")
    ds = synthetic_dataset(
        n_objects=3,
        trials_per_object=6,
        test_per_object=2,
        length=60,
        input_names=SATA_INPUTS,
        extra_splits=("daily", "repeat"),
    )
    data = save(ds, root / "data")
    cfg = root / "configs"
    cfg.mkdir()
    # the same tiny LSTM as tests/train (one compilation per session), and a fitted LR
    (cfg / "lstm.toml").write_text(
        'protocol = "sata"\nepochs = 3\nbatch_size = 16\nseed = 0\n\n[model]\nname = "lstm"\n'
        "hidden_size = 8\nwindow = 8\nnum_features = 7\n"
    )
    (cfg / "lr.toml").write_text(
        'protocol = "sata"\nepochs = 1\nseed = 0\n\n[model]\nname = "lr"\nwindow = 8\nnum_features = 7\n'
    )
    return root, data, cfg


def test_tiny_reproduce_writes_results_tables_figures_and_runs(tiny_sata):
    root, data, cfg = tiny_sata
    out = root / "out"
    seen = []
    res = reproduce(
        "sata",
        out,
        data=data,
        models=["lr", "lstm"],
        config_dir=cfg,
        t_study=False,
        progress_fn=lambda stage, info: seen.append(stage),
    )
    saved = json.loads((out / "results.json").read_text())
    assert saved["models"].keys() == {"lr", "lstm"}
    for m in saved["models"].values():
        assert {"rmse", "mae", "mape"} <= set(m) and m["rmse"] > 0
    assert set(saved["per_object"]["lstm"]) == {"O1", "O2", "O3"}
    assert saved["repeat"]["lstm"]["rmse"] is not None and set(saved["daily"]["lr"]) == {"O1", "O2", "O3"}
    rmse = {k: saved["models"][k]["rmse"] for k in ("lstm", "lr")}
    assert saved["orderings"]["lstm < lr"] is (rmse["lstm"] < rmse["lr"])
    assert saved["wall_time_s"]["total_s"] > 0
    tables = (out / "tables.md").read_text()
    assert "Table III" in tables and "Table IV" in tables and "Table V" in tables
    # Table III holds each model's saved test numbers, Table IV its per-object RMSE
    for name, label in (("lstm", "LSTM"), ("lr", "LR")):
        m = saved["models"][name]
        assert f"| {label} | {m['rmse']:.3f} | {m['mae']:.3f} | {m['mape']:.1f} |" in tables, name
        per = saved["per_object"][name]
        assert f"| {label} | " + " | ".join(f"{per[o]:.2f}" for o in ("O1", "O2", "O3")) + " |" in tables, name
    for fig in ("fig_traces.png", "fig_per_object_rmse.png", "fig_hysteresis.png"):
        assert (out / fig).stat().st_size > 1000, fig
    assert "figures_error" not in saved
    assert (out / "runs" / "lstm" / "run.json").exists() and (out / "runs" / "lr" / "run.json").exists()
    assert "model" in seen and "epoch" in seen

    # the run directories work with `jaxglove evaluate`
    from jaxglove.cli import main

    assert main(["evaluate", str(out / "runs" / "lstm"), "--data", str(data), "--split", "repeat", "--json"]) == 0

    # a second call reuses the finished runs
    again = reproduce("sata", out, data=data, models=["lstm"], config_dir=cfg, t_study=False)
    assert again["models"]["lstm"]["rmse"] == pytest.approx(res["models"]["lstm"]["rmse"])
    assert again["wall_time_s"]["train_lstm_s"] < res["wall_time_s"]["train_lstm_s"]


def test_reproduce_rejects_unknown_models(tiny_sata):
    root, data, cfg = tiny_sata
    with pytest.raises(Exception, match="unknown model 'bt_lstm' for sata"):
        reproduce("sata", root / "bad", data=data, models=["bt_lstm"], config_dir=cfg)


def test_model_overrides_reach_only_the_models_that_have_the_key(tiny_sata):
    root, data, cfg = tiny_sata
    out = root / "unroll"
    reproduce(
        "sata",
        out,
        data=data,
        models=["lr", "lstm"],
        config_dir=cfg,
        t_study=False,
        overrides=["model.unroll=2", "epochs=1"],
    )
    lstm = json.loads((out / "runs" / "lstm" / "config.json").read_text())
    lr = json.loads((out / "runs" / "lr" / "config.json").read_text())
    assert lstm["model"]["unroll"] == 2 and lstm["epochs"] == 1
    assert "unroll" not in lr["model"] and lr["epochs"] == 1
    with pytest.raises(Exception, match="no model among lr, lstm has config key 'unrol'"):
        reproduce("sata", root / "typo", data=data, models=["lr", "lstm"], config_dir=cfg, overrides=["model.unrol=2"])
    assert not (root / "typo").exists()


def test_sata_stiffness_table_pools_the_deformable_objects():
    from types import SimpleNamespace

    from jaxglove.train.reproduce import _sata_extras

    ds = SimpleNamespace(trials=[], meta={"objects": {"O1": {}, "O2": {}, "O7": {"rigid": True}}})
    per = {
        "O1": {"rmse": 3.0, "n": 1, "mape": 1.0},
        "O2": {"rmse": 4.0, "n": 1, "mape": 2.0},
        "O7": {"rmse": 100.0, "n": 2, "mape": 3.0},
    }
    test = {
        "per_object": {o: {"rmse": 0.5, "n": 1} for o in per},
        "targets": {"stiffness": {"rmse": 70.0}},
        "per_object_stiffness": per,
        "worst_trials": [],
    }
    results = {
        "paper": "sata",
        "quick": True,
        "models": {"sata_lstm": {"rmse": 0.5, "mae": 0.4, "mape": 9.0, "unit": "N"}},
    }
    _sata_extras(results, {"sata_lstm": {"test": test}}, ds, quick=True)
    st = results["stiffness"]["sata_lstm"]
    assert st["rmse_deformable"] == pytest.approx((0.5 * (9.0 + 16.0)) ** 0.5)  # O7 (rigid) left out
    assert st["mape_per_object"] == {"O1": 1.0, "O2": 2.0, "O7": 3.0}
    assert "| SATA-LSTM | 70.0 | 3.5 | 3.0 | 4.0 | 100.0 |" in tables_markdown(results)


def test_orderings_and_their_margins():
    from jaxglove.train.reproduce import _orderings

    models = {
        "lr": {"rmse": 2.0, "rmse_deformable": 1.0},
        "lstm": {"rmse": 1.0, "rmse_deformable": 1.0},
        "lstm_stiffness": {"rmse": 0.5, "rmse_deformable": 1.0},
        "sata_lstm": {"rmse": 1.1},
    }
    holds, margins = _orderings("sata", {"models": models})
    assert holds == {
        "sata_lstm < lstm": False,
        "lstm_stiffness < lstm": True,
        "lstm < lr": True,
        "sata_lstm < lstm_stiffness": False,
        "sata_lstm < lstm (deformable objects only)": None,
        "lstm_stiffness < lstm (deformable objects only)": False,  # a tie is not below
        "lstm < lr (deformable objects only)": False,
        "sata_lstm < lstm_stiffness (deformable objects only)": None,
    }
    assert margins["sata_lstm < lstm"] == pytest.approx(10.0) and margins["lstm < lr"] == pytest.approx(-50.0)
    assert margins["lstm_stiffness < lstm (deformable objects only)"] == 0.0
    assert margins["sata_lstm < lstm (deformable objects only)"] is None
    bt = {"lstm": {"rmse": 1.0}, "lstm_boa": {"rmse": 0.8}, "bt_lstm": {"rmse": 0.8}}
    holds, margins = _orderings("bt", {"models": bt})
    assert holds == {"bt_lstm <= lstm_boa": True, "bt_lstm < lstm": True, "lstm_boa < lstm": True}
    assert margins["bt_lstm < lstm"] == pytest.approx(-20.0)
    assert _orderings("sgpn", {"models": {"sgpn": {"rmse": 1.0}}}) == ({}, {})
