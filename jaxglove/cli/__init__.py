"""The ``jaxglove`` command line.

Each subcommand lives in its own module of this package with ``add_parser(subparsers)``, which
registers an ``argparse`` parser and sets ``func`` to a function ``run(args) -> int``. Command modules
import jax and the heavy parts of the library only inside ``run``, so that ``jaxglove --help`` is fast.
A ``JaxgloveError`` raised anywhere becomes one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys

from jaxglove import __version__
from jaxglove.errors import JaxgloveError

# Order is the order shown by --help: the physical chain, then the experiments.
COMMANDS = (
    "demo",
    "simulate",
    "data",
    "train",
    "evaluate",
    "reproduce",
    "sweep",
    "sysid",
    "recalibrate",
    "latency",
    "export",
    "control",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="jaxglove",
        description="Soft wearable robotic gloves in JAX: simulate, train, evaluate, identify, control.",
    )
    parser.add_argument("--version", action="version", version=f"jaxglove {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        modname = f"jaxglove.cli.{name}"
        if importlib.util.find_spec(modname) is None:
            continue
        importlib.import_module(modname).add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except JaxgloveError as err:
        print(f"jaxglove: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("jaxglove: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
