"""Closed-loop force control and SGPN position control (jaxglove.control).

One tiny SATA-LSTM run (1 epoch on a synthetic data set renamed to the SATA channels) closes the loop;
every loop test uses the same horizon so that the loop compiles once, and its gradient once.
"""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxglove import control
from jaxglove.cli import main
from jaxglove.errors import JaxgloveError

S = 100  # loop samples of every loop test (1 s at 100 Hz: the flexion drive first takes up the wire slack): one compilation
TINY_SATA = {
    "name": "sata_lstm",
    "hidden_size": 8,
    "stiffness_hidden_size": 8,
    "window": 8,
    "num_features": 7,
    "query_size": 4,
}


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    from jaxglove.train import train
    from jaxglove.train.synthetic import synthetic_dataset

    ds = synthetic_dataset(n_objects=2, trials_per_object=3, test_per_object=1, length=40)
    ds = dataclasses.replace(ds, input_names=control.SATA_INPUTS)
    d = tmp_path_factory.mktemp("ctl") / "sata"
    train(ds, model=TINY_SATA, run_dir=d, epochs=1, batch_size=16)
    return d


@pytest.fixture(scope="module")
def loop(run_dir):
    run = control.load_force_run(run_dir)
    spec = control.LoopSpec("sata", run.model.predict, run.normalizer, run.window, pid=control.PID_CONFIGS["sata"])
    return run, spec, control.make_closed_loop(spec)


@pytest.fixture(scope="module")
def o2():
    return control.object_params("sata", "O2")


def _run(loop, o2, gains=control.HAND_GAINS["sata"], feedback="true", value=4.0):
    run, _, fn = loop
    tgt = control.step_target(value, S / 100.0, 100.0)
    out = fn(o2, run.params, control.PIDGains(*map(jnp.float32, gains)), tgt, jnp.zeros(2), jax.random.key(0), feedback)
    return jax.tree.map(np.asarray, out)


def test_loop_channels_equal_trial_channels():
    rng = np.random.default_rng(0)
    names = (
        "ext_tension_middle",
        "ext_tension_index",
        "flex_tension",
        "encoder",
        "current",
        "position",
        "ext_tension",
        "flex_bending",
        "ext_bending",
    )
    traj = {k: jnp.asarray(rng.standard_normal(12), jnp.float32) for k in names}
    cmd = jnp.asarray(np.cumsum(rng.uniform(-1e-4, 3e-4, (12, 2)), 0), jnp.float32)
    grasp = jnp.asarray(rng.integers(0, 2, 12), jnp.float32)
    for variant in ("sata", "bt"):
        whole = np.asarray(control.trial_channels(variant, traj, cmd, grasp))
        assert whole.shape == (12, len(control.INPUTS[variant]))
        for k in range(12):
            sig = {n: v[k] for n, v in traj.items()}
            prev = None if k == 0 else {n: v[k - 1] for n, v in traj.items()}
            one = control.channels(variant, sig, prev, cmd[k], None if k == 0 else cmd[k - 1], grasp[k])
            np.testing.assert_allclose(np.asarray(one), whole[k], rtol=0, atol=0, err_msg=f"{variant} sample {k}")
    sata = np.asarray(control.trial_channels("sata", traj, cmd, grasp))
    np.testing.assert_allclose(sata[1:, 5], np.diff(np.asarray(traj["encoder"])), rtol=1e-6)
    assert sata[0, 5] == 0.0 and sata[0, 6] == 0.0


def test_pid_limits_and_anti_windup():
    cfg = control.PIDConfig(u_max=0.01, rate_limit=1.0, deriv_tau=0.01)
    g = control.PIDGains(jnp.float32(0.01), jnp.float32(0.1), jnp.float32(0.0))
    st = control.pid_init()
    us = []
    for _ in range(200):
        st, u = control.pid_step(g, cfg, st, 4.0, 0.0, 0.01)
        us.append(float(u))
    assert max(us) <= cfg.u_max + 1e-9
    # saturated with positive error: the integral stops growing (conditional integration)
    assert float(st.integral) < 0.1
    # one step of a negative error brings the command off the limit at once (no wound-up integral)
    st, u = control.pid_step(g, cfg, st, 0.0, 4.0, 0.01)
    assert float(u) < cfg.u_max
    # the rate limit
    cfg2 = control.PIDConfig(u_max=1.0, rate_limit=0.1)
    st2, u2 = control.pid_step(g, cfg2, control.pid_init(), 100.0, 0.0, 0.01)
    assert float(u2) == pytest.approx(0.1 * 0.01, rel=1e-5)


