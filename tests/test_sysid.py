"""Tests of `jaxglove.sysid`: solver and covariance on closed-form problems, trial reconstruction,
and recovery of plant parameters from noisy simulated trials (one compiled residual-Jacobian).

The MJX part compiles one program (``residual_jacobian_program("exact")`` for one problem shape) once per module:
the synthetic trials are generated with the primal output of that same program (noise-free signals
at the true parameters) plus the plant's sensor-noise model drawn in numpy, and then fitted.
"""

import json
import math

import numpy as np
import pytest

from jaxglove import sysid
from jaxglove.cli import main
from jaxglove.data.dataset import Dataset, Trial

# Recovery is asserted against the fit's own standard error: with 8 noisy trials every parameter's
# error is within a fraction of its se (docs/sysid.md: mu 1e-5 %, tendon stiffness 0.008 %, object
# stiffness 0.03 %, damping 0.01 %; se 0.01-0.5 %); a 3 se bound fails a wrong fit by orders of
# magnitude and a correct one only with a 0.3 % chance per parameter on another noise draw.
RECOVERY_SE = 3.0
FIT_NAMES = ("mu", "tendon_stiffness", "object_stiffness", "object_damping")
TRUE = {"mu": 0.15, "tendon_stiffness": 3000.0, "object_stiffness": 1200.0, "object_damping": 8.0}
START = {"mu": 0.12, "tendon_stiffness": 2400.0, "object_stiffness": 1500.0, "object_damping": 6.0}  # -20..+25 %
# Protocol-like grasps with fast command changes (0.2 s closing and release, 1.3 s in all): the
# object's damping force c d(delta)/dt matters only while the finger loads or unloads the object
# (c / k ~ 7 ms), so the fast ramps make it identifiable (docs/sysid.md: 0.5 s ramps and 4 trials
# gave -2.0 % on one of four noise seeds).
TIMING = {"start_s": 0.1, "grasp_s": 0.2, "hold_s": 0.35, "release_s": 0.2, "rest_s": 0.45}
THETAS = (0.0, 0.643, 1.286, 1.929, 2.571, 3.214, 3.857, 4.5)  # rad, one sheath bending per trial (8 trials)
PHASES = ({},)  # per-trial phase durations: all the dataset's here
# The recorded plant (dataset.meta["plant"]), independent of the sata defaults: wire slack and current
# limit of a soft-tendon glove, on which the 3 kN/m tendon of TRUE reaches the object within 9.4 cm.
PLANT = {"flex_slack": 0.03, "current_limit": 0.33}


# ----------------------------------------------------------------------------------------------
# Solver, covariance, reparameterisation (no MJX)


def _exp_problem(seed=0, noise=0.01):
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2, 60)
    a, b = 2.0, 1.3
    y = a * np.exp(-b * t) + noise * rng.normal(size=t.shape)

    def rj(z):  # z [K, 2]
        za, zb = z[:, :1], z[:, 1:]
        model = za * np.exp(-zb * t[None])
        r = model - y[None]
        j = np.stack([np.exp(-zb * t[None]), -za * t[None] * np.exp(-zb * t[None])], -1)
        return r, j

    return rj, (a, b)


@pytest.mark.parametrize("method", ["lm", "gn"])
def test_solver_fits_exponential(method):
    rj, (a, b) = _exp_problem()
    tr = sysid.solve(rj, np.array([[1.0, 0.5], [3.0, 3.0]]), method=method, max_iter=60)
    best = tr.z[np.argmin(tr.cost)]
    np.testing.assert_allclose(best, [a, b], rtol=0.02)
    assert tr.history[-1] <= tr.history[0]
    assert np.all(np.diff(tr.history) <= 1e-12), "best cost never increases"


@pytest.mark.parametrize("method", ["lm", "gn"])
def test_lazy_jacobians_take_the_same_steps(method):
    # residuals at trial points, Jacobians only at accepted ones (MINPACK / mujoco.minimize): the
    # iterates are those of the eager solver, the rejected trials cost no Jacobian
    rj, _ = _exp_problem()
    z0 = np.array([[0.2, 4.0], [1.0, 6.0]])  # far starts: some trial steps are rejected
    eager = sysid.solve(rj, z0, method=method, max_iter=60)
    lazy = sysid.solve(
        rj, z0, method=method, max_iter=60, residual_fn=lambda z: rj(z)[0], jacobian_fn=lambda z, r: rj(z)[1]
    )
    np.testing.assert_allclose(lazy.z, eager.z, rtol=1e-12)
    assert lazy.history == eager.history and lazy.evaluations == eager.evaluations
    assert eager.jacobians == eager.evaluations and lazy.jacobians < lazy.evaluations


