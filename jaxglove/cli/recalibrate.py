"""``jaxglove recalibrate RUN --data DIR --out OUT``: re-fit the plant to a re-assembled glove and fine-tune."""

from __future__ import annotations

import argparse
import json
import sys

from jaxglove.errors import JaxgloveError


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "recalibrate",
        help="fit the plant to a few repeat trials, re-simulate, fine-tune a trained estimator",
        description="Recalibration after re-assembly (SATA Sec. IV.F, BT Sec. IV.F): fit the re-assembly "
        "parameters of the plant (sheath routing, slack, load-cell and force-sensor calibration) to N "
        "trials of the repeat split of DIR, re-simulate the training protocol with the fitted plant, "
        "fine-tune the estimator of RUN on it, and report the repeatability RMSE on the other repeat "
        "trials before and after. Writes OUT/result.json, OUT/fit.png and OUT/run (the fine-tuned run).",
    )
    p.add_argument("run_dir", metavar="RUN", help="trained run directory (jaxglove train)")
    p.add_argument("--data", required=True, metavar="DIR", help="dataset with a repeat split")
    p.add_argument("--out", required=True, metavar="OUT", help="output directory")
    p.add_argument("--trials", type=int, default=3, metavar="N", help="repeat trials for the plant fit (default 3)")
    p.add_argument("--fit", default=None, metavar="NAMES", help="plant parameters (default: the re-assembly ones)")
    p.add_argument("--epochs", type=int, default=10, help="fine-tuning epochs (default 10)")
    p.add_argument("--learning-rate", type=float, default=None, help="fine-tuning step size (default 0.3 x the run's)")
    p.add_argument("--max-iter", type=int, default=30, help="plant-fit iterations per stage (default 30)")
    p.add_argument(
        "--starts", type=int, default=1, metavar="K", help="vmapped starting points of the plant fit (default 1)"
    )
    p.add_argument(
        "--scale",
        default="sensor",
        choices=("sensor", "std", "noise"),
        help="residual scale of the plant fit (default sensor: the plant's sensor-noise model; see jaxglove sysid)",
    )
    p.add_argument(
        "--single-stage",
        action="store_true",
        help="fit all parameters at once (default: the plant's own parameters first, then all)",
    )
    p.add_argument(
        "--seed", type=int, default=0, help="seed of the fine-tuning (the re-simulation: the data's + 1 + seed)"
    )
    p.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.trials < 1 or args.epochs < 0 or args.max_iter < 1 or args.starts < 1:
        raise JaxgloveError("--trials, --max-iter and --starts must be >= 1, --epochs >= 0")
    names = None
    if args.fit is not None:
        names = [s.strip() for s in args.fit.split(",") if s.strip()]
        if not names:
            raise JaxgloveError(f"--fit '{args.fit}': no names")

    from jaxglove import sysid
    from jaxglove.data import dataset

    sysid.check_recalibrate_out(args.out)
    ds = dataset.load(args.data)
    quiet = args.json

    def say(msg):
        if not quiet:
            print(msg, file=sys.stderr)

    res = sysid.recalibrate(
        args.run_dir,
        ds,
        trials=args.trials,
        names=names,
        epochs=args.epochs,
        learning_rate=args.learning_rate,
        max_iter=args.max_iter,
        starts=args.starts,
        scale=args.scale,
        staged=not args.single_stage,
        seed=args.seed,
        out=args.out,
        progress=say,
    )
    if args.json:
        print(json.dumps({k: res[k] for k in ("before", "after", "overrides", "fit_trials", "eval_trials")}))
    else:
        b, a = res["before"], res["after"]
        print(
            f"repeatability on {b['n_trials']} held-out repeat trials: RMSE {b['rmse']:.4g} -> {a['rmse']:.4g} N, "
            f"MAE {b['mae']:.4g} -> {a['mae']:.4g} N"
        )
        print("fitted plant: " + ", ".join(f"{k}={v:.4g}" for k, v in res["overrides"].items()))
        print(f"wrote {args.out}/result.json, fit.png, run/")
    return 0
