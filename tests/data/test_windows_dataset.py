"""Windows on a real (quick-simulated) dataset: trials never straddle splits, statistics from training only."""

import numpy as np

from jaxglove.data import windows


def test_no_trial_in_two_splits_and_normalizer_from_training_rows(sata_real):
    ds = sata_real
    t = 40
    train_all = ds.trial_indices("train")
    tr, va = windows.split_train_val([x.object for x in ds.trials], train_all, 0.2, seed=0)
    te = ds.trial_indices("test")
    rep = ds.trial_indices("repeat")
    sets = {"train": tr, "val": va, "test": te, "repeat": rep}
    # Every window's rows lie inside one trial, and the trial sets of the splits are disjoint.
    row_trial = np.repeat(np.arange(ds.num_trials), ds.trial_lengths())
    owners = {}
    for name, ids in sets.items():
        assert len(ids) > 0, name
        ends = windows.window_ends(ds.offsets, ids, t)
        assert len(ends) == sum(int(ds.trial_lengths()[i]) - t + 1 for i in ids)
        first, last = row_trial[ends - t + 1], row_trial[ends]
        assert np.array_equal(first, last), name
        for trial in np.unique(last):
            assert trial not in owners, (trial, owners.get(trial), name)
            owners[trial] = name
    assert {ds.trials[i].object for i in va} == {"O1", "O7"}  # stratified by object
    # Normalisation statistics come from the training rows only.
    rows = np.concatenate([np.arange(ds.offsets[i], ds.offsets[i + 1]) for i in tr])
    norm = windows.Normalizer.fit(ds.x, ds.y, rows=rows)
    np.testing.assert_allclose(np.asarray(norm.x_mean), ds.x[rows].astype(np.float64).mean(0), rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(np.asarray(norm.y_std), ds.y[rows].astype(np.float64).std(0), rtol=1e-4)
    x2, y2 = ds.x.copy(), ds.y.copy()
    other = np.setdiff1d(np.arange(ds.x.shape[0]), rows)
    x2[other] += 100.0
    y2[other] *= 3.0
    norm2 = windows.Normalizer.fit(x2, y2, rows=rows)
    np.testing.assert_array_equal(np.asarray(norm2.x_mean), np.asarray(norm.x_mean))
    np.testing.assert_array_equal(np.asarray(norm2.y_std), np.asarray(norm.y_std))
