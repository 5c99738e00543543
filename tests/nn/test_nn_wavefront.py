"""The wavefront schedule of stacked LSTMs against the layer-after-layer schedule."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxglove.config import ConfigError
from jaxglove.nn import build_model, get_model, lstm_layer, stacked_lstm, stacked_lstm_init, wavefront_lstm
from jaxglove.nn.lstm import _recurrence, append_constant, wavefront_system

T, F, H = 5, 2, 3


def layer_by_layer(params, xs, extra):
    """Every layer's hidden states ``[L, T, H]``, the layers run one after another."""
    out = []
    for layer in params:
        xs, _ = lstm_layer(layer, xs if extra is None else append_constant(xs, extra))
        out.append(xs)
    return jnp.stack(out)


@pytest.mark.parametrize("num_layers", [1, 2, 3])
@pytest.mark.parametrize("with_extra", [False, True])
def test_every_layer_equals_layer_by_layer(num_layers, with_extra):
    e = 1 if with_extra else 0
    rng = np.random.default_rng(num_layers)
    for x64, tol, unroll in ((False, 1e-6, 1), (True, 1e-13, 2)):
        with jax.enable_x64(x64):
            params = stacked_lstm_init(jax.random.key(num_layers), F, H, num_layers, extra=e)
            xs = jnp.asarray(rng.normal(size=(T, F)), params[0].w_hh.dtype)
            extra = jnp.asarray(rng.normal(size=(e,)), xs.dtype) if with_extra else None
            got, want = jax.jit(
                lambda: (wavefront_lstm(params, xs, extra, unroll), layer_by_layer(params, xs, extra))
            )()
            assert got.shape == (num_layers, T, H) and got.dtype == xs.dtype
            np.testing.assert_allclose(got, want, rtol=tol, atol=tol, err_msg=f"x64={x64}")


def test_upper_layers_stay_exactly_zero_before_their_first_step():
    """Large weights and biases: the state of layer l and its tangent are exactly 0 for tau < l."""
    for x64 in (False, True):
        with jax.enable_x64(x64):
            params = stacked_lstm_init(jax.random.key(0), F, H, 3, extra=1)
            params = jax.tree.map(lambda a: 5 * a, params)
            rng = np.random.default_rng(0)
            xs = 10 * jnp.asarray(rng.normal(size=(T, F)), params[0].w_hh.dtype)
            extra = jnp.asarray([5.0], xs.dtype)
            w, zx = wavefront_system(params, xs, extra)
            zero = jnp.zeros((3 * H,), xs.dtype)
            tangents = tuple(jnp.asarray(rng.normal(size=a.shape), a.dtype) for a in (w, zx))
            rec = jax.jit(lambda w, zx: _recurrence(w, zx, zero, zero, 1)[0])
            hs, dhs = jax.jvp(rec, (w, zx), tangents)
            assert np.all(np.isfinite(np.asarray(hs))) and np.all(np.isfinite(np.asarray(dhs)))
            for l in range(3):
                block = slice(l * H, (l + 1) * H)
                np.testing.assert_array_equal(hs[:l, block], 0.0, err_msg=f"layer {l + 1}")
                np.testing.assert_array_equal(dhs[:l, block], 0.0, err_msg=f"layer {l + 1} tangent")
                assert np.any(np.asarray(hs[l, block]) != 0.0) and np.any(np.asarray(dhs[l, block]) != 0.0)
            if x64:
                got, want = jax.jit(lambda: (wavefront_lstm(params, xs, extra), layer_by_layer(params, xs, extra)))()
                np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("num_layers", [1, 2, 3])
def test_stacked_lstm_grad_jvp_vmap_float64(num_layers):
    """Reverse and forward mode under vmap, with respect to the weights, the inputs and the extra features."""
    with jax.enable_x64(True):
        params = stacked_lstm_init(jax.random.key(num_layers), F, H, num_layers, extra=1)
        rng = np.random.default_rng(num_layers)
        args = (params, jnp.asarray(rng.normal(size=(2, T, F))), jnp.asarray(rng.normal(size=(2, 1))))
        w = jnp.asarray(rng.normal(size=(2, T, H)))
        tangents = jax.tree.map(lambda a: jnp.asarray(rng.normal(size=a.shape)), args)

        def run(schedule, unroll):
            batched = jax.vmap(lambda p, x, e: stacked_lstm(p, x, unroll, schedule, e), (None, 0, 0))
            grads = jax.grad(lambda *a: jnp.vdot(batched(*a), w), argnums=(0, 1, 2))(*args)
            return batched(*args), grads, jax.jvp(batched, args, tangents)

        got, want = jax.jit(lambda: run("wavefront", 2))(), jax.jit(lambda: run("layers", 1))()
        for what, a, b in zip(("forward", "grad", "jvp"), got, want):
            for u, v in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
                np.testing.assert_allclose(u, v, rtol=1e-10, atol=1e-12, err_msg=what)


SMALL = dict(num_features=F, window=T, hidden_size=H)
MODELS = {  # the stacks of 1, 2, 3 layers with and without the extra input: test_stacked_lstm_grad_jvp_vmap_float64
    "lstm": dict(num_layers=3),
    "sata_lstm": dict(num_layers=2, stiffness_hidden_size=2, stiffness_num_layers=1, query_size=2),
    "lstm_stiffness": dict(num_layers=2, stiffness_hidden_size=2, stiffness_num_layers=1),
    "bt_lstm": dict(num_layers=3, bending_index=1, rho_init=1.5),
}


@pytest.mark.parametrize("name", list(MODELS))
def test_models_forward_and_grad_float64(name):
    """The models under vmap: outputs and gradients with respect to all parameters and the inputs."""
    with jax.enable_x64(True):
        layers, wave = (
            get_model(name, **SMALL, **MODELS[name], schedule=s, unroll=u) for s, u in (("layers", 1), ("wavefront", 3))
        )
        params = layers.init(jax.random.key(0))
        rng = np.random.default_rng(0)
        x = jnp.asarray(rng.normal(size=(2, T, F)))
        w = jnp.asarray(rng.normal(size=(2, len(layers.targets))))

        def run(model):
            batched = jax.vmap(model.predict, (None, 0))
            return jax.value_and_grad(lambda p, x: jnp.vdot(batched(p, x), w), argnums=(0, 1))(params, x)

        for a, b in zip(
            jax.tree.leaves(jax.jit(lambda: run(wave))()), jax.tree.leaves(jax.jit(lambda: run(layers))()), strict=True
        ):
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12)


def test_schedule_config_key():
    assert get_model("sata_lstm").config.schedule == "layers"
    model = build_model({"name": "lstm_stiffness", "schedule": "wavefront"})
    assert model.config.schedule == "wavefront"
    for name in MODELS:
        with pytest.raises(ConfigError, match="model.schedule: must be one of 'layers', 'wavefront', got 'wave'"):
            get_model(name, schedule="wave")
