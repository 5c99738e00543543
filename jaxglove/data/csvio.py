"""CSV export and schema-checked CSV import of datasets.

The CSV schema is one long table, one row per sample::

    trial,object,split,time,<the protocol's inputs>,<the protocol's targets>

* ``trial``: trial identifier (any text; export writes ``0, 1, ...``). The rows of a trial must be
  contiguous; trials are told apart per file, so two files may both number their trials from 0.
* ``object``: object name (``O1``..``O7``, ``letter_cup``, ``S1``..``S5``, ...). Optional on import:
  without it every trial is named after its file (``logs/O3.csv`` -> ``O3``).
* ``split``: one of ``jaxglove.data.SPLITS``. Optional on import, default ``train``.
* ``time``: seconds (any origin; import stores time since the trial's first sample).
* channels in SI units (``docs/data.md`` lists them per protocol).

``object`` and ``split`` must be constant within a trial. Export writes float32 channels with 9
significant digits and time with Python's shortest round-trip ``repr``, so ``import(export(D))``
reproduces ``x``, ``y``, ``time`` and ``offsets`` bit for bit.

What a CSV does not carry: dataset-level metadata (plant parameters, seed, object table), and
per-trial metadata other than object and split. On import, a protocol with a ``stiffness`` target
gets each trial's ``stiffness`` (N/m) back from that channel (its value at the trial's first sample),
and objects named as in the protocol get the protocol's object facts (stiffness, size).

Checks on import, each an error naming the file, the row (line of the file, the header being row
1) and the column: missing, unknown or duplicate columns; empty cells, non-numeric cells, NaN or
infinity; time that goes backwards or repeats within a trial; a sampling interval that disagrees with
the rate (``--rate``, default the protocol's: every step within ``STEP_TOLERANCE`` and each trial's
mean within ``RATE_TOLERANCE`` of ``1 / rate``); trials shorter than the window; an empty file.
"""

from __future__ import annotations

import csv
import math
import os
import sys
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np

from jaxglove import gloves
from jaxglove.data.dataset import SPLITS, Dataset, Trial
from jaxglove.errors import JaxgloveError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

META_COLUMNS = ("trial", "object", "split", "time")
REQUIRED_META = ("trial", "time")
DEFAULT_SPLIT = "train"

# Sampling-rate tolerances, relative to the nominal interval 1 / rate.
STEP_TOLERANCE = 0.5  # every step: catches dropped or doubled samples, tolerates jitter
RATE_TOLERANCE = 0.02  # each trial's mean interval: catches a wrong --rate

_BLOCK = 65536  # rows parsed at a time
_F32_FORMAT = "%.9g"  # 9 significant digits round-trip every float32 exactly


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def columns(ds_or_protocol_inputs: Sequence[str], targets: Sequence[str]) -> tuple[str, ...]:
    """The CSV header: ``trial, object, split, time``, then the inputs, then the targets."""
    return META_COLUMNS + tuple(ds_or_protocol_inputs) + tuple(targets)


def export_csv(ds: Dataset, path: str | os.PathLike, overwrite: bool = False) -> Path:
    """Writes ``ds`` as one long CSV table (atomically: a temporary file renamed at the end).

    Args:
      ds: the dataset.
      path: output ``.csv`` file.
      overwrite: replace an existing file.

    Returns:
      The path written.

    Raises:
      JaxgloveError: ``path`` exists (unless ``overwrite``) or is a directory.
    """
    path = Path(path)
    if path.is_dir():
        raise JaxgloveError(f"{path}: is a directory, expected a .csv file name")
    if path.exists() and not overwrite:
        raise JaxgloveError(f"{path}: file exists (pass --force to replace it)")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w", newline="") as f:
            w = csv.writer(f, lineterminator="\n")
            w.writerow(columns(ds.input_names, ds.target_names))
            x = np.asarray(ds.x, np.float32)
            y = np.asarray(ds.y, np.float32)
            for i, trial in enumerate(ds.trials):
                s = ds.trial_slice(i)
                times = [repr(float(t)) for t in np.asarray(ds.time[s], np.float64)]
                vals = np.concatenate([x[s], y[s]], axis=1).astype(np.float64).tolist()
                head = [str(i), trial.object, trial.split]
                w.writerows(head + [t] + [_F32_FORMAT % v for v in row] for t, row in zip(times, vals))
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the file ordinary permissions
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def read_column_map(path: str | os.PathLike) -> tuple[dict[str, str], tuple[str, ...]]:
    """Reads a column-mapping TOML file.

    The file maps the column names of a user's logs to jaxglove's, and may list columns to drop::

        ignore = ["comment", "fsr_raw"]       # optional
        [columns]
        "Flex tension (N)" = "flex_tension"
        t = "time"

    Returns:
      ``(mapping, ignore)``: user name -> canonical name, and names to drop.

    Raises:
      JaxgloveError: unreadable file, bad TOML, unknown keys, or non-string values.
    """
    path = Path(path)
    try:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
    except OSError as err:
        raise JaxgloveError(f"{path}: cannot read column map: {err.strerror}") from None
    except tomllib.TOMLDecodeError as err:
        raise JaxgloveError(f"{path}: invalid TOML: {err}") from None
    for key in doc:
        if key not in ("columns", "ignore"):
            raise JaxgloveError(f"{path}: unknown key '{key}' (expected [columns] and ignore)")
    mapping = doc.get("columns", {})
    if not isinstance(mapping, dict):
        raise JaxgloveError(f"{path}: 'columns' must be a table of user_name = \"canonical_name\"")
    for k, v in mapping.items():
        if not isinstance(v, str):
            raise JaxgloveError(f"{path}: columns.{k} must be a string (a jaxglove channel name)")
    ignore = doc.get("ignore", [])
    if not isinstance(ignore, list) or not all(isinstance(v, str) for v in ignore):
        raise JaxgloveError(f"{path}: 'ignore' must be a list of column names")
    return dict(mapping), tuple(ignore)


