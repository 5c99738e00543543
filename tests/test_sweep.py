"""Sweeps: config format, member i equals training alone, the CLI's outputs, sharding over 4 CPU devices."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import numpy as np
import pytest

from jaxglove.config import ConfigError
from jaxglove.data import save
from jaxglove.errors import JaxgloveError
from jaxglove.sweep.spec import from_document, load_spec
from jaxglove.train import load_run, train
from jaxglove.train.config import to_dict
from jaxglove.train.synthetic import synthetic_dataset

REPO = Path(__file__).resolve().parents[1]
RTOL = 1e-5  # member i of a sweep vs the same config trained alone: final and best params

TINY = {
    "protocol": "sata",
    "epochs": 2,
    "batch_size": 16,
    "stride": 2,
    "val_fraction": 0.25,
    "model": {"name": "lstm", "hidden_size": 4, "num_layers": 1, "window": 6, "num_features": 7},
}


@pytest.fixture(scope="module")
def tiny_ds():
    return synthetic_dataset(n_objects=2, trials_per_object=4, test_per_object=1, length=30, seed=1)


def _max_rel(a, b) -> float:
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    assert len(la) == len(lb)
    return max(
        float(np.max(np.abs(np.asarray(x) - np.asarray(y))) / max(float(np.max(np.abs(np.asarray(y)))), 1e-12))
        for x, y in zip(la, lb)
    )


def _alone(ds, cfg):
    opts = {k: v for k, v in to_dict(cfg).items() if k not in ("model", "epochs", "protocol")}
    return train(ds, model=cfg.model, epochs=cfg.epochs, protocol=cfg.protocol, **opts)


# ------------------------------------------------------------------------------------------ config


def test_grid_zip_dotted_and_errors(tmp_path):
    spec = from_document(
        {**TINY, "sweep": {"seed": [0, 1], "model": {"window": [6, 8]}, "learning_rate": [1e-3, 2e-3]}}
    )
    pts = spec.points()
    assert len(pts) == 8 and pts[0] == {"seed": 0, "model.window": 6, "learning_rate": 1e-3}
    assert pts[1] == {"seed": 0, "model.window": 6, "learning_rate": 2e-3}  # last axis fastest
    z = from_document({**TINY, "sweep": {"mode": "zip", "seed": [0, 1], "learning_rate": [1e-3, 2e-3]}})
    assert z.points() == [{"seed": 0, "learning_rate": 1e-3}, {"seed": 1, "learning_rate": 2e-3}]
    _, d = spec.member_dicts(["epochs=5"])[3]
    assert d["model"]["window"] == 8 and d["epochs"] == 5 and d["model"]["hidden_size"] == 4
    with pytest.raises(ConfigError, match="sweep.seed"):
        from_document({**TINY, "sweep": {"seed": 3}})
    with pytest.raises(ConfigError, match="zip"):
        from_document({**TINY, "sweep": {"mode": "zip", "seed": [0, 1], "learning_rate": [1e-3]}})
    with pytest.raises(ConfigError, match="mode"):
        from_document({**TINY, "sweep": {"mode": "random", "seed": [0]}})
    with pytest.raises(ConfigError, match="base"):
        from_document({"base": "no/such.toml", "sweep": {"seed": [0]}}, tmp_path / "x.toml")


def test_shipped_configs():
    qs = load_spec(REPO / "configs/sweeps/quick_seeds.toml")
    assert qs.axes == {"seed": list(range(8))} and qs.base["model"]["name"] == "lstm"
    assert qs.base["model"]["num_layers"] == 2 and qs.base["model"]["hidden_size"] == 16  # base + override
    sl = load_spec(REPO / "configs/sweeps/seq_len.toml")
    assert sl.axes["model.window"] == [20, 40, 60] and sl.base["model"]["name"] == "sata_lstm"
    pl = load_spec(REPO / "configs/sweeps/plant_stiffness.toml")
    assert min(pl.plant["grid"]["object_stiffness"]) == 200.0 and max(pl.plant["grid"]["object_stiffness"]) == 5000.0


def test_plant_grid_checks():
    from jaxglove.sweep.plant import grid_points

    pts = grid_points({"object_stiffness": [200.0, 5000.0], "theta": [0.0, 1.0]})
    assert pts[1] == {"object_stiffness": 200.0, "theta": 1.0} and len(pts) == 4
    with pytest.raises(JaxgloveError, match="unknown plant parameter"):
        grid_points({"stiffnes": [1.0]})
    with pytest.raises(JaxgloveError, match="outside the bounds"):
        grid_points({"mu": [0.9]})


# ------------------------------------------------------------------------------ member equals alone


def test_member_equals_training_alone(tiny_ds):
    """Traced seed / lr / wd / noise / loss weights in one group; a second window = a second group."""
    from jaxglove.sweep.models import member_configs, prepare_member, train_group

    doc = {
        **TINY,
        "sweep": {
            "mode": "zip",
            "seed": [0, 3, 5],
            "learning_rate": [1e-3, 4e-3, 2e-3],
            "weight_decay": [0.0, 1e-3, 1e-5],
            "noise_std": [0.0, 0.1, 0.05],
        },
    }
    members = [prepare_member(i, pt, c, tiny_ds) for i, (pt, c) in enumerate(member_configs(from_document(doc)))]
    assert len({m.group_key() for m in members}) == 1
    results = train_group(members, tiny_ds)
    for r in results[1:2]:  # seed 3, lr 4e-3, weight decay and noise (each `train` call compiles anew)
        alone = _alone(tiny_ds, r.member.cfg)
        assert _max_rel(r.params, alone.params) < RTOL, r.member.overrides
        assert _max_rel(r.best_params, alone.best_params) < RTOL, r.member.overrides
        assert r.best_epoch == alone.best_epoch
        np.testing.assert_allclose(
            [h["train_loss"] for h in r.history], [h["train_loss"] for h in alone.history], rtol=1e-5
        )
    # members differ from each other (the traced hyperparameters are not ignored); member 0 (plain)
    # equals training alone through the CLI test
    assert (
        _max_rel(results[0].params, results[1].params) > 1e-2 and _max_rel(results[2].params, results[1].params) > 1e-2
    )
    groups = {
        m.group_key()
        for m in (
            prepare_member(i, pt, c, tiny_ds)
            for i, (pt, c) in enumerate(member_configs(from_document({**TINY, "sweep": {"model.window": [6, 8]}})))
        )
    }
    assert len(groups) == 2


# ----------------------------------------------------------------------------------------------- CLI


def test_cli_outputs_and_member_config_trains_alone(tmp_path, tiny_ds):
    from jaxglove.cli import main

    data = tmp_path / "data"
    save(tiny_ds, data)
    cfg = tmp_path / "s.toml"
    cfg.write_text(
        textwrap.dedent("""
        protocol = "sata"
        epochs = 2
        batch_size = 16
        stride = 2
        val_fraction = 0.25
        [model]
        name = "lstm"
        hidden_size = 4
        num_layers = 1
        window = 6
        num_features = 7
        [sweep]
        seed = [0, 1]
        loss_weights = [[1.0], [0.5]]
    """)
    )
    out = tmp_path / "out"
    assert main(["sweep", "--config", str(cfg), "--data", str(data), "--out", str(out), "--quiet"]) == 0
    res = json.loads((out / "results.json").read_text())
    assert [m["index"] for m in res["members"]] == [0, 1, 2, 3]
    for m in res["members"]:
        assert set(m["metrics"]) >= {"rmse", "mae", "mape"} and m["metrics"]["rmse"] > 0
    assert (out / "table.md").read_text().count("\n|") >= 5 and (out / "sweep.png").stat().st_size > 1000
    # a member's config.toml is accepted as it is by `jaxglove train`, and gives the member's model
    run = tmp_path / "alone"
    member = out / "members" / "3"
    assert (
        main(["train", "--config", str(member / "config.toml"), "--data", str(data), "--out", str(run), "--quiet"]) == 0
    )
    assert (run / "config.toml").read_text() == (member / "config.toml").read_text()
    assert _max_rel(load_run(member).params, load_run(run).params) < RTOL
    assert res["members"][3]["config"]["loss_weights"] == [0.5] and res["members"][3]["config"]["seed"] == 1
    # user errors: one line, exit 2
    assert main(["sweep", "--config", str(cfg), "--data", str(data), "--out", str(out), "--quiet"]) == 2
    assert main(["sweep", "--config", str(cfg), "--out", str(tmp_path / "o2")]) == 2


# ---------------------------------------------------------------------------------------- sharding

SHARDED = r"""
import json, sys
import jax, numpy as np
assert len(jax.devices()) == 4, jax.devices()
from jaxglove.train.synthetic import synthetic_dataset
from jaxglove.sweep.spec import from_document
from jaxglove.sweep import sharding as S
from jaxglove.sweep.models import member_configs, prepare_member, train_group, sweep_fns