def test_pid_deadband_rests_inside_and_subtracts_outside():
    # P and I act on e - clip(e, -db, db): inside the band nothing moves; outside, one step from rest
    # is the closed form u = kp (e - db) + ki (e - db) dt.
    cfg = control.PIDConfig(u_min=-1.0, u_max=1.0, rate_limit=100.0, deadband=0.1)
    g = control.PIDGains(jnp.float32(0.01), jnp.float32(0.1), jnp.float32(0.0))
    st0 = control.pid_init(measurement=3.95, command=0.02)._replace(integral=jnp.float32(0.2))
    for y in (3.95, 4.05, 4.1):
        st, u = control.pid_step(g, cfg, st0, 4.0, y, 0.01)
        assert float(st.integral) == pytest.approx(0.2) and float(u) == pytest.approx(0.1 * 0.2, rel=1e-6)
    for e in (0.5, -0.3):
        st, u = control.pid_step(g, cfg, control.pid_init(measurement=4.0 - e), 4.0, 4.0 - e, 0.01)
        e_db = e - np.sign(e) * 0.1
        assert float(st.integral) == pytest.approx(e_db * 0.01, rel=1e-5)
        assert float(u) == pytest.approx(0.01 * e_db + 0.1 * e_db * 0.01, rel=1e-5)


def test_metrics_of_a_known_trace():
    t = (np.arange(100) + 1) * 0.01
    tgt = np.full(100, 2.0)
    f = np.minimum(t / 0.5, 1.0) * 2.0 + np.where(t > 0.5, 0.1, 0.0)
    out = {"time": t, "target": tgt, "force_true": f, "estimate": f}
    m = control.control_metrics(out)
    i = np.flatnonzero(f >= 1.8)[0]
    assert m["t90_s"] == pytest.approx(t[i], abs=1e-9)
    err = f[i:] - 2.0
    assert m["rmse"] == pytest.approx(np.sqrt(np.mean(err**2)))
    assert m["mape"] == pytest.approx(100 * np.mean(np.abs(err) / 2.0))
    assert m["overshoot"] == pytest.approx(0.1)
    with pytest.raises(JaxgloveError):
        control.control_metrics({**out, "target": np.zeros(100)})


def test_closed_loop_true_feedback_pushes_force_up(loop, o2):
    out = _run(loop, o2)
    assert out["force_true"].shape == (S,) and out["channels"].shape == (S, 7)
    assert np.all(np.isfinite(out["force_true"]))
    assert np.all(np.diff(out["command"]) >= -1e-9) or out["force_true"].max() > 1.0  # it closes, not opens
    assert out["command"].max() > 0.01  # the integrator drove the flexion drive
    np.testing.assert_array_equal(out["feedback"], out["force_true"])


def test_true_feedback_reaches_6_n_on_o5(loop):
    # SATA IV.G: 6 N on O5 was 80 % of its maximum grasp force; the plant must be able to apply it (the
    # plant of before stalled at its current limit: 5.73 N here, 5.68 N over 8 s). Judged on the last
    # 0.1 s, not the peak: the fingertip's impact on the object gives a transient spike.
    out = _run(loop, control.object_params("sata", "O5"), value=6.0)
    assert out["force_true"][-10:].mean() > 5.8, out["force_true"][-10:]
    assert out["command"].max() < control.PID_CONFIGS["sata"].u_max


