"""``jaxglove reproduce {sata,bt,sgpn}``: a paper's experiments end to end (data, models, tables, figures)."""

from __future__ import annotations

import argparse
import sys

from jaxglove.errors import JaxgloveError

_PAPERS = ("sata", "bt", "sgpn")


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "reproduce",
        help="reproduce a paper: simulate, train every model, evaluate, write tables and figures",
        description="Simulate the paper's protocol (or reuse --data), train every model of the paper from "
        "configs/<model>.toml, evaluate them, and write DIR/results.json, DIR/tables.md, PNG figures and "
        "one run directory per model (DIR/runs/<model>). --quick is a CPU-sized version (minutes); the "
        "full protocol is meant for a GPU. --seeds and --model-seeds repeat it over protocol and model seeds "
        "and report every table as mean and spread, each ordering as held on k of n seeds.",
    )
    p.add_argument("paper", metavar="{sata,bt,sgpn}", help="which paper")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument(
        "--quick", action="store_true", help="CPU-sized: quick dataset, fewer epochs, larger stride, smaller nets"
    )
    p.add_argument("--data", default=None, metavar="DIR", help="use this dataset instead of simulating")
    p.add_argument("--models", default=None, metavar="LIST", help="comma-separated subset of the paper's models")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        dest="overrides",
        metavar="KEY=VALUE",
        help="config override for every model (after --quick's), e.g. epochs=3; repeatable",
    )
    p.add_argument("--seed", type=int, default=None, help="protocol seed when simulating (default 0)")
    p.add_argument(
        "--seeds",
        default=None,
        metavar="LIST",
        help="protocol seeds, e.g. 0,1,2: one simulated dataset and one complete output (DIR/seed<S>) each; "
        "DIR gets the means, spreads and orderings over them",
    )
    p.add_argument(
        "--model-seeds",
        default=None,
        metavar="LIST",
        help="train every model once per seed, e.g. 0,1,2, and report the mean and spread over them "
        "(default: each config's seed)",
    )
    p.add_argument("--no-t-study", action="store_true", help="skip the SATA T = 20/40/60 study")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _seeds(flag: str, text: str | None) -> list[int] | None:
    """``"0,1,2"`` -> ``[0, 1, 2]``; a one-line error naming ``flag`` for anything else."""
    if text is None:
        return None
    parts = [t.strip() for t in text.split(",")]
    try:
        return [int(t) for t in parts]
    except ValueError:
        raise JaxgloveError(f"{flag}: expected comma-separated integers such as 0,1,2, got '{text}'") from None


def run(args: argparse.Namespace) -> int:
    if args.paper not in _PAPERS:
        raise JaxgloveError(f"unknown paper '{args.paper}' (choose from {', '.join(_PAPERS)})")
    from jaxglove.train.reproduce import PAPERS, reproduce

    seeds = _seeds("--seeds", args.seeds)
    model_seeds = _seeds("--model-seeds", args.model_seeds)
    if seeds is not None and args.seed is not None:
        raise JaxgloveError("--seed and --seeds both give the protocol seed: give one of them")
    models = [m.strip() for m in args.models.split(",") if m.strip()] if args.models else None
    n = len(models) if models else len(PAPERS[args.paper]["models"])
    n *= len(model_seeds or [0]) * len(seeds or [0])
    if args.paper == "sata" and not args.no_t_study and (models is None or "sata_lstm" in models):
        n += 3 if args.quick else 2
    bar = None
    if not args.quiet:
        from tqdm import tqdm

        bar = tqdm(total=n, desc=f"reproduce {args.paper}", unit="model", file=sys.stderr, dynamic_ncols=True)
    where = {"seed": ""}

    def progress(stage: str, info: dict) -> None:
        if bar is None:
            return
        if stage == "seed":
            where["seed"] = f"seed {info['seed']} " if info["of"] > 1 else ""
        elif stage == "simulate":
            bar.set_postfix_str(f"{where['seed']}simulating {info['protocol']}")
        elif stage == "model":
            ms = f" (model seed {info['model_seed']})" if model_seeds and "model_seed" in info else ""
            bar.set_postfix_str(f"{where['seed']}{info['model']}{ms}")
        elif stage == "epoch":
            loss = info.get("train_loss")
            bar.set_postfix_str(
                f"{where['seed']}{info['model']} epoch {info['epoch'] + 1} loss {loss:.4g}"
                if loss == loss and loss is not None
                else f"{where['seed']}{info['model']} fitted"
            )
        elif stage in ("done", "t_done"):
            bar.update(1)

    try:
        res = reproduce(
            args.paper,
            args.out,
            quick=args.quick,
            data=args.data,
            models=models,
            overrides=args.overrides,
            seed=0 if args.seed is None else args.seed,
            seeds=seeds,
            model_seeds=model_seeds,
            t_study=not args.no_t_study,
            progress_fn=progress,
        )
    finally:
        if bar is not None:
            bar.close()
    several = len(res["seeds"]["protocol"]) > 1 or len(res["seeds"]["model"]) > 1
    if several:
        print(
            f"means over the {res['spread_over']} ({', '.join(map(str, res['seeds'][res['spread_over'].split()[0]]))})"
        )
    for k, v in res["models"].items():
        print(
            f"{k:<16} RMSE {v['rmse']:.4f}  MAE {v['mae']:.4f}  MAPE {v['mape'] if v['mape'] is None else round(v['mape'], 1)}"
        )
    pct = lambda v: "-" if v is None else f"{v:.1f} %"
    for k, st in res.get("stiffness", {}).items():
        w, a = (st.get("worst_deformable", {}).get(s, {}) for s in ("in_contact", "all"))
        obj = lambda d: d.get("mae_pct_object") or ("(differs by seed)" if d.get("mae_pct") is not None else "-")
        print(
            f"{k:<16} stiffness MAE of the worst deformable object: {obj(w)} {pct(w.get('mae_pct'))} in contact, "
            f"{obj(a)} {pct(a.get('mae_pct'))} over all windows"
        )
    for group in ("orderings", "diagnostics"):
        for k, v in res.get(group, {}).items():
            o = res.get("ordering_seeds", {}).get(k, {})
            if several and o.get("n_runs"):
                margins = ", ".join(f"{m:.1f}" if m is not None else "-" for m in o["margins_pct"].values())
                print(
                    f"{k}: held on {o['held']} of {o['n']} protocol seeds, {o['held_runs']} of {o['n_runs']} runs (margins % {margins})"
                )
            else:
                print(f"{k}: {'-' if v is None else ('holds' if v else 'does NOT hold')}")
    print(f"{args.out}: results.json, tables.md, figures ({res['wall_time_s'].get('total_s', 0):.0f} s)")
    return 0
