import json
import math

import numpy as np
import pytest

from jaxglove.cli import main
from jaxglove.train import Run, evaluate, load_run, predict, train
from jaxglove.train import metrics as M
from jaxglove.train.synthetic import synthetic_dataset


def test_metrics_by_hand_including_mape_exclusion():
    y = np.array([0.2, 1.0, 2.0, -4.0])
    p = np.array([0.4, 1.5, 1.0, -3.0])
    m = M.regression_metrics(y, p)
    assert m["rmse"] == pytest.approx(math.sqrt((0.04 + 0.25 + 1 + 1) / 4))
    assert m["mae"] == pytest.approx(0.675)
    # |y| = 0.2 < 0.5 N is left out: (0.5/1 + 1/2 + 1/4) / 3
    assert m["mape"] == pytest.approx(100 * (0.5 + 0.5 + 0.25) / 3)
    assert m["n_mape"] == 3
    assert M.mape(y, p, min_abs=0.0) == pytest.approx(100 * (1.0 + 0.5 + 0.5 + 0.25) / 4)
    assert M.mape(np.array([0.1]), np.array([1.0])) is None


def test_force_and_angle_bins_and_bending_extremes():
    y = np.array([0.5, 1.2, 1.8, 3.9])
    p = y + np.array([0.1, -0.2, 0.4, 1.0])
    bins = M.force_ranges(y, p)
    assert [(b["lo"], b["hi"], b["n"]) for b in bins] == [(0, 1, 1), (1, 2, 2), (2, 3, 0), (3, 4, 1)]
    assert bins[1]["rmse"] == pytest.approx(math.sqrt((0.04 + 0.16) / 2)) and bins[2]["rmse"] is None
    ang = M.angle_ranges(np.array([10.0, 40.0, 350.0, 400.0]), np.array([1.0, 2.0, 3.0, 4.0]))
    assert len(ang) == 11 and ang[0]["n"] == 1 and ang[1]["rmse"] == 2.0 and ang[9]["rmse"] == 3.0
    assert ang[10]["hi"] is None and ang[10]["rmse"] == 4.0
    w = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.5], [1.0, 3.0, 0.0]])
    np.testing.assert_allclose(M.cumulative_change(w), [2.0, 0.5, 5.0])
    ext = M.extremes_rmse(M.cumulative_change(w), np.array([1.0, 2.0, 3.0]), k=1)
    assert ext == {"k": 1, "smallest": 2.0, "largest": 3.0}


def test_fingertip_table_by_hand():
    names = [f"{f}_tip_{a}" for f in ("thumb", "index") for a in "xyz"] + ["palm_x"]
    t = np.zeros((3, 7))
    t[:, 0] = [0.0, 0.03, 0.04]  # thumb tip moves along x: extent 0.04 m
    p = t.copy()
    p[:, 1] = [0.0, 0.003, 0.004]  # 0, 3, 4 mm errors along y
    tab = M.fingertip_metrics(names, t, p, scale=1000.0)
    assert tab["thumb"]["max_error"] == pytest.approx(4.0)
    assert tab["thumb"]["rmse"] == pytest.approx(math.sqrt((9 + 16) / 3))
    assert tab["thumb"]["distance"] == pytest.approx(40.0)
    assert tab["thumb"]["nrmse"] == pytest.approx(100 * math.sqrt(25 / 3) / 40)
    assert tab["index"]["distance"] == 0.0 and tab["index"]["nrmse"] is None
    assert set(tab) == {"thumb", "index", "average"}


def test_evaluate_matches_predictions_and_load_run(tiny_run, tiny_ds):
    run_dir, res = tiny_run
    run = load_run(run_dir)
    model, params, normalizer, config = run
    assert model.name == "lstm" and config.inputs == tiny_ds.input_names
    ids = tiny_ds.trial_indices("test")
    p = predict(run, tiny_ds, ids)
    assert p.y_pred.shape == (sum(tiny_ds.trial_lengths()[ids] - 7), 1)
    ev = evaluate(run_dir, tiny_ds, "test")
    err = p.y_pred[:, 0] - p.y_true[:, 0]
    assert ev["rmse"] == pytest.approx(float(np.sqrt(np.mean(err**2))))
    assert ev["unit"] == "N" and ev["n_windows"] == len(err)
    assert set(ev["per_object"]) == {"O1", "O2", "O3"}
    assert sum(b["n"] for b in ev["per_force_range"]) == len(err)
    worst = ev["worst_trials"][0]
    assert worst["rmse"] == pytest.approx(max(float(np.sqrt(np.mean(err[p.trial == i] ** 2))) for i in ids))
    with pytest.raises(Exception, match="no 'daily' trials"):
        evaluate(run, tiny_ds, "daily")