def test_release_ramps_at_the_rate_limit(loop, o2):
    # After the step the command returns to u_min at the rate limit (the drive's speed), not faster.
    run, _, fn = loop
    tgt = control.step_target(4.0, 0.3, 100.0, total_s=S / 100.0)
    out = fn(
        o2,
        run.params,
        control.PIDGains(*map(jnp.float32, control.HAND_GAINS["sata"])),
        tgt,
        jnp.zeros(2),
        jax.random.key(0),
        "true",
    )
    c = np.asarray(out["command"])[31:]  # the command applied over each sample after the release
    step = control.PID_CONFIGS["sata"].rate_limit / 100.0
    assert c[0] > 4 * step
    np.testing.assert_allclose(np.diff(c), -np.minimum(step, c[:-1]), atol=1e-7)


def test_in_loop_estimate_equals_streaming_estimator(loop, o2, run_dir):
    from jaxglove.realtime import Estimator

    out = _run(loop, o2, feedback="estimate")
    est = Estimator(run_dir)
    ref = est.run(out["channels"])[:, 0]
    np.testing.assert_allclose(out["estimate"], ref, rtol=1e-4, atol=1e-4, err_msg="loop estimator != Estimator")
    np.testing.assert_array_equal(out["feedback"], out["estimate"])


def test_gradient_through_the_loop(loop, o2):
    run, spec, _ = loop
    # Without the deadband: inside it the command does not depend on the gains, a kink that the
    # finite difference would straddle.
    spec = dataclasses.replace(spec, feedback="true", pid=dataclasses.replace(spec.pid, deadband=0.0))
    tgt = jnp.asarray(control.step_target(4.0, S / 100.0, 100.0))

    def loss(z):
        g = jnp.exp(z)
        out = control.closed_loop(
            spec, o2, run.params, control.PIDGains(g[0], g[1], g[2]), tgt, jnp.zeros(2), jax.random.key(0)
        )
        return control.control_loss(out, settle_s=0.1)

    # Forward mode along the log-ki direction (reverse mode works too, see docs/control.md, but its XLA
    # compile is far slower on CPU); checked against a central finite difference.
    z = jnp.log(jnp.asarray(control.HAND_GAINS["sata"][:2] + (1e-4,), jnp.float32))
    v = jnp.asarray([0.0, 1.0, 0.0])
    jvp = jax.jit(lambda z: jax.jvp(loss, (z,), (v,)))
    val, dval = jvp(z)
    assert np.isfinite(float(val)) and np.isfinite(float(dval)) and abs(float(dval)) > 0
    h = 0.01
    fd = (float(jvp(z + h * v)[0]) - float(jvp(z - h * v)[0])) / (2 * h)
    # the loop has kinks (command range and rate limits, conditional integration): a first-order
    # agreement, same sign and within a factor of two
    assert np.sign(float(dval)) == np.sign(fd) and 0.5 < float(dval) / fd < 2.0, (float(dval), fd)


def test_solve_pressures_recovers_a_linear_map_within_bounds():
    rng = np.random.default_rng(1)
    a = jnp.asarray(rng.uniform(0.5, 1.5, (15, 5)) * 1e-3, jnp.float32)  # mm-scale tips per kPa

    class Norm:
        x = staticmethod(lambda p: p / 1e3)  # Pa -> kPa
        y_inverse = staticmethod(lambda y: y)

    predict = lambda params, x: a @ x[0]  # noqa: E731  15 = 5 tips x 3
    cols = np.arange(15).reshape(5, 3)
    p_true = np.array([20e3, 40e3, 60e3, 30e3, 50e3])
    targets = np.asarray(a @ (p_true / 1e3)).reshape(5, 3)
    p, tips = control.solve_pressures(predict, None, Norm, targets, cols, steps=600, learning_rate=0.05)
    np.testing.assert_allclose(np.asarray(tips), targets, atol=2e-4)
    # unreachable targets (beyond 13 psi): the pressures stay inside the bounds
    p2, _ = control.solve_pressures(predict, None, Norm, targets * 10, cols, steps=100)
    assert np.all(np.asarray(p2) <= control.PRESSURE_MAX) and np.all(np.asarray(p2) >= 0)
    assert np.asarray(p2).min() > 0.9 * control.PRESSURE_MAX


