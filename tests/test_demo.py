"""``jaxglove demo``: registered with light imports, prints one row per estimator, errors are user errors."""

import subprocess
import sys

import pytest

from jaxglove.cli import build_parser, main


def test_demo_registered_with_light_imports():
    args = build_parser().parse_args(["demo", "--quick"])
    assert args.quick and args.batch == 32 and args.func.__name__ == "run"
    code = "import sys, jaxglove.cli.demo; print(sorted(m for m in ('jax', 'numpy', 'torch') if m in sys.modules))"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[]"


def test_demo_quick_prints_table(capsys):
    assert main(["demo", "--quick", "--batch", "4", "--repeats", "1", "--models", "sata_lstm,lr,rf"]) == 0
    out = capsys.readouterr().out
    rows = {
        line.split()[0]: line.split()
        for line in out.splitlines()[3:]
        if line and line.split()[0] in ("sata_lstm", "lr", "rf")
    }
    assert set(rows) == {"sata_lstm", "lr", "rf"}, out
    assert rows["sata_lstm"][2:4] == ["4x7", "4x2"] and rows["lr"][2:4] == ["4x7", "4x1"]
    assert rows["lr"][1] == "29" and rows["rf"][2] == "nodes" and rows["rf"][4] == "4x1"
    for row in rows.values():
        assert float(row[-1]) > 0 and float(row[-2]) >= 0


@pytest.mark.parametrize("argv", [["demo", "--models", "lstm,nope"], ["demo", "--batch", "0"]])
def test_demo_user_errors(argv, capsys):
    assert main(argv) == 2
    assert "jaxglove: error: demo:" in capsys.readouterr().err
