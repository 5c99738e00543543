"""``jaxglove data {export,import,info}``: CSV export and schema-checked import of datasets."""

from __future__ import annotations

import argparse
from pathlib import Path

from jaxglove.errors import JaxgloveError


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "data",
        help="export a dataset to CSV, import CSV logs, summarise a dataset",
        description="Convert between the dataset directory format (dataset.json + arrays.npz) and one "
        "long CSV table: trial, object, split, time, then the protocol's inputs and targets (SI units).",
    )
    sub = p.add_subparsers(dest="data_command", metavar="ACTION")

    e = sub.add_parser("export", help="write a dataset directory as one CSV table")
    e.add_argument("dataset", metavar="DIR", help="dataset directory (from simulate or data import)")
    e.add_argument("--out", required=True, metavar="FILE.csv", help="output CSV file")
    e.add_argument("--force", action="store_true", help="replace an existing FILE.csv")
    e.set_defaults(func=run_export)

    i = sub.add_parser(
        "import",
        help="read CSV logs (real or exported) into a dataset directory",
        description="Read CSV logs into a dataset directory. Columns: trial, time, the protocol's inputs "
        "and targets; optional object (default: the file's name) and split (default: train). Every "
        "problem is reported as one line naming the file, row and column; nothing is written then.",
    )
    i.add_argument("files", nargs="+", metavar="FILE.csv", help="CSV files, concatenated in order")
    i.add_argument("--protocol", required=True, metavar="P", help="sata, bt or sgpn: which channels")
    i.add_argument("--out", required=True, metavar="DIR", help="output dataset directory (new or empty)")
    i.add_argument("--rate", type=float, default=None, metavar="HZ", help="sampling rate (default: the protocol's)")
    i.add_argument("--columns", default=None, metavar="MAP.toml", help='column-name mapping: [columns] yours = "ours"')
    i.add_argument(
        "--window", type=int, default=None, metavar="T", help="minimum trial length (default: the protocol's window)"
    )
    i.set_defaults(func=run_import)

    n = sub.add_parser("info", help="summarise a dataset directory")
    n.add_argument("dataset", metavar="DIR")
    n.set_defaults(func=run_info)

    p.set_defaults(func=lambda args: (p.print_help(), 0)[1])


def _check_out_dir(out: Path) -> None:
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise JaxgloveError(f"{out}: output directory exists and is not empty")


def run_export(args: argparse.Namespace) -> int:
    from jaxglove.data import csvio, dataset

    ds = dataset.load(args.dataset)
    out = csvio.export_csv(ds, args.out, overwrite=args.force)
    print(f"wrote {out}: {ds.num_trials} trials, {ds.x.shape[0]} rows")
    return 0


def run_import(args: argparse.Namespace) -> int:
    from jaxglove.data import csvio, dataset

    out = Path(args.out)
    _check_out_dir(out)
    mapping, ignore = csvio.read_column_map(args.columns) if args.columns else ({}, ())
    ds = csvio.import_csv(
        args.files, args.protocol, rate_hz=args.rate, column_map=mapping, ignore=ignore, window=args.window
    )
    dataset.save(ds, out)
    print(f"wrote {out}: {summary(ds)}")
    return 0


def summary(ds) -> str:
    """One line: protocol, trials per split, samples, rate."""
    counts: dict[str, int] = {}
    for t in ds.trials:
        counts[t.split] = counts.get(t.split, 0) + 1
    splits = ", ".join(f"{k} {v}" for k, v in counts.items())
    return f"{ds.protocol}, {ds.num_trials} trials ({splits}), {ds.x.shape[0]} samples at {ds.rate_hz:g} Hz"


def run_info(args: argparse.Namespace) -> int:
    import numpy as np

    from jaxglove.data import dataset

    ds = dataset.load(args.dataset)
    print(summary(ds))
    objs: dict[str, dict[str, int]] = {}
    for t in ds.trials:
        objs.setdefault(t.object, {}).setdefault(t.split, 0)
        objs[t.object][t.split] += 1
    for o, c in objs.items():
        print(f"  {o:<12} " + ", ".join(f"{k} {v}" for k, v in c.items()))
    print(f"  {'channel':<20} {'unit':<6} {'min':>12} {'max':>12}")
    for name in ds.input_names + ds.target_names:
        a = ds.channel(name)
        print(f"  {name:<20} {ds.units.get(name, ''):<6} {float(np.min(a)):>12.5g} {float(np.max(a)):>12.5g}")
    return 0
