"""Tests of the SGPN protocol (jaxglove.data.protocols.sgpn): profiles in full mode without
simulating, simulated data in quick mode only (one compiled rollout, shared with the plant tests)."""

import filecmp

import numpy as np
import pytest

from jaxglove.data import load, save
from jaxglove.data.protocols import sgpn
from jaxglove.errors import JaxgloveError
from jaxglove.plant import pneumatic as pn


@pytest.fixture(scope="module")
def quick():
    return sgpn.simulate(seed=0, quick=True)


def test_channel_constants():
    assert sgpn.INPUTS == ("p_thumb", "p_index", "p_middle", "p_ring", "p_pinky") == pn.PRESSURE_NAMES
    assert sgpn.TARGETS == pn.POSITION_NAMES and len(sgpn.TARGETS) == 78
    assert set(sgpn.UNITS) == set(sgpn.INPUTS) | set(sgpn.TARGETS)
    assert {sgpn.UNITS[n] for n in sgpn.INPUTS} == {"Pa"} and {sgpn.UNITS[n] for n in sgpn.TARGETS} == {"m"}
    assert sgpn.RATE_HZ == pn.RATE_HZ == 20.0 and sgpn.WINDOW == 1
    assert sgpn.PRESSURE_MAX == pn.PRESSURE_MAX


def test_full_mode_profiles_match_the_paper():
    profiles = sgpn.grasp_profiles(seed=0, quick=False)
    splits = [s for s, _, _ in profiles]
    assert splits == ["train"] * 10 + ["test"] * 2
    n = {s: sum(c.shape[0] for t, c, _ in profiles if t == s) for s in ("train", "test")}
    assert abs(n["train"] - 2950) <= 30 and abs(n["test"] - 400) <= 10, n
    peaks = []
    for _split, cmd, _meta in profiles:
        assert cmd.shape[1] == 5 and cmd.shape[0] <= sgpn.PAD_SAMPLES
        assert cmd.min() >= 0.0 and cmd.max() <= sgpn.PRESSURE_MAX + 1e-6
        assert np.all(cmd[:10] == 0.0) and np.all(cmd[-10:] == 0.0), "rest before and after each grasp"
        assert cmd.max() > 0.3 * sgpn.PRESSURE_MAX
        peaks.append(cmd.max())
    train_peaks = np.array(peaks[:10]) / sgpn.PRESSURE_MAX
    assert train_peaks.max() == pytest.approx(1.0) and train_peaks.min() < 0.5  # cover 0-13 psi
    assert np.all(np.array(peaks[10:]) <= max(peaks[:10]))  # test in the training range
    onsets = np.array([m["onset_s"] for _, _, m in profiles])
    assert np.all(onsets.std(axis=1) > 0.0)  # per-finger timing varies
    assert len({round(p, 3) for p in peaks}) == len(peaks)  # every grasp differs
    other = sgpn.grasp_profiles(seed=1, quick=False)
    assert any(a[1].shape != b[1].shape or not np.array_equal(a[1], b[1]) for a, b in zip(profiles, other))


def test_quick_dataset(quick):
    ds = quick
    assert ds.protocol == "sgpn" and ds.rate_hz == 20.0
    assert ds.input_names == sgpn.INPUTS and ds.target_names == sgpn.TARGETS
    assert [t.split for t in ds.trials] == ["train"] * 3 + ["test"]
    assert {t.object for t in ds.trials} == {"grasp"}
    assert ds.x.dtype == np.float32 and ds.y.dtype == np.float32
    assert ds.x.shape == (400, 5) and ds.y.shape == (400, 78)
    n_train = ds.trial_lengths()[ds.trial_indices("train")].sum()
    assert n_train == 300 and ds.trial_lengths()[ds.trial_indices("test")].sum() == 100
    np.testing.assert_allclose(ds.time[ds.trial_slice(1)], np.arange(ds.trial_lengths()[1]) / 20.0)
    assert ds.meta["seed"] == 0 and ds.meta["source"] == "simulated"
    assert set(ds.meta["objects"]) == {"grasp"}
    assert set(ds.meta["plant"]) == set(pn.PARAMS)
    assert ds.meta["plant"]["position_noise"] == pytest.approx(1.2e-3)
    # Pressures in Pa within the PWM range (plus sensor noise), positions in m.
    assert ds.x.max() <= sgpn.PRESSURE_MAX + 5 * 400 and ds.x.max() > 0.5 * sgpn.PRESSURE_MAX
    assert ds.x.min() > -5 * 400
    assert np.abs(ds.y).max() < 0.25
    np.testing.assert_allclose(ds.channel("palm_x"), 0.0, atol=6e-3)
    # The grasp flexes the index finger: tip moves palmar (+z) by centimetres.
    z = ds.channel("index_tip_z")[ds.trial_slice(0)]
    assert z.max() - z[:10].mean() > 0.02


def test_determinism_same_bytes(quick, tmp_path):
    again = sgpn.simulate(seed=0, quick=True)
    a, b = save(quick, tmp_path / "a"), save(again, tmp_path / "b")
    for name in ("arrays.npz", "dataset.json"):
        assert filecmp.cmp(a / name, b / name, shallow=False), name
    back = load(a)
    np.testing.assert_array_equal(back.y, quick.y)
    assert back.meta["plant"] == quick.meta["plant"]


def test_plant_overrides_recorded_and_effective(quick, capsys):
    ds = sgpn.simulate(seed=0, quick=True, plant_overrides={"gain_index": 2e-7}, progress=True)
    assert "sgpn grasps" in capsys.readouterr().err  # tqdm bar
    assert ds.meta["plant"]["gain_index"] == pytest.approx(2e-7)
    assert ds.meta["plant_overrides"] == {"gain_index": pytest.approx(2e-7)}
    assert ds.meta["plant"]["gain_middle"] == quick.meta["plant"]["gain_middle"]
    np.testing.assert_array_equal(ds.x, quick.x)  # same seed, same pressures
    travel = lambda d: np.ptp(d.channel("index_tip_z"))
    assert travel(ds) < 0.6 * travel(quick)  # a weaker index actuator flexes the index less
    assert np.ptp(ds.channel("middle_tip_z")) == pytest.approx(np.ptp(quick.channel("middle_tip_z")))


def test_unknown_override_and_object_raise():
    with pytest.raises(JaxgloveError, match="gain_indx"):
        sgpn.simulate(quick=True, plant_overrides={"gain_indx": 1e-6})
    with pytest.raises(JaxgloveError, match="O1"):
        sgpn.simulate(quick=True, objects=["O1"])
