"""``jaxglove export``: a deployment artifact (serialized jax.export) of a trained run."""

from __future__ import annotations

import argparse
import json


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "export",
        help="write a run's streaming estimator as a serialized jax.export artifact",
        description="Export the streaming estimator of a run directory (one sample in, the estimates out, "
        "window and normalisation inside) as a zip of meta.json (channels, units, targets, window, "
        "normalisation) and step.jaxexport (jax.export serialization). Load it with "
        "jaxglove.realtime.load_exported(FILE), which needs neither the model nor the training code.",
    )
    p.add_argument("run_dir", metavar="RUN", help="run directory (jaxglove train)")
    p.add_argument("--out", required=True, metavar="FILE", help="artifact to write (e.g. sata.jgx)")
    p.add_argument("--which", choices=("best", "latest"), default="best", help="checkpoint (default: best)")
    p.add_argument(
        "--platform",
        action="append",
        default=None,
        metavar="P",
        help="jax.export platform (repeatable; default: this machine's, e.g. cpu)",
    )
    p.add_argument("--json", action="store_true", help="print the artifact's meta.json")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from jaxglove import realtime

    path = realtime.export(args.run_dir, args.out, which=args.which, platforms=args.platform)
    meta = realtime.load_exported(path).meta
    if args.json:
        print(json.dumps({"file": str(path), **{k: v for k, v in meta.items() if k != "normalizer"}}))
    else:
        print(
            f"wrote {path}: {meta['model']}, window {meta['window']}, inputs {', '.join(meta['inputs'])} "
            f"-> {', '.join(meta['targets'])} ({', '.join(meta['platforms'])})"
        )
    return 0
