"""CSV export and schema-checked import: round trip, and one clear line for every bad input."""

import csv
import io

import numpy as np
import pytest

from jaxglove.cli import main
from jaxglove.data import csvio, load, save
from jaxglove.errors import JaxgloveError


def _export(ds, tmp_path, name="d.csv"):
    d = tmp_path / "ds"
    save(ds, d)
    f = tmp_path / name
    assert main(["data", "export", str(d), "--out", str(f)]) == 0
    return f


def _assert_same(a, b, stiffness=False):
    assert a.protocol == b.protocol and a.rate_hz == b.rate_hz
    assert a.input_names == b.input_names and a.target_names == b.target_names
    for k in ("x", "y", "time", "offsets"):
        got, want = getattr(a, k), getattr(b, k)
        assert got.dtype == want.dtype, k
        np.testing.assert_array_equal(got, want, err_msg=k)
    assert [(t.object, t.split) for t in a.trials] == [(t.object, t.split) for t in b.trials]
    if stiffness:
        assert [t.meta["stiffness"] for t in a.trials] == [t.meta["stiffness"] for t in b.trials]


@pytest.mark.parametrize("protocol", ["sata", "bt"])
def test_round_trip_through_cli_is_exact(protocol, make_dataset, tmp_path):
    ds = make_dataset(protocol, lengths=(45, 50, 41, 40, 42))
    f = _export(ds, tmp_path)
    header = f.read_text().splitlines()[0].split(",")
    assert header == ["trial", "object", "split", "time", *ds.input_names, *ds.target_names]
    out = tmp_path / "back"
    assert main(["data", "import", str(f), "--protocol", protocol, "--out", str(out)]) == 0
    back = load(out)
    _assert_same(back, ds, stiffness=(protocol == "sata"))
    assert back.meta["source"] == "imported"
    assert back.units == ds.units
    # A second round trip writes the same CSV bytes.
    f2 = tmp_path / "again.csv"
    assert main(["data", "export", str(out), "--out", str(f2)]) == 0
    assert f2.read_bytes() == f.read_bytes()


def test_round_trip_keeps_float32_extremes(sata_small, tmp_path):
    x = sata_small.x.copy()
    x[0, 0] = np.float32(1.0) + np.finfo(np.float32).eps
    x[1, 1] = np.finfo(np.float32).tiny
    x[2, 2] = np.finfo(np.float32).max
    x[3, 3] = np.float32(-1e-30)
    import dataclasses

    ds = dataclasses.replace(sata_small, x=x)
    f = tmp_path / "e.csv"
    csvio.export_csv(ds, f)
    back = csvio.import_csv([f], "sata")
    np.testing.assert_array_equal(back.x, x)


def test_optional_columns_and_several_files(sata_small, tmp_path):
    f = _export(sata_small, tmp_path)
    rows = list(csv.reader(io.StringIO(f.read_text())))
    head = rows[0]
    keep = [j for j, c in enumerate(head) if c not in ("object", "split")]
    body = [[r[j] for j in keep] for r in rows]
    a, b = tmp_path / "O4.csv", tmp_path / "O5.csv"
    for p in (a, b):
        with open(p, "w", newline="") as fh:
            csv.writer(fh).writerows(body)
    ds = csvio.import_csv([a, b], "sata")
    assert ds.num_trials == 2 * sata_small.num_trials  # trial labels are per file
    assert [t.object for t in ds.trials] == ["O4"] * 3 + ["O5"] * 3
    assert {t.split for t in ds.trials} == {"train"}
    np.testing.assert_array_equal(ds.x[: sata_small.x.shape[0]], sata_small.x)


def test_column_map_renames_and_ignores(sata_small, tmp_path):
    f = _export(sata_small, tmp_path)
    text = f.read_text().splitlines()
    head = text[0].replace("flex_tension", "Flex tension (N)").replace(",time,", ",t_s,")
    lines = [head + ",comment"] + [ln + ",hello" for ln in text[1:]]
    g = tmp_path / "renamed.csv"
    g.write_text("\n".join(lines) + "\n")
    m = tmp_path / "map.toml"
    m.write_text('ignore = ["comment"]\n[columns]\n"Flex tension (N)" = "flex_tension"\nt_s = "time"\n')
    out = tmp_path / "mapped"
    assert main(["data", "import", str(g), "--protocol", "sata", "--out", str(out), "--columns", str(m)]) == 0
    _assert_same(load(out), sata_small, stiffness=True)


