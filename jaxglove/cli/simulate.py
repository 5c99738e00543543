"""``jaxglove simulate {sata,bt,sgpn}``: run a paper's data-collection protocol on the simulated plant."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from jaxglove import gloves
from jaxglove.errors import JaxgloveError


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "simulate",
        help="simulate a paper's data-collection protocol into a dataset directory",
        description="Simulate the SATA (7 cylinders of graded stiffness, 100 Hz), BT (5 dynamometer sizes, "
        "random sheath bending, 80 Hz) or SGPN (pneumatic glove, 20 Hz) protocol on jaxglove's plant and "
        "write a dataset directory (dataset.json + arrays.npz). Same seed, same bytes.",
    )
    p.add_argument("protocol", metavar="{sata,bt,sgpn}", help="which protocol")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (new or empty)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--quick", action="store_true", help="a small version of the protocol (tests, demos)")
    p.add_argument("--objects", default=None, metavar="LIST", help="comma-separated objects, e.g. O2,O5")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        dest="overrides",
        metavar="plant.NAME=VALUE",
        help="override a plant parameter (SI units; names as in jaxglove.plant PARAMS); repeatable",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def parse_overrides(items: list[str]) -> dict[str, float]:
    """``["plant.mu=0.2", ...]`` -> ``{"mu": 0.2}``.

    Raises:
      JaxgloveError: an item not of the form ``plant.NAME=VALUE`` with a finite number.
    """
    out: dict[str, float] = {}
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key.startswith("plant.") or len(key) <= len("plant."):
            raise JaxgloveError(f"--set {item}: expected plant.NAME=VALUE, e.g. plant.mu=0.2")
        try:
            v = float(value)
        except ValueError:
            raise JaxgloveError(f"--set {item}: value '{value}' is not a number") from None
        if not math.isfinite(v):
            raise JaxgloveError(f"--set {item}: value must be finite")
        out[key[len("plant.") :]] = v
    return out


def parse_objects(text: str | None) -> list[str] | None:
    if text is None:
        return None
    names = [s.strip() for s in text.split(",") if s.strip()]
    if not names:
        raise JaxgloveError(f"--objects '{text}': no object names")
    return names


def run(args: argparse.Namespace) -> int:
    if args.protocol not in gloves.NAMES:
        raise JaxgloveError(f"unknown protocol '{args.protocol}' (choose from {', '.join(gloves.NAMES)})")
    out = Path(args.out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise JaxgloveError(f"{out}: output directory exists and is not empty")
    overrides = parse_overrides(args.overrides)
    objects = parse_objects(args.objects)

    from jaxglove.cli.data import summary
    from jaxglove.data import dataset, protocols

    mod = protocols.get_protocol(args.protocol)
    ds = mod.simulate(
        seed=args.seed,
        quick=args.quick,
        objects=objects,
        plant_overrides=overrides or None,
        progress=not args.quiet and sys.stderr.isatty(),
    )
    dataset.save(ds, out)
    print(f"wrote {out}: {summary(ds)}")
    return 0
