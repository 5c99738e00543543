"""Kelvin-Voigt object law: creep against the closed form, contact force properties."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxglove.plant import objects


@pytest.mark.parametrize("k,c", [(567.0, 5.0), (1967.0, 5.0), (4130.0, 30.0)])
def test_creep_matches_closed_form(k, c):
    force, dt, n = 5.0, 2e-5, 2000
    x = np.asarray(objects.creep(force, k, c, dt, n))
    t = dt * np.arange(1, n + 1)
    exact = force / k * (1.0 - np.exp(-k * t / c))
    err = np.max(np.abs(x - exact)) / (force / k)
    assert err < 0.01, f"creep error {err:.4f} of F/k for k={k}, c={c}"
    assert t[-1] > 3 * c / k, "test must cover several creep time constants"


def test_force_law():
    f = objects.kelvin_voigt_force(jnp.array([-1e-3, 2e-3, 2e-3]), jnp.array([0.0, 0.0, 0.1]), 1000.0, 10.0)
    np.testing.assert_allclose(f, [0.0, 2.0, 3.0], atol=2e-3)
    no_adhesion = objects.kelvin_voigt_force(1e-3, -1.0, 1000.0, 10.0)
    assert 0.0 <= float(no_adhesion) < 0.01, "the dashpot must not pull the finger"
    g = jax.grad(objects.kelvin_voigt_force, argnums=(2, 3))(2e-3, 0.1, 1000.0, 10.0)
    np.testing.assert_allclose(g, [2e-3, 0.1], rtol=1e-3)


def test_pinch_penetration():
    d = objects.pinch_penetration(
        jnp.array([[0.02, 0.0, -0.05], [0.06, 0.0, -0.05]]),
        jnp.array([-0.03, 0.0, -0.057]),
        jnp.array([1.0, 0.0, 0.0]),
        0.068,
    )
    np.testing.assert_allclose(d, [0.018, -0.022], atol=1e-7)
