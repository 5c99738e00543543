"""The prose files describe the project, and the commands they show parse.

README.md, CHANGELOG.md, benchmarks/RESULTS.md and docs/*.md speak of the library in its own terms:
no words of how it was developed (sessions, helpers, engineers, briefs, issue numbers) and no paths
of a development machine. Every ``jaxglove`` command line in their fenced code blocks is parsed by
the real command-line parser, so a renamed or removed option fails here.
"""

import contextlib
import io
import re
import shlex
from pathlib import Path

import pytest

from jaxglove.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
PROSE = sorted(
    [ROOT / "README.md", ROOT / "CHANGELOG.md", ROOT / "benchmarks" / "RESULTS.md", *(ROOT / "docs").glob("*.md")]
)
BANNED = {
    "session": re.compile(r"\bsessions?\b", re.I),
    "helper": re.compile(r"\bhelpers?\b", re.I),
    "engineer": re.compile(r"\bengineers?\b", re.I),
    "the brief": re.compile(r"\b(the|a|this) brief\b", re.I),
    "issue number": re.compile(r"\bissues?\s*#?\s*\d+", re.I),
    "#N": re.compile(r"(?<![\w&/])#\d+\b"),
    "/work/": re.compile(r"/work/"),
}
# Placeholders of the usage lines, replaced by a value of the option's type.
PLACEHOLDERS = {"N": "3", "K": "2", "T": "40", "S": "0", "I": "0", "Y": "0.5", "LR": "0.001"}


def test_prose_files_exist():
    names = {p.relative_to(ROOT).as_posix() for p in PROSE}
    assert {"README.md", "CHANGELOG.md", "benchmarks/RESULTS.md", "docs/train.md"} <= names


@pytest.mark.parametrize("path", PROSE, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_prose_speaks_of_the_project(path):
    hits = [
        f"{path.name}:{n}: {what}: {line.strip()[:100]}"
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
        for what, pat in BANNED.items()
        if pat.search(line)
    ]
    assert not hits, "\n".join(hits)


def shown_commands(text: str) -> list[str]:
    """``jaxglove`` command lines of the fenced code blocks, one per alternative of a usage line."""
    lines, fenced, cont = [], False, False
    for raw in text.splitlines():
        if raw.lstrip().startswith("```"):
            fenced, cont = not fenced, False
            continue
        if not fenced:
            continue
        line = re.split(r"\s#\s|\s{2,}#", raw)[0].strip()
        line = line.split("&& ", 1)[1] if line.startswith("pip install") and "&& jaxglove" in line else line
        if cont and raw[:1].isspace() and line.startswith("["):  # a wrapped usage line
            lines[-1] += " " + line
        elif line.startswith("jaxglove "):
            lines.append(line[len("jaxglove ") :])
        cont = line.startswith(("jaxglove ", "[")) and bool(lines)
    return [alt.strip() for line in lines for alt in line.split(" | ")]


def normalise(cmd: str) -> list[str]:
    """A usage line as argv: optional parts kept, the first of each choice, placeholders typed."""
    cmd = cmd.replace("[", " ").replace("]", " ").replace("...", " ")
    cmd = re.sub(r"\{([^,}]+)[^}]*\}", r"\1", cmd)
    argv = []
    for tok in shlex.split(cmd):
        tok = tok.split("|")[0] if "|" in tok and not tok.startswith("-") else tok
        argv.append(PLACEHOLDERS.get(tok, tok))
    return argv


def test_normalise_usage_line():
    assert normalise("sysid DIR --fit mu [--method lm|gn|adam] [--trials N] ...") == [
        "sysid",
        "DIR",
        "--fit",
        "mu",
        "--method",
        "lm",
        "--trials",
        "3",
    ]
    assert normalise("reproduce {sata,bt,sgpn} --out DIR") == ["reproduce", "sata", "--out", "DIR"]


def test_shown_commands_finds_usage_lines():
    text = "```\njaxglove latency RUN --json | export RUN --out F   # two\n```\n`jaxglove inline` only\n"
    assert shown_commands(text) == ["latency RUN --json", "export RUN --out F"]
    wrapped = "```\njaxglove sysid DIR --fit mu\n        [--trials N]\n[--x]\n```\n"
    assert shown_commands(wrapped) == ["sysid DIR --fit mu [--trials N]"]


@pytest.mark.parametrize("path", PROSE, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_shown_commands_parse(path):
    parser = build_parser()
    bad = []
    for cmd in shown_commands(path.read_text(encoding="utf-8")):
        err = io.StringIO()
        try:
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                parser.parse_args(normalise(cmd))
        except SystemExit as exc:
            if exc.code:
                bad.append(f"jaxglove {cmd}\n    {err.getvalue().strip().splitlines()[-1]}")
    assert not bad, f"{path.name}: commands the CLI does not accept:\n" + "\n".join(bad)
