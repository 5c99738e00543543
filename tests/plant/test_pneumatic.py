"""Tests of the SGPN pneumatic glove plant (jaxglove.plant.pneumatic).

One compiled rollout (``simulate_jit`` at the SGPN protocol's padded length, shared with
tests/data/test_protocol_sgpn.py) serves most tests: a pressure staircase 0, 25, 50, 75, 100% of
13 psi. References are closed-form physics and the C MuJoCo library on the same MJCF.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxglove.errors import JaxgloveError
from jaxglove.plant import pneumatic as pn

S = 350  # = jaxglove.data.protocols.sgpn.PAD_SAMPLES, so the compiled rollout is shared
STAIR = 70  # samples per pressure level (3.5 s)
LEVELS = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
SETTLE_TOL = 1e-4  # m: fingertip motion over the last 1.5 s of a stair
NOISE_RTOL = 0.05  # relative error of the sample std over 350 x 78 draws (about 0.4% expected)


@pytest.fixture(scope="module")
def params():
    # No wrist wander: the posture at constant pressure is then stationary.
    return pn.with_overrides(pn.default_params(), {"wrist_wander": 0.0})


@pytest.fixture(scope="module")
def stairs(params):
    cmd = np.repeat(LEVELS, STAIR)[:, None] * np.full((1, 5), pn.PRESSURE_MAX, np.float32)
    out = pn.simulate_jit(params, jnp.asarray(cmd, jnp.float32), jax.random.key(3))
    return cmd, jax.tree_util.tree_map(np.asarray, out)


@pytest.fixture(scope="module")
def mj_model():
    return mujoco.MjModel.from_xml_path(str(pn.ASSET))


def _tip(out, finger, k):
    return out["positions_clean"][k, pn.fingertip_indices(finger)]


def test_names_and_layout_constants():
    assert len(pn.POSITION_NAMES) == 78 and len(set(pn.POSITION_NAMES)) == 78
    assert pn.POSITION_NAMES[:3] == ("thumb_metacarpal_x", "thumb_metacarpal_y", "thumb_metacarpal_z")
    assert pn.POSITION_NAMES[12:15] == ("thumb_tip_x", "thumb_tip_y", "thumb_tip_z")
    assert pn.POSITION_NAMES[15] == "index_metacarpal_x"
    assert pn.POSITION_NAMES[-3:] == ("palm_x", "palm_y", "palm_z")
    assert pn.PRESSURE_MAX == pytest.approx(89631.8, abs=1.0)
    assert set(pn.PARAMS) == set(pn.params_to_dict(pn.default_params()))
    for name, spec in pn.PARAMS.items():
        lo, hi = spec.bounds
        assert lo <= pn.params_to_dict(pn.default_params())[name] <= hi, name


def test_overrides_unknown_name_raises():
    with pytest.raises(JaxgloveError, match="no_such_gain"):
        pn.with_overrides(pn.default_params(), {"no_such_gain": 1.0})
    p = pn.with_overrides(pn.default_params(), {"gain_index": 2e-7})
    assert pn.params_to_dict(p)["gain_index"] == pytest.approx(2e-7)


def test_shapes_and_dtypes(stairs):
    _, out = stairs
    shapes = {
        "pressure": (S, 5),
        "pressure_true": (S, 5),
        "positions": (S, 78),
        "positions_clean": (S, 78),
        "qpos": (S, 15),
        "gravity": (S, 3),
    }
    assert {k: v.shape for k, v in out.items()} == shapes
    for k, v in out.items():
        assert v.dtype == np.float32, k
        assert np.all(np.isfinite(v)), k


def test_zero_pressure_rest_is_static_equilibrium_under_gravity(stairs, params, mj_model):
    _, out = stairs
    k = STAIR - 1
    assert np.abs(out["positions_clean"][k] - out["positions_clean"][k - 30]).max() < SETTLE_TOL
    assert np.abs(out["pressure_true"][:STAIR]).max() == 0.0
    # Static balance at qvel = 0: joint torques (no pressure) + gravity (C MuJoCo qfrc_bias) = 0.
    q = out["qpos"][k].astype(np.float64)
    d = mujoco.MjData(mj_model)
    mj_model.opt.gravity[:] = out["gravity"][k]
    d.qpos[:] = q
    mujoco.mj_forward(mj_model, d)
    tau = np.asarray(pn.joint_torques(params, jnp.asarray(q, jnp.float32), jnp.zeros(5)))
    gravity_torque = -d.qfrc_bias
    assert np.abs(gravity_torque).max() > 5e-3  # gravity and the hand's weight matter at rest
    np.testing.assert_allclose(tau + gravity_torque, 0.0, atol=2e-4, err_msg="residual torque at rest")
    # The relaxed fingers sag into flexion: below the palm plane (+z is palmar, downwards).
    for f in pn.FINGERS[1:]:
        assert _tip(out, f, k)[2] > 0.01, f


def test_more_pressure_more_flexion_and_paper_travel(stairs):
    _, out = stairs
    ends = [STAIR * (i + 1) - 1 for i in range(len(LEVELS))]
    travel = {}
    for f in pn.FINGERS:
        rest = _tip(out, f, ends[0])
        d = np.array([np.linalg.norm(_tip(out, f, k) - rest) for k in ends])
        assert np.all(np.diff(d) > 2e-3), (f, d)  # monotone, at least 2 mm per 3.25 psi
        travel[f] = d[-1]
        q = out["qpos"][ends, pn.FINGERS.index(f) * 3 : pn.FINGERS.index(f) * 3 + 3]
        assert np.all(np.diff(q, axis=0) > 0), (f, q)  # every joint flexes further
    assert 0.060 < travel["index"] < 0.085, travel  # paper: 73 mm
    assert 0.025 < travel["thumb"] < 0.045, travel  # paper: 34 mm
    assert travel["thumb"] < travel["pinky"] < travel["ring"], travel
    for k in ends[1:]:  # settled at every level
        assert np.abs(out["positions_clean"][k] - out["positions_clean"][k - 30]).max() < SETTLE_TOL


def test_pressure_first_order_lag(stairs, params):
    cmd, out = stairs
    p = out["pressure_true"][STAIR : 2 * STAIR, 1].astype(np.float64)
    m = np.arange(STAIR)
    expected = cmd[STAIR, 1] * (1.0 - np.exp(-m / (pn.RATE_HZ * float(params.tau_inflate))))
    np.testing.assert_allclose(p, expected, rtol=1e-4, atol=1.0)


def test_leap_layout(stairs, mj_model):
    _, out = stairs
    pos = out["positions_clean"].reshape(S, 26, 3)
    noisy = out["positions"].reshape(S, 26, 3)
    np.testing.assert_array_equal(pos[:, 0], pos[:, 1], err_msg="thumb metacarpal == thumb proximal")
    np.testing.assert_array_equal(noisy[:, 0], noisy[:, 1], err_msg="one Leap reading for both")
    np.testing.assert_allclose(pos[:, 25], 0.0, atol=1e-7, err_msg="palm centre at the origin")
    # Against C MuJoCo forward kinematics at the recorded joint angles, mid-grasp.
    d = mujoco.MjData(mj_model)
    k = 4 * STAIR - 1
    d.qpos[:] = out["qpos"][k]
    mujoco.mj_kinematics(mj_model, d)
    for f in pn.FINGERS:
        for p in pn.POINTS:
            name = (
                "thumb_proximal_base"
                if (f, p) == ("thumb", "metacarpal")
                else (f"{f}_tip" if p == "tip" else f"{f}_{p}_base")
            )
            col = pn.POSITION_NAMES.index(f"{f}_{p}_x")
            np.testing.assert_allclose(
                out["positions_clean"][k, col : col + 3], d.site(name).xpos, atol=2e-6, err_msg=name
            )
    # Segment lengths of the index finger stay rigid (realistic anatomy, 47 / 27 / 20 mm).
    idx = pn.FINGERS.index("index") * 5
    lengths = np.linalg.norm(np.diff(pos[:, idx + 1 : idx + 5], axis=1), axis=-1)
    np.testing.assert_allclose(lengths, np.broadcast_to([0.047, 0.027, 0.020], lengths.shape), atol=1e-5)


def test_sensor_noise(stairs, params):
    _, out = stairs
    e = out["positions"] - out["positions_clean"]
    assert abs(e.mean()) < 1e-4
    assert e.std() == pytest.approx(1.2e-3, rel=NOISE_RTOL)
    ep = out["pressure"] - out["pressure_true"]
    assert ep.std() == pytest.approx(float(params.pressure_noise), rel=NOISE_RTOL * 2)


def _c_step(mj_model, params, q0, p0, cmd, gain_index):
    """One sample period of the plant in C MuJoCo (float64), the reference for MJX's ``step``."""
    torques = jax.jit(pn.joint_torques)
    m = mj_model
    m.opt.gravity[:] = np.asarray(pn.gravity_vector(params, jnp.zeros(2)))
    m.dof_damping[:] = np.repeat(
        [[float(params.damping_proximal), float(params.damping_middle), float(params.damping_distal)]], 5, 0
    ).reshape(15)
    prm = params.replace(gain_index=jnp.float32(gain_index))
    d = mujoco.MjData(m)
    d.qpos[:] = q0
    p = np.array(p0, np.float64)
    h = m.opt.timestep
    for _ in range(int(round(1 / (pn.RATE_HZ * h)))):
        tau = np.where(cmd > p, float(params.tau_inflate), float(params.tau_deflate))
        p = p + (1 - np.exp(-h / tau)) * (cmd - p)
        d.qfrc_applied[:] = np.asarray(torques(prm, jnp.asarray(d.qpos, jnp.float32), jnp.asarray(p, jnp.float32)))
        mujoco.mj_step(m, d)
    mujoco.mj_kinematics(m, d)
    return d.site("index_tip").xpos.copy(), d.qpos.copy()


