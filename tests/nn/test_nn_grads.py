"""Gradients against central finite differences in float64; BT-LSTM finite for every bending sign."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads
from nn_helpers import TRAINED

from jaxglove.nn import bending_term, get_model

TINY = {
    "lstm": dict(num_features=2, window=4, hidden_size=3, num_layers=2),
    "lstm_stiffness": dict(num_features=2, window=4, hidden_size=3, stiffness_hidden_size=2, stiffness_num_layers=1),
    "sata_lstm": dict(num_features=2, window=4, hidden_size=3, stiffness_hidden_size=2, stiffness_num_layers=1,
                      query_size=2),
    "fc": dict(num_features=2, window=4, hidden_sizes=(3, 3)),
    "bt_lstm": dict(num_features=2, window=4, hidden_size=3, num_layers=2, bending_index=1, rho_init=1.5),
    "lstm_boa": dict(num_features=2, window=4, hidden_size=3, num_layers=2),
    "sgpn": dict(hidden_size=4, num_layers=2, targets=("a", "b", "c")),
}


@pytest.mark.parametrize("name", TRAINED)
def test_gradients_match_finite_differences_float64(name):
    with jax.enable_x64(True):
        model = get_model(name, **TINY[name])
        params = model.init(jax.random.key(1))
        c = model.config
        x = jnp.asarray(np.random.default_rng(2).normal(size=(c.window, c.num_features)))
        f = jax.jit(model.predict)
        out = f(params, x)
        assert out.dtype == jnp.float64, f"{name}: {out.dtype} under x64"
        assert all(leaf.dtype == jnp.float64 for leaf in jax.tree.leaves(params)), name
        check_grads(f, (params, x), order=1, modes=("rev",), atol=1e-6, rtol=1e-5, eps=1e-6)


BENDING = {
    "negative": np.linspace(1.0, -1.0, 6),
    "zero": np.zeros(6),
    "positive": np.linspace(-1.0, 1.0, 6),
}


@pytest.fixture(scope="module")
def bt():
    model = get_model("bt_lstm", num_features=3, window=6, hidden_size=4, num_layers=2, bending_index=2)
    params = model.init(jax.random.key(3))
    value_and_grad = jax.jit(jax.value_and_grad(lambda p, x: jnp.sum(model.predict(p, x)), argnums=(0, 1)))
    return model, params, value_and_grad


@pytest.mark.parametrize("sign", list(BENDING))
@pytest.mark.parametrize("rho_value", [0.3, 1.0, 2.5])
def test_bt_lstm_finite_for_every_bending_sign(bt, sign, rho_value):
    model, params, value_and_grad = bt
    raw = jnp.log(jnp.expm1(jnp.asarray(rho_value, jnp.float32)))
    params = params._replace(layers=tuple(layer._replace(rho_raw=raw) for layer in params.layers))
    x = np.random.default_rng(4).normal(size=(6, 3)).astype(np.float32)
    x[:, 2] = BENDING[sign]
    value, (g_params, g_x) = value_and_grad(params, jnp.asarray(x))
    assert np.isfinite(float(value)), (sign, rho_value)
    for leaf in jax.tree.leaves((g_params, g_x)):
        assert np.all(np.isfinite(np.asarray(leaf))), (sign, rho_value)
    g_rho = np.array([float(layer.rho_raw) for layer in g_params.layers])
    if sign == "zero":
        np.testing.assert_array_equal(g_rho, 0.0)
    else:
        assert np.all(g_rho != 0.0), "rho must be trainable when the bending changes"


@pytest.mark.parametrize("g", [-0.3, 0.0, 0.3])
@pytest.mark.parametrize("rho_value", [0.5, 1.0, 2.5])
def test_bending_term_grads_finite_and_correct(g, rho_value):
    with jax.enable_x64(True):
        args = (jnp.asarray(g), jnp.asarray(rho_value))
        check_grads(bending_term, args, order=1, modes=("fwd", "rev"), atol=1e-6, rtol=1e-5, eps=1e-7)
        grads = jax.grad(bending_term, argnums=(0, 1))(*args)
        assert all(np.isfinite(float(v)) for v in grads)
        assert float(bending_term(-args[0], args[1])) == -float(bending_term(*args))