def _protocol_schema(protocol: str) -> tuple[tuple[str, ...], tuple[str, ...], dict, float, int, dict]:
    if protocol not in gloves.NAMES:
        raise JaxgloveError(f"unknown protocol '{protocol}' (choose from {', '.join(gloves.NAMES)})")
    g = gloves.get(protocol)
    return g.inputs, g.targets, dict(g.units), g.rate_hz, g.window, gloves.plain(g.objects)


def _parse_numeric(name: str, column: str, cells: list[str], lines: np.ndarray) -> np.ndarray:
    try:
        arr = np.array(cells, dtype=np.float64)
    except ValueError:
        for i, c in enumerate(cells):
            try:
                float(c)
            except ValueError:
                what = "empty cell" if not c.strip() else f"not a number: {c!r}"
                raise JaxgloveError(f"{name}: row {lines[i]}, column '{column}': {what}") from None
        raise  # pragma: no cover
    bad = ~np.isfinite(arr)
    if column != "time":
        with np.errstate(over="ignore"):
            bad |= ~np.isfinite(arr.astype(np.float32))
    if bad.any():
        i = int(np.argmax(bad))
        what = "NaN" if math.isnan(arr[i]) else ("infinite" if math.isinf(arr[i]) else "out of float32 range")
        raise JaxgloveError(f"{name}: row {lines[i]}, column '{column}': {what} ({cells[i].strip()!r})")
    return arr