def test_read_positions(tmp_path):
    c = tmp_path / "t.csv"
    c.write_text("finger,x,y,z\nindex,0.01,0.02,0.03\nthumb,0.1,0.2,0.3\n")
    t, m = control.read_positions(c)
    np.testing.assert_array_equal(m, [1, 1, 0, 0, 0])
    np.testing.assert_allclose(t[1], [0.01, 0.02, 0.03])
    j = tmp_path / "t.json"
    j.write_text(json.dumps({"positions": {"pinky": [0.0, 0.1, 0.2]}}))
    t, m = control.read_positions(j)
    assert m[4] == 1 and m.sum() == 1
    for text, msg in [
        ("finger,x,y\nindex,1,2\n", "header"),
        ("finger,x,y,z\nfoot,1,2,3\n", "unknown finger"),
        ("finger,x,y,z\nindex,a,2,3\n", "numbers"),
    ]:
        c.write_text(text)
        with pytest.raises(JaxgloveError, match=msg):
            control.read_positions(c)
    with pytest.raises(JaxgloveError, match="no such"):
        control.read_positions(tmp_path / "none.csv")


def test_cli_user_errors(run_dir, tmp_path, capsys):
    assert main(["control", "--run", str(tmp_path / "missing"), "--json"]) == 2
    assert main(["control", "--run", str(run_dir), "--gains", "1,2", "--json"]) == 2
    assert main(["control", "--run", str(run_dir), "--positions", str(tmp_path / "p.csv")]) == 2
    assert main(["control", "--run", str(run_dir), "--object", "O9"]) == 2
    assert main(["control", "--run", str(run_dir), "--preload", "0.5"]) == 2
    assert main(["control", "--run", str(run_dir), "--preload", "5,1"]) == 2  # pre-load above the 4 N target
    assert main(["control", "--run", str(run_dir), "--deadband", "-0.1"]) == 2
    err = capsys.readouterr().err
    assert err.count("jaxglove: error:") == 7 and "O9" in err and "--preload" in err and "pre-load" in err
    assert "--deadband" in err


def test_hold_trials_hold_the_force_with_the_loop_channels(o2):
    # Closed-loop training trials: the PID on the true force reaches the target, then releases; the
    # channels are the loop's (d_encoder is the encoder's difference, 0 at the first sample).
    # 3 s: the flexion drive first takes up the wire slack (about 0.6 s), then holds until 2 s.
    x, f = control.hold_trials("sata", o2, 1, 0, 3.0, targets=(3.0, 3.0))
    assert x.shape == (1, 300, 7) and f.shape == (1, 300)
    np.testing.assert_allclose(x[0, 1:, 5], np.diff(x[0, :, 3]), rtol=1e-5, atol=1e-9)
    assert x[0, 0, 5] == 0.0
    assert 2.4 < f[0, 190:200].mean() and f[0, :200].max() < 3.5  # near 3 N before the release at 2 s
    assert abs(f[0, -10:].mean()) < 0.3  # released


def test_dithered_hold_trials_reverse_the_command(o2):
    # hold_trials(dither=...) adds white noise to the flexion command while the target is on (here a
    # standard deviation of 0.163 mm, seed 2's draw from [0, 0.2 mm]): the drive also opens during
    # the hold, where the true-force loop alone only closes and settles; dither 0 is the plain trial.
    plain = control.hold_trials("sata", o2, 1, 2, 3.0, targets=(3.0, 3.0))[0]
    np.testing.assert_array_equal(control.hold_trials("sata", o2, 1, 2, 3.0, targets=(3.0, 3.0), dither=0.0)[0], plain)
    dith = control.hold_trials("sata", o2, 1, 2, 3.0, targets=(3.0, 3.0), dither=2e-4)[0]
    back = [int((x[0, 100:200, 5] < -1e-6).sum()) for x in (plain, dith)]  # samples the drive opens, 1-2 s
    assert back[0] == 0 and back[1] >= 10, back


