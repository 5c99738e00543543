"""``jaxglove sweep``: many models (or plants) in one compiled program, sharded over the devices."""

from __future__ import annotations

import argparse
from pathlib import Path

from jaxglove.errors import JaxgloveError


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "sweep",
        help="train a grid of configs in one vmapped program per shape, or sweep the plant under a trained estimator",
        description="Training sweep (--data): the [sweep] lists of a sweep config (configs/sweeps/*.toml) over its "
        "base training config; members of one shape train together in one jitted program vmapped (and sharded) "
        "over a leading model axis. Writes OUT/results.json, table.md, sweep.png and members/<i>/ (a run "
        "directory with config.toml). Plant sweep (--run): the [plant] grid of object stiffness, mu, theta ... "
        "simulated in one vmapped rollout and the run's estimation error on every grid point "
        "(OUT/results.json, table.md, heatmap.png). See docs/sweep.md.",
    )
    p.add_argument("--config", required=True, metavar="TOML", help="sweep config (configs/sweeps/NAME.toml)")
    p.add_argument("--data", metavar="DIR", default=None, help="dataset directory (training sweep)")
    p.add_argument("--run", metavar="RUN", default=None, help="trained run directory (plant sweep)")
    p.add_argument("--out", required=True, metavar="OUT", help="output directory (new or empty)")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        dest="overrides",
        metavar="KEY=VALUE",
        help="override a key of the base config for every member (epochs=3); repeatable",
    )
    p.add_argument("--split", default="test", help="split evaluated (training sweep; default test)")
    p.add_argument(
        "--no-runs",
        action="store_true",
        help="write only members/<i>/config.toml, not full run directories with checkpoints",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from jaxglove.sweep.spec import load_spec

    spec = load_spec(args.config)
    out = Path(args.out)
    if args.run is not None:
        if args.data is not None:
            raise JaxgloveError("give either --data (training sweep) or --run (plant sweep), not both")
        if not spec.plant:
            raise JaxgloveError(f"{args.config}: --run needs a [plant] table (a plant sweep config)")
        if args.overrides:
            raise JaxgloveError("--set applies to training sweeps; edit the [plant] table instead")
        from jaxglove.sweep.plant import run_plant_sweep

        res = run_plant_sweep(spec.plant, args.run, out, progress=not args.quiet)
        print(
            f"{out}: {len(res['points'])} plant grid points; RMSE {res['summary']['rmse_min']:.4g}.."
            f"{res['summary']['rmse_max']:.4g} {res['unit']} (results.json, table.md, heatmap.png)"
        )
        return 0
    if args.data is None:
        raise JaxgloveError("a training sweep needs --data DIR (or --run RUN for a [plant] sweep)")
    if not spec.axes and spec.plant:
        raise JaxgloveError(f"{args.config}: a [plant] sweep needs --run RUN (a trained run directory)")
    from jaxglove.data import load
    from jaxglove.sweep.models import run_sweep

    dataset = load(args.data)
    res = run_sweep(
        spec,
        dataset,
        out,
        overrides=args.overrides,
        split=args.split,
        write_runs=not args.no_runs,
        progress=not args.quiet,
    )
    ok = [m["metrics"]["rmse"] for m in res["members"] if m["metrics"].get("rmse") is not None]
    rng = f"; test RMSE {min(ok):.4g}..{max(ok):.4g}" if ok else ""
    print(
        f"{out}: {len(res['members'])} members in {len(res['groups'])} compiled group(s), "
        f"{res['wall_s']:.1f} s{rng} (results.json, table.md, sweep.png)"
    )
    return 0
