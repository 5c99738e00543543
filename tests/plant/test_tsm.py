"""Tendon-sheath law against the closed-form capstan (Euler-Eytelwein) equation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxglove.plant import tsm

RTOL = 1e-2  # the brief's 1 % on the capstan ratio


@pytest.mark.parametrize("mu", [0.05, 0.15, 0.3])
@pytest.mark.parametrize("theta_deg", [0.0, 90.0, 180.0, 360.0, 400.0])
def test_capstan_ratio_both_directions(mu, theta_deg):
    theta = np.deg2rad(theta_deg)
    tp = 20.0
    pull = tsm.distal_tension(tp, mu, theta, 0.05)  # 50 v_s toward the drive
    release = tsm.distal_tension(tp, mu, theta, -0.05)
    np.testing.assert_allclose(pull, tp * np.exp(-mu * theta), rtol=RTOL, err_msg="pulling")
    np.testing.assert_allclose(release, tp * np.exp(mu * theta), rtol=RTOL, err_msg="releasing")


def test_transition_is_smooth_and_monotone():
    v = jnp.linspace(-5e-3, 5e-3, 201)
    td = tsm.distal_tension(10.0, 0.2, jnp.pi, v, transition_velocity=1e-3)
    assert np.all(np.diff(np.asarray(td)) < 0), "T_d must fall monotonically with sliding velocity"
    np.testing.assert_allclose(td[100], 10.0, rtol=1e-6, err_msg="T_d = T_p at v = 0")
    g = jax.vmap(jax.grad(lambda vv: tsm.distal_tension(10.0, 0.2, jnp.pi, vv)))(v)
    assert np.all(np.isfinite(np.asarray(g))), "derivative must exist through v = 0"


def test_sliding_direction_memory():
    s = jnp.float32(0.0)
    for _ in range(200):  # 1 mm of pulling at 1 cm/s in 0.5 ms steps: 10 stick lengths
        s = tsm.sliding_direction_step(s, 0.01, 5e-4 / 1.0, stick_length=1e-4)
    np.testing.assert_allclose(s, 1.0, atol=1e-3, err_msg="sliding toward the drive -> s = +1")
    held = tsm.sliding_direction_step(s, 0.0, 0.1)
    np.testing.assert_allclose(held, s, atol=1e-6, err_msg="stick (v = 0) must freeze the direction")
    for _ in range(200):
        s = tsm.sliding_direction_step(s, -0.01, 5e-4, stick_length=1e-4)
    np.testing.assert_allclose(s, -1.0, atol=1e-3, err_msg="releasing -> s = -1")


def _drive(xs, glove, mu, theta, k1=4000.0, k2=4000.0, dt=5e-4):
    def body(c, x):
        y, s = c
        y, s, tp, td = tsm.sheath_transmission(
            x, glove, y, s, dt, proximal_stiffness=k1, distal_stiffness=k2, mu=mu, wrap_angle=theta
        )
        return (y, s), (tp, td, y)

    _, out = jax.lax.scan(body, (jnp.float32(0.0), jnp.float32(0.0)), xs)
    return [np.asarray(o) for o in out]


def test_sheath_transmission_capstan_and_hysteresis():
    mu, theta = 0.15, np.pi
    t = np.arange(4000) * 5e-4
    x = 0.05 * np.sin(np.pi * t / 2.0)  # out 50 mm (many stick lengths) and back over 2 s
    tp, td, y = _drive(jnp.asarray(x, jnp.float32), 0.0, mu, theta)
    # mid-pull, and late release (past the stick band, where T_p must fall by exp(2 mu theta))
    i_pull, i_rel = 1000, 3500
    np.testing.assert_allclose(
        td[i_pull] / tp[i_pull], np.exp(-mu * theta), rtol=RTOL, err_msg="pulling: T_d = T_p exp(-mu theta)"
    )
    np.testing.assert_allclose(
        td[i_rel] / tp[i_rel], np.exp(mu * theta), rtol=RTOL, err_msg="releasing: T_d = T_p exp(+mu theta)"
    )
    # distal tension continuous through the reversal (no jump when the drive turns)
    assert np.max(np.abs(np.diff(td))) < 0.01 * td.max(), "distal tension must not jump at reversal"
    # proximal tension vs drive position encloses area (loop)
    area = abs(np.sum(0.5 * (tp[1:] + tp[:-1]) * np.diff(x)))
    assert area > 0.01 * tp.max() * x.max(), f"T_p-x loop area {area} too small"
    # force balance of the node: tension in both springs
    np.testing.assert_allclose(tp[i_pull], 4000.0 * (x[i_pull] - y[i_pull]), rtol=1e-2)
