"""Drive models, grasp commands and sensor models."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxglove.plant import drives, glove, sensors


def test_commands_shapes_and_timing():
    c = drives.sata_grasp_command(100.0)
    assert c.shape == (520, 2)
    np.testing.assert_allclose(c[:, 0].max(), 0.094, rtol=1e-3)
    assert float(c[:, 1].min()) < 0.0, "extension motor releases during the grasp"
    np.testing.assert_allclose(c[-1], [0.0, 0.0], atol=1e-7)
    b = jax.vmap(lambda e: drives.bt_grasp_command(80.0, e))(jnp.array([0.03, 0.05]))
    assert b.shape == (2, 400, 2)
    np.testing.assert_allclose(b[:, :, 0].max(axis=1), [0.03, 0.05], rtol=1e-3)


def test_dc_motor_stalls_at_current_limit():
    p = glove.default_params("sata")
    kw = dict(
        torque_constant=p.motor_torque_constant,
        gear_ratio=p.gear_ratio,
        gear_efficiency=p.gear_efficiency,
        spool_radius=p.spool_radius,
        rotor_inertia=p.rotor_inertia,
        viscous=p.motor_viscous,
        current_limit=p.current_limit,
        position_gain=p.position_gain,
        velocity_gain=p.velocity_gain,
    )
    stall = float(p.motor_torque_constant * p.gear_ratio * p.gear_efficiency / p.spool_radius * p.current_limit)

    def run(load):
        def body(c, _):
            x, v = c
            x, v, i = drives.dc_motor_step(x, v, 0.05, load, 5e-4, **kw)
            return (x, v), (x, i)

        _, (x, i) = jax.lax.scan(body, (0.0, 0.0), None, length=6000)
        return np.asarray(x), np.asarray(i)

    x_free, _ = run(0.0)
    np.testing.assert_allclose(x_free[-1], 0.05, atol=1e-4, err_msg="unloaded: reaches target")
    x_stall, i_stall = run(1.05 * stall)
    assert x_stall[-1] < 0.0, "above the stall tension the motor is back-driven"
    np.testing.assert_allclose(i_stall[-1], p.current_limit, rtol=1e-3)


def test_linear_actuator_speed_and_force_limit():
    def run(load):
        def body(x, _):
            x, v = drives.linear_actuator_step(x, 0.05, load, 5e-4, max_speed=0.02, force_limit=100.0, servo_gain=20.0)
            return x, v

        _, v = jax.lax.scan(body, 0.0, None, length=400)
        return np.asarray(v)

    v = run(0.0)
    np.testing.assert_allclose(v.max(), 0.02, rtol=1e-2, err_msg="speed limit")
    assert run(130.0).max() < 1e-3, "stalls above the force limit"


def test_sensors():
    x = jnp.array([0.0123456, 0.05])
    q = sensors.quantize(x, 2e-5)
    np.testing.assert_allclose(np.asarray(q) / 2e-5, np.round(np.asarray(x) / 2e-5), atol=1e-3)
    np.testing.assert_allclose(jax.grad(lambda v: sensors.quantize(v, 2e-5))(0.0123), 1.0)
    f = sensors.fsr(jnp.array([0.0, 5.0]), 1.0, 0.0, 0.05, 0.0, 0.0, jnp.zeros(2))
    assert 0.0 == float(f[0]) and 4.8 < float(f[1]) < 5.0, "FSR: sub-linear by a few percent"
    z = jax.random.normal(jax.random.key(0), (20000,))
    r = sensors.linear_sensor(10.0, 1.0, 0.5, 0.05, z)
    np.testing.assert_allclose([r.mean(), r.std()], [10.5, 0.05], rtol=0.02)
