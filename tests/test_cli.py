import importlib.util
import re
import subprocess
import sys

import pytest

from jaxglove import __version__
from jaxglove.cli import COMMANDS, main


def test_help_lists_commands(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    listed = out[out.index("COMMAND") :]
    names = [n for n in COMMANDS if importlib.util.find_spec(f"jaxglove.cli.{n}") is not None]
    assert {"simulate", "train", "reproduce", "control"} <= set(names)
    for name in names:
        assert re.search(rf"^ {{4}}{name}(\s|$)", listed, re.M), f"'{name}' is not listed in --help"
    # and every command parses its own --help
    for name in names:
        with pytest.raises(SystemExit) as exit_:
            main([name, "--help"])
        assert exit_.value.code == 0, name
        assert f"usage: jaxglove {name}" in capsys.readouterr().out, name


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.strip() == f"jaxglove {__version__}"


def test_console_script_help_runs():
    res = subprocess.run([sys.executable, "-m", "jaxglove", "--help"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "usage: jaxglove" in res.stdout
