"""flax.nnx wrappers hold the pure params as nnx.Param and compute exactly the pure functions."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from flax import nnx
from nn_helpers import SMALL, TRAINED, make_data

from jaxglove.nn.flax_nnx import MODULES, Estimator


def test_one_module_per_trained_estimator():
    assert sorted(MODULES) == sorted(TRAINED)
    assert all(issubclass(cls, Estimator) and cls.model_name == name for name, cls in MODULES.items())


@pytest.mark.parametrize("name", TRAINED)
def test_module_equals_pure_function(built, name):
    b = built[name]
    module = MODULES[name](params=b.params, **SMALL[name])
    params = nnx.state(module, nnx.Param)
    assert len(jax.tree.leaves(params)) == len(jax.tree.leaves(b.params))
    x, _ = make_data(b.model, 1, seed=5)
    got = nnx.jit(lambda m, x: m.predict(x))(module, x[0])
    np.testing.assert_allclose(got, b.predict(b.params, x[0]), rtol=1e-6, atol=1e-7, err_msg=name)
    fresh = MODULES[name](rngs=nnx.Rngs(params=7), **SMALL[name])
    want = b.model.init(nnx.Rngs(params=7).params())
    jax.tree.map(np.testing.assert_array_equal, fresh.pure_params(), want)


def test_module_trains_with_nnx_optimizer(built):
    b = built["fc"]
    module = MODULES["fc"](params=b.params, **SMALL["fc"])
    x, y = make_data(b.model, 8, seed=6)
    opt = nnx.Optimizer(module, optax.adam(1e-2), wrt=nnx.Param)

    @nnx.jit
    def step(module, opt, x, y):
        def loss(m):
            return jnp.mean((jax.vmap(m)(x) - y) ** 2)

        value, grads = nnx.value_and_grad(loss)(module)
        opt.update(module, grads)
        return value

    first = float(step(module, opt, x, y))
    for _ in range(5):
        last = float(step(module, opt, x, y))
    assert last < first
    assert not np.allclose(module.pure_params()[0].w, b.params[0].w)
