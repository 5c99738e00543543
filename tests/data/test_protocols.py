"""Protocol bookkeeping (splits, counts, metadata, seeds, overrides, CLI) on a cheap stand-in plant.

The stand-in replaces the MJX rollout (``_tendon._batched_simulate``) by a few elementwise formulas
of the same inputs (command, theta, per-trial parameters, key), so that the full-size protocols run
in seconds. The physics of the real plant is tested in ``test_protocols_plant.py``.
"""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxglove.cli import main
from jaxglove.data import load, protocols
from jaxglove.data.protocols import _tendon, bt, sata
from jaxglove.errors import JaxgloveError


@functools.cache
def _fake_batched(variant, rate_hz):
    def one(p, cmd, th, key):
        z = jax.random.normal(key, (cmd.shape[0],))
        pos = cmd[:, 0]
        contact = jax.nn.relu(pos - 0.03)
        force_true = p.object_stiffness * contact * 0.05 * (0.06 / p.object_span) * jnp.exp(-0.1 * th[:, 0])
        force = force_true + 0.05 * z + p.force_offset
        flex = 500.0 * pos * jnp.exp(p.mu * (th[:, 0] + p.theta_offset)) * p.flex_tension_gain + p.flex_tension_offset
        ext = (1.0 - pos) * p.ext_tension_gain + p.ext_tension_offset
        return {
            "ext_tension_middle": ext,
            "ext_tension_index": ext + 0.1,
            "flex_tension": flex,
            "encoder": jnp.round(pos / 2e-5) * 2e-5,
            "current": 0.4 * jnp.tanh(100.0 * pos) + 0.001 * z,
            "force": force,
            "force_true": force_true,
            "position": pos + 1e-5 * z,
            "ext_tension": ext,
            "flex_bending": th[:, 0],
            "ext_bending": th[:, 1],
        }

    return jax.jit(jax.vmap(one))


@pytest.fixture
def fake_plant(monkeypatch):
    monkeypatch.setattr(_tendon, "_batched_simulate", _fake_batched)


def _count(ds):
    c = {}
    for t in ds.trials:
        c[(t.split, t.object)] = c.get((t.split, t.object), 0) + 1
    return c


def test_registry_is_lazy_and_complete():
    assert protocols.PROTOCOLS == ("sata", "bt", "sgpn")
    for name in protocols.PROTOCOLS:
        mod = protocols.get_protocol(name)
        assert callable(mod.simulate)
        assert set(mod.UNITS) >= set(mod.INPUTS) | set(mod.TARGETS)
    assert protocols.rate_hz("sata") == 100.0 and protocols.rate_hz("bt") == 80.0
    assert protocols.default_window("bt") == 40
    with pytest.raises(JaxgloveError, match="unknown protocol 'xyz'"):
        protocols.get_protocol("xyz")
    assert sata.INPUTS == (
        "ext_tension_middle",
        "ext_tension_index",
        "flex_tension",
        "encoder",
        "current",
        "d_encoder",
        "d_current",
    )
    assert bt.INPUTS == (
        "grasp_state",
        "moving_state",
        "cmd_position",
        "position",
        "flex_tension",
        "ext_tension",
        "flex_bending",
        "ext_bending",
    )


