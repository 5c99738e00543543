"""The glove plant end to end: the papers' Section II phenomena, magnitudes, batching, gradients.

Two compiled rollouts are shared by the module: a SATA stiffness x mu grid of 64 trials (one jitted,
vmapped call) and a BT batch over sheath bending, object span and end-point; plus one jacfwd.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxglove.plant import drives, glove

STIFFNESS = np.array([567.0, 683.0, 950.0, 1215.0, 1433.0, 1733.0, 1967.0, 4130.0])  # N/m
MU = np.linspace(0.05, 0.3, 8)
SATA_CMD = dict(start_s=0.1, grasp_s=1.0, hold_s=0.5, release_s=0.8, rest_s=0.2)
BT_CMD = dict(start_s=0.1, grasp_s=2.0, hold_s=0.3, release_s=1.0, rest_s=0.1)
# BT cases: (end point m, theta rad, span m)
BT_CASES = [
    (0.04, 0.0, 0.078),
    (0.04, np.pi, 0.078),
    (0.04, 2 * np.pi, 0.078),
    (0.04, np.pi, 0.068),
    (0.04, np.pi, 0.088),
    (0.03, np.pi, 0.078),
    (0.045, np.pi, 0.078),
]


def _batched(params, n):
    return jax.tree.map(lambda x: jnp.broadcast_to(x, (n,)), params)


@pytest.fixture(scope="module")
def sata_fn():
    cmd = drives.sata_grasp_command(100.0, **SATA_CMD)
    theta = jnp.zeros_like(cmd)
    return jax.jit(jax.vmap(lambda p: glove.simulate("sata", p, cmd, theta, jax.random.key(0))))


@pytest.fixture(scope="module")
def sata_grid(sata_fn):
    k, mu = np.meshgrid(STIFFNESS, MU, indexing="ij")  # [8, 8]
    p = _batched(glove.default_params("sata"), 64).replace(
        object_stiffness=jnp.asarray(k.ravel(), jnp.float32), mu=jnp.asarray(mu.ravel(), jnp.float32)
    )
    out = sata_fn(p)
    return {name: np.asarray(v).reshape(8, 8, -1) for name, v in out.items()}


@pytest.fixture(scope="module")
def bt_out():
    end, th, span = (jnp.asarray(np.array(c), jnp.float32) for c in zip(*BT_CASES))
    cmds = jax.vmap(lambda e: drives.bt_grasp_command(80.0, e, **BT_CMD))(end)
    thetas = jnp.broadcast_to(th[:, None, None], cmds.shape)
    p = _batched(glove.default_params("bt"), len(BT_CASES)).replace(object_span=span)
    f = jax.jit(jax.vmap(lambda p, c, t: glove.simulate("bt", p, c, t, jax.random.key(1))))
    return {name: np.asarray(v) for name, v in f(p, cmds, thetas).items()}


def _loading(x):
    """Index range of the loading phase: start until the peak of the drive position."""
    return slice(0, int(np.argmax(x)) + 1)


def _at(x_query, x, y):
    """y at x == x_query on the (monotonically rising) loading branch."""
    order = np.argsort(x)
    return np.interp(x_query, x[order], y[order])


def test_channels_and_shapes(sata_grid, bt_out):
    for name in glove.SENSOR_CHANNELS["sata"] + ("force_true", "flex_tension_true"):
        assert sata_grid[name].shape[:2] == (8, 8), name
        assert np.all(np.isfinite(sata_grid[name])), name
    for name in glove.SENSOR_CHANNELS["bt"] + ("force_true",):
        assert bt_out[name].shape[0] == len(BT_CASES) and np.all(np.isfinite(bt_out[name])), name


def test_grid_of_64_is_one_call(sata_grid):
    peak = sata_grid["force_true"].max(-1)
    assert peak.shape == (8, 8)
    assert len(np.unique(np.round(peak, 4))) > 32, "the 64 grid points must differ"


def test_sata_softer_object_more_encoder_travel_less_force(sata_grid):
    travel = sata_grid["encoder"].max(-1)  # [k, mu]
    peak = sata_grid["force_true"].max(-1)
    assert np.all(np.diff(travel, axis=0) < 0), f"travel must fall with stiffness:\n{travel}"
    assert np.all(np.diff(peak, axis=0) > 0), f"peak force must rise with stiffness:\n{peak}"


def test_sata_equal_force_softer_needs_more_tension(sata_grid):
    j = 2  # mu about 0.12, the SATA default
    tension_at = []
    for i in range(len(STIFFNESS)):
        f, t = sata_grid["force_true"][i, j], sata_grid["flex_tension_true"][i, j]
        sl = _loading(f)
        tension_at.append(_at(3.0, f[sl], t[sl]))  # flexion tension when F reaches 3 N while loading
    assert np.all(np.diff(tension_at) < 0), f"tension at 3 N must fall with stiffness: {tension_at}"


def test_sata_magnitudes(sata_grid):
    j = 2
    peak = sata_grid["force_true"][:7, j].max(-1)  # the six silicone objects + letter cup
    assert np.all((peak > 4.0) & (peak < 9.0)), f"SATA peak fingertip forces {peak} N"
    d = sata_grid["deformation_index"][:7, j].max(-1)
    assert np.all((d > 1e-3) & (d < 1.2e-2)), f"object deformation at peak {d} m"


def test_sata_silicone_holds_are_position_limited(sata_grid):
    # The flexion motor reaches its position command on the silicone cylinders instead of stalling at
    # its current limit, so the hold tension carries the object (SATA Fig. 2): it rises with stiffness.
    j = 2
    p = glove.default_params("sata")
    hold = sata_grid["flex_tension_true"][:7, j].max(-1)
    assert np.all(np.diff(hold) > 0.1), f"hold tension must rise with stiffness: {hold}"
    current = sata_grid["current_true"][:7, j].max(-1)
    assert np.all(current < 0.95 * float(p.current_limit)), f"silicone holds at the current limit: {current}"


def test_tension_force_loops_enclose_area(sata_grid):
    for i in (0, 6):
        f, t = sata_grid["force_true"][i, 4], sata_grid["flex_tension_true"][i, 4]
        area = abs(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(t)))  # closed loop: integral of F dT
        assert area > 0.02 * f.max() * t.max(), f"tension-force loop area {area} (k={STIFFNESS[i]})"
        x = sata_grid["encoder"][i, 4]
        area_x = abs(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(x)))
        assert area_x > 0.02 * f.max() * x.max(), f"position-force loop area {area_x}"


def test_bt_more_bending_more_tension_less_force(bt_out):
    x_q = 0.03  # same actuation length on the loading branch (m)
    tension, force = [], []
    for c in range(3):  # theta 0, pi, 2 pi
        x = bt_out["drive_flex_true"][c]
        sl = _loading(x)
        tension.append(_at(x_q, x[sl], bt_out["flex_tension_true"][c][sl]))
        force.append(_at(x_q, x[sl], bt_out["force_true"][c][sl]))
    assert np.all(np.diff(tension) > 0), f"drive-side tension must rise with bending: {tension}"
    assert np.all(np.diff(force) < 0), f"fingertip force must fall with bending: {force}"


def test_bt_larger_object_faster_higher_tension_and_force(bt_out):
    small, mid, large = 3, 1, 4  # spans 68, 78, 88 mm at theta = pi
    x_q = 0.03
    vals = {}
    for c in (small, mid, large):
        x = bt_out["drive_flex_true"][c]
        sl = _loading(x)
        vals[c] = (
            _at(x_q, x[sl], bt_out["flex_tension_true"][c][sl]),
            _at(x_q, x[sl], bt_out["force_true"][c][sl]),
            bt_out["flex_tension_true"][c].max(),
            bt_out["force_true"][c].max(),
        )
    for k in range(4):
        assert vals[small][k] < vals[mid][k] < vals[large][k], f"quantity {k}: {vals}"


def test_bt_magnitudes(bt_out):
    lo, hi = bt_out["force_true"][5].max(), bt_out["force_true"][6].max()
    assert 3.0 < lo < 10.0 and 10.0 < hi < 20.0, f"BT peak forces {lo}, {hi} N (paper: 5-16 N)"
    np.testing.assert_allclose(bt_out["flex_bending"][1].mean(), np.pi, atol=0.01)


def test_jacfwd_peak_force_matches_central_differences(sata_fn):
    cmd = drives.sata_grasp_command(100.0, **SATA_CMD)
    theta = jnp.zeros_like(cmd)
    base = glove.default_params("sata")
    x0 = jnp.array([0.12, 1433.0, 5.0], jnp.float32)  # mu, k (N/m), c (N s/m)

    def with_x(x):
        return base.replace(mu=x[0], object_stiffness=x[1], object_damping=x[2])

    def peak(x):
        return glove.simulate("sata", with_x(x), cmd, theta, jax.random.key(0))["force_true"].max()

    jac = np.asarray(jax.jit(jax.jacfwd(peak))(x0))
    # central differences through the already-compiled 64-trial grid function
    h = np.array([0.01, 40.0, 1.0])
    xs = np.tile(np.asarray(x0), (64, 1))
    for i in range(3):
        xs[2 * i, i] += h[i]
        xs[2 * i + 1, i] -= h[i]
    p = jax.vmap(with_x)(jnp.asarray(xs, jnp.float32))
    pk = np.asarray(sata_fn(p)["force_true"]).max(-1)
    cd = np.array([(pk[2 * i] - pk[2 * i + 1]) / (2 * h[i]) for i in range(3)])
    assert np.all(np.abs(cd) > 0), f"derivatives must be nonzero: {cd}"
    np.testing.assert_allclose(jac, cd, rtol=0.1, atol=1e-6, err_msg="d peak / d (mu, k, c)")
