"""``jaxglove control``: closed-loop force control on the simulated glove, or SGPN position control."""

from __future__ import annotations

import argparse
import json


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "control",
        help="PID force control with the trained estimator in the loop; SGPN position control",
        description="Force control (a sata or bt run): a PID on the estimated fingertip force drives the "
        "simulated glove's flexion drive for a target step; reports time to 90%% of the target and RMSE / "
        "MAPE after reaching it, with estimated and with true-force feedback. Position control (an sgpn "
        "run): solves the five pressures (0-13 psi) for target fingertip positions by gradient through the "
        "SGPN and applies them to the simulated pneumatic glove; reports the error per finger. "
        "See docs/control.md.",
    )
    p.add_argument("--run", required=True, metavar="RUN", help="run directory (sata / bt: force; sgpn: position)")
    p.add_argument(
        "--object", default=None, help="object (sata: O1..O7, letter_cup, tennis_ball; bt: S1..S5; default O2 / S3)"
    )
    p.add_argument("--target", type=float, default=None, help="target force, N (default 4 for sata, 8 for bt)")
    p.add_argument(
        "--duration", type=float, default=None, help="length of the target step, s (default 8 for sata, 5 for bt)"
    )
    p.add_argument(
        "--total",
        type=float,
        default=None,
        help="run length from the step's start, s; the target is 0 (release) after the step "
        "(default: step + 0 s for sata, + 2 s for bt)",
    )
    p.add_argument(
        "--preload",
        default=None,
        metavar="F0,T0",
        help="approach before the step: hold F0 N for T0 s (the glove closes onto the object "
        "at the drive's speed, the contact stroke fed forward), then step; t90 and MAPE are "
        "timed from the step (default: none for sata, 0.5,2 for bt; '0,0' for none)",
    )
    p.add_argument(
        "--gains",
        default=None,
        metavar="KP,KI,KD",
        help="PID gains in m/N, m/(N s), m s/N (default: the hand-tuned ones)",
    )
    p.add_argument(
        "--deadband",
        type=float,
        default=None,
        metavar="N",
        help="PID error deadband, N: the command rests while the fed-back force is this close to the "
        "target (default 0.05 for sata, 0 for bt; 0: off)",
    )
    p.add_argument(
        "--tune",
        action="store_true",
        help="also tune the gains by gradient through the closed loop (estimated feedback) and "
        "report them against the hand-tuned ones",
    )
    p.add_argument("--tune-steps", type=int, default=12, help="Adam steps of --tune (default 12)")
    p.add_argument("--tune-horizon", type=float, default=3.0, help="seconds of the rollout --tune differentiates")
    p.add_argument("--tune-lr", type=float, default=0.05, help="Adam step on the log-gains (default 0.05)")
    p.add_argument(
        "--tune-mode",
        choices=("forward", "reverse"),
        default="forward",
        help="forward: jax.jacfwd, 3 tangents (default; compiles in minutes); reverse: jax.grad "
        "(works, the glove has no constraint rows, but its XLA compile is much slower on CPU)",
    )
    p.add_argument("--seed", type=int, default=0, help="sensor noise seed")
    p.add_argument(
        "--positions",
        default=None,
        metavar="FILE",
        help="sgpn: target fingertip positions, CSV 'finger,x,y,z' or JSON {finger: [x, y, z]} (m)",
    )
    p.add_argument("--data", default=None, metavar="DIR", help="sgpn: take the targets from a test trial of this data")
    p.add_argument("--trial", type=int, default=None, help="sgpn --data: trial index (default: first test trial)")
    p.add_argument(
        "--sample",
        type=int,
        default=None,
        help="sgpn --data: sample of the trial (default: the one of highest pressure)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", default=None, metavar="FILE", help="force control: write the plot here (png)")
    p.set_defaults(func=run)


def _numbers(text, flag, form):
    """``text`` as len(form.split(",")) comma-separated non-negative numbers."""
    from jaxglove.errors import JaxgloveError

    n = len(form.split(","))
    try:
        v = tuple(float(x) for x in text.split(","))
    except ValueError:
        v = ()
    if len(v) != n or any(not x >= 0 for x in v):
        raise JaxgloveError(f"{flag}: expected {n} non-negative numbers {form}, got '{text}'")
    return v


def _protocol(run_dir):
    from jaxglove.train.checkpoint import read_run_config

    return read_run_config(run_dir).protocol


def run(args: argparse.Namespace) -> int:
    from jaxglove import gloves
    from jaxglove.errors import JaxgloveError

    protocol = _protocol(args.run)
    glove = gloves.GLOVES.get(protocol)
    if glove is not None and not glove.drive_position:  # no tendon drive: the pneumatic glove's position control
        return _position(args)
    if args.positions or args.data:
        raise JaxgloveError("--positions / --data need an sgpn run")
    return _force(args, protocol)