def test_evaluate_json_cli(tiny_run, tiny_ds_dir, capsys):
    run_dir, _ = tiny_run
    assert main(["evaluate", str(run_dir), "--data", str(tiny_ds_dir), "--json", "--mape-min", "1.0"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"rmse", "mae", "mape", "per_object", "per_force_range", "worst_trials", "targets"} <= set(out)
    assert out["mape_min_abs"] == 1.0 and isinstance(out["rmse"], float)


def test_fitted_model_with_bending_channel(tmp_path):
    names = (
        "grasp_state",
        "moving_state",
        "cmd_position",
        "position",
        "flex_tension",
        "ext_tension",
        "flex_bending",
        "ext_bending",
    )
    ds = synthetic_dataset(
        n_objects=2,
        trials_per_object=4,
        test_per_object=2,
        length=50,
        input_names=names,
        with_stiffness=False,
        protocol="bt",
    )
    res = train(ds, model={"name": "lr", "window": 5, "num_features": 8}, epochs=1, run_dir=tmp_path / "lr")
    assert res.history[0]["fit_windows"] > 0
    ev = evaluate(tmp_path / "lr", ds, "test", extremes_k=10)
    assert sum(b["n"] for b in ev["per_angle_range"]) == ev["n_windows"]
    assert ev["bending_change"]["k"] == 10 and ev["bending_change"]["unit"] == "rad"
    assert ev["rmse"] < float(np.std(ds.y[:, 0]))  # better than predicting the mean


def test_contact_mask_relative_and_stiffness_metrics_by_hand():
    force = np.array([0.0, 0.2, 0.21, 3.0, 5.0, 0.1])
    np.testing.assert_array_equal(M.contact_mask(force), [False, False, True, True, True, False])  # above 0.2 N
    np.testing.assert_array_equal(M.contact_mask(force, 1.0), [False, False, False, True, True, False])
    r = M.relative_metrics(np.array([500.0, 500.0, 1500.0]), np.array([400.0, 600.0, 1800.0]))
    assert r["mae"] == pytest.approx(500 / 3) and r["rmse"] == pytest.approx(math.sqrt((1e4 + 1e4 + 9e4) / 3))
    assert r["mae_pct"] == pytest.approx(100 * (500 / 3) / (2500 / 3)) and r["n"] == 3
    assert r["rmse_pct"] == pytest.approx(100 * r["rmse"] / (2500 / 3))
    assert M.relative_metrics(np.zeros(0), np.zeros(0)) == {
        "mae": None,
        "rmse": None,
        "mae_pct": None,
        "rmse_pct": None,
        "n": 0,
    }
    objects = np.array(["O1", "O1", "O1", "O2", "O2", "O2"])
    k = np.array([500.0, 500.0, 500.0, 1000.0, 1000.0, 1000.0])
    k_hat = np.array([1200.0, 1200.0, 550.0, 900.0, 1100.0, 700.0])
    st = M.stiffness_metrics(objects, k, k_hat, M.contact_mask(force), 0.2)
    assert st["contact_force_n"] == 0.2
    assert st["all"]["n"] == 6 and st["in_contact"]["n"] == 3
    assert st["all"]["per_object"]["O1"]["mae_pct"] == pytest.approx(100 * (700 + 700 + 50) / 3 / 500)
    assert st["in_contact"]["per_object"]["O1"]["mae_pct"] == pytest.approx(10.0)  # the 550 window alone
    assert st["in_contact"]["per_object"]["O2"]["mae"] == pytest.approx(100.0)  # 900 and 1100; 700 is out
    assert st["in_contact"]["mae"] == pytest.approx(250 / 3)
    none = M.stiffness_metrics(objects, k, k_hat, np.zeros(6, bool), 0.2)["in_contact"]
    assert none["n"] == 0 and none["per_object"]["O1"]["mae_pct"] is None


def test_summary_by_hand():
    s = M.summary([1.0, None, 2.0, 6.0])
    assert s["mean"] == pytest.approx(3.0) and s["n"] == 3 and (s["min"], s["max"]) == (1.0, 6.0)
    assert s["std"] == pytest.approx(math.sqrt(((1 - 3) ** 2 + (2 - 3) ** 2 + (6 - 3) ** 2) / 2))  # ddof 1
    assert M.summary([4.0]) == {"mean": 4.0, "std": None, "min": 4.0, "max": 4.0, "n": 1}
    assert M.summary([None]) == {"mean": None, "std": None, "min": None, "max": None, "n": 0}


@pytest.fixture(scope="module")
def stiffness_lr(tmp_path_factory, tiny_ds):
    """A fitted LR that estimates force and stiffness (no compilation)."""
    run_dir = tmp_path_factory.mktemp("runs") / "lr_k"
    model = {"name": "lr", "window": 5, "num_features": 7, "targets": ["force", "stiffness"]}
    train(tiny_ds, model=model, epochs=1, run_dir=run_dir)
    return run_dir


def test_evaluate_reports_stiffness_on_all_and_in_contact_windows(stiffness_lr, tiny_ds):
    ev = evaluate(stiffness_lr, tiny_ds, "test", contact_force=0.5)
    p = predict(load_run(stiffness_lr), tiny_ds, tiny_ds.trial_indices("test"))
    st = ev["stiffness"]
    contact = p.y_true[:, 0] > 0.5
    assert 0 < contact.sum() < len(contact) and st["contact_force_n"] == 0.5
    assert st["in_contact"]["n"] == int(contact.sum()) and st["all"]["n"] == len(contact)
    err = np.abs(p.y_pred[:, 1] - p.y_true[:, 1])
    objects = np.array([tiny_ds.trials[i].object for i in p.trial])
    for o in ("O1", "O3"):
        m = contact & (objects == o)
        want = 100 * err[m].mean() / np.abs(p.y_true[m, 1]).mean()
        assert st["in_contact"]["per_object"][o]["mae_pct"] == pytest.approx(want)
    assert st["all"]["mae"] == pytest.approx(err.mean())


def test_evaluate_cli_prints_the_stiffness_and_takes_contact_force(stiffness_lr, tiny_ds_dir, capsys):
    assert main(["evaluate", str(stiffness_lr), "--data", str(tiny_ds_dir)]) == 0
    out = capsys.readouterr().out
    assert "stiffness, all windows:" in out and "stiffness, in contact (force > 0.2 N):" in out
    assert main(["evaluate", str(stiffness_lr), "--data", str(tiny_ds_dir), "--json", "--contact-force", "1.5"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["stiffness"]["contact_force_n"] == 1.5
    assert res["stiffness"]["in_contact"]["n"] < res["stiffness"]["all"]["n"]


def test_a_target_channel_as_input_carries_the_stiffness(tiny_ds):
    from jaxglove.train.loop import select_channels

    names = (*tiny_ds.input_names, "stiffness")
    x, y = select_channels(tiny_ds, names, ("force",))
    np.testing.assert_array_equal(x[:, -1], tiny_ds.channel("stiffness"))
    np.testing.assert_array_equal(x[:, :-1], tiny_ds.x)
    with pytest.raises(Exception, match="input channel 'nope' is not in this sata dataset"):
        select_channels(tiny_ds, ("nope",), ("force",))
    # the synthetic force holds 0.3 k: with the true stiffness an LR estimates it better
    plain = train(tiny_ds, model={"name": "lr", "window": 8, "num_features": 7}, epochs=1)
    oracle = train(tiny_ds, model={"name": "lr", "window": 8, "num_features": 8}, epochs=1, inputs=names)
    assert oracle.config.inputs == names
    rm = lambda r: evaluate(Run(r.model, r.params, r.normalizer, r.config), tiny_ds, "test")["rmse"]
    assert rm(oracle) < 0.9 * rm(plain)
