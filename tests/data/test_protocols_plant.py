"""The protocols on the real MJX tendon-glove plant: the signals span the papers' ranges.

SATA runs in the tests (one quick simulation of O1 and O7 per session, ``sata_real``, with fewer
trials); the BT check
costs a second MJX compile and runs only with ``JAXGLOVE_SLOW_TESTS=1``.
"""

import os

import numpy as np
import pytest

from jaxglove.data.protocols import bt, sata


def _peaks(ds, channel, split=None, objects=None):
    a = ds.channel(channel)
    return np.array([a[ds.trial_slice(i)].max() for i in ds.trial_indices(split, objects)])


def test_rigid_stand_in_is_the_plants():
    from jaxglove import control, gloves

    k = float(control.object_params("sata", "O7").object_stiffness)
    assert k == sata.RIGID_STIFFNESS == sata.OBJECTS["O7"]["contact_stiffness"] == gloves.RIGID_STIFFNESS


def test_same_seed_same_bytes_on_the_real_plant(sata_real_dir, sata_real_simulate, tmp_path):
    # The CLI on the MJX plant again (compiled already): the same seed writes the same files.
    again = sata_real_simulate(tmp_path / "again")
    for name in ("dataset.json", "arrays.npz"):
        assert (again / name).read_bytes() == (sata_real_dir / name).read_bytes(), name


def test_sata_quick_dataset_layout(sata_real):
    ds = sata_real
    assert ds.protocol == "sata" and ds.input_names == sata.INPUTS and ds.target_names == sata.TARGETS
    assert sorted({(t.split, t.object) for t in ds.trials}) == sorted(
        (s, o) for s in ("train", "test", "repeat") for o in ("O1", "O7")
    )
    assert len(ds.trial_indices("train", ["O1"])) == 4 and len(ds.trial_indices("test", ["O7"])) == 2
    assert np.isfinite(ds.x).all() and np.isfinite(ds.y).all()
    assert ds.meta["source"] == "simulated" and ds.meta["seed"] == 0 and ds.meta["quick"] is True


def test_sata_signals_span_the_papers_ranges(sata_real):
    ds = sata_real
    f_soft = _peaks(ds, "force", "train", ["O1"])
    f_rigid = _peaks(ds, "force", "train", ["O7"])
    # SATA: peak fingertip forces of roughly 5-8 N on the silicone cylinders (4 N and 6 N force-control
    # targets were 80 % of the maximum grasp force of O2 and O5); the rigid PLA cylinder takes more.
    assert 3.0 < f_soft.min() and f_soft.max() < 12.0, f_soft
    assert f_rigid.mean() > f_soft.mean()
    # Softer object -> larger encoder travel (SATA Fig. 2(a)); the flexion wire is pulled about 9.4 cm.
    e_soft = _peaks(ds, "encoder", "train", ["O1"])
    e_rigid = _peaks(ds, "encoder", "train", ["O7"])
    assert e_soft.mean() > e_rigid.mean()
    assert 0.04 < e_rigid.min() and e_soft.max() < 0.0945
    # The flexion motor reaches its command on the silicone (current below the driver's limit) and the
    # hold tension carries the object; on the rigid PLA it approaches the stall tension.
    limit = ds.meta["plant"]["current_limit"]
    assert _peaks(ds, "current", "train", ["O1"]).max() < 0.85 * limit
    assert (
        _peaks(ds, "flex_tension", "train", ["O7"]).mean() > _peaks(ds, "flex_tension", "train", ["O1"]).mean() + 10.0
    )
    # Forces rest near zero before the grasp, and tensions rise during it.
    for i in ds.trial_indices("test"):
        s = ds.trial_slice(i)
        assert abs(ds.channel("force")[s][:10].mean()) < 0.5
        assert ds.channel("flex_tension")[s].max() > 5.0
    # The stiffness target is the trial's stiffness, constant in the trial.
    for i in ds.trial_indices():
        k = ds.channel("stiffness")[ds.trial_slice(i)]
        assert k.min() == k.max() == np.float32(ds.trials[i].meta["stiffness"])


@pytest.mark.skipif(not os.environ.get("JAXGLOVE_SLOW_TESTS"), reason="second MJX compile; set JAXGLOVE_SLOW_TESTS=1")
def test_bt_signals_span_the_papers_ranges():
    ds = bt.simulate(seed=0, quick=True, objects=["S1", "S5"])
    peaks = _peaks(ds, "force", "train")
    # BT Sec. III.B: random end-points so that the fingertip force is 5-16 N during firm grasp; the
    # random sheath bending (0-360 deg) spreads the peaks around the range calibrated at 180 deg.
    assert 3.0 < peaks.min() and peaks.max() < 25.0, peaks
    assert np.quantile(peaks, 0.1) > 4.0 and np.quantile(peaks, 0.9) < 19.0, peaks
    assert peaks.max() - peaks.min() > 6.0, peaks
    assert np.isfinite(ds.x).all()


def test_csv_round_trip_of_a_simulated_dataset(sata_real, tmp_path):
    from jaxglove.data import csvio

    f = csvio.export_csv(sata_real, tmp_path / "sata.csv")
    back = csvio.import_csv([f], "sata")
    for k in ("x", "y", "time", "offsets"):
        np.testing.assert_array_equal(getattr(back, k), getattr(sata_real, k), err_msg=k)
    assert [(t.object, t.split, t.meta["stiffness"]) for t in back.trials] == [
        (t.object, t.split, t.meta["stiffness"]) for t in sata_real.trials
    ]