def test_sata_full_protocol_counts_and_metadata(fake_plant):
    ds = sata.simulate(seed=0)
    c = _count(ds)
    for o in sata.MAIN_OBJECTS:
        assert (c[("train", o)], c[("test", o)], c[("repeat", o)]) == (80, 20, 20), o
    assert c[("daily", "letter_cup")] == c[("daily", "tennis_ball")] == 20
    assert not any(s == "daily" and o in sata.MAIN_OBJECTS for s, o in c)
    assert ds.num_trials == 7 * 120 + 40
    assert set(ds.trial_lengths()) == {520}
    assert ds.rate_hz == 100.0 and ds.input_names == sata.INPUTS and ds.target_names == sata.TARGETS
    # Stiffness drawn per trial from N(mean, std); the target channel carries it.
    k_col = ds.target_names.index("stiffness")
    for o in ("O1", "O4", "tennis_ball"):
        ids = ds.trial_indices(objects=[o])
        ks = np.array([ds.trials[i].meta["stiffness"] for i in ids])
        info = sata.OBJECTS[o]
        assert abs(ks.mean() - info["stiffness_mean"]) < 0.5 * info["stiffness_std"], o
        assert 0.6 * info["stiffness_std"] < ks.std() < 1.4 * info["stiffness_std"], o
        for i in ids[:5]:
            assert np.all(ds.y[ds.trial_slice(i), k_col] == np.float32(ds.trials[i].meta["stiffness"]))
    rigid = [ds.trials[i] for i in ds.trial_indices(objects=["O7"])]
    # O7: the plant's rigid contact stiffness, labelled RIGID_LABEL (stiffest class, not 2e4).
    assert all(t.meta["rigid"] and t.meta["stiffness"] == sata.RIGID_LABEL for t in rigid)
    assert all(t.meta["contact_stiffness"] == sata.RIGID_STIFFNESS for t in rigid)
    assert sata.RIGID_LABEL > max(v["stiffness_mean"] for v in sata.OBJECTS.values() if not v["rigid"])
    for i in ds.trial_indices(objects=["O7"])[:3]:
        assert np.all(ds.y[ds.trial_slice(i), k_col] == np.float32(sata.RIGID_LABEL))
    soft = [t for t in ds.trials if not t.meta["rigid"]]
    assert all(t.meta["contact_stiffness"] == t.meta["stiffness"] for t in soft)
    # Per-trial placement jitter and wearer's hand stiffness, around their nominal values.
    spans = np.array([t.meta["span"] for t in ds.trials])
    assert abs(spans.mean() - 0.05) < 0.5e-3 and 0.6 * sata.PLACEMENT_STD < spans.std() < 1.4 * sata.PLACEMENT_STD
    hands = np.array([t.meta["hand_stiffness"] for t in ds.trials]) / ds.meta["plant"]["hand_stiffness"]
    assert (
        abs(hands.mean() - 1.0) < 0.03
        and 0.6 * sata.HAND_STIFFNESS_REL_STD < hands.std() < 1.4 * sata.HAND_STIFFNESS_REL_STD
    )
    assert hands.min() >= 0.5 and hands.max() <= 1.5
    assert not any(ds.trials[i].meta["rigid"] for i in ds.trial_indices(objects=["O3"]))
    assert ds.meta["objects"]["O2"]["stiffness_mean"] == 683.0
    # Differences in time per sample, first sample 0.
    for i in (0, 500):
        s = ds.trial_slice(i)
        enc, cur = ds.channel("encoder")[s], ds.channel("current")[s]
        np.testing.assert_allclose(ds.channel("d_encoder")[s][1:], np.diff(enc), atol=1e-7)
        np.testing.assert_allclose(ds.channel("d_current")[s][1:], np.diff(cur), atol=1e-6)
        assert ds.channel("d_encoder")[s][0] == 0.0 and ds.channel("d_current")[s][0] == 0.0
    assert np.isfinite(ds.x).all() and np.isfinite(ds.y).all()


def test_sata_repeat_split_is_a_reassembled_system(fake_plant):
    ds = sata.simulate(seed=3, quick=True, objects=["O2"])
    rp, p = ds.meta["repeat_plant"], ds.meta["plant"]
    assert set(rp) == set(sata.REPEAT_PERTURBATION)
    assert all(rp[k] != p[k] for k in rp)
    off = ds.input_names.index("flex_tension")
    for i, t in enumerate(ds.trials):
        first = ds.x[ds.trial_slice(i)][0, off]  # stand-in: tension at rest = load-cell offset
        want = rp["flex_tension_offset"] if t.split == "repeat" else p["flex_tension_offset"]
        assert first == pytest.approx(want, abs=1e-5), t
        assert t.meta.get("reassembled", False) == (t.split == "repeat")
    # "Another day": the repeat trials' noise differs from the train trials'.
    tr = ds.trials.index(next(t for t in ds.trials if t.split == "train"))
    rep = ds.trials.index(next(t for t in ds.trials if t.split == "repeat"))
    assert not np.array_equal(ds.x[ds.trial_slice(tr), 4], ds.x[ds.trial_slice(rep), 4])


def test_sata_quick_objects_and_overrides(fake_plant):
    ds = sata.simulate(
        seed=1,
        quick=True,
        objects=["O5", "O2", "letter_cup"],
        plant_overrides={"mu": 0.2, "tendon_stiffness": 3000.0, "object_damping": 7.0},
    )
    assert {t.object for t in ds.trials} == {"O2", "O5", "letter_cup"}
    c = _count(ds)
    assert (c[("train", "O2")], c[("test", "O2")], c[("repeat", "O5")], c[("daily", "letter_cup")]) == (10, 3, 3, 3)
    assert set(ds.trial_lengths()) == {430}
    from jaxglove.plant import glove

    assert set(ds.meta["plant"]) == set(glove.PARAMS)
    assert ds.meta["plant"]["mu"] == pytest.approx(0.2) and ds.meta["plant"]["object_damping"] == 7.0
    assert ds.meta["plant_overrides"] == {"mu": 0.2, "tendon_stiffness": 3000.0, "object_damping": 7.0}
    # Keys depend on (seed, split, object, index) only: the O2 trials do not change with the selection.
    ds2 = sata.simulate(
        seed=1,
        quick=True,
        objects=["O2"],
        plant_overrides={"mu": 0.2, "tendon_stiffness": 3000.0, "object_damping": 7.0},
    )
    a = ds.select(ds.trial_indices("train", ["O2"]))
    b = ds2.select(ds2.trial_indices("train", ["O2"]))
    np.testing.assert_array_equal(a.y, b.y)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"objects": ["O8"]}, "unknown sata object 'O8'"),
        ({"plant_overrides": {"bogus": 1.0}}, "unknown plant parameter 'bogus'"),
        ({"plant_overrides": {"mu": 5.0}}, r"plant.mu=5: out of bounds \[0, 0.5\]"),
        ({"plant_overrides": {"object_stiffness": 900.0}}, "set per trial"),
    ],
)
def test_sata_bad_arguments(fake_plant, kwargs, match):
    with pytest.raises(JaxgloveError, match=match):
        sata.simulate(quick=True, **kwargs)


