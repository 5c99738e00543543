"""MJX rollout of the glove MJCF against MuJoCo C (mj_step), JAX-only forces off, same ctrl."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from jaxglove.plant import glove
from jaxglove.plant._mjx import mjx

# float32 MJX vs float64 C over 600 Euler steps (0.3 s) of a tendon-pulled hand: joint angles agree to
# 1e-3 rad, tendon lengths to 1e-5 m, fingertip positions to 1e-5 m.
QPOS_ATOL = 1e-3
TENDON_ATOL = 1e-5
SITE_ATOL = 1e-5


def test_mjx_matches_mujoco_c():
    m = glove.load_mj_model(glove.DT_TARGET)
    n = 600
    t = np.arange(n) * m.opt.timestep
    # flexion tendons pulled with ramps, extension tendons lightly loaded (N); ctrl = -tension
    ctrl = np.stack(
        [-8.0 * np.minimum(t / 0.15, 1.0), -6.0 * np.minimum(t / 0.2, 1.0), -1.0 + 0 * t, -0.5 + 0 * t], axis=1
    )
    d = mujoco.MjData(m)
    d.qpos[:] = glove.Q_REST
    q_c, ten_c, tip_c = [], [], []
    tip = m.site("index_tip").id
    for i in range(n):
        d.ctrl[:] = ctrl[i]
        mujoco.mj_step(m, d)
        assert d.nefc == 0, "the glove MJCF must have no constraint rows"
        q_c.append(d.qpos.copy())
        ten_c.append(d.ten_length.copy())
        tip_c.append(d.site_xpos[tip].copy())

    mx = mjx.put_model(m)
    dx = mjx.make_data(mx).replace(qpos=jnp.asarray(glove.Q_REST, jnp.float32))

    def body(dd, u):
        dd = mjx.step(mx, dd.replace(ctrl=u))
        return dd, (dd.qpos, dd.ten_length, dd.site_xpos[tip])

    _, (q_j, ten_j, tip_j) = jax.jit(lambda dd, u: jax.lax.scan(body, dd, u))(dx, jnp.asarray(ctrl, jnp.float32))
    q_c, ten_c, tip_c = map(np.asarray, (q_c, ten_c, tip_c))
    assert np.ptp(q_c[:, 0]) > 0.2, "the test must move the fingers substantially"
    np.testing.assert_allclose(q_j, q_c, atol=QPOS_ATOL, err_msg="qpos")
    np.testing.assert_allclose(ten_j, ten_c, atol=TENDON_ATOL, err_msg="ten_length")
    np.testing.assert_allclose(tip_j, tip_c, atol=SITE_ATOL, err_msg="site_xpos[index_tip]")


def test_lean_step_matches_mujoco_c_and_mjx_step():
    """glove._mjx_step (the plant's step) against mj_step with xfrc_applied, and its jvp against mjx.step's."""
    m = glove.load_mj_model(glove.DT_TARGET)
    model = glove.make_model("sata")
    bodies = model.tip_bodies
    n = 300
    t = np.arange(n) * m.opt.timestep
    ctrl = np.stack(
        [-8.0 * np.minimum(t / 0.1, 1.0), -6.0 * np.minimum(t / 0.12, 1.0), -1.0 + 0 * t, -0.5 + 0 * t], axis=1
    )
    qfrc = 0.02 * np.sin(np.outer(t, np.arange(1, 7)) * 20.0)
    force = np.zeros((n, 2, 3))
    force[:, :, 0] = -3.0 * np.minimum(t / 0.2, 1.0)[:, None]  # push the fingertips back along -x
    torque = np.zeros((n, 2, 3))
    torque[:, :, 1] = 0.01 * np.cos(30 * t)[:, None]
    d = mujoco.MjData(m)
    d.qpos[:] = glove.Q_REST
    q_c, ten_c = [], []
    for i in range(n):
        d.ctrl[:] = ctrl[i]
        d.qfrc_applied[:] = qfrc[i]
        d.xfrc_applied[:] = 0.0
        for k, b in enumerate(bodies):
            d.xfrc_applied[b] = np.concatenate([force[i, k], torque[i, k]])
        mujoco.mj_step(m, d)
        q_c.append(d.qpos.copy())
        ten_c.append(d.ten_length.copy())

    mx = mjx.put_model(m)
    dx = mjx.make_data(mx).replace(qpos=jnp.asarray(glove.Q_REST, jnp.float32))
    f32 = lambda a: jnp.asarray(a, jnp.float32)

    def run(step, x0, scale):
        def body(dd, u):
            c, q, f, tq = u
            dd = step(dd.replace(ctrl=scale * c, qfrc_applied=q), scale * f, tq)
            return dd, (dd.qpos, dd.ten_length)

        return jax.lax.scan(body, dx.replace(qvel=x0), (f32(ctrl), f32(qfrc), f32(force), f32(torque)))[1]

    lean = lambda dd, f, tq: glove._mjx_step(mx, dd, bodies, f, tq)

    def full(dd, f, tq):
        x = jnp.zeros((m.nbody, 6), jnp.float32).at[jnp.array(bodies)].set(jnp.concatenate([f, tq], -1))
        return mjx.step(mx, dd.replace(xfrc_applied=x))

    x0, s0 = jnp.zeros(6, jnp.float32), jnp.float32(1.0)
    q_j, ten_j = jax.jit(lambda: run(lean, x0, s0))()
    np.testing.assert_allclose(q_j, np.asarray(q_c), atol=QPOS_ATOL, err_msg="qpos vs mj_step")
    np.testing.assert_allclose(ten_j, np.asarray(ten_c), atol=TENDON_ATOL, err_msg="ten_length vs mj_step")
    tangent = (jnp.linspace(-0.5, 0.5, 6, dtype=jnp.float32), jnp.float32(0.3))
    tan = lambda step: jax.jit(lambda: jax.jvp(lambda a, b: run(step, a, b), (x0, s0), tangent)[1])()
    (dq_l, dten_l), (dq_f, dten_f) = tan(lean), tan(full)
    assert float(jnp.max(jnp.abs(dq_f))) > 1e-2, "the tangent must move the joints"
    np.testing.assert_allclose(dq_l, dq_f, rtol=1e-3, atol=1e-4 * float(jnp.max(jnp.abs(dq_f))))
    np.testing.assert_allclose(dten_l, dten_f, rtol=1e-3, atol=1e-4 * float(jnp.max(jnp.abs(dten_f))))
