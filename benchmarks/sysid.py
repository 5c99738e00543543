"""System identification: exact forward-mode Jacobians vs central differences, same LM loop.

One problem: recover ``mu``, ``tendon_stiffness``, ``object_stiffness``, ``object_damping`` of the SATA
plant from noisy trials (``quick``: the 8 short trials of tests/test_sysid.py, 1.3 s with 0.2 s
closing and release, generated from the noise-free signals at known parameters plus the plant's
sensor-noise model; full: 4 trials of O4 from the SATA protocol ``simulate(quick=True,
plant_overrides=...)``), starting 20-25 % away. Both run the same `jaxglove.sysid.fit` (equal-weight
prefit, then the noise-weighted fit; Levenberg-Marquardt, identical damping logic) on one batched
residual-and-Jacobian program: ``jax.jacfwd`` (exact) or ``2n + 1`` residual evaluations vmapped in
one program (central differences), or ``n + 1`` (forward differences, the scheme of MuJoCo's
``python/mujoco/sysid`` toolbox, ``mujoco.minimize.jacobian_fd``), each over a sweep of steps in the
logistic coordinates. The exact fit first runs to
convergence (ftol 1e-7); its final cost (+0.1 %) is the target that both are then timed to reach
(compilation excluded: each program is warmed up first; exact and FD alternate, twice each, the
faster run of each is kept). ``ratio = peer_s / jaxglove_s``; rollouts count residual evaluations
(a central-difference Jacobian is 2n + 1 rollouts, a forward one n + 1, an exact one a single
forward-mode rollout).

Run: ``python -m benchmarks.sysid [--full]`` or ``python -m benchmarks.run --suite sysid``.

Also ``python -m benchmarks.sysid --recalibrate [--protocol bt] [--seed S]``: the recalibration
workflow end to end on quick SATA (or BT) data (simulate, train a small LSTM, `jaxglove.sysid.recalibrate`, and the control fine-tuned on
the nominal plant), printing RMSE before/after.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

NAMES = ("mu", "tendon_stiffness", "object_stiffness", "object_damping")
TRUE = {"mu": 0.15, "tendon_stiffness": 3000.0, "object_stiffness": 1200.0, "object_damping": 8.0}
START = {"mu": 0.12, "tendon_stiffness": 2400.0, "object_stiffness": 1500.0, "object_damping": 6.0}
# the recovery problem of tests/test_sysid.py: 8 grasps with 0.2 s closing and release
TIMING = {"start_s": 0.1, "grasp_s": 0.2, "hold_s": 0.35, "release_s": 0.2, "rest_s": 0.45}
THETAS = (0.0, 0.643, 1.286, 1.929, 2.571, 3.214, 3.857, 4.5)
# the recorded plant, independent of the sata defaults (as in tests/test_sysid.py): slack and current
# limit of a soft-tendon glove, on which the 3 kN/m tendon of TRUE reaches the object within 9.4 cm
PLANT = {"flex_slack": 0.03, "current_limit": 0.33}


def _noise(sim, channels, rng):
    from jaxglove.plant import glove

    p = glove.default_params("sata")
    out = sim.copy()
    for k, c in enumerate(channels):
        v = sim[..., k]
        if "tension" in c:
            out[..., k] = v + float(p.loadcell_noise) * rng.normal(size=v.shape)
        elif c == "current":
            out[..., k] = v + float(p.current_noise) * rng.normal(size=v.shape)
        elif c == "encoder":
            out[..., k] = float(p.encoder_resolution) * np.round(v / float(p.encoder_resolution))
        elif c == "force":
            out[..., k] = v + (float(p.force_noise) + float(p.force_noise_rel) * np.abs(v)) * rng.normal(size=v.shape)
    return out


def quick_dataset(seed: int = 0):
    """8 short SATA trials of an O4-like object (k = 1200 N/m), theta 0-4.5 rad, known parameters."""
    import jax.numpy as jnp

    from jaxglove import sysid
    from jaxglove.data.dataset import Dataset, Trial
    from jaxglove.plant import drives

    n = drives.sata_grasp_command(100.0, **TIMING).shape[0]
    nt = len(THETAS)
    chans = sysid.RESIDUAL_CHANNELS["sata"]
    trials = tuple(
        Trial("O4", "train", {"stiffness": TRUE["object_stiffness"], "span": 0.05, "theta": th}) for th in THETAS
    )
    skel = Dataset(
        protocol="sata",
        rate_hz=100.0,
        input_names=chans[:-1],
        target_names=("force",),
        units={c: ("A" if c == "current" else "m" if c == "encoder" else "N") for c in chans},
        x=np.zeros((n * nt, 5), np.float32),
        y=np.zeros((n * nt, 1), np.float32),
        time=np.tile(np.arange(n) / 100.0, nt),
        offsets=np.arange(nt + 1, dtype=np.int64) * n,
        trials=trials,
        meta={"trial_timing_s": dict(TIMING), "command": {"pull_m": 0.094, "ext_release_m": 0.02}, "plant": PLANT},
    )
    gen = sysid.build_problem(skel, NAMES, list(range(nt)), scale={c: 1.0 for c in chans})
    z = sysid.to_unconstrained(gen, np.array([TRUE[k] for k in NAMES]))
    r, _ = sysid.residual_jacobian_program("exact")(gen, jnp.asarray(z[None], jnp.float32))
    sim = np.asarray(r[0]).reshape(np.asarray(gen.measured).shape)
    flat = _noise(sim, gen.channels, np.random.default_rng(seed)).reshape(-1, len(chans))
    return Dataset(**{**skel.__dict__, "x": flat[:, :5].astype(np.float32), "y": flat[:, 5:].astype(np.float32)})


def full_dataset(seed: int = 0):
    """4 train trials of O4 from the SATA protocol (quick) with the known parameters."""
    from jaxglove.data.protocols import sata

    ds = sata.simulate(
        seed=seed,
        quick=True,
        objects=["O4"],
        plant_overrides={**PLANT, **{k: v for k, v in TRUE.items() if k != "object_stiffness"}},
    )
    return ds.select(ds.trial_indices("train")[:4])


def recalibration_problem(seed: int = 0):
    """The plant fit of the recalibration workflow (docs/sysid.md): 8 re-assembly parameters.

    Quick SATA protocol data of O2, O4, O6; the 3 ``repeat`` trials ``recalibrate`` fits (one per
    object); names `jaxglove.sysid.recalibration_params`; start at the nominal plant (the fit's
    default); truth ``meta["repeat_plant"]``.

    Returns:
      ``(dataset, names, start, truth, trials)``.
    """
    from jaxglove import sysid
    from jaxglove.data.protocols import sata

    ds = sata.simulate(seed=seed, quick=True, objects=["O2", "O4", "O6"])
    names = sysid.recalibration_params("sata")
    start = {k: float(v) for k, v in sysid.trial_plant(ds, 0).items() if k in names}
    return ds, names, start, dict(ds.meta["repeat_plant"]), sysid.select_trials(ds, 3, split="repeat")


def run(
    quick: bool = True,
    central_steps: tuple = (1e-2, 3e-3, 1e-3),
    forward_steps: tuple = (1e-2, 3e-3, 1e-3, 3e-4),
    problem: str = "recovery",
) -> list[dict]:
    """Rows ``sysid/lm_exact_vs_fd[_forward]_h``: the whole fit (std prefit + weighted fit) to the same cost.

    One row per finite-difference scheme and step (logistic coordinates: central differences with
    ``central_steps``, forward differences as MuJoCo's sysid toolbox with ``forward_steps``), all
    against the same exact runs. ``problem``: ``"recovery"`` (the 4 parameters of the recovery test;
    ``quick=False``: on protocol data) or ``"recalibration"`` (`recalibration_problem`).
    """
    import jax.numpy as jnp

    from jaxglove import sysid

    if problem == "recalibration":
        ds, names, start, truth, trials = recalibration_problem()
    else:
        ds, names, start = (quick_dataset() if quick else full_dataset()), NAMES, START
        trials = list(range(ds.num_trials))
        truth = dict(TRUE)
        if not quick:
            truth["object_stiffness"] = float(np.mean([t.meta["stiffness"] for t in ds.trials]))
    prob = sysid.build_problem(ds, names, trials)
    z0 = sysid.to_unconstrained(prob, np.array([start[k] for k in names]))[None]
    methods = (
        [("exact", 1e-2, True)]
        + [("fd", h, True) for h in central_steps]
        + [("fd_forward", h, True) for h in forward_steps]
        + [("exact", 1e-2, False)]
    )
    z = jnp.asarray(z0, jnp.float32)
    r0 = sysid.residual_program()(prob, z)
    for kind, h, lazy in methods:  # compile (one program per kind) + warm up
        if lazy:
            sysid.jacobian_program(kind)(prob, z, r0, h)
        else:
            sysid.residual_jacobian_program(kind)(prob, z, h)
    max_iter = 30 if problem == "recovery" else 60
    fit = lambda jac, h, lazy, **kw: sysid.fit(
        ds, names, trials, init=start, max_iter=max_iter, jacobian=jac, fd_step=h, lazy_jacobian=lazy, **kw
    )
    ref = fit("exact", 1e-2, True, ftol=1e-7)
    target = ref.cost * (1 + 1e-3)
    timed = {}
    for m in methods * 2:  # alternate; keep the faster of two runs each
        c0 = time.process_time()
        res = fit(*m, target_cost=target)
        res.cpu_s = time.process_time() - c0
        if m not in timed or res.cpu_s < timed[m].cpu_s:
            timed[m] = res
    tag = "" if problem == "recovery" and quick else "_protocol" if problem == "recovery" else "_recalibration"
    return [_row(timed[methods[0]], timed[m], m, target, ds, truth, names, tag) for m in methods[1:]]


def _row(ex, fd, method, target, ds, truth, names, tag) -> dict:
    from benchmarks.common import device_name

    kind, step, lazy = method
    err = lambda res: {k: float(res.params[k] / truth[k] - 1) for k in names}
    width = {"fd": 2 * len(names), "fd_forward": len(names), "exact": 1}[kind]  # rollouts per Jacobian
    scheme = {"fd": "central", "fd_forward": "forward", "exact": "exact (eager Jacobians)"}[kind]
    row = {
        "name": f"sysid/lm_exact_vs_{kind}" + tag + ("" if lazy else "_eager") + f"_h{step:g}",
        "fd_scheme": scheme,
        "fd_step": step,
        "device": device_name(),
        "jaxglove_s": ex.time_s,
        "peer": f"{scheme} Jacobian ({width} residuals vmapped per Jacobian), same fit",
        "peer_s": fd.time_s,
        "ratio": fd.time_s / ex.time_s,
        "cpu_ratio": fd.cpu_s / ex.cpu_s,
        "cpu_s": ex.cpu_s,
        "peer_cpu_s": fd.cpu_s,
        "iterations": ex.iterations,
        "peer_iterations": fd.iterations,
        "evaluations": ex.evaluations,
        "peer_evaluations": fd.evaluations,
        "jacobians": ex.jacobians,
        "peer_jacobians": fd.jacobians,
        "rollouts": ex.evaluations + ex.jacobians,  # primal rollouts (each exact J: 1 + n tangents)
        "peer_rollouts": fd.evaluations + fd.jacobians * width,
        "cost": ex.cost,
        "peer_cost": fd.cost,
        "target_cost": target,
        "peer_reached_target": bool(fd.cost <= target),
        "s_per_evaluation": ex.time_s / max(ex.evaluations, 1),
        "peer_s_per_evaluation": fd.time_s / max(fd.evaluations, 1),
        "trials": len(ex.trials),
        "parameters": len(names),
        "samples_per_trial": int(ds.trial_lengths()[ex.trials[0]]),
        "rel_error": err(ex),
        "peer_rel_error": err(fd),
        "load_average": list(os.getloadavg()),
    }
    row["note"] = (
        f"LM iterations {ex.iterations} (exact) vs {fd.iterations} ({scheme}, h={step:g}) to cost "
        f"{target:.6g}; CPU {ex.cpu_s:.2f} s vs {fd.cpu_s:.2f} s"
    )
    return row


#: The estimator the recalibration demo trains per protocol (small: the demo times the workflow).
DEMO_MODELS = {
    "sata": {"name": "lstm", "hidden_size": 32, "num_layers": 1, "window": 40, "num_features": 7},
    "bt": {"name": "bt_lstm", "hidden_size": 32, "num_layers": 1, "window": 40, "num_features": 8, "bending_index": 6},
}
#: Objects of the demo's quick data per protocol (None: all).
DEMO_OBJECTS = {"sata": ("O2", "O4", "O6"), "bt": None}


def recalibration_demo(
    workdir: str | None = None, epochs_train: int = 30, protocol: str = "sata", seed: int = 0
) -> dict:
    """The recalibration workflow of docs/sysid.md on quick protocol data (slow: minutes).

    Simulate (protocol seed ``seed``; SATA: O2, O4, O6, BT: all sizes), train a small estimator
    (`DEMO_MODELS`) for ``epochs_train`` epochs, `jaxglove.sysid.recalibrate` with its defaults (3
    fit trials), and the control: the same fine-tuning on the *nominal* plant re-simulated with the
    same seed, evaluated on the same held-out repeat trials.
    """
    from jaxglove import sysid
    from jaxglove.data import dataset, protocols
    from jaxglove.train import evaluate, load_run, train
    from jaxglove.train.evaluation import Run

    mod = protocols.get_protocol(protocol)
    objects = DEMO_OBJECTS[protocol]
    objects = list(objects) if objects else None
    work = Path(workdir or tempfile.mkdtemp(prefix="jaxglove_recal_"))
    data_dir = work / "data"
    if not (data_dir / "dataset.json").is_file():
        dataset.save(mod.simulate(seed=seed, quick=True, objects=objects), data_dir)
    ds = dataset.load(data_dir)
    run_dir = work / "run"
    if not (run_dir / "run.json").is_file():
        train(ds, model=DEMO_MODELS[protocol], epochs=epochs_train, run_dir=run_dir, stride=2)
    t0 = time.perf_counter()
    res = sysid.recalibrate(run_dir, ds, trials=3, out=work / "recal", progress=lambda m: print(m, file=sys.stderr))
    res["workflow_s"] = time.perf_counter() - t0
    run = load_run(run_dir)
    nominal = mod.simulate(seed=seed + 1, quick=True, objects=objects)  # recalibrate's re-simulation seed
    params, _ = sysid.finetune(run, nominal, epochs=len(res["finetune"]), seed=0)
    control = evaluate(Run(run.model, params, run.normalizer, run.config), ds.select(res["eval_trials"]), "repeat")
    res["control_nominal"] = {k: control[k] for k in res["after"]}
    truth = ds.meta["repeat_plant"]
    fitted = res["plant"]
    res["fit_error_se"] = {k: (v - truth[k]) / fitted["stderr"][k] for k, v in fitted["params"].items()}
    res["workdir"] = str(work)
    return res


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--full", action="store_true", help="protocol data instead of the quick trials")
    p.add_argument(
        "--problem",
        default="recovery",
        choices=("recovery", "recalibration"),
        help="recovery: the 4 parameters of the recovery test; recalibration: the 8 re-assembly "
        "parameters of the recalibration fit",
    )
    p.add_argument("--recalibrate", action="store_true", help="run the recalibration workflow demo")
    p.add_argument("--workdir", default=None)
    p.add_argument("--seed", type=int, default=0, help="protocol seed of the recalibration demo")
    p.add_argument("--protocol", default="sata", choices=("sata", "bt"), help="protocol of the recalibration demo")
    p.add_argument("--central", default="1e-2,3e-3,1e-3", help="central-difference steps (comma list)")
    p.add_argument("--forward", default="1e-2,3e-3,1e-3,3e-4", help="forward-difference steps (comma list)")
    args = p.parse_args(argv)
    if args.recalibrate:
        res = recalibration_demo(args.workdir, protocol=args.protocol, seed=args.seed)
        keys = (
            "before",
            "after",
            "control_nominal",
            "overrides",
            "fit_error_se",
            "fit_trials",
            "workflow_s",
            "workdir",
        )
        print(json.dumps({k: res[k] for k in keys}, indent=1))
        return 0
    steps = lambda v: tuple(float(x) for x in v.split(",") if x)
    for row in run(
        quick=not args.full, central_steps=steps(args.central), forward_steps=steps(args.forward), problem=args.problem
    ):
        print(json.dumps(row, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
