"""Cells, attention and the SATA force path against independent NumPy references (plain loops)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxglove.nn import (
    LSTMState,
    bending_gradient,
    bending_term,
    bt_lstm_cell,
    get_model,
    lstm_cell,
    lstm_layer,
    stacked_lstm,
    stacked_lstm_init,
    temporal_attention,
    temporal_attention_init,
)
from jaxglove.nn.bt import rho

RTOL, ATOL = 1e-5, 1e-5  # float32 vs float64 NumPy reference


def sig(z):
    return 1.0 / (1.0 + np.exp(-z))


def np_lstm_layer(w_ih, w_hh, b_ih, b_hh, xs, bts=None):
    """Reference LSTM / BT-LSTM layer, one scalar loop per unit. bts: BT per step or None."""
    w_ih, w_hh, b_ih, b_hh, xs = (np.asarray(a, np.float64) for a in (w_ih, w_hh, b_ih, b_hh, xs))
    H = w_hh.shape[1]
    h, c = np.zeros(H), np.zeros(H)
    out = []
    for t in range(xs.shape[0]):
        h_new, c_new = np.zeros(H), np.zeros(H)
        for j in range(H):
            z = [
                sum(w_ih[g * H + j, k] * xs[t, k] for k in range(xs.shape[1]))
                + sum(w_hh[g * H + j, k] * h[k] for k in range(H))
                + b_ih[g * H + j]
                + b_hh[g * H + j]
                for g in range(4)
            ]
            i, f, gg, o = sig(z[0]), sig(z[1]), np.tanh(z[2]), sig(z[3])
            c_new[j] = f * c[j] + i * gg
            h_new[j] = o * np.tanh(c_new[j])
            if bts is not None:
                h_new[j] += bts[t] * c[j]
                c_new[j] += bts[t] * c[j]
        h, c = h_new, c_new
        out.append(h.copy())
    return np.stack(out)


def np_dense(d, x):
    w, b = np.asarray(d.w, np.float64), np.asarray(d.b, np.float64)
    return np.array([sum(w[o, i] * x[i] for i in range(w.shape[1])) + b[o] for o in range(w.shape[0])])


def np_lstm_regressor(p, xs):
    for layer in p.lstm:
        xs = np_lstm_layer(*layer, xs)
    return np_dense(p.head, xs[-1])


def np_attention(a, H_hat):
    a = [np.asarray(v, np.float64) for v in a]
    w, b, w_h, b_h, w_q, b_q = a
    total = np.zeros(H_hat.shape[1])
    for t in range(H_hat.shape[0]):
        total += H_hat[t]
    q = np.maximum(w @ total + b, 0.0)
    alpha = sig(w_h @ H_hat[-1] + w_q @ q + b_h + b_q)
    return (1 + alpha) * H_hat[-1], alpha


@pytest.fixture(scope="module")
def xs():
    return np.random.default_rng(0).normal(size=(6, 3)).astype(np.float32)


def test_stacked_lstm_matches_numpy(xs):
    params = stacked_lstm_init(jax.random.key(1), 3, 8, 2)
    got = jax.jit(stacked_lstm)(params, jnp.asarray(xs))
    ref = xs
    for layer in params:
        ref = np_lstm_layer(*layer, ref)
    np.testing.assert_allclose(got, ref, rtol=RTOL, atol=ATOL, err_msg="stacked_lstm hidden states")


def test_lstm_layer_extra_matches_numpy_on_the_appended_input(xs):
    """``extra=e`` (projected once) is the layer on ``[x_t, e]``."""
    layer = stacked_lstm_init(jax.random.key(3), 3, 5, 1, extra=2)[0]
    e = np.asarray([0.7, -1.3], np.float32)
    got, _ = jax.jit(lambda x, e: lstm_layer(layer, x, extra=e))(jnp.asarray(xs), jnp.asarray(e))
    ref = np_lstm_layer(*layer, np.concatenate([xs, np.broadcast_to(e, (xs.shape[0], 2))], 1))
    np.testing.assert_allclose(got, ref, rtol=RTOL, atol=ATOL)


def test_scan_equals_step_loop_and_unroll(xs):
    params = stacked_lstm_init(jax.random.key(2), 3, 8, 2)
    seq = jnp.asarray(xs)
    cell = jax.jit(lstm_cell)
    for layer in params:
        state = LSTMState(jnp.zeros(8), jnp.zeros(8))
        hs = []
        for t in range(seq.shape[0]):
            state, h = cell(layer, state, seq[t])
            hs.append(h)
        seq = jnp.stack(hs)
    run = jax.jit(stacked_lstm, static_argnames="unroll")
    np.testing.assert_allclose(run(params, jnp.asarray(xs)), seq, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(run(params, jnp.asarray(xs), unroll=3), seq, rtol=1e-6, atol=1e-6)


def test_lstm_model_matches_numpy(xs):
    model = get_model("lstm", num_features=3, hidden_size=5, num_layers=2, window=6)
    p = model.init(jax.random.key(3))
    np.testing.assert_allclose(jax.jit(model.apply)(p, xs), np_lstm_regressor(p, xs), rtol=RTOL, atol=ATOL)


@pytest.fixture(scope="module")
def bt_setup():
    model = get_model("bt_lstm", num_features=3, hidden_size=5, num_layers=2, window=6, bending_index=1, rho_init=1.7)
    p = model.init(jax.random.key(4))
    x = np.random.default_rng(5).normal(size=(6, 3)).astype(np.float32)
    x[:, 1] = np.array([0.0, 0.8, 0.3, 0.3, -0.9, 0.4])  # rising, falling and flat bending
    return model, p, x


def np_bending(x, idx, rho_val, eps):
    T = x.shape[0]
    out = []
    for t in range(T):
        g = 0.0 if t == 0 else float(x[t, idx]) - float(x[t - 1, idx])
        g *= (t + 1) / T
        out.append(g * (g * g + eps * eps) ** ((rho_val - 1) / 2))
    return np.array(out)


def test_bt_lstm_matches_numpy(bt_setup):
    model, p, x = bt_setup
    xs = x.astype(np.float64)
    for layer in p.layers:
        bts = np_bending(x, 1, float(rho(layer)), model.config.eps)
        xs = np_lstm_layer(*layer[:4], xs, bts)
    ref = np_dense(p.head, xs[-1])
    np.testing.assert_allclose(jax.jit(model.apply)(p, x), ref, rtol=RTOL, atol=ATOL, err_msg="bt_lstm force")


def test_bt_scan_equals_step_loop(bt_setup):
    model, p, x = bt_setup
    g = bending_gradient(jnp.asarray(x), 1)
    seq = jnp.asarray(x)
    cell = jax.jit(bt_lstm_cell)
    for layer in p.layers:
        bts = bending_term(g, rho(layer), model.config.eps)
        state = LSTMState(jnp.zeros(5), jnp.zeros(5))
        hs = []
        for t in range(seq.shape[0]):
            state, h = cell(layer, state, seq[t], bts[t])
            hs.append(h)
        seq = jnp.stack(hs)
    np.testing.assert_allclose(jax.jit(model.apply)(p, x), p.head.w @ seq[-1] + p.head.b, rtol=1e-6, atol=1e-6)


def test_bending_gradient_definition():
    x = jnp.asarray(np.arange(12.0).reshape(4, 3) ** 2, jnp.float32)
    g = bending_gradient(x, 2)
    col = np.asarray(x)[:, 2]
    want = np.array([0.0] + [(col[t] - col[t - 1]) * (t + 1) / 4 for t in range(1, 4)])
    np.testing.assert_allclose(g, want, rtol=1e-6)


def test_bending_term_is_signed_power():
    g = jnp.asarray([-2.0, -0.5, 0.0, 0.5, 2.0])
    for r in (0.5, 1.0, 2.3):
        bt = bending_term(g, jnp.asarray(r), eps=1e-4)
        np.testing.assert_allclose(bt, np.sign(g) * np.abs(g) ** r, rtol=1e-4, atol=1e-6, err_msg=f"rho={r}")
    np.testing.assert_array_equal(bending_term(g, jnp.asarray(1.0)), g)


def test_attention_matches_numpy_and_alpha_in_unit_interval():
    params = temporal_attention_init(jax.random.key(6), 9, 10)
    H = np.random.default_rng(7).normal(size=(6, 9)).astype(np.float32)
    enh, alpha = temporal_attention(params, jnp.asarray(H))
    ref_enh, ref_alpha = np_attention(params, H.astype(np.float64))
    np.testing.assert_allclose(alpha, ref_alpha, rtol=RTOL, atol=ATOL, err_msg="alpha")
    np.testing.assert_allclose(enh, ref_enh, rtol=RTOL, atol=ATOL, err_msg="enhanced")
    for scale in (1.0, 5.0):
        _, a = temporal_attention(params, jnp.asarray(scale * H))
        assert np.all((np.asarray(a) > 0) & (np.asarray(a) < 1)), a


def test_sata_force_path_matches_numpy():
    model = get_model(
        "sata_lstm",
        num_features=3,
        hidden_size=4,
        num_layers=2,
        stiffness_hidden_size=3,
        stiffness_num_layers=2,
        window=5,
        query_size=3,
    )
    p = model.init(jax.random.key(8))
    x = np.random.default_rng(9).normal(size=(5, 3)).astype(np.float32)
    s = np_lstm_regressor(p.stiffness, x)
    seq = x.astype(np.float64)
    for layer in p.force_lstm:
        seq = np_lstm_layer(*layer, np.concatenate([seq, np.full((5, 1), s[0])], 1))
    H_hat = np.concatenate([seq, np.full((5, 1), s[0])], 1)
    enh, _ = np_attention(p.attention, H_hat)
    out = jax.jit(model.apply)(p, x)
    np.testing.assert_allclose(out.stiffness, s, rtol=RTOL, atol=ATOL, err_msg="stiffness")
    np.testing.assert_allclose(out.force, np_dense(p.head, enh), rtol=RTOL, atol=ATOL, err_msg="force")


def test_lstm_stiffness_matches_numpy():
    model = get_model("lstm_stiffness", num_features=3, hidden_size=4, stiffness_hidden_size=3, window=5)
    p = model.init(jax.random.key(10))
    x = np.random.default_rng(11).normal(size=(5, 3)).astype(np.float32)
    s = np_lstm_regressor(p.stiffness, x)
    f = np_lstm_regressor(p.force, np.concatenate([x, np.full((5, 1), s[0])], 1))
    out = jax.jit(model.apply)(p, x)
    np.testing.assert_allclose(out.stiffness, s, rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(out.force, f, rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(jax.jit(model.predict)(p, x), np.concatenate([f, s]), rtol=RTOL, atol=ATOL)


def test_fc_and_sgpn_match_numpy():
    for name, kw, shape in (
        ("fc", dict(window=4, num_features=3, hidden_sizes=(6, 5)), (4, 3)),
        ("sgpn", dict(hidden_size=7, num_layers=3), (1, 5)),
    ):
        model = get_model(name, **kw)
        p = model.init(jax.random.key(12))
        x = np.random.default_rng(13).normal(size=shape).astype(np.float32)
        h = x.reshape(-1).astype(np.float64)
        for k, layer in enumerate(p):
            h = np_dense(layer, h)
            if k < len(p) - 1:
                h = np.maximum(h, 0)
        np.testing.assert_allclose(jax.jit(model.apply)(p, x), h, rtol=RTOL, atol=ATOL, err_msg=name)