# ---------------------------------------------------------------- bad inputs, through the CLI


def _lines(f):
    return f.read_text().splitlines()


def _set_cell(lines, row, column, value):
    """row: 1-based line of the file (header = 1)."""
    head = lines[0].split(",")
    cells = lines[row - 1].split(",")
    cells[head.index(column)] = value
    lines[row - 1] = ",".join(cells)
    return lines


def _drop_column(lines, column):
    j = lines[0].split(",").index(column)
    return [",".join(c for k, c in enumerate(ln.split(",")) if k != j) for ln in lines]


def _time_at(lines, row):
    return float(lines[row - 1].split(",")[3])


BAD = {
    # name: (mutation(lines) -> lines, extra CLI args, strings the one error line must contain)
    "missing_column": (lambda L: _drop_column(L, "current"), [], ["'current'", "missing"]),
    "unknown_column": (
        lambda L: [L[0] + ",bogus"] + [ln + ",1" for ln in L[1:]],
        [],
        ["'bogus'", "unknown column", "row 1"],
    ),
    "nan": (lambda L: _set_cell(L, 7, "encoder", "nan"), [], ["row 7", "'encoder'", "NaN"]),
    "inf": (lambda L: _set_cell(L, 9, "force", "-inf"), [], ["row 9", "'force'", "infinite"]),
    "float32_overflow": (lambda L: _set_cell(L, 9, "current", "1e39"), [], ["row 9", "'current'", "float32"]),
    "non_numeric": (lambda L: _set_cell(L, 12, "flex_tension", "abc"), [], ["row 12", "'flex_tension'", "'abc'"]),
    "empty_cell": (lambda L: _set_cell(L, 13, "current", ""), [], ["row 13", "'current'", "empty"]),
    "time_backwards": (
        lambda L: _set_cell(L, 20, "time", repr(_time_at(L, 19) - 0.001)),
        [],
        ["row 20", "'time'", "backwards"],
    ),
    "time_repeats": (lambda L: _set_cell(L, 20, "time", repr(_time_at(L, 19))), [], ["row 20", "'time'", "repeats"]),
    "time_gap": (lambda L: _set_cell(L, 20, "time", repr(_time_at(L, 19) + 0.018)), [], ["row 20", "'time'", "step"]),
    "rate_disagrees": (lambda L: L, ["--rate", "40"], ["row 3", "'time'", "--rate 40"]),
    "mean_rate_disagrees": (
        # every step 3 % longer: within the per-step tolerance, outside the mean tolerance
        lambda L: [L[0]] + [_set_cell([L[0], ln], 2, "time", repr(_time_at([L[0], ln], 2) * 1.03))[1] for ln in L[1:]],
        [],
        ["row 2", "'time'", "Hz"],
    ),
    "short_trial": (lambda L: L, ["--window", "46"], ["row 2", "'trial'", "45 samples", "window of 46"]),
    "unknown_split": (
        lambda L: [ln.replace(",test,", ",testing,") for ln in L],
        [],
        ["row 47", "'split'", "testing"],
    ),
    "object_changes": (lambda L: _set_cell(L, 30, "object", "O2"), [], ["row 30", "'object'", "constant"]),
    "trial_not_contiguous": (lambda L: _set_cell(L, 30, "trial", "1"), [], ["'trial'", "contiguous"]),
    "ragged_row": (lambda L: L[:10] + [L[10] + ",3"] + L[11:], [], ["row 11", "cells"]),
    "header_only": (lambda L: L[:1], [], ["empty file"]),
    "empty_file": (lambda L: [], [], ["empty file"]),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_is_one_line_and_writes_nothing(case, sata_small, tmp_path, capsys):
    mutate, extra, must = BAD[case]
    f = _export(sata_small, tmp_path)
    lines = mutate(_lines(f))
    bad = tmp_path / f"bad_{case}.csv"
    bad.write_text("\n".join(lines) + ("\n" if lines else ""))
    out = tmp_path / "out"
    capsys.readouterr()
    rc = main(["data", "import", str(bad), "--protocol", "sata", "--out", str(out), *extra])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.endswith("\n") and err.count("\n") == 1, err
    assert err.startswith("jaxglove: error: ") and str(bad) in err, err
    for s in must:
        assert s in err, (s, err)
    assert "Traceback" not in err
    assert not out.exists()
    assert not any(p.name.startswith(".out") for p in tmp_path.iterdir())


def test_valid_file_passes_the_same_checks(sata_small, tmp_path):
    # The mutations above are what fails: the unmutated export imports fine with the same arguments.
    f = _export(sata_small, tmp_path)
    assert csvio.import_csv([f], "sata", window=41).num_trials == 3
    assert csvio.import_csv([f], "sata", rate_hz=100.0).num_trials == 3
    with pytest.raises(JaxgloveError, match="window of 46"):
        csvio.import_csv([f], "sata", window=46)


def test_existing_output_directory_is_refused(sata_small, tmp_path, capsys):
    f = _export(sata_small, tmp_path)
    out = tmp_path / "full"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    capsys.readouterr()
    assert main(["data", "import", str(f), "--protocol", "sata", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(out) in err and "not empty" in err
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]
    # An existing empty directory is fine.
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["data", "import", str(f), "--protocol", "sata", "--out", str(empty)]) == 0
    assert (empty / "dataset.json").is_file()


def test_bad_column_map_and_missing_file(sata_small, tmp_path, capsys):
    f = _export(sata_small, tmp_path)
    m = tmp_path / "map.toml"
    m.write_text('[columns]\nflex = "flex_tensions"\n')
    text = f.read_text().replace("flex_tension", "flex", 1)
    g = tmp_path / "g.csv"
    g.write_text(text)
    capsys.readouterr()
    assert (
        main(["data", "import", str(g), "--protocol", "sata", "--out", str(tmp_path / "o"), "--columns", str(m)]) == 2
    )
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "'flex_tensions'" in err and "mapped from 'flex'" in err and str(g) in err
    m.write_text("[columns\n")
    assert (
        main(["data", "import", str(f), "--protocol", "sata", "--out", str(tmp_path / "o"), "--columns", str(m)]) == 2
    )
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(m) in err and "TOML" in err
    assert main(["data", "import", str(tmp_path / "nope.csv"), "--protocol", "sata", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "nope.csv" in err
    assert main(["data", "import", str(f), "--protocol", "sgpx", "--out", str(tmp_path / "o")]) == 2
    assert "sgpx" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_export_refuses_existing_file_unless_forced(sata_small, tmp_path, capsys):
    f = _export(sata_small, tmp_path)
    before = f.read_bytes()
    d = tmp_path / "ds"
    capsys.readouterr()
    assert main(["data", "export", str(d), "--out", str(f)]) == 2
    assert "exists" in capsys.readouterr().err
    assert main(["data", "export", str(d), "--out", str(f), "--force"]) == 0
    assert f.read_bytes() == before


def test_info_summarises(sata_small, tmp_path, capsys):
    d = tmp_path / "ds"
    save(sata_small, d)
    capsys.readouterr()
    assert main(["data", "info", str(d)]) == 0
    out = capsys.readouterr().out
    assert "sata, 3 trials" in out and "letter_cup" in out and "flex_tension" in out


def test_parsing_in_blocks_keeps_rows_and_errors(sata_small, tmp_path, monkeypatch):
    monkeypatch.setattr(csvio, "_BLOCK", 7)  # many blocks, the last one partial
    f = _export(sata_small, tmp_path)
    back = csvio.import_csv([f], "sata")
    np.testing.assert_array_equal(back.x, sata_small.x)
    np.testing.assert_array_equal(back.time, sata_small.time)
    lines = _set_cell(_lines(f), 100, "d_current", "x1")
    g = tmp_path / "g.csv"
    g.write_text("\n".join(lines) + "\n")
    with pytest.raises(JaxgloveError, match=r"row 100, column 'd_current': not a number: 'x1'"):
        csvio.import_csv([g], "sata")


def test_outputs_get_ordinary_permissions(sata_small, tmp_path):
    import os
    import stat

    mask = os.umask(0o022)
    try:
        d = save(sata_small, tmp_path / "perm")
        f = csvio.export_csv(sata_small, tmp_path / "perm.csv")
    finally:
        os.umask(mask)
    assert stat.S_IMODE(d.stat().st_mode) == 0o755
    assert stat.S_IMODE(f.stat().st_mode) == 0o644