def test_bt_full_protocol(fake_plant):
    ds = bt.simulate(seed=0)
    c = _count(ds)
    for o in bt.OBJECTS:
        assert (c[("train", o)], c[("test", o)], c[("dynamic", o)], c[("repeat", o)]) == (40, 10, 10, 10), o
    assert ds.rate_hz == 80.0 and ds.input_names == bt.INPUTS and ds.target_names == ("force",)
    lengths = ds.trial_lengths()
    assert lengths.min() >= 320 and lengths.max() <= 400 and len(set(lengths)) > 10
    eps = np.array([t.meta["end_point"] for t in ds.trials])
    ranges = ds.meta["command"]["end_point_range_m"]
    for o, (lo, hi) in ranges.items():
        e = eps[[i for i, t in enumerate(ds.trials) if t.object == o]]
        assert lo <= e.min() and e.max() <= hi and e.max() - e.min() > 0.5 * (hi - lo), o
    # Calibrated on the stand-in: peak force 0.05 * k_obj * (e - 0.03) * (0.06 / size) * exp(-0.1 pi) = 5 N ..16 N.
    k = 1.5e4 * 0.05 * np.exp(-0.1 * np.pi)
    for o in ("S1", "S5"):
        size = bt.OBJECTS[o]["size"]
        want = [0.03 + f / (k * 0.06 / size) for f in bt.FORCE_RANGE]
        np.testing.assert_allclose(ranges[o], want, atol=0.003)
    thetas = np.array([t.meta["theta"] for t in ds.trials if t.split in ("train", "test")])
    assert thetas.min() >= 0.0 and thetas.max() <= 2 * math.pi and thetas.max() - thetas.min() > 5.5
    assert ds.meta["objects"]["S3"]["size"] == 0.078
    for i in range(0, ds.num_trials, 37):
        t, s = ds.trials[i], ds.trial_slice(i)
        g, m, cmd = ds.channel("grasp_state")[s], ds.channel("moving_state")[s], ds.channel("cmd_position")[s]
        assert set(np.unique(g)) == {0.0, 1.0} and set(np.unique(m)) == {0.0, 1.0}
        assert cmd.max() == pytest.approx(t.meta["end_point"], rel=1e-4)
        assert g[0] == 0 and g[int(np.argmax(cmd))] == 1 and g[-1] == 0
        assert len(cmd) == round((bt.START_S + t.meta["grasp_s"] + bt.RELEASE_S + bt.REST_S) * bt.RATE_HZ)
        assert 2.0 <= t.meta["grasp_s"] <= 3.0
        th = ds.channel("flex_bending")[s]  # stand-in: the BoA reading is theta itself
        assert th.min() >= 0.0 and th.max() <= 2 * math.pi + 1e-5
        if t.split == "dynamic":
            assert th.max() - th.min() > 0.5, t.meta
        else:
            assert th.max() - th.min() < 1e-5 and th[0] == pytest.approx(t.meta["theta"], abs=1e-5)
        # Longer end-points take longer to reach (grasp 2-3 s "depending on the angular distance").
    gs = np.array([t.meta["grasp_s"] for t in ds.trials])
    s1 = [i for i, t in enumerate(ds.trials) if t.object == "S1"]
    assert np.corrcoef(eps[s1], gs[s1])[0, 1] > 0.99
    assert set(ds.meta["repeat_plant"]) == set(bt.REPEAT_PERTURBATION)