def _read_file(
    path: Path,
    allowed: Sequence[str],
    required: Sequence[str],
    mapping: Mapping[str, str],
    ignore: Iterable[str],
    numeric: Iterable[str],
) -> tuple[dict, np.ndarray]:
    """Reads one file: canonical column -> its cells (float64 array for ``numeric`` columns, else a
    list of str), and each data row's line number (header = 1)."""
    numeric = set(numeric)
    name = str(path)
    ignore = set(ignore)
    try:
        f = open(path, newline="", encoding="utf-8-sig")
    except OSError as err:
        raise JaxgloveError(f"{name}: cannot read: {err.strerror}") from None
    with f:
        reader = csv.reader(f)
        try:
            header = next(reader, None)
            while header is not None and not any(c.strip() for c in header):
                header = next(reader, None)
            if header is None:
                raise JaxgloveError(f"{name}: empty file (no header, no rows)")
            header_line = reader.line_num
            cols: list[str | None] = []
            seen: dict[str, str] = {}
            for raw in header:
                user = raw.strip()
                if user in ignore:
                    cols.append(None)
                    continue
                canon = mapping.get(user, user)
                if canon not in allowed:
                    hint = f" (mapped from '{user}')" if canon != user else ""
                    raise JaxgloveError(
                        f"{name}: row {header_line}, column '{canon}'{hint}: unknown column; expected "
                        f"{', '.join(allowed)} (rename with --columns MAP.toml or drop it with ignore)"
                    )
                if canon in seen:
                    raise JaxgloveError(
                        f"{name}: row {header_line}, column '{canon}': duplicate column ('{seen[canon]}' and '{user}')"
                    )
                seen[canon] = user
                cols.append(canon)
            missing = [c for c in required if c not in seen]
            if missing:
                raise JaxgloveError(
                    f"{name}: row {header_line}, column '{missing[0]}': missing column"
                    + (f" (also missing: {', '.join(missing[1:])})" if len(missing) > 1 else "")
                )
            cells: dict[str, list] = {c: [] for c in seen}
            keep = [(j, c) for j, c in enumerate(cols) if c is not None]
            lines: list[int] = []
            flushed = 0

            def flush():
                # Parse the pending numeric cells into float64 blocks (bounded memory for big logs).
                nonlocal flushed
                block_lines = np.array(lines[flushed:], np.int64)
                for c in seen:
                    if c in numeric and len(cells[c]) and isinstance(cells[c][-1], str):
                        k = len(cells[c]) - (len(lines) - flushed)
                        arr = _parse_numeric(name, c, cells[c][k:], block_lines)
                        del cells[c][k:]
                        cells[c].append(arr)
                flushed = len(lines)

            for row in reader:
                if not row or not any(c.strip() for c in row):
                    continue  # blank lines (e.g. a trailing newline)
                if len(row) != len(header):
                    raise JaxgloveError(
                        f"{name}: row {reader.line_num}: {len(row)} cells, the header has {len(header)}"
                    )
                for j, c in keep:
                    cells[c].append(row[j])
                lines.append(reader.line_num)
                if len(lines) - flushed >= _BLOCK:
                    flush()
            if len(lines) > flushed:
                flush()
        except csv.Error as err:
            raise JaxgloveError(f"{name}: row {reader.line_num}: malformed CSV: {err}") from None
        except UnicodeDecodeError:
            raise JaxgloveError(f"{name}: not a UTF-8 text file") from None
    if not lines:
        raise JaxgloveError(f"{name}: empty file (a header but no data rows)")
    for c in seen:
        if c in numeric:
            cells[c] = np.concatenate(cells[c])
    return cells, np.array(lines, np.int64)


