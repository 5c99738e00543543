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
    "lstm_stiffness": dict(
        num_features=2, window=4, hidden_size=3, num_layers=1, stiffness_hidden_size=2, stiffness_num_layers=1
    ),
    "sata_lstm": dict(
        num_features=2,
        window=4,
        hidden_size=3,
        num_layers=2,
        stiffness_hidden_size=2,
        stiffness_num_layers=1,
        query_size=2,
    ),
    "fc": dict(num_features=2, window=4, hidden_sizes=(3, 3)),
    "bt_lstm": dict(num_features=2, window=4, hidden_size=3, num_layers=2, bending_index=1, rho_init=1.5),
    "lstm_boa": dict(num_features=2, window=4, hidden_size=3, num_layers=1),
    "sgpn": dict(hidden_size=4, num_layers=2, targets=("a", "b", "c")),
}


def directional_check(loss, args, seeds=(0, 1), eps=1e-6):
    """Central finite differences of ``loss`` along random directions vs. the reverse-mode gradient.

    One jitted function computes ``<grad loss(args), v>`` and ``(loss(args + eps v) - loss(args - eps v)) / 2 eps``
    (the numerics of ``jax.test_util.check_grads``, order 1, reverse mode, in a single compilation).
    """

    @jax.jit
    def both(args, v):
        grad = jax.grad(lambda a: loss(*a))(args)
        plus = jax.tree.map(lambda a, d: a + eps * d, args, v)
        minus = jax.tree.map(lambda a, d: a - eps * d, args, v)
        numeric = (loss(*plus) - loss(*minus)) / (2 * eps)
        analytic = sum(jnp.vdot(g, d) for g, d in zip(jax.tree.leaves(grad), jax.tree.leaves(v)))
        return numeric, analytic

    leaves, tree = jax.tree.flatten(args)
    for seed in seeds:
        rng = np.random.default_rng(seed)
        v = jax.tree.unflatten(tree, [rng.normal(size=np.shape(leaf)) for leaf in leaves])
        numeric, analytic = both(args, v)
        np.testing.assert_allclose(analytic, numeric, rtol=1e-6, atol=1e-8, err_msg=f"direction {seed}")


@pytest.mark.parametrize("name", TRAINED)
def test_gradients_match_finite_differences_float64(name):
    with jax.enable_x64(True):
        model = get_model(name, **TINY[name])
        params = model.init(jax.random.key(1))
        c = model.config
        rng = np.random.default_rng(2)
        x = jnp.asarray(rng.normal(size=(c.window, c.num_features)))
        w = jnp.asarray(rng.normal(size=len(model.targets)))
        assert all(leaf.dtype == jnp.float64 for leaf in jax.tree.leaves(params)), name
        out = jax.eval_shape(model.predict, params, x)
        assert out.dtype == jnp.float64, f"{name}: {out.dtype} under x64"
        directional_check(lambda p, x: jnp.vdot(model.predict(p, x), w), (params, x))


def test_directional_check_can_fail():
    with jax.enable_x64(True), pytest.raises(AssertionError):
        wrong = jax.custom_vjp(lambda x: jnp.sum(jnp.sin(x)))
        wrong.defvjp(lambda x: (jnp.sum(jnp.sin(x)), x), lambda x, g: (g * 1.01 * jnp.cos(x),))
        directional_check(wrong, (jnp.arange(3.0),))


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


_bending_term = jax.jit(bending_term)


@pytest.mark.parametrize("g", [-0.3, 0.0, 0.3])
@pytest.mark.parametrize("rho_value", [0.5, 1.0, 2.5])
def test_bending_term_grads_finite_and_correct(g, rho_value):
    with jax.enable_x64(True):
        args = (jnp.asarray(g), jnp.asarray(rho_value))
        check_grads(_bending_term, args, order=1, modes=("rev",), atol=1e-6, rtol=1e-5, eps=1e-7)
        grads = jax.grad(_bending_term, argnums=(0, 1))(*args)
        assert all(np.isfinite(float(v)) for v in grads)
        assert float(_bending_term(-args[0], args[1])) == -float(_bending_term(*args))


@pytest.mark.parametrize("kd_in_place", [True, False], ids=["kd-in-place", "kd-scan-output"])
def test_lstm_layer_custom_jvp_matches_autodiff_of_the_cell_float64(kd_in_place, monkeypatch):
    """`lstm_layer`'s hand-written JVP (and its transpose) against autodiff through `lstm_cell`.

    Forward and reverse mode, under ``vmap``, with a nonzero initial state and cotangents on every
    output (``hs``, final ``h`` and ``c``), so the initial-state and final-cell terms are exercised;
    both forms of the saved terms (in place on the CPU, a scan output on GPUs).
    """
    from jaxglove.nn import LSTMState, lstm_cell, lstm_layer, stacked_lstm_init
    from jaxglove.nn import lstm as lstm_module

    monkeypatch.setattr(lstm_module, "_kd_in_place", lambda: kd_in_place)

    with jax.enable_x64(True):
        layer = stacked_lstm_init(jax.random.key(0), 3, 5, 1)[0]
        rng = np.random.default_rng(0)
        xs = jnp.asarray(rng.normal(size=(2, 6, 3)))
        state = LSTMState(jnp.asarray(rng.normal(size=(2, 5))), jnp.asarray(rng.normal(size=(2, 5))))

        def by_cell(p, x, s):
            final, hs = jax.lax.scan(lambda c, xt: lstm_cell(p, c, xt), s, x)
            return hs, final

        def run(f):
            return jax.vmap(lambda x, s: f(layer, x, s))(xs, state)

        args = (layer, xs, state)
        tangents = jax.tree.map(lambda a: jnp.asarray(rng.normal(size=a.shape)), args)
        fast = lambda p, x, s: jax.vmap(lambda xx, ss: lstm_layer(p, xx, ss), (0, 0))(x, s)
        ref = lambda p, x, s: jax.vmap(lambda xx, ss: by_cell(p, xx, ss), (0, 0))(x, s)
        np.testing.assert_allclose(run(lstm_layer)[0], run(by_cell)[0], rtol=1e-12)
        out_f, tan_f = jax.jvp(fast, args, tangents)
        out_r, tan_r = jax.jvp(ref, args, tangents)
        for a, b in zip(jax.tree.leaves((out_f, tan_f)), jax.tree.leaves((out_r, tan_r))):
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12)
        cts = jax.tree.map(lambda a: jnp.asarray(rng.normal(size=a.shape)), out_r)
        g_f = jax.vjp(fast, *args)[1](cts)
        g_r = jax.vjp(ref, *args)[1](cts)
        for a, b in zip(jax.tree.leaves(g_f), jax.tree.leaves(g_r)):
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12)
