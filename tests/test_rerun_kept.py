"""A re-run of `frfid fit` / `frfid tune` that computes the same numbers says it kept the file.

``update_file(..., keep_unchanged=True)`` leaves the file untouched when the new group
equals the old one (tests/test_update_unchanged.py); the CLI used to print "wrote ...
(replaced the earlier /fit)" all the same. The truth checked here is the file itself:
its identity (device, inode, modification time) is unchanged exactly when the CLI says
"kept", and changes when the settings change the numbers.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from typer.testing import CliRunner

from frfid.fileformat import file_version
from frfid.workflow import FitOptions, TuneOptions, run_fit, run_tune
from frfid_cli.app import app

runner = CliRunner()


def _run(*args: str) -> str:
    """The command's output without any whitespace (the console wraps long lines anywhere,
    inside a long path too)."""
    out = runner.invoke(app, list(args))
    assert out.exit_code == 0, out.output
    return _squash(out.output)


def _squash(text: str) -> str:
    return "".join(text.split())


def test_fit_rerun_with_the_same_numbers_keeps_the_file(slave_h5, tmp_path: Path) -> None:
    path = Path(shutil.copy(slave_h5, tmp_path / "s.h5"))
    assert _squash(f"wrote {path}:/fit") in _run("fit", str(path))
    first = file_version(path)
    out = _run("fit", str(path), "--force")
    assert _squash(f"kept {path}:/fit") in out and "wrote" not in out
    assert file_version(path) == first
    again = json.loads(runner.invoke(app, ["fit", str(path), "--force", "--json"]).output)
    assert again["rewritten"] is False and again["replaced"] is True
    assert file_version(path) == first
    out = _run("fit", str(path), "--force", "--fmax", "20")
    assert _squash(f"wrote {path}:/fit (replaced the earlier /fit)") in out
    assert file_version(path) != first


def test_tune_rerun_with_the_same_numbers_keeps_the_file(slave_h5, tmp_path: Path) -> None:
    path = Path(shutil.copy(slave_h5, tmp_path / "s.h5"))
    _run("fit", str(path))
    assert _squash(f"wrote {path}:/tune") in _run("tune", str(path), "--bandwidth", "3")
    first = file_version(path)
    out = _run("tune", str(path), "--bandwidth", "3", "--force")
    assert _squash(f"kept {path}:/tune") in out and "wrote" not in out
    assert file_version(path) == first
    out = _run("tune", str(path), "--bandwidth", "3.5", "--force")
    assert _squash(f"wrote {path}:/tune (replaced") in out
    assert file_version(path) != first


def test_the_library_reports_what_the_cli_prints(slave_h5, tmp_path: Path) -> None:
    path = Path(shutil.copy(slave_h5, tmp_path / "s.h5"))
    assert run_fit(path).rewritten is True
    assert run_fit(path, FitOptions(force=True)).rewritten is False
    assert run_tune(path, TuneOptions(bandwidth_hz=3.0)).rewritten is True
    kept = run_tune(path, TuneOptions(bandwidth_hz=3.0, force=True))
    assert kept.saved is True and kept.rewritten is False
    dry = run_tune(path, TuneOptions(bandwidth_hz=3.5, force=True, dry_run=True))
    assert dry.saved is False and dry.rewritten is False
