"""``python -m benchmarks.run [--suite train,infer,plant,sweep,sysid] [--quick] [--json OUT.json]``.

Runs each suite module ``benchmarks/<suite>.py`` (``run(quick) -> list[dict]``), prints a markdown
table to stdout and writes the rows as a JSON list. A suite whose module does not exist yet is
reported as skipped on stderr; one that raises is reported and the others still run.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
import traceback

SUITES = ("train", "infer", "plant", "sweep", "sysid")


def run_suites(suites: list[str], quick: bool, on_rows=None) -> list[dict]:
    """Rows of every suite in order; missing or failing suites are reported on stderr.

    ``on_rows(rows)`` is called with all rows so far after each suite (the CLI rewrites the JSON file,
    so a long run that is stopped keeps the finished suites).
    """
    from benchmarks.common import ROW_KEYS

    rows: list[dict] = []
    for suite in suites:
        try:
            mod = importlib.import_module(f"benchmarks.{suite}")
        except ModuleNotFoundError as e:
            if e.name in (f"benchmarks.{suite}",):
                print(f"[run] suite '{suite}' skipped: benchmarks/{suite}.py does not exist yet", file=sys.stderr)
                continue
            print(f"[run] suite '{suite}' skipped: cannot import ({e})", file=sys.stderr)
            continue
        t0 = time.perf_counter()
        try:
            out = list(mod.run(quick))
        except Exception:  # noqa: BLE001 - one broken suite does not lose the others' rows
            print(f"[run] suite '{suite}' failed:\n{traceback.format_exc()}", file=sys.stderr)
            continue
        for r in out:
            missing = [k for k in ROW_KEYS if k not in r]
            if missing:
                print(f"[run] suite '{suite}': row {r.get('name')} lacks {missing}", file=sys.stderr)
        print(f"[run] suite '{suite}': {len(out)} rows in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
        rows.extend(out)
        if on_rows is not None:
            on_rows(rows)
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.run", description=__doc__.splitlines()[0])
    p.add_argument(
        "--suite",
        default=",".join(SUITES),
        help=f"comma-separated suites, modules benchmarks/<suite>.py (default: {','.join(SUITES)})",
    )
    p.add_argument("--quick", action="store_true", help="small repeats; epochs timed in part and extrapolated")
    p.add_argument("--json", metavar="OUT.json", help="write the rows here")
    p.add_argument(
        "--threads",
        type=int,
        default=None,
        help="CPU threads for both jax and torch (1: single-threaded XLA and torch; default: each framework's own)",
    )
    args = p.parse_args(argv)
    suites = [s.strip() for s in args.suite.split(",") if s.strip()]
    bad = [s for s in suites if not s.isidentifier() or s in ("run", "common", "torch_ref")]
    if bad:
        print(f"[run] not a suite: {bad}; suites: {', '.join(SUITES)} (or any benchmarks/<suite>.py)", file=sys.stderr)
        return 2

    from benchmarks.common import set_threads

    set_threads(args.threads)
    from benchmarks.common import device_name, markdown_table

    print(f"[run] device: {device_name()}; quick={args.quick}; threads={args.threads or 'default'}", file=sys.stderr)

    def write(rows: list[dict]) -> None:
        if args.json:
            with open(args.json, "w") as f:
                json.dump(rows, f, indent=1)

    rows = run_suites(suites, args.quick, write)
    write(rows)
    print(markdown_table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
