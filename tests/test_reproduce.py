"""A tiny end-to-end ``reproduce``: the real pipeline on a tiny synthetic SATA-like dataset."""

import json

import pytest

from jaxglove.data import save
from jaxglove.train.reproduce import reproduce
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
    # the oracle diagnostic as a fitted LR (no compilation): the 7 inputs and the stiffness target
    inputs = ", ".join(f'"{n}"' for n in (*SATA_INPUTS, "stiffness"))
    (cfg / "lstm_oracle.toml").write_text(
        f'protocol = "sata"\nepochs = 1\nseed = 0\ninputs = [{inputs}]\n\n[model]\nname = "lr"\n'
        "window = 8\nnum_features = 8\n"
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
        models=["lr", "lstm", "lstm_oracle"],
        config_dir=cfg,
        t_study=False,
        progress_fn=lambda stage, info: seen.append(stage),
    )
    saved = json.loads((out / "results.json").read_text())
    assert saved["models"].keys() == {"lr", "lstm", "lstm_oracle"}
    # one protocol seed and one model seed: the multi-seed format with n = 1
    assert saved["seeds"] == {"protocol": [0], "model": [0]} and saved["spread_over"] == "model seeds"
    assert saved["per_seed"]["0"]["rmse"]["lstm"] == saved["models"]["lstm"]["rmse"]
    assert (
        saved["spread"]["models"]["lstm"]["rmse"]["n"] == 1 and saved["spread"]["models"]["lstm"]["rmse"]["std"] is None
    )
    assert saved["ordering_seeds"]["lstm < lr"]["n"] == 1 and saved["ordering_seeds"]["lstm < lr"]["n_runs"] == 1
    oracle, lstm = saved["models"]["lstm_oracle"]["rmse"], saved["models"]["lstm"]["rmse"]
    assert saved["diagnostics"]["lstm_oracle < lstm"] is (oracle < lstm)
    assert "lstm_oracle < lstm" not in saved["orderings"]
    assert saved["diagnostic_margins_pct"]["lstm_oracle < lstm"] == pytest.approx(
        100 * (saved["models"]["lstm_oracle"]["rmse"] / saved["models"]["lstm"]["rmse"] - 1)
    )
    oracle_cfg = json.loads((out / "runs" / "lstm_oracle" / "config.json").read_text())
    assert oracle_cfg["inputs"][-1] == "stiffness" and oracle_cfg["inputs"][:-1] == list(SATA_INPUTS)
    for m in saved["models"].values():
        assert {"rmse", "mae", "mape"} <= set(m) and m["rmse"] > 0
    assert set(saved["per_object"]["lstm"]) == {"O1", "O2", "O3"}
    assert saved["repeat"]["lstm"]["rmse"] is not None and set(saved["daily"]["lr"]) == {"O1", "O2", "O3"}
    rmse = {k: saved["models"][k]["rmse"] for k in ("lstm", "lr")}
    assert saved["orderings"]["lstm < lr"] is (rmse["lstm"] < rmse["lr"])
    assert saved["wall_time_s"]["total_s"] > 0
    tables = (out / "tables.md").read_text()
    assert "Table III" in tables and "Table IV" in tables and "Table V" in tables
    assert "Stiffness value (diagnostic" in tables and "±" not in tables
    assert "| claim | holds | RMSE a vs b (%) |" in tables  # the single-seed orderings table
    # Table III holds each model's saved test numbers, Table IV its per-object RMSE
    for name, label in (("lstm", "LSTM"), ("lr", "LR")):
        m = saved["models"][name]
        assert f"| {label} | {m['rmse']:.3f} | {m['mae']:.3f} | {m['mape']:.1f} |" in tables, name
        per = saved["per_object"][name]
        assert f"| {label} | " + " | ".join(f"{per[o]:.2f}" for o in ("O1", "O2", "O3")) + " |" in tables, name
    for fig in ("fig_traces.png", "fig_per_object_rmse.png", "fig_hysteresis.png", "fig_seeds.png"):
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


def _fake_protocol(monkeypatch, calls):
    """`get_protocol("sata").simulate` replaced by a tiny synthetic dataset per seed (no plant)."""
    import jaxglove.data.protocols as protocols

    class Fake:
        @staticmethod
        def simulate(seed=0, quick=False, progress=False, **_):
            calls.append(seed)
            return synthetic_dataset(
                n_objects=3,
                trials_per_object=6,
                test_per_object=2,
                length=60,
                seed=seed,
                input_names=SATA_INPUTS,
                extra_splits=("daily", "repeat"),
            )

    monkeypatch.setattr(protocols, "get_protocol", lambda name: Fake)


