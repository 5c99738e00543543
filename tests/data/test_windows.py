import jax
import numpy as np
import pytest

from jaxglove.data import windows
from jaxglove.errors import JaxgloveError


def test_window_ends_stay_inside_trials():
    offsets = np.array([0, 5, 12, 14])
    ends = windows.window_ends(offsets, [0, 1, 2], window=3)
    assert ends.tolist() == [2, 3, 4, 7, 8, 9, 10, 11]
    assert windows.window_ends(offsets, [1], window=3, stride=2).tolist() == [7, 9, 11]
    with pytest.raises(JaxgloveError):
        windows.window_ends(offsets, [0], window=0)


def test_gather_matches_slicing_under_jit():
    x = np.arange(40, dtype=np.float32).reshape(20, 2)
    ends = np.array([3, 7, 19])
    got = jax.jit(windows.gather, static_argnums=2)(x, ends, 4)
    want = np.stack([x[e - 3 : e + 1] for e in ends])
    np.testing.assert_array_equal(np.asarray(got), want)


def test_split_by_trial_is_disjoint_and_stratified():
    objects = ["O1"] * 10 + ["O2"] * 10 + ["O3"] * 3
    tr, va = windows.split_train_val(objects, range(23), 0.2, seed=0)
    assert set(tr).isdisjoint(va) and len(tr) + len(va) == 23
    val_objects = [objects[i] for i in va]
    assert val_objects.count("O1") == 2 and val_objects.count("O2") == 2 and val_objects.count("O3") == 1
    tr2, va2 = windows.split_train_val(objects, range(23), 0.2, seed=0)
    assert tr.tolist() == tr2.tolist()


def test_normalizer_roundtrip_uses_given_rows():
    rng = np.random.default_rng(0)
    x = rng.normal(3.0, 2.0, size=(100, 3)).astype(np.float32)
    x[:, 2] = 7.0
    y = rng.normal(-1.0, 0.5, size=(100, 1)).astype(np.float32)
    n = windows.Normalizer.fit(x, y, rows=np.arange(50))
    np.testing.assert_allclose(np.asarray(n.x_mean), x[:50].mean(0), rtol=1e-5)
    assert float(n.x_std[2]) == 1.0
    y_back = n.y_inverse(n.y(y))
    np.testing.assert_allclose(np.asarray(y_back), y, rtol=1e-5, atol=1e-6)
    n2 = windows.Normalizer.from_dict(n.to_dict())
    np.testing.assert_array_equal(np.asarray(n2.y_std), np.asarray(n.y_std))