def test_bt_channels_are_the_control_loops(fake_plant):
    # The closed loop computes the estimator's inputs sample by sample (traced, in a lax.scan) from
    # the plant's signals, the command and the grasping state, its first sample differing from
    # itself; on a BT trial they are the dataset's, bit for bit (one definition of the movement
    # state for training and deployment).
    from jaxglove import control

    ds = bt.simulate(seed=0, quick=True, objects=["S2"])
    s = ds.trial_slice(0)
    x = ds.x[s]
    flex = ds.channel("cmd_position")[s]
    cmd = jnp.asarray(np.stack([flex, -bt.EXT_RATIO * flex], -1))
    sig = {n: jnp.asarray(ds.channel(n)[s]) for n in bt.INPUTS[3:]}  # the sensor channels
    grasp = jnp.asarray(ds.channel("grasp_state")[s])

    def step(carry, inp):
        prev, prev_cmd = carry
        now, c, g = inp
        return (now, c), control.channels("bt", now, prev, c, prev_cmd, g)

    first = ({n: v[0] for n, v in sig.items()}, cmd[0])
    _, rows = jax.jit(lambda: jax.lax.scan(step, first, (sig, cmd, grasp)))()
    np.testing.assert_array_equal(np.asarray(rows), x)
    moving = x[:, bt.INPUTS.index("moving_state")]
    assert 0 < moving.sum() < len(moving)


def test_bt_objects_selection_and_errors(fake_plant):
    ds = bt.simulate(quick=True, objects=["S5", "S1"])
    assert [o for o in bt.OBJECTS if o in {t.object for t in ds.trials}] == ["S1", "S5"]
    assert _count(ds)[("train", "S1")] == 8 and _count(ds)[("test", "S5")] == 3
    with pytest.raises(JaxgloveError, match="unknown bt object 'O1'"):
        bt.simulate(quick=True, objects=["O1"])
    with pytest.raises(JaxgloveError, match="object_span"):
        bt.simulate(quick=True, plant_overrides={"object_span": 0.07})


# ---------------------------------------------------------------- the simulate command


def test_cli_same_seed_same_bytes(fake_plant, tmp_path, capsys):
    runs = {}
    for name, seed in (("a", 4), ("b", 4), ("c", 5)):
        out = tmp_path / name
        argv = [
            "simulate",
            "sata",
            "--quick",
            "--objects",
            "O1,O7",
            "--seed",
            str(seed),
            "--out",
            str(out),
            "--set",
            "plant.mu=0.2",
            "--set",
            "plant.object_damping=9",
        ]
        assert main(argv) == 0
        runs[name] = {f: (out / f).read_bytes() for f in ("dataset.json", "arrays.npz")}
    assert runs["a"] == runs["b"]
    assert runs["a"]["arrays.npz"] != runs["c"]["arrays.npz"]
    ds = load(tmp_path / "a")
    assert ds.meta["seed"] == 4 and ds.meta["plant"]["mu"] == pytest.approx(0.2)
    assert ds.meta["plant"]["object_damping"] == 9.0
    assert "wrote" in capsys.readouterr().out


@pytest.mark.parametrize(
    "args, needle",
    [
        (["sata", "--set", "plant.bogus=1"], "bogus"),
        (["sata", "--set", "plant.mu=0.9"], "plant.mu"),
        (["sata", "--set", "plant.tendon_stiffness=abc"], "not a number"),
        (["sata", "--set", "mu=0.1"], "plant.NAME=VALUE"),
        (["sata", "--objects", "O2,O9"], "'O9'"),
        (["bt", "--objects", "S6"], "'S6'"),
        (["sgpx"], "sgpx"),
    ],
)
def test_cli_bad_arguments_one_line_nothing_written(fake_plant, tmp_path, capsys, args, needle):
    out = tmp_path / "out"
    rc = main(["simulate", *args, "--quick", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and err.startswith("jaxglove: error: ") and needle in err, err
    assert not out.exists()


def test_cli_refuses_non_empty_out(fake_plant, tmp_path, capsys):
    out = tmp_path / "full"
    out.mkdir()
    (out / "x.txt").write_text("keep")
    assert main(["simulate", "bt", "--quick", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not empty" in err and str(out) in err
    assert [p.name for p in out.iterdir()] == ["x.txt"]


def test_cli_dispatches_sgpn(monkeypatch, tmp_path, make_dataset):
    from jaxglove.data.protocols import sgpn

    calls = []

    def fake(seed=0, quick=False, objects=None, plant_overrides=None, progress=False):
        calls.append((seed, quick, objects, plant_overrides))
        return make_dataset("sgpn", lengths=(5, 6))

    monkeypatch.setattr(sgpn, "simulate", fake)
    out = tmp_path / "s"
    assert main(["simulate", "sgpn", "--quick", "--seed", "2", "--out", str(out), "--set", "plant.x=1"]) == 0
    assert calls == [(2, True, None, {"x": 1.0})]
    assert load(out).protocol == "sgpn"