def test_adam_lowers_cost():
    rj, _ = _exp_problem()
    tr = sysid.solve(rj, np.array([[1.0, 0.5]]), method="adam", max_iter=200, learning_rate=0.05)
    assert tr.history[-1] < 0.05 * tr.history[0]


def test_lm_stops_at_target_cost():
    rj, _ = _exp_problem()
    tr = sysid.solve(rj, np.array([[1.0, 0.5]]), max_iter=60, target_cost=1.0)
    assert tr.cost[0] <= 1.0 and tr.iterations < 60


def test_covariance_matches_ordinary_least_squares():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(200, 3))
    beta = np.array([1.0, -2.0, 0.5])
    y = x @ beta + 0.3 * rng.normal(size=200)
    bhat, *_ = np.linalg.lstsq(x, y, rcond=None)
    r = x @ bhat - y
    s2 = r @ r / (200 - 3)
    expect = s2 * np.linalg.inv(x.T @ x)
    # a reparameterised coordinate: theta = 2 z -> J_z = 2 J_theta, dtheta/dz = 2
    cov, sigma2 = sysid.covariance(2 * x, r, np.full(3, 2.0))
    np.testing.assert_allclose(sigma2, s2, rtol=1e-10)
    np.testing.assert_allclose(cov, expect, rtol=1e-8)


def test_bounds_reparameterisation_round_trip():
    p = sysid.Problem(
        command=None,
        theta=None,
        measured=None,
        mask=None,
        scale=None,
        base=None,
        sel=None,
        lower=np.array([0.0, 300.0], np.float32),
        upper=np.array([0.5, 5e4], np.float32),
    )
    theta = np.array([0.15, 2500.0])
    z = sysid.to_unconstrained(p, theta)
    np.testing.assert_allclose(np.asarray(sysid.to_physical(p, z)), theta, rtol=1e-5)
    inside = np.asarray(sysid.to_physical(p, np.array([-50.0, 50.0])))
    assert 0.0 <= inside[0] <= 0.5 and 300.0 <= inside[1] <= 5e4


def test_list_params_from_plant_table():
    from jaxglove.plant import glove

    rows = {r["name"]: r for r in sysid.list_params()}
    for name in (
        "mu",
        "tendon_stiffness",
        "object_stiffness",
        "object_damping",
        "theta_offset",
        "flex_tension_gain",
        "flex_tension_offset",
        "force_gain",
        "force_offset",
    ):
        assert name in rows, name
        assert (rows[name]["lower"], rows[name]["upper"]) == glove.PARAMS[name][1]
    assert "loadcell_noise" not in rows and rows["object_stiffness"]["per_object"]


def test_cli_list_params(capsys):
    assert main(["sysid", "--list-params"]) == 0
    out = capsys.readouterr().out
    assert "tendon_stiffness" in out and "N/m" in out


