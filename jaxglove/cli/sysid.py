"""``jaxglove sysid DIR --fit NAME,... --out OUT``: fit tendon-glove plant parameters to recorded trials."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from jaxglove.errors import JaxgloveError

_METHODS = ("lm", "gn", "adam")  # = jaxglove.sysid.METHODS (not imported: keep --help fast)


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "sysid",
        help="identify plant parameters (friction, stiffness, sensor gains ...) from recorded trials",
        description="Fit tendon-glove plant parameters so that the noise-free simulated sensor signals "
        "match the recorded trials of DIR under the recorded commands: Levenberg-Marquardt with exact "
        "forward-mode Jacobians through the MJX rollout, bounds by a scaled logistic, K vmapped starts. "
        "Writes OUT/result.json and OUT/fit.png. See docs/sysid.md.",
    )
    p.add_argument("data", nargs="?", metavar="DIR", help="dataset directory (sata or bt protocol)")
    p.add_argument(
        "--fit", default=None, metavar="NAMES", help="comma-separated parameter names, e.g. mu,tendon_stiffness"
    )
    p.add_argument("--out", default=None, metavar="OUT", help="output directory (result.json, fit.png)")
    p.add_argument("--json", action="store_true", help='print {"params", "stderr", "cost"} as JSON on stdout')
    p.add_argument("--trials", type=int, default=None, metavar="N", help="fit N trials (evenly spaced; default all)")
    p.add_argument("--split", default=None, help="only trials of this split (train, test, repeat, ...)")
    p.add_argument("--objects", default=None, metavar="LIST", help="only trials of these objects, e.g. O4")
    p.add_argument("--channels", default=None, metavar="LIST", help="residual channels (default: all sensors)")
    p.add_argument(
        "--scale",
        default="sensor",
        choices=("sensor", "std", "noise"),
        help="residual scale: the plant's sensor-noise model per sample (default; after a "
        "prefit with std), the channel's std, or a noise estimate from the data",
    )
    p.add_argument("--method", default="lm", choices=_METHODS, help="solver (default lm)")
    p.add_argument("--starts", type=int, default=1, metavar="K", help="vmapped starting points (default 1)")
    p.add_argument("--max-iter", type=int, default=30, help="solver iterations (default 30)")
    p.add_argument("--seed", type=int, default=0, help="seed of the perturbed starts")
    p.add_argument("--init", action="append", default=[], metavar="NAME=VALUE", help="starting value; repeatable")
    p.add_argument("--no-plot", action="store_true", help="do not write fit.png")
    p.add_argument("--list-params", action="store_true", help="list the fittable parameters and exit")
    p.set_defaults(func=run)


def _names(text: str | None, flag: str) -> list[str] | None:
    if text is None:
        return None
    names = [s.strip() for s in text.split(",") if s.strip()]
    if not names:
        raise JaxgloveError(f"{flag} '{text}': no names")
    return names


def _inits(items: list[str]) -> dict[str, float]:
    out = {}
    for item in items:
        k, sep, v = item.partition("=")
        try:
            out[k.strip()] = float(v)
        except ValueError:
            raise JaxgloveError(f"--init {item}: expected NAME=VALUE") from None
        if not sep or not k.strip():
            raise JaxgloveError(f"--init {item}: expected NAME=VALUE")
    return out


def print_params() -> None:
    from jaxglove import sysid

    rows = sysid.list_params()
    w = max(len(r["name"]) for r in rows)
    print(f"{'name':<{w}}  {'unit':<9} {'lower':>10} {'upper':>10}  description")
    for r in rows:
        desc = r["description"] + (" (per object)" if r["per_object"] else "")
        print(f"{r['name']:<{w}}  {r['unit']:<9} {r['lower']:>10.4g} {r['upper']:>10.4g}  {desc}")


def run(args: argparse.Namespace) -> int:
    if args.list_params:
        print_params()
        return 0
    if not args.data:
        raise JaxgloveError("sysid: give a dataset directory DIR (or --list-params)")
    names = _names(args.fit, "--fit")
    if not names:
        raise JaxgloveError("sysid: --fit NAME,NAME,... is required (see --list-params)")
    if not args.out:
        raise JaxgloveError("sysid: --out OUT is required")
    if args.starts < 1 or args.max_iter < 1:
        raise JaxgloveError("--starts and --max-iter must be >= 1")
    init = _inits(args.init)

    from jaxglove import sysid
    from jaxglove.data import dataset

    ds = dataset.load(args.data)
    quiet = args.json or not sys.stderr.isatty()

    def progress(it, cost):
        if not quiet:
            print(f"  iteration {it}: cost {cost:.6g}", file=sys.stderr)

    res = sysid.fit(
        ds,
        names,
        args.trials,
        method=args.method,
        starts=args.starts,
        split=args.split,
        objects=_names(args.objects, "--objects"),
        channels=_names(args.channels, "--channels"),
        scale=args.scale,
        init=init,
        seed=args.seed,
        max_iter=args.max_iter,
        progress_fn=progress,
    )
    d = sysid.write_report(res, Path(args.out), plot=not args.no_plot)
    if args.json:
        print(json.dumps({"params": d["params"], "stderr": d["stderr"], "cost": d["cost"]}))
    else:
        print(
            f"fitted {len(res.trials)} trials ({', '.join(res.objects)}), {res.method}, "
            f"{res.iterations} iterations, cost {res.cost:.6g}"
        )
        for k, v in res.params.items():
            print(f"  {k} = {v:.6g} +- {res.stderr[k]:.3g}")
        print("  residual RMS: " + ", ".join(f"{c} {v:.4g}" for c, v in res.rms.items()))
        print(f"wrote {Path(args.out) / 'result.json'}" + ("" if args.no_plot else f", {Path(args.out) / 'fit.png'}"))
    return 0
