import subprocess
import sys

from jaxglove.cli import main


def test_help_lists_commands(capsys):
    try:
        main(["--help"])
    except SystemExit as e:
        assert e.code == 0
    out = capsys.readouterr().out
    assert "jaxglove" in out and "COMMAND" in out


def test_console_script_help_runs():
    res = subprocess.run([sys.executable, "-m", "jaxglove", "--help"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "usage: jaxglove" in res.stdout