ds = synthetic_dataset(n_objects=2, trials_per_object=4, test_per_object=1, length=30, seed=1)
doc = json.loads(sys.argv[1])
ms = [prepare_member(i, pt, c, ds) for i, (pt, c) in enumerate(member_configs(from_document(doc)))]
mesh = S.device_mesh()
sharded = train_group(ms, ds, mesh)
plain = train_group(ms, ds, None)
err = max(float(np.max(np.abs(a - b))) for r, q in zip(sharded, plain)
          for a, b in zip(jax.tree.leaves(r.params), jax.tree.leaves(q.params)))
m = ms[0]
fns = sweep_fns(m.net.name, m.net.config, m.cfg.batch_size, m.window, False)
seeds = S.shard_leading(np.arange(S.padded_size(len(ms), mesh), dtype=np.int32), mesh)
params, _ = fns.init(seeds)
leaf = jax.tree.leaves(params)[0]
print(json.dumps({"err": err, "n_dev": len(leaf.sharding.device_set), "shard_rows": [s.data.shape[0] for s in leaf.addressable_shards],
                  "rows": leaf.shape[0], "spec": str(leaf.sharding.spec)}))
"""


def test_sharded_over_4_cpu_devices_equals_unsharded():
    doc = {**TINY, "epochs": 1, "sweep": {"seed": [0, 1, 2], "learning_rate": [1e-3, 3e-3]}}  # 6 members, padded to 8
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=4", "JAX_PLATFORMS": "cpu"}
    p = subprocess.run(
        [sys.executable, "-c", SHARDED, json.dumps(doc)], env=env, capture_output=True, text=True, timeout=300, cwd=REPO
    )
    assert p.returncode == 0, p.stderr[-3000:]
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out["n_dev"] == 4 and out["rows"] == 8 and out["shard_rows"] == [2, 2, 2, 2], out
    assert "batch" in out["spec"]
    assert out["err"] < 1e-6, out


PLANT_SHARDED = r"""
import json
import jax, numpy as np
assert len(jax.devices()) == 4
from jaxglove.sweep import sharding as S
from jaxglove.sweep.plant import grid_points, simulate_points, trial_command
cmd = trial_command({"start_s": 0.02, "grasp_s": 0.03, "hold_s": 0.01, "release_s": 0.01, "rest_s": 0.01})
pts = grid_points({"object_stiffness": [200.0, 5000.0, 1000.0], "mu": [0.12]})
ch = ("force_true", "flex_tension")
dev = simulate_points(pts, cmd, 0, S.device_mesh(), channels=ch, on_device=True)
plain = simulate_points(pts, cmd, 0, None, channels=ch)
f = dev["force_true"]
err = max(float(np.max(np.abs(np.asarray(dev[c])[:3] - plain[c]))) for c in ch)
print(json.dumps({"err": err, "n_dev": len(f.sharding.device_set), "rows": f.shape[0],
                  "shard_rows": [s.data.shape[0] for s in f.addressable_shards],
                  "differ": float(np.max(np.abs(plain["flex_tension"][0] - plain["flex_tension"][1])))}))
"""


@pytest.mark.skipif(
    not os.environ.get("JAXGLOVE_SLOW_TESTS"),
    reason="two MJX compiles, about 2 min on 2 cores: set JAXGLOVE_SLOW_TESTS=1",
)
def test_plant_points_sharded_over_4_cpu_devices_equal_unsharded():
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=4", "JAX_PLATFORMS": "cpu"}
    p = subprocess.run(
        [sys.executable, "-c", PLANT_SHARDED], env=env, capture_output=True, text=True, timeout=600, cwd=REPO
    )
    assert p.returncode == 0, p.stderr[-3000:]
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out["n_dev"] == 4 and out["rows"] == 4 and out["shard_rows"] == [1, 1, 1, 1], out
    assert out["err"] <= 1e-5 * 50, out  # N; float32 plant, same program partitioned
    assert out["differ"] > 0, out  # the grid points are not all the same trial