def test_cli_user_errors_exit_2(tmp_path, capsys):
    assert main(["sysid", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "--fit" in capsys.readouterr().err
    assert main(["sysid", str(tmp_path / "nope"), "--fit", "mu", "--out", str(tmp_path / "o")]) == 2
    assert (
        main(["recalibrate", str(tmp_path), "--data", str(tmp_path), "--out", str(tmp_path / "o"), "--starts", "0"])
        == 2
    )
    assert "--starts" in capsys.readouterr().err
    (tmp_path / "o" / "run").mkdir(parents=True)
    (tmp_path / "o" / "run" / "run.json").write_text("{}")
    assert main(["recalibrate", str(tmp_path), "--data", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "already exists" in capsys.readouterr().err


# ----------------------------------------------------------------------------------------------
# Trial reconstruction (SATA command from the dataset's timing; BT command from cmd_position)


_N_THETAS = len(THETAS)


def _sata_skeleton(n_trials=_N_THETAS, obj="O4", stiffness=TRUE["object_stiffness"]):
    from jaxglove.plant import drives

    n = drives.sata_grasp_command(100.0, **TIMING).shape[0]
    chans = ("ext_tension_middle", "ext_tension_index", "flex_tension", "encoder", "current", "force")
    trials = tuple(
        Trial(
            obj,
            "train",
            {"stiffness": stiffness, "span": 0.05, "theta": THETAS[i % len(THETAS)], **PHASES[i % len(PHASES)]},
        )
        for i in range(n_trials)
    )
    return Dataset(
        protocol="sata",
        rate_hz=100.0,
        input_names=chans[:-1],
        target_names=("force",),
        units={c: ("A" if c == "current" else "m" if c == "encoder" else "N") for c in chans},
        x=np.zeros((n * n_trials, 5), np.float32),
        y=np.zeros((n * n_trials, 1), np.float32),
        time=np.tile(np.arange(n) / 100.0, n_trials),
        offsets=np.arange(n_trials + 1, dtype=np.int64) * n,
        trials=trials,
        meta={"trial_timing_s": dict(TIMING), "command": {"pull_m": 0.094, "ext_release_m": 0.02}, "plant": PLANT},
    )


def test_sata_trial_inputs_follow_dataset_timing():
    from jaxglove.plant import drives

    ds = _sata_skeleton()
    cmd, theta = sysid.trial_inputs(ds, 2)
    expect = drives.sata_grasp_command(100.0, pull=0.094, ext_release=0.02, **TIMING)
    # per-trial phase durations override the dataset's
    ds_fast = Dataset(
        **{
            **ds.__dict__,
            "trials": (ds.trials[0], Trial("O4", "train", {"grasp_s": 0.3, "hold_s": 0.25}), *ds.trials[2:]),
        }
    )
    fast, _ = sysid.trial_inputs(ds_fast, 1)
    np.testing.assert_allclose(
        fast,
        np.asarray(
            drives.sata_grasp_command(100.0, pull=0.094, ext_release=0.02, **{**TIMING, "grasp_s": 0.3, "hold_s": 0.25})
        ),
        atol=1e-7,
    )
    np.testing.assert_allclose(cmd, np.asarray(expect), atol=1e-7)
    np.testing.assert_allclose(theta, THETAS[2])
    plant = sysid.trial_plant(ds, 0)
    assert plant["object_stiffness"] == TRUE["object_stiffness"] and plant["object_span"] == 0.05


def test_trial_plant_reads_the_protocols_per_trial_plant():
    from jaxglove.plant import glove

    ds = _sata_skeleton(2)
    # as protocols.sata records a rigid O7 trial: label stiffness, the plant's contact stiffness, the hand's
    rigid = Trial(
        "O7",
        "repeat",
        {
            "stiffness": 5000.0,
            "rigid": True,
            "span": 0.05,
            "contact_stiffness": 2.0e4,
            "hand_stiffness": 0.3,
            "reassembled": True,
        },
    )
    ds = Dataset(**{**ds.__dict__, "trials": (rigid, ds.trials[1])})
    p0, p1 = sysid.trial_plant(ds, 0), sysid.trial_plant(ds, 1)
    assert (p0["object_stiffness"], p0["hand_stiffness"]) == (2.0e4, 0.3)
    assert p1["object_stiffness"] == TRUE["object_stiffness"]
    assert p1["hand_stiffness"] == float(glove.default_params("sata").hand_stiffness)


def test_fit_stages_put_the_plant_before_the_sensor_calibration():
    names = sysid.recalibration_params("sata")
    plant, both = sysid.fit_stages(names)
    assert set(plant) == {"theta_offset", "flex_slack", "ext_slack"} and both == tuple(names)
    assert sysid.fit_stages(["mu", "tendon_stiffness"]) == [("mu", "tendon_stiffness")]
    assert sysid.fit_stages(["force_offset", "flex_tension_gain"]) == [("force_offset", "flex_tension_gain")]


def test_bt_trial_inputs_from_channels():
    n = 50
    rng = np.random.default_rng(0)
    names = (
        "grasp_state",
        "moving_state",
        "cmd_position",
        "position",
        "flex_tension",
        "ext_tension",
        "flex_bending",
        "ext_bending",
    )
    x = rng.normal(size=(2 * n, len(names))).astype(np.float32)
    ds = Dataset(
        protocol="bt",
        rate_hz=80.0,
        input_names=names,
        target_names=("force",),
        units={},
        x=x,
        y=np.zeros((2 * n, 1), np.float32),
        time=np.tile(np.arange(n) / 80.0, 2),
        offsets=np.array([0, n, 2 * n]),
        trials=(
            Trial("S1", "train", {"theta": 2.0, "theta_ext": 2.1, "size": 0.07}),
            Trial("S2", "dynamic", {"theta": 2.0, "theta_amplitude": 1.0}),
        ),
        meta={"command": {"ext_ratio": 0.5}},
    )
    cmd, theta = sysid.trial_inputs(ds, 0)
    np.testing.assert_allclose(cmd[:, 0], x[:n, 2])
    np.testing.assert_allclose(cmd[:, 1], -0.5 * x[:n, 2], rtol=1e-6)
    np.testing.assert_allclose(theta, np.broadcast_to([2.0, 2.1], (n, 2)), rtol=1e-6)
    _, theta_dyn = sysid.trial_inputs(ds, 1)  # moving sheath: the BoA channels
    np.testing.assert_allclose(theta_dyn, x[n:, 6:8])
    assert sysid.trial_plant(ds, 0)["object_span"] == 0.07


def test_sensor_noise_scale_from_plant_noise_model():
    from jaxglove.plant import glove

    ds = _sata_skeleton(n_trials=2)
    force = np.linspace(0.0, 10.0, ds.x.shape[0], dtype=np.float32)[:, None]
    ds = Dataset(**{**ds.__dict__, "x": np.ones_like(ds.x), "y": force})
    p = sysid.build_problem(ds, ["mu"], [0, 1], scale="sensor")
    sc = np.asarray(p.scale)
    d = glove.default_params("sata")
    assert sc.shape == np.asarray(p.measured).shape
    k = p.channels.index
    np.testing.assert_allclose(sc[..., k("flex_tension")], float(d.loadcell_noise), rtol=1e-6)
    np.testing.assert_allclose(sc[..., k("current")], float(d.current_noise), rtol=1e-6)
    np.testing.assert_allclose(sc[..., k("encoder")], float(d.encoder_resolution) / math.sqrt(12), rtol=1e-6)
    mid = sc[0, 10:-10, k("force")]  # away from the ends of the 5-sample average
    y = np.asarray(p.measured)[0, 10:-10, k("force")]
    np.testing.assert_allclose(mid, float(d.force_noise) + float(d.force_noise_rel) * y, rtol=1e-4)


def test_per_object_unknowns():
    ds = _sata_skeleton(n_trials=2)
    ds = Dataset(**{**ds.__dict__, "trials": (ds.trials[0], Trial("O2", "train", {"stiffness": 683.0}))})
    p = sysid.build_problem(ds, ["mu", "object_stiffness"], [0, 1])
    assert p.labels == ("mu", "object_stiffness[O2]", "object_stiffness[O4]")
    np.testing.assert_array_equal(np.asarray(p.sel), [[0, 2], [0, 1]])
    with pytest.raises(Exception, match="not fitted"):
        sysid.build_problem(ds, ["loadcell_noise"], [0])


# ----------------------------------------------------------------------------------------------
# Recovery from noisy simulated trials (MJX; one compile for the module)


def _add_sensor_noise(sim, channels, rng):
    """The plant's default SATA sensor noise (glove.PARAMS defaults), drawn in numpy."""
    from jaxglove.plant import glove

    p = glove.default_params("sata")
    out = sim.copy()
    for k, c in enumerate(channels):
        v = sim[..., k]
        if c in ("ext_tension_middle", "ext_tension_index", "flex_tension"):
            out[..., k] = v + float(p.loadcell_noise) * rng.normal(size=v.shape)
        elif c == "current":
            out[..., k] = v + float(p.current_noise) * rng.normal(size=v.shape)
        elif c == "encoder":
            res = float(p.encoder_resolution)
            out[..., k] = res * np.round(v / res)
        elif c == "force":
            out[..., k] = v + (float(p.force_noise) + float(p.force_noise_rel) * np.abs(v)) * rng.normal(size=v.shape)
    return out


@pytest.fixture(scope="module")
def recovery():
    import jax.numpy as jnp

    skel = _sata_skeleton()
    ids = list(range(skel.num_trials))
    gen = sysid.build_problem(skel, FIT_NAMES, ids, scale={c: 1.0 for c in sysid.RESIDUAL_CHANNELS["sata"]})
    fn = sysid.residual_jacobian_program("exact")
    z_true = sysid.to_unconstrained(gen, np.array([TRUE[n] for n in FIT_NAMES]))
    r, jac = fn(gen, jnp.asarray(z_true[None], jnp.float32))
    sim = np.asarray(r[0]).reshape(np.asarray(gen.measured).shape)
    noisy = _add_sensor_noise(sim, gen.channels, np.random.default_rng(0))
    flat = noisy.reshape(-1, noisy.shape[-1])
    ds = Dataset(**{**skel.__dict__, "x": flat[:, :5].astype(np.float32), "y": flat[:, 5:].astype(np.float32)})
    res = sysid.fit(ds, FIT_NAMES, method="lm", init=START, max_iter=15)
    return dict(ds=ds, sim=sim, res=res, gen=gen, fn=fn, z_true=z_true, jac=np.asarray(jac[0]), r=np.asarray(r[0]))


def test_exact_jacobian_matches_central_differences(recovery):
    import jax.numpy as jnp

    gen, fn, z = recovery["gen"], recovery["fn"], recovery["z_true"]
    # directional derivative J v along a random direction, against central differences of step h:
    # the fast grasps' contact onsets and stick-slip reversals are sharp, so a large step measures
    # the secant, not the tangent (8 trials: 43 % apart at h = 4e-3, 6.5 % at 1e-3, 1.2 % at 3e-4,
    # where float32 round-off begins); the difference must shrink with h toward the tangent (a wrong
    # Jacobian stays O(1) apart)
    v = np.random.default_rng(3).normal(size=z.shape)
    v /= np.linalg.norm(v)
    exact = recovery["jac"] @ v
    rel = []
    for h in (1e-3, 3e-4):
        rp, _ = fn(gen, jnp.asarray((z + h * v)[None], jnp.float32))
        rm, _ = fn(gen, jnp.asarray((z - h * v)[None], jnp.float32))
        fd = (np.asarray(rp[0], np.float64) - np.asarray(rm[0], np.float64)) / (2 * h)
        rel.append(np.linalg.norm(fd - exact) / np.linalg.norm(exact))
    assert rel[1] < 0.03 and rel[1] < rel[0], f"relative differences {rel} between jacfwd and central differences"


@pytest.mark.parametrize("name", FIT_NAMES)
def test_recovers_parameter_within_three_standard_errors(recovery, name):
    res = recovery["res"]
    err, se = res.params[name] - TRUE[name], res.stderr[name]
    assert 0 < se < 0.01 * TRUE[name], f"{name}: se {se:.3g} (a 1 % se would not identify it)"
    assert abs(err) <= RECOVERY_SE * se, (
        f"{name}: {res.params[name]:.6g} vs {TRUE[name]:.6g} ({err / TRUE[name]:+.4%}, {err / se:+.2f} se)"
    )


def test_fit_lowers_cost_to_noise_level(recovery):
    res = recovery["res"]
    assert res.prefit_history[-1] < 0.05 * res.prefit_history[0]  # the equal-weight prefit
    assert res.history[-1] <= res.history[0]
    # noise-weighted residuals: 2 C / m is about 1 at the optimum (the encoder's quantisation error
    # is below res / sqrt(12) while the finger stands still, hence somewhat less)
    m = res.problem.num_residuals
    assert 0.6 < 2 * res.cost / m < 1.2, 2 * res.cost / m
    assert all(s > 0 for s in res.stderr.values())
    # at the optimum the residual RMS is the sensor noise: 0.05 N load cells, 0.005 A current
    assert res.rms["flex_tension"] < 0.1 and res.rms["current"] < 0.01, res.rms


def test_result_json_and_figure(recovery, tmp_path):
    d = sysid.write_report(recovery["res"], tmp_path, plot=True)
    saved = json.loads((tmp_path / "result.json").read_text())
    assert saved == json.loads(json.dumps(d))
    assert set(saved["params"]) == set(FIT_NAMES) and set(saved["stderr"]) == set(FIT_NAMES)
    assert math.isfinite(saved["cost"]) and set(saved["rms"]) == set(recovery["gen"].channels)
    for n in FIT_NAMES:  # information shares: which channels identify each parameter
        assert abs(sum(saved["information"][n].values()) - 1) < 1e-6, n
        assert saved["stderr_sandwich"][n] > 0
    assert (tmp_path / "fit.png").stat().st_size > 10_000


def test_cli_sysid_json(recovery, tmp_path, capsys):
    from jaxglove.data import dataset

    dataset.save(recovery["ds"], tmp_path / "data")
    rc = main(
        [
            "sysid",
            str(tmp_path / "data"),
            "--fit",
            ",".join(FIT_NAMES),
            "--out",
            str(tmp_path / "out"),
            "--json",
            "--max-iter",
            "1",
            "--no-plot",
        ]
        + [f"--init={k}={v}" for k, v in TRUE.items()]
    )
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"params", "stderr", "cost"}
    for n in ("mu", "tendon_stiffness"):  # started at the truth: stays within the noise
        assert abs(out["params"][n] - TRUE[n]) <= RECOVERY_SE * out["stderr"][n], n
    assert (tmp_path / "out" / "result.json").is_file()