def test_protocol_and_model_seeds_write_each_seed_and_the_means(tiny_sata, monkeypatch, capsys):
    import numpy as np

    root, _, cfg = tiny_sata
    calls = []
    _fake_protocol(monkeypatch, calls)
    out = root / "seeds"
    seen = []
    res = reproduce(
        "sata",
        out,
        models=["lr", "lstm"],
        config_dir=cfg,
        seeds=[3, 1],
        model_seeds=[0, 2],
        progress_fn=lambda stage, info: seen.append((stage, info.get("seed"))),
    )
    assert calls == [3, 1] and ("seed", 3) in seen and ("seed", 1) in seen
    saved = json.loads((out / "results.json").read_text())
    assert saved["seeds"] == {"protocol": [3, 1], "model": [0, 2]} and saved["spread_over"] == "protocol seeds"
    per = {p: json.loads((out / f"seed{p}" / "results.json").read_text()) for p in (3, 1)}
    for p, r in per.items():
        assert r["seeds"] == {"protocol": [p], "model": [0, 2]}
        assert (out / f"seed{p}" / "runs" / "lstm" / "run.json").exists()  # the config's own seed 0
        assert (out / f"seed{p}" / "runs" / "lstm_seed2" / "run.json").exists()
        assert json.loads((out / f"seed{p}" / "runs" / "lstm_seed2" / "config.json").read_text())["seed"] == 2
        by = r["per_seed"][str(p)]["rmse_by_model_seed"]["lstm"]
        assert r["models"]["lstm"]["rmse"] == pytest.approx(np.mean([by["0"], by["2"]]))
        assert r["spread"]["models"]["lstm"]["rmse"]["std"] == pytest.approx(np.std([by["0"], by["2"]], ddof=1))
        m = {s: 100 * (by[s] / r["per_seed"][str(p)]["rmse_by_model_seed"]["lr"][s] - 1) for s in ("0", "2")}
        o = r["ordering_seeds"]["lstm < lr"]
        assert o["model_seed_margins_pct"][str(p)] == pytest.approx(m)
        assert o["model_seed_spread_pct"][str(p)] == pytest.approx(np.std(list(m.values()), ddof=1))
        assert o["held_runs"] == sum(v < 0 for v in m.values()) and o["n_runs"] == 2
        assert (out / f"seed{p}" / "tables.md").read_text().count("±") > 0
    means = [per[p]["models"]["lstm"]["rmse"] for p in (3, 1)]
    assert saved["models"]["lstm"]["rmse"] == pytest.approx(np.mean(means))
    s = saved["spread"]["models"]["lstm"]["rmse"]
    assert (s["std"], s["min"], s["max"], s["n"]) == (pytest.approx(np.std(means, ddof=1)), min(means), max(means), 2)
    o = saved["ordering_seeds"]["lstm < lr"]
    assert o["held"] == sum(per[p]["orderings"]["lstm < lr"] for p in (3, 1)) and o["n"] == 2 and o["n_runs"] == 4
    assert o["margins_pct"] == {str(p): per[p]["ordering_margins_pct"]["lstm < lr"] for p in (3, 1)}
    assert set(saved["per_seed"]) == {"3", "1"} and saved["data"] == [per[3]["data"], per[1]["data"]]
    assert "t_study" not in saved  # the tiny configs have no sata_lstm
    tables = (out / "tables.md").read_text()
    assert "held on (protocol seeds)" in tables and "per protocol seed" in tables and "±" in tables
    assert (out / "fig_seeds.png").stat().st_size > 1000 and "figures_error" not in saved
    assert res["models"] == saved["models"]

    # the command line on the same directory: every run reused, the orderings printed as k of n
    import jaxglove.train.reproduce as rp
    from jaxglove.cli import main

    monkeypatch.setattr(rp, "CONFIG_DIR", cfg)
    argv = ["reproduce", "sata", "--out", str(out), "--seeds", "3,1", "--model-seeds", "0,2", "--models", "lr,lstm"]
    assert main([*argv, "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "means over the protocol seeds (3, 1)" in printed
    assert f"lstm < lr: held on {o['held']} of 2 protocol seeds, {o['held_runs']} of 4 runs" in printed
    again = json.loads((out / "results.json").read_text())["models"]
    assert {k: v["rmse"] for k, v in again.items()} == {k: v["rmse"] for k, v in saved["models"].items()}


def test_seed_errors_are_one_line_and_write_nothing(tiny_sata, capsys):
    from jaxglove.cli import main

    root, data, cfg = tiny_sata
    out = root / "never"
    for argv, msg in (
        (["--seeds", "0,a"], "--seeds: expected comma-separated integers such as 0,1,2, got '0,a'"),
        (["--model-seeds", ""], "--model-seeds: expected comma-separated integers"),
        (["--seeds", "0,1,0"], "--seeds: seed 0 is given twice"),
        (["--seeds", "-1"], "--seeds: seeds are integers >= 0, got -1"),
        (["--seed", "1", "--seeds", "0,1"], "--seed and --seeds both give the protocol seed"),
        (["--data", str(data), "--seeds", "0,1"], "--data is one dataset: several --seeds need the protocol simulated"),
        (["--model-seeds", "0,1", "--set", "seed=4"], "--model-seeds and --set seed=... both set the model seed"),
    ):
        assert main(["reproduce", "sata", "--out", str(out), "--quiet", *argv]) == 2, argv
        err = capsys.readouterr().err
        assert err.startswith(f"jaxglove: error: {msg}") and err.count("\n") == 1, err
    assert not out.exists()


def test_stiffness_summary_takes_the_worst_deformable_object():
    from jaxglove.train.reproduce import stiffness_summary

    def blk(per):
        return {"per_object": {o: {"mae_pct": a, "rmse_pct": b} for o, (a, b) in per.items()}}

    st = {
        "contact_force_n": 0.2,
        "all": blk({"O1": (40.0, 50.0), "O2": (60.0, 55.0), "O7": (90.0, 95.0)}),
        "in_contact": blk({"O1": (5.0, 7.1), "O2": (3.0, 4.0), "O7": (80.0, 85.0)}),
    }
    w = stiffness_summary(st, {"O7"})["worst_deformable"]  # O7 (rigid) left out
    assert w["all"] == {"mae_pct": 60.0, "mae_pct_object": "O2", "rmse_pct": 55.0, "rmse_pct_object": "O2"}
    assert w["in_contact"] == {"mae_pct": 5.0, "mae_pct_object": "O1", "rmse_pct": 7.1, "rmse_pct_object": "O1"}


def test_orderings_and_their_margins():
    from jaxglove.train.reproduce import _orderings

    models = {
        "lr": {"rmse": 2.0, "rmse_deformable": 1.0},
        "lstm": {"rmse": 1.0, "rmse_deformable": 1.0},
        "lstm_stiffness": {"rmse": 0.5, "rmse_deformable": 1.0},
        "sata_lstm": {"rmse": 1.1},
        "lstm_oracle": {"rmse": 0.75, "rmse_deformable": 0.9},
    }
    groups = _orderings("sata", {"models": models})
    holds, margins = groups["orderings"]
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
    d_holds, d_margins = groups["diagnostics"]
    assert d_holds == {"lstm_oracle < lstm": True, "lstm_oracle < lstm (deformable objects only)": True}
    assert d_margins["lstm_oracle < lstm"] == pytest.approx(-25.0)
    assert d_margins["lstm_oracle < lstm (deformable objects only)"] == pytest.approx(-10.0)
    bt = {"lstm": {"rmse": 1.0}, "lstm_boa": {"rmse": 0.8}, "bt_lstm": {"rmse": 0.8}}
    groups = _orderings("bt", {"models": bt})
    assert set(groups) == {"orderings"}
    holds, margins = groups["orderings"]
    assert holds == {"bt_lstm <= lstm_boa": True, "bt_lstm < lstm": True, "lstm_boa < lstm": True}
    assert margins["bt_lstm < lstm"] == pytest.approx(-20.0)
    assert _orderings("sgpn", {"models": {"sgpn": {"rmse": 1.0}}}) == {"orderings": ({}, {})}


def test_shipped_oracle_config_adds_the_stiffness_target_as_eighth_input():
    from jaxglove.config import CONFIG_DIR
    from jaxglove.data.protocols.sata import INPUTS
    from jaxglove.train.config import load_config
    from jaxglove.train.reproduce import QUICK, _overrides

    cfg = load_config(CONFIG_DIR / "lstm_oracle.toml", _overrides("sata", "lstm_oracle", True, [], "lstm"))
    lstm = load_config(CONFIG_DIR / "lstm.toml", _overrides("sata", "lstm", True, [], "lstm"))
    assert cfg.inputs == (*INPUTS, "stiffness") and cfg.model["num_features"] == 8
    assert QUICK["sata"]["lstm_oracle"] == QUICK["sata"]["lstm"]  # the same quick settings as the plain LSTM
    diff = {k for k in cfg.to_dict() if cfg.to_dict()[k] != lstm.to_dict()[k]}
    assert diff == {"inputs", "model"}
    assert {k for k in cfg.model if cfg.model[k] != lstm.model[k]} == {"num_features"}