def test_jacfwd_matches_central_differences_and_c_mujoco(params, mj_model):
    """d(index fingertip after one 50 ms step) / d(gain_index), forward mode through mjx.step; the
    jitted MJX step against the un-jitted C MuJoCo step with the same torques."""
    idx = pn.fingertip_indices("index")
    p0 = np.full(5, 0.5 * pn.PRESSURE_MAX, np.float32)
    cmd = np.full(5, 0.8 * pn.PRESSURE_MAX, np.float32)
    state = pn.init_state(params).replace(pressure=jnp.asarray(p0))

    def tip(g):
        new = pn.step(params.replace(gain_index=g), state, jnp.asarray(cmd))
        y = pn.observe(new)[idx]
        return y, (y, new.data.qpos)

    g0 = float(params.gain_index)
    d0, (y0, q0) = jax.jit(jax.jacfwd(tip, has_aux=True))(params.gain_index)
    h = 0.01 * g0
    q_init = np.asarray(state.data.qpos, np.float64)
    y_plus, _ = _c_step(mj_model, params, q_init, p0, cmd, g0 + h)
    y_minus, _ = _c_step(mj_model, params, q_init, p0, cmd, g0 - h)
    y_ref, q_ref = _c_step(mj_model, params, q_init, p0, cmd, g0)
    fd = (y_plus - y_minus) / (2 * h)
    assert np.abs(fd).max() * g0 > 1e-3  # the gain moves the tip by millimetres
    np.testing.assert_allclose(np.asarray(d0), fd, rtol=2e-2, atol=2e-3 * np.abs(fd).max())
    np.testing.assert_allclose(np.asarray(q0), q_ref, atol=2e-4, err_msg="MJX step vs C mj_step")
    np.testing.assert_allclose(np.asarray(y0), y_ref, atol=1e-5, err_msg="MJX fingertip vs C")
    assert np.abs(q_ref - q_init).max() > 1e-2  # it did move


