"""Every estimator through get_model: shapes, dtypes, jit, vmap, float64, registry and config errors."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from nn_helpers import SMALL, make_data

from jaxglove.config import ConfigError, from_dict
from jaxglove.errors import JaxgloveError
from jaxglove.nn import (
    MODELS,
    ForceStiffness,
    build_model,
    get_model,
    joint_loss,
    model_config_class,
    num_params,
)

JAX_MODELS = [n for n in MODELS if n != "rf"]
TOL = dict(rtol=1e-5, atol=1e-6)


def test_registry_names():
    assert MODELS == ("lstm", "lstm_stiffness", "sata_lstm", "fc", "lr", "rf", "bt_lstm", "lstm_boa", "sgpn")


@pytest.mark.parametrize("name", MODELS)
def test_shapes_and_dtypes(built, name):
    b = built[name]
    model, params = b.model, b.params
    x, _ = make_data(model, 1)
    k = len(model.targets)
    assert len(model.loss_weights) == k and model.name == name
    if name == "rf":
        out = pred = model.predict(params, x[0])
    else:
        out = jax.eval_shape(model.apply, params, x[0])
        pred = b.predict(params, x[0])
    if name in ("sata_lstm", "lstm_stiffness"):
        assert isinstance(out, ForceStiffness)
        assert out.force.shape == (1,) and out.stiffness.shape == (1,)
        assert out.force.dtype == out.stiffness.dtype == np.float32
        assert model.targets == ("force", "stiffness") and model.loss_weights == (1.0, 1.0)
    else:
        assert out.shape == (k,) and out.dtype == np.float32, (out.shape, out.dtype)
    assert pred.shape == (k,) and pred.dtype == np.float32, (pred.shape, pred.dtype)
    assert np.all(np.isfinite(np.asarray(pred)))
    assert model.trainable == (name not in ("lr", "rf"))
    assert (model.fit is not None) == (name in ("lr", "rf"))


def test_sgpn_targets_are_the_protocol_channels(built):
    from jaxglove.data.protocols import sgpn

    model = built["sgpn"].model
    assert model.targets == tuple(sgpn.TARGETS) and len(model.targets) == 78
    assert model.loss_weights == (1 / 78,) * 78
    assert model.config.window == 1 and model.config.num_features == 5


@pytest.mark.parametrize("name", JAX_MODELS)
def test_jit_equals_nojit_and_vmap_equals_per_sample(built, name):
    b = built[name]
    x, _ = make_data(b.model, 3, seed=2)
    per_sample = np.stack([np.asarray(b.predict(b.params, xi)) for xi in x])
    np.testing.assert_allclose(b.batch(b.params, x), per_sample, **TOL, err_msg=f"{name}: vmap vs per sample")
    eager = b.model.predict(b.params, x[0])
    np.testing.assert_allclose(eager, per_sample[0], **TOL, err_msg=f"{name}: jit vs no jit")


def test_rf_is_fitted_host_model(built):
    model, params = built["rf"].model, built["rf"].params
    x, _ = make_data(model, 4, seed=3)
    batch = model.apply(params, x)
    assert batch.shape == (4, 1) and batch.dtype == np.float32
    np.testing.assert_allclose(np.stack([model.predict(params, xi) for xi in x]), batch)
    with pytest.raises(JaxgloveError, match="not fitted"):
        model.apply(model.init(jax.random.key(0)), x[0])
    with pytest.raises(JaxgloveError, match="rf.fit"):
        model.fit(x[:, :, :2], np.zeros((4, 1)))


def test_lr_fit_recovers_linear_map():
    model = get_model("lr", num_features=2, window=3, ridge=0.0)
    rng = np.random.default_rng(4)
    x = rng.normal(size=(50, 3, 2))
    w, b = rng.normal(size=6), 0.7
    y = (x.reshape(50, -1) @ w + b)[:, None]
    params = model.fit(x, y)
    np.testing.assert_allclose(params.w[0], w, rtol=1e-3, atol=1e-4)
    np.testing.assert_allclose(params.b, [b], rtol=1e-3, atol=1e-4)
    pred = jax.jit(jax.vmap(model.apply, (None, 0)))(params, x.astype(np.float32))
    np.testing.assert_allclose(pred, y, rtol=1e-3, atol=1e-3)
    ridged = get_model("lr", num_features=2, window=3, ridge=10.0).fit(x, y)
    assert np.linalg.norm(ridged.w) < np.linalg.norm(params.w)


def test_lr_float64_fit():
    with jax.enable_x64(True):
        model = get_model("lr", **SMALL["lr"])
        x, y = make_data(model, 30, dtype=np.float64)
        params = model.fit(x, y)
        assert params.w.dtype == jnp.float64 and model.apply(params, x[0]).dtype == jnp.float64


def test_joint_loss_is_eq3():
    pred = ForceStiffness(jnp.array([[1.0], [2.0], [0.0]]), jnp.array([[0.5], [0.0], [1.0]]))
    force, stiff = jnp.array([0.0, 2.0, 3.0]), jnp.array([[0.5], [1.0], [-1.0]])
    want = np.mean([1.0, 0.0, 9.0]) + np.mean([0.0, 1.0, 4.0])
    np.testing.assert_allclose(joint_loss(pred, force, stiff), want, rtol=1e-6)


def test_get_model_errors_name_the_key():
    with pytest.raises(JaxgloveError, match="unknown model 'lstmm'"):
        get_model("lstmm")
    with pytest.raises(JaxgloveError, match="hidden_sise"):
        get_model("lstm", hidden_sise=8)
    with pytest.raises(JaxgloveError, match="hidden_size"):
        get_model("sata_lstm", hidden_size=0)
    with pytest.raises(JaxgloveError, match="bending_index"):
        get_model("bt_lstm", num_features=6)
    with pytest.raises(JaxgloveError, match="hidden_size"):
        get_model("lstm", hidden_size="big")
    with pytest.raises(JaxgloveError, match="model_config_class|unknown model"):
        model_config_class("nope")


def test_config_class_from_dict_and_config_argument():
    for name in MODELS:
        cls = model_config_class(name)
        assert dataclasses.is_dataclass(cls)
        with pytest.raises(dataclasses.FrozenInstanceError):
            cls().window = 3
        cfg = from_dict(cls, SMALL[name])
        model = get_model(name, config=cfg)
        assert model.config == cfg == get_model(name, **SMALL[name]).config
    cfg = from_dict(model_config_class("lstm"), {"hidden_size": 8})
    assert get_model("lstm", config=cfg, num_layers=3).config == dataclasses.replace(cfg, num_layers=3)
    assert build_model({"name": "lstm", "hidden_size": 8}).config.hidden_size == 8
    with pytest.raises(ConfigError, match="unknown config key 'model.foo'"):
        from_dict(model_config_class("lstm"), {"foo": 1}, prefix="model.")
    with pytest.raises(JaxgloveError, match="config must be"):
        get_model("lstm", config=cfg.__dict__)


def test_paper_defaults_and_parameter_counts():
    def lstm_count(f, h, layers):
        return sum(4 * h * ((f if k == 0 else h) + h) + 8 * h for k in range(layers))

    lstm = get_model("lstm")
    c = lstm.config
    assert (c.num_features, c.window, c.hidden_size, c.num_layers) == (7, 40, 100, 2)
    assert num_params(jax.eval_shape(lstm.init, jax.random.key(0))) == lstm_count(7, 100, 2) + 101
    boa = get_model("lstm_boa").config
    assert (boa.num_features, boa.window, boa.hidden_size, boa.num_layers) == (8, 40, 128, 3)
    bt = get_model("bt_lstm")
    assert (bt.config.num_features, bt.config.hidden_size, bt.config.num_layers, bt.config.bending_index) == (
        8,
        128,
        3,
        6,
    )
    assert num_params(jax.eval_shape(bt.init, jax.random.key(0))) == lstm_count(8, 128, 3) + 129 + 3
    base = get_model("lstm", num_layers=3, hidden_size=128, num_features=6)
    assert num_params(jax.eval_shape(base.init, jax.random.key(0))) == lstm_count(6, 128, 3) + 129
    sg = get_model("sgpn")
    assert (
        num_params(jax.eval_shape(sg.init, jax.random.key(0))) == 5 * 128 + 128 + 5 * (128 * 128 + 128) + 128 * 78 + 78
    )
    sata = get_model("sata_lstm")
    assert sata.config.query_size == 10
    want = (lstm_count(7, 100, 2) + 101) + (4 * 100 * (8 + 100) + 800 + 4 * 100 * (101 + 100) + 800)
    want += 10 * 101 + 10 + 101 * 101 + 101 + 101 * 10 + 101 + 102
    p = sata.init(jax.random.key(0))
    assert num_params(p) == want
    out = jax.jit(sata.apply)(p, jnp.asarray(np.random.default_rng(0).normal(size=(40, 7)), jnp.float32))
    assert out.force.shape == (1,) and np.all(np.isfinite(np.asarray(out.force)))


def test_pytorch_initialisation_bounds(built):
    p = built["lstm"].params
    bound = 1 / np.sqrt(SMALL["lstm"]["hidden_size"])
    for k, layer in enumerate(p.lstm):
        for field, value in zip(layer._fields, layer):
            v = np.asarray(value)
            assert np.abs(v).max() <= bound and np.abs(v).max() > 0.8 * bound, (k, field)
            assert abs(v.mean()) < 4 * bound / np.sqrt(3 * v.size), (k, field)  # 4 sigma of U(-b, b)
    assert np.abs(np.asarray(p.head.w)).max() <= bound
    leaves = [np.asarray(v).ravel() for v in jax.tree.leaves(p)]
    assert len({tuple(v[:3]) for v in leaves}) == len(leaves), "arrays must not share random draws"
