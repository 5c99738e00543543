import json
import math

import numpy as np
import pytest

from jaxglove.cli import main
from jaxglove.train import evaluate, load_run, predict, train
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