def _force(args, variant) -> int:
    from jaxglove import control
    from jaxglove.errors import JaxgloveError

    run = control.load_force_run(args.run)
    case = control.CASES[control.DEFAULT_CASE[variant]]
    obj = args.object or case.object
    target = case.target if args.target is None else args.target
    hold = case.hold_s if args.duration is None else args.duration
    total = args.total if args.total is not None else (hold + case.total_s - case.hold_s)
    preload = case.preload if args.preload is None else _numbers(args.preload, "--preload", "F0,T0")
    if not (target > 0 and hold > 0 and total >= hold):
        raise JaxgloveError("--target and --duration must be > 0 and --total >= --duration")
    if args.deadband is not None and not args.deadband >= 0:
        raise JaxgloveError(f"--deadband must be >= 0 N, got {args.deadband:g}")
    hand = _numbers(args.gains, "--gains", "KP,KI,KD") if args.gains else control.HAND_GAINS[variant]
    res = control.force_control(
        run, obj, target, hold, total, gains=hand, seed=args.seed, preload=preload, deadband=args.deadband
    )
    out = {k: v for k, v in res.items() if k != "traces"}
    if args.tune:
        tuned, hist = _tune(args, run, obj, target, hold, hand, preload)
        res_t = control.force_control(
            run, obj, target, hold, total, gains=tuned, seed=args.seed, preload=preload, deadband=args.deadband
        )
        out["tuned"] = {"gains": res_t["gains"], "metrics": res_t["metrics"], "loss_history": hist}
    if args.plot:
        control.plot_control(res_t if args.tune else res, args.plot)
        out["plot"] = args.plot
    if args.json:
        print(json.dumps(out))
        return 0
    _print(out)
    return 0


def _tune(args, run, obj, target, hold, hand, preload):
    import jax
    import jax.numpy as jnp

    from jaxglove import control

    horizon = min(hold, args.tune_horizon)
    pp, tgt, th, pid = control.case_setup(run.variant, obj, target, horizon, horizon, preload)
    spec = control.LoopSpec(run.variant, run.model.predict, run.normalizer, run.window, feedback="estimate", pid=pid)
    gains, hist = control.tune_gains(
        spec,
        pp,
        run.params,
        control.PIDGains(*map(jnp.float32, hand)),
        tgt,
        th,
        jax.random.key(args.seed + 1),
        steps=args.tune_steps,
        mode=args.tune_mode,
        learning_rate=args.tune_lr,
    )
    return tuple(float(v) for v in gains), hist


def _f(v, nd=3):
    return "-" if v is None else f"{v:.{nd}f}"


def _print(out):
    pre = out["preload"]
    approach = (
        (
            f" after a {pre['time_s']:g} s approach to {pre['force']:g} N (contact stroke "
            f"{1e3 * out['command_offset_m']:.1f} mm fed forward)"
        )
        if pre["time_s"] > 0
        else ""
    )
    print(
        f"{out['variant']} force control, object {out['object']}, {out['target']:g} N for {out['hold_s']:g} s"
        f"{approach} ({out['rate_hz']:g} Hz)"
    )
    rows = [("hand", out["gains"], out["metrics"])]
    if "tuned" in out:
        rows.append(("tuned", out["tuned"]["gains"], out["tuned"]["metrics"]))
    for name, g, ms in rows:
        print(f"  {name} gains kp {g['kp']:.4g} m/N, ki {g['ki']:.4g} m/(N s), kd {g['kd']:.4g} m s/N")
        for fb, m in ms.items():
            print(
                f"    {fb:>8} feedback: t90 {_f(m['t90_s'], 2)} s, RMSE {_f(m['rmse'])} N, MAPE {_f(m['mape'], 2)} % "
                f"after reaching; overshoot {_f(m['overshoot'])} N; estimator RMSE {_f(m['estimate_rmse'])} N"
            )
    if "plot" in out:
        print(f"  plot: {out['plot']}")


def _position(args) -> int:
    from jaxglove import control
    from jaxglove.errors import JaxgloveError

    if bool(args.positions) == bool(args.data):
        raise JaxgloveError("sgpn position control needs exactly one of --positions FILE or --data DIR")
    extra = {}
    if args.positions:
        targets, mask = control.read_positions(args.positions)
    else:
        from jaxglove.data import load

        ds = load(args.data)
        targets, trial, sample = control.positions_from_trial(ds, args.trial, args.sample)
        mask = None
        extra = {"data": args.data, "trial": trial, "sample": sample}
        ref = ds.x[ds.trial_slice(trial)][sample]
    res = {
        **control.position_control(
            args.run, targets, mask, seed=args.seed, reference_pressures=None if args.positions else ref
        ),
        **extra,
    }
    if args.json:
        print(json.dumps(res))
        return 0
    print("SGPN position control: pressures " + ", ".join(f"{p:.2f}" for p in res["pressures_psi"]) + " psi")
    for f, v in res["fingers"].items():
        print(f"  {f:<7} error {v['error_mm']:.2f} mm (SGPN residual {v['model_error_mm']:.2f} mm)")
    print(f"  mean {res['mean_error_mm']:.2f} mm, max {res['max_error_mm']:.2f} mm")
    if "reference" in res:
        print(f"  holding the trial's own pressures instead: mean {res['reference']['mean_error_mm']:.2f} mm")
    return 0