def test_step_target_with_preload():
    t = control.step_target(8.0, 1.0, 10.0, total_s=1.5, preload=(0.5, 0.3))
    np.testing.assert_array_equal(t, [0.5] * 3 + [8.0] * 10 + [0.0] * 5)
    np.testing.assert_array_equal(control.step_target(8.0, 1.0, 10.0), [8.0] * 10)
    with pytest.raises(JaxgloveError, match="pre-load"):
        control.step_target(1.0, 1.0, 10.0, preload=(1.0, 0.3))


def test_metrics_and_loss_are_timed_from_the_step_after_a_preload():
    # The same step trace, once from t = 0 and once after 0.5 s at a 0.5 N pre-load: the metrics and
    # the tuning loss (without its command-rate term) must not see the pre-load.
    dt = 0.01
    f = np.minimum((np.arange(100) + 1) * dt / 0.5, 1.0) * 2.1
    pre = np.full(50, 0.4)
    runs = []
    for head_f, head_t in [(np.zeros(0), np.zeros(0)), (pre, np.full(50, 0.5))]:
        n = head_f.size + 100
        out = {
            "time": (np.arange(n) + 1) * dt,
            "target": np.concatenate([head_t, np.full(100, 2.0)]),
            "force_true": np.concatenate([head_f, f]),
            "estimate": np.concatenate([head_f, f]),
            "command": np.zeros(n),
        }
        runs.append(out)
    m0, m1 = (control.control_metrics(o) for o in runs)
    for k in ("t90_s", "rmse", "mape", "overshoot", "step_mae", "final_force"):
        assert m1[k] == pytest.approx(m0[k], abs=1e-9), k
    assert m0["start_force"] is None and m1["start_force"] == pytest.approx(0.4)
    assert m0["step_mae"] == pytest.approx(np.mean(np.abs(f - 2.0)))
    loss = jax.jit(lambda o: control.control_loss(o, rate_weight=0.0))
    l0, l1 = (float(loss({k: jnp.asarray(v, jnp.float32) for k, v in o.items()})) for o in runs)
    assert l1 == pytest.approx(l0, rel=1e-5) and l0 > 0


def test_contact_command_is_the_closing_stroke():
    # Held just below the contact command the fingertip does not press the object; just above it does.
    s3, th = control.object_params("bt", "S3"), jnp.asarray(control.BT_THETA, jnp.float32)
    u_c = control.contact_command("bt", s3, th, speed=0.01)
    assert 0.0 < u_c < control.PID_CONFIGS["bt"].u_max
    held = []
    for u in (u_c - 0.002, u_c + 0.002):  # as long as the ramp (640 samples): the same compiled plant
        cmd = jnp.asarray(np.tile([u, -control.EXT_RATIO["bt"] * u], (640, 1)), jnp.float32)
        out = control.compiled_simulate()("bt", s3, cmd, jnp.broadcast_to(th, cmd.shape), jax.random.key(0))
        held.append(float(out["force_true"][-10:].mean()))
    assert held[0] < 0.05 < held[1], held


def test_hold_trials_with_an_estimator_run_its_loop(loop, o2):
    # Data aggregation: hold_trials(run=...) records the loop fed by that estimator's estimate, with
    # the trial's target, gain scale and noise key (1.5 s: a 0.5 s hold at 3 N, then the release).
    run, _, fn = loop
    x, f = control.hold_trials("sata", o2, 1, 3, 1.5, targets=(3.0, 3.0), run=run)
    rng = np.random.default_rng(3)
    rng.uniform(3.0, 3.0)
    scale = rng.uniform(0.6, 1.4)
    gains = control.PIDGains(*(jnp.float32(scale * g) for g in control.HAND_GAINS["sata"]))
    tgt = control.step_target(3.0, 1.5, 100.0, hold_s=0.5)
    outs = {
        fb: fn(o2, run.params, gains, tgt, jnp.zeros(2), jax.random.key(3 * 7919), fb) for fb in ("estimate", "true")
    }
    np.testing.assert_allclose(x[0], np.asarray(outs["estimate"]["channels"]), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(f[0], np.asarray(outs["estimate"]["force"]), rtol=1e-5, atol=1e-6)
    assert np.abs(x[0, :, 3] - np.asarray(outs["true"]["channels"])[:, 3]).max() > 1e-3  # the feedback matters
