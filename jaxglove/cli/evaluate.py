"""``jaxglove evaluate``: the papers' metrics of a trained run on a dataset split."""

from __future__ import annotations

import argparse
import json


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "evaluate",
        help="RMSE/MAE/MAPE and breakdowns of a trained run on a dataset split",
        description="Evaluate a run directory (jaxglove train) on one split of a dataset: RMSE, MAE, MAPE "
        "(physical units), per object, per 1 N force range, per 36 degree bending range (BT data), worst "
        "trials, and the SGPN paper's per-fingertip table for position models.",
    )
    p.add_argument("run_dir", metavar="RUN", help="run directory")
    p.add_argument("--data", required=True, metavar="DIR", help="dataset directory")
    p.add_argument("--split", default="test", help="split to evaluate (default: test)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument(
        "--mape-min",
        type=float,
        default=None,
        metavar="Y",
        help="leave samples with |y| < Y out of MAPE (default 0.5, in the target's unit)",
    )
    p.add_argument(
        "--contact-force",
        type=float,
        default=None,
        metavar="N",
        help="stiffness errors on the windows whose force target is above N newtons (default 0.2)",
    )
    p.add_argument("--which", choices=("best", "latest"), default="best", help="checkpoint (default: best)")
    p.set_defaults(func=run)


def _fmt(v, nd=3):
    return "-" if v is None else f"{v:.{nd}f}"


def run(args: argparse.Namespace) -> int:
    from jaxglove.data import load
    from jaxglove.train import evaluate, load_run
    from jaxglove.train.metrics import CONTACT_FORCE_N, MAPE_MIN_ABS

    run = load_run(args.run_dir, which=args.which)
    dataset = load(args.data)
    res = evaluate(
        run,
        dataset,
        args.split,
        mape_min=MAPE_MIN_ABS if args.mape_min is None else args.mape_min,
        contact_force=CONTACT_FORCE_N if args.contact_force is None else args.contact_force,
    )
    if args.json:
        print(json.dumps(res))
        return 0
    u = res["unit"]
    print(f"{res['model']} on {args.split}: {res['n_windows']} windows of {res['n_trials']} trials")
    print(
        f"  RMSE {_fmt(res['rmse'])} {u}   MAE {_fmt(res['mae'])} {u}   MAPE {_fmt(res['mape'], 1)} % "
        f"(|y| >= {res['mape_min_abs']} {u})"
    )
    for name, m in list(res["targets"].items())[1:]:
        if "fingertips" not in res and name not in res:  # stiffness: its own lines below
            print(f"  {name}: RMSE {_fmt(m['rmse'])}  MAE {_fmt(m['mae'])}  MAPE {_fmt(m['mape'], 1)} %")
    if "stiffness" in res:
        st = res["stiffness"]
        for key, what in (("all", "all windows"), ("in_contact", f"in contact (force > {st['contact_force_n']:g} N)")):
            b = st[key]
            print(
                f"  stiffness, {what}: {b['n']} windows, MAE {_fmt(b['mae'], 1)} N/m ({_fmt(b['mae_pct'], 1)} %), "
                f"RMSE {_fmt(b['rmse'], 1)} N/m ({_fmt(b['rmse_pct'], 1)} %)"
            )
            print(
                "    per object (MAE %): "
                + ", ".join(f"{o} {_fmt(v['mae_pct'], 1)}" for o, v in b["per_object"].items())
            )
    print("  per object (RMSE): " + ", ".join(f"{k} {_fmt(v['rmse'])}" for k, v in res["per_object"].items()))
    if "per_force_range" in res:
        print(
            "  per force range (RMSE): "
            + ", ".join(f"[{b['lo']:g},{b['hi']:g}) {_fmt(b['rmse'])}" for b in res["per_force_range"] if b["n"])
        )
    if "per_angle_range" in res:
        print(
            "  per bending range, deg (RMSE): "
            + ", ".join(
                f"[{b['lo'] or 0:g},{'inf' if b['hi'] is None else format(b['hi'], 'g')}) {_fmt(b['rmse'])}"
                for b in res["per_angle_range"]
                if b["n"]
            )
        )
    if "bending_change" in res:
        b = res["bending_change"]
        print(
            f"  {b['k']} windows of smallest / largest cumulative bending change: RMSE {_fmt(b['smallest'])} / {_fmt(b['largest'])}"
        )
    if "fingertips" in res:
        fu = res.get("fingertip_unit", "")
        print(f"  fingertip        max err   RMSE   distance  NRMSE ({fu})")
        for k, v in res["fingertips"].items():
            print(
                f"  {k:<14} {_fmt(v['max_error'], 2):>8} {_fmt(v['rmse'], 2):>7} {_fmt(v['distance'], 2):>9} {_fmt(v['nrmse'], 2):>6} %"
            )
    print(
        "  worst trials: " + ", ".join(f"#{t['trial']} ({t['object']}) {_fmt(t['rmse'])}" for t in res["worst_trials"])
    )
    return 0
