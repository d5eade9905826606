"""The command line as a newcomer meets it: ``rig --version``, the commands in the order of use,
a description for every command, help texts without raw markup, and ``rig run --help`` saying
where the live view goes."""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import pytest

import rig
import sim.cli
from rig.cli import COMMANDS, build_parser, main

ROOT = Path(__file__).resolve().parents[1]
# RST roles and literals, rich markup, argparse %-escapes left over, Markdown emphasis
MARKUP = re.compile(r"``|:(func|class|mod|meth|data):|\[/?(bold|red|green|dim|italic)[^\]]*\]"
                    r"|%\(|%%|\*\*")


def _subparsers(p: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for a in p._actions:
        if isinstance(a, argparse._SubParsersAction):
            return dict(a.choices)
    return {}


def _every_parser() -> dict[str, argparse.ArgumentParser]:
    top = build_parser()
    out = {"rig": top}
    for name, p in _subparsers(top).items():
        out[f"rig {name}"] = p
        for sub, q in _subparsers(p).items():
            out[f"rig {name} {sub}"] = q
    return out


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"rig {rig.__version__}"
    assert rig.__version__ == version("rig")  # one version: the package's and pyproject's


def test_commands_are_listed_in_the_order_of_use() -> None:
    assert list(_subparsers(build_parser())) == ["run", "export", "fit", "predict", "report",
                                                  "diagnose", "sim"]
    assert COMMANDS[-1] is sim.cli  # registered by a plain import, seen by lint-imports
    text = build_parser().format_help()
    where = [text.index(f"\n    {c} ") for c in ("run", "export", "fit", "predict", "report",
                                                   "diagnose", "sim")]
    assert where == sorted(where)
    assert "--version" in text


def test_every_command_has_a_description_and_no_raw_markup() -> None:
    parsers = _every_parser()
    assert set(parsers) >= {"rig run", "rig sim", "rig sim record", "rig sim serve"}
    for name, p in parsers.items():
        assert p.description and len(p.description) > 40, name
        text = p.format_help()
        bad = MARKUP.search(text)
        assert bad is None, (name, bad.group(0) if bad else "")
    sim = " ".join(parsers["rig sim"].format_help().split())
    assert "'rig sim record' writes a campaign straight from the physics plant" in sim
    assert "record" in sim and "serve" in sim
    rec = " ".join(parsers["rig sim record"].format_help().split())
    assert "numbered from 1 in run order" in rec


def test_run_help_says_where_the_live_view_goes() -> None:
    text = " ".join(_every_parser()["rig run"].format_help().split())
    assert "the live view is drawn on stderr" in text
    assert ("When stderr is not a terminal (redirected to a file or a pipe) it gives way, "
            "without a warning, to plain lines on stdout") in text
    assert "redirecting stdout alone (rig run ... > out.txt) keeps the live view" in text
    assert ("--plain one plain line per event on stdout instead of the live view on stderr "
            "(headless runs; the default when stderr is not a terminal)") in text


def test_the_console_script_prints_the_version() -> None:
    done = subprocess.run([sys.executable, "-m", "rig", "--version"], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and done.stdout.strip() == f"rig {rig.__version__}"


def test_export_help_names_what_reads_its_files() -> None:
    text = " ".join(_every_parser()["rig export"].format_help().split())
    assert "pandas.read_csv(path, comment='#')" in text
    assert "cycle_start and cycle_end are 0-based sample indices" in text
    assert "numbered from 1 in run order, as 'rig sim record' numbers them" in text