def test_jit_matches_eager_torques_and_gravity(params):
    q = jnp.linspace(-0.5, 2.2, 15, dtype=jnp.float32)  # reaches into the end-range stops
    p = jnp.linspace(0.0, pn.PRESSURE_MAX, 5, dtype=jnp.float32)
    eager = pn.joint_torques(params, q, p)
    jitted = jax.jit(pn.joint_torques)(params, q, p)
    np.testing.assert_allclose(jitted, eager, rtol=1e-6, atol=1e-6)  # float32 sums of ~1 N m terms
    w = jnp.array([0.1, -0.2])
    np.testing.assert_allclose(jax.jit(pn.gravity_vector)(params, w), pn.gravity_vector(params, w), rtol=1e-6)
    assert float(jnp.linalg.norm(pn.gravity_vector(params, w))) == pytest.approx(9.81, rel=1e-6)
    # Closed form at one joint: index MCP (column 3) at theta = 0.5 rad, p = 50 kPa.
    th, pr = 0.5, 5e4
    qq = jnp.zeros(15).at[3].set(th)
    pp = jnp.zeros(5).at[1].set(pr)
    expected = (
        float(params.gain_index) * pr
        - float(params.actuator_stiffness)
        * (1 + pr / float(params.stiffening_pressure))
        * (th + th**3 / float(params.actuator_stiffening) ** 2)
        - float(params.stiffness_proximal) * (th - 0.25)
    )
    assert float(pn.joint_torques(params, qq, pp)[3]) == pytest.approx(expected, rel=1e-4)
