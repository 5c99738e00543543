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
  ctrl = np.stack([-8.0 * np.minimum(t / 0.15, 1.0), -6.0 * np.minimum(t / 0.2, 1.0),
                   -1.0 + 0 * t, -0.5 + 0 * t], axis=1)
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

  _, (q_j, ten_j, tip_j) = jax.jit(lambda dd, u: jax.lax.scan(body, dd, u))(
      dx, jnp.asarray(ctrl, jnp.float32))
  q_c, ten_c, tip_c = map(np.asarray, (q_c, ten_c, tip_c))
  assert np.ptp(q_c[:, 0]) > 0.2, "the test must move the fingers substantially"
  np.testing.assert_allclose(q_j, q_c, atol=QPOS_ATOL, err_msg="qpos")
  np.testing.assert_allclose(ten_j, ten_c, atol=TENDON_ATOL, err_msg="ten_length")
  np.testing.assert_allclose(tip_j, tip_c, atol=SITE_ATOL, err_msg="site_xpos[index_tip]")