def import_csv(
    paths: Sequence[str | os.PathLike],
    protocol: str,
    rate_hz: float | None = None,
    column_map: Mapping[str, str] | None = None,
    ignore: Iterable[str] = (),
    window: int | None = None,
) -> Dataset:
    """Reads CSV logs in the schema of this module into a ``Dataset`` (checks everything first).

    Args:
      paths: one or more CSV files; their trials are concatenated in the order given.
      protocol: ``sata``, ``bt`` or ``sgpn``: which channels are expected.
      rate_hz: sampling rate (Hz); default the protocol's (100, 80, 20 Hz).
      column_map: user column name -> canonical name (see ``read_column_map``).
      ignore: user column names to drop.
      window: minimum trial length in samples; default the protocol's window ``T`` (40, 40, 1).

    Returns:
      The dataset, with ``meta = {"source": "imported", "files": [...], "objects": {...}}``.

    Raises:
      JaxgloveError: naming the file, row and column of the first problem found.
    """
    inputs, targets, units, default_rate, default_win, known_objects = _protocol_schema(protocol)
    rate = default_rate if rate_hz is None else float(rate_hz)
    if not math.isfinite(rate) or rate <= 0:
        raise JaxgloveError(f"--rate must be a positive number of Hz, got {rate_hz}")
    win = default_win if window is None else int(window)
    if win < 1:
        raise JaxgloveError(f"--window must be >= 1, got {window}")
    if not paths:
        raise JaxgloveError("no CSV files given")
    rate_src = f"--rate {rate:g} Hz" if rate_hz is not None else f"the {protocol} rate {rate:g} Hz (set --rate)"
    win_src = "--window" if window is not None else f"the {protocol} window; set --window"
    channels = inputs + targets
    allowed = META_COLUMNS + channels
    required = REQUIRED_META + channels
    mapping = dict(column_map or {})
    dt0 = 1.0 / rate

    xs, ys, times, trials, files = [], [], [], [], []
    for p in paths:
        path = Path(p)
        name = str(path)
        cells, lines = _read_file(path, allowed, required, mapping, ignore, ("time",) + channels)
        n = len(cells["trial"])
        labels = [c.strip() for c in cells["trial"]]
        for i, lab in enumerate(labels):
            if not lab:
                raise JaxgloveError(f"{name}: row {lines[i]}, column 'trial': empty cell")
        objects = [c.strip() for c in cells["object"]] if "object" in cells else [path.stem] * n
        splits = [c.strip() or DEFAULT_SPLIT for c in cells["split"]] if "split" in cells else [DEFAULT_SPLIT] * n
        t_all = cells["time"]
        vals = {c: cells[c] for c in channels}

        # Contiguous runs of one trial label.
        starts = [0] + [i for i in range(1, n) if labels[i] != labels[i - 1]]
        bounds = starts + [n]
        seen_labels: dict[str, int] = {}
        for a in starts:
            lab = labels[a]
            if lab in seen_labels:
                raise JaxgloveError(
                    f"{name}: row {lines[a]}, column 'trial': trial '{lab}' continues after other "
                    f"trials (it started at row {seen_labels[lab]}); a trial's rows must be contiguous"
                )
            seen_labels[lab] = int(lines[a])
        for a, b in zip(bounds[:-1], bounds[1:]):
            lab = labels[a]
            for col, per_row in (("object", objects), ("split", splits)):
                if col == "object" and "object" not in cells:
                    continue
                for i in range(a, b):
                    if not per_row[i]:
                        raise JaxgloveError(f"{name}: row {lines[i]}, column '{col}': empty cell")
                    if per_row[i] != per_row[a]:
                        raise JaxgloveError(
                            f"{name}: row {lines[i]}, column '{col}': '{per_row[i]}' differs from "
                            f"'{per_row[a]}' earlier in trial '{lab}' ({col} must be constant within a trial)"
                        )
            if splits[a] not in SPLITS:
                raise JaxgloveError(
                    f"{name}: row {lines[a]}, column 'split': unknown split '{splits[a]}' "
                    f"(expected one of {', '.join(SPLITS)})"
                )
            t = t_all[a:b]
            dt = np.diff(t)
            if (dt < 0).any():
                i = a + 1 + int(np.argmax(dt < 0))
                raise JaxgloveError(
                    f"{name}: row {lines[i]}, column 'time': time goes backwards within trial '{lab}' "
                    f"({t_all[i - 1]!r} -> {t_all[i]!r} s)"
                )
            if (dt == 0).any():
                i = a + 1 + int(np.argmax(dt == 0))
                raise JaxgloveError(
                    f"{name}: row {lines[i]}, column 'time': time repeats within trial '{lab}' ({t_all[i]!r} s)"
                )
            off = np.abs(dt - dt0) > STEP_TOLERANCE * dt0
            if off.any():
                i = a + 1 + int(np.argmax(off))
                raise JaxgloveError(
                    f"{name}: row {lines[i]}, column 'time': step of {dt[i - a - 1]:.6g} s disagrees with "
                    f"{rate_src} (expected {dt0:.6g} s +- {STEP_TOLERANCE:.0%})"
                )
            if b - a >= 2:
                mean_dt = (t[-1] - t[0]) / (b - a - 1)
                if abs(mean_dt - dt0) > RATE_TOLERANCE * dt0:
                    raise JaxgloveError(
                        f"{name}: row {lines[a]}, column 'time': trial '{lab}' is sampled at "
                        f"{1.0 / mean_dt:.6g} Hz, which disagrees with {rate_src} (tolerance {RATE_TOLERANCE:.0%})"
                    )
            if b - a < win:
                raise JaxgloveError(
                    f"{name}: row {lines[a]}, column 'trial': trial '{lab}' has {b - a} samples, fewer than "
                    f"the window of {win} ({win_src})"
                )
            meta: dict = {"file": path.name, "trial_label": lab}
            if "stiffness" in targets:
                meta["stiffness"] = float(np.float32(vals["stiffness"][a]))
            trials.append(Trial(objects[a], splits[a], meta))
            times.append(t - t[0])
        xs.append(np.stack([vals[c] for c in inputs], axis=1).astype(np.float32))
        ys.append(np.stack([vals[c] for c in targets], axis=1).astype(np.float32))
        files.append(name)
        del cells

    lengths = np.array([len(t) for t in times], np.int64)
    objects_meta: dict = {}
    for tr in trials:
        if tr.object not in objects_meta:
            objects_meta[tr.object] = dict(known_objects.get(tr.object, {}))
    return Dataset(
        protocol=protocol,
        rate_hz=rate,
        input_names=inputs,
        target_names=targets,
        units={c: units.get(c, "") for c in channels},
        x=np.concatenate(xs, axis=0),
        y=np.concatenate(ys, axis=0),
        time=np.concatenate(times).astype(np.float64),
        offsets=np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
        trials=tuple(trials),
        meta={"source": "imported", "files": files, "objects": objects_meta},
    )


__all__ = ["RATE_TOLERANCE", "STEP_TOLERANCE", "columns", "export_csv", "import_csv", "read_column_map"]
