"""The `pipeline` command itself: help for users, and a command that does not load fails loudly."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.cli.main import COMMANDS, main

ROOT = Path(__file__).resolve().parents[1]


def test_help_speaks_to_users(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "photon trap" in out and "3D print" in out
    assert "pipeline run designs/" in out          # where to start
    for name in COMMANDS:
        assert f"\n    {name} " in out
    for code in ("0 ", "1 ", "2 ", "3 ", "4 ", "130"):
        assert f"\n  {code}" in out                # every exit code, documented
    assert "entry point" not in out and "subcommands" not in out   # no developer notes


def test_every_command_has_help_that_says_what_it_does(capsys):
    for name in COMMANDS:
        assert main([name, "--help"]) == 0
        out = capsys.readouterr().out
        assert out.startswith(f"usage: pipeline {name}")
        assert COMMANDS[name][1] in out


def test_no_command_is_a_usage_error(capsys):
    assert main([]) == 2
    assert "usage: pipeline" in capsys.readouterr().err


def _copy_of_the_package(tmp_path) -> Path:
    root = tmp_path / "site"
    shutil.copytree(ROOT / "pipeline", root / "pipeline", ignore=shutil.ignore_patterns("__pycache__"))
    return root


def _pipeline(root: Path, *args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pipeline", *args], cwd=root, capture_output=True, text=True,
                          env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"}, timeout=120)


@pytest.mark.parametrize("damage", ["deleted", "syntax error", "import error"])
def test_a_command_that_does_not_load_fails_every_invocation(tmp_path, damage):
    root = _copy_of_the_package(tmp_path)
    check = root / "pipeline" / "cli" / "check.py"
    if damage == "deleted":
        check.unlink()
    elif damage == "syntax error":
        check.write_text(check.read_text() + "\ndef broken(:\n")
    else:
        check.write_text("import pipeline.no_such_module\n" + check.read_text())
    for args in (["check"], ["--help"], ["trace", "--help"]):
        p = _pipeline(root, *args)
        assert p.returncode == 4, (args, p.stdout, p.stderr)
        lines = p.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
        assert "command 'check' does not load" in lines[0] and "installation is broken" in lines[0]
    assert "check" not in p.stdout


def test_an_intact_copy_loads(tmp_path):
    p = _pipeline(_copy_of_the_package(tmp_path), "--help")
    assert p.returncode == 0 and "check" in p.stdout


def test_ci_runs_check_unconditionally():
    ci = (ROOT / ".ci" / "run").read_text()
    lines = [line.strip() for line in ci.splitlines() if line.strip() and not line.strip().startswith("#")]
    assert "pipeline check" in lines                 # its own line: not behind an `if`
    assert not any(line.startswith("if") and "check" in line for line in lines)


def test_a_malformed_source_date_epoch_is_one_line_before_anything_runs(tmp_path):
    # numpy's f2py, which scipy imports, reads the variable with int(): without the CLI's own
    # check first, `pipeline shape` ended in its traceback
    import os

    out = tmp_path / "part"
    r = subprocess.run([sys.executable, "-m", "pipeline", "shape", str(ROOT / "designs" / "antenna.toml"),
                        "--surface", str(ROOT / "designs" / "antenna" / "surface.npz"), "--out", str(out)],
                       capture_output=True, text=True, env=dict(os.environ, SOURCE_DATE_EPOCH="yesterday"))
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "pipeline: environment: SOURCE_DATE_EPOCH: must be whole seconds since 1970-01-01 UTC, got 'yesterday'"]
    assert not out.exists()
