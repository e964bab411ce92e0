"""Hostile cases of ``frfid analyze``'s results file (frfid/analyze/store.py).

The analyses write their group through frfid.fileformat's atomic writers; these tests
run the real command in a child process (``frfid_cli.app.main``) and check what a user
finds afterwards when the disk fills up (RLIMIT_FSIZE, EFBIG), when the command is killed
in the middle of its write (SIGKILL, SIGTERM), and when two analyses write one file at
once. The truth: the file as it was before (byte for byte), or the complete new one with
every group of both writers; never a half file, a lost group or a temporary file left.

The children are paused inside their write by ``_DRIVER``'s hooks (environment
variables naming marker files), so the timing of each case is forced, not hoped for.
The analysis is a tiny Z-width (one joint, one damping, short runs: ~0.1 s of work).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path
from types import SimpleNamespace

import h5py
import pytest
from cli_errors import assert_user_error
from hostile import REPO, file_size_limit, temps, wait_for

from frfid.analyze.store import write_group
from frfid.analyze.workflow import run_zwidth
from frfid.fileformat import open_for_reading

TINY = """format_version = 1
[zwidth]
rate_hz = 1000.0
compare_rates_hz = [1000.0]
damping_grid_n_m_s_per_rad = [0.05]
k_min_n_m_per_rad = 1.0
k_max_n_m_per_rad = 1e5
rel_tol = 0.5
duration_s = 0.1
initial_penetration_rad = 0.01
max_substep_s = 5e-4
"""

# `frfid ...` with hooks in the analysis file's writer (frfid.analyze.store):
# HOOK_WAIT     the write waits for this file before it starts;
# HOOK_BEFORE   created when the write starts (before any lock is taken);
# HOOK_INSIDE   created inside the write (the temporary copy open, the group being
#               written), which then waits for HOOK_HOLD and sleeps HOOK_SLEEP_S.
_DRIVER = """
    import os, sys, time
    from pathlib import Path
    import frfid.analyze.store as store
    from frfid_cli.app import main

    hook = {k: os.environ.get("HOOK_" + k)
            for k in ("WAIT", "BEFORE", "INSIDE", "HOLD", "SLEEP_S")}

    def wait(path):
        deadline = time.monotonic() + 300
        while not Path(path).exists():
            if time.monotonic() > deadline:
                sys.exit(f"hook: {path} did not appear in 300 s")
            time.sleep(0.02)

    real_attr = store.write_json_attr

    def write_json_attr(g, key, value):
        real_attr(g, key, value)
        if hook["INSIDE"] and not Path(hook["INSIDE"]).exists():
            Path(hook["INSIDE"]).write_text("")
            if hook["HOLD"]:
                wait(hook["HOLD"])
            time.sleep(float(hook["SLEEP_S"] or 0))

    store.write_json_attr = write_json_attr
    real_write = store.write_group

    def write_group(*args, **kwargs):
        if hook["WAIT"]:
            wait(hook["WAIT"])
        if hook["BEFORE"]:
            Path(hook["BEFORE"]).write_text("")
        return real_write(*args, **kwargs)

    import frfid.analyze.workflow as workflow
    workflow.write_group = write_group
    main(sys.argv[1:])
"""


def _args(params: Path, out: Path, robot: str = "slave") -> list[str]:
    return ["analyze", "zwidth", "--robot", robot, "--joint", "1", "--params", str(params),
            "--out", str(out), "--no-plot", "--workers", "1", "--json"]


_CHILDREN: list[subprocess.Popen] = []


@pytest.fixture(autouse=True)
def _no_child_left():
    """A test that fails while a child waits in its hook kills the child."""
    yield
    while _CHILDREN:
        proc = _CHILDREN.pop()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


def _start(args: list[str], preexec=None, **hooks: Path | float) -> subprocess.Popen:
    env = {**os.environ, **{f"HOOK_{k}": str(v) for k, v in hooks.items()}}
    proc = subprocess.Popen([sys.executable, "-c", textwrap.dedent(_DRIVER), *args],
                            cwd=REPO, env=env, preexec_fn=preexec, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _CHILDREN.append(proc)
    return proc


def _finish(proc: subprocess.Popen, timeout_s: float = 180) -> SimpleNamespace:
    """The ended child as a CliRunner-like result (for assert_user_error); a child still
    running after ``timeout_s`` is killed (exit -9)."""
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
    return SimpleNamespace(exit_code=proc.returncode, stdout=out, stderr=err)


def _groups(path: Path) -> set[str]:
    """The analysis groups of a complete file (read through frfid's checked reader)."""
    with open_for_reading(path) as f:
        return {f"{top}/{name}" for top in f for name in f[top]}


@pytest.fixture(scope="module")
def made(tmp_path_factory) -> SimpleNamespace:
    """The tiny settings and an analysis file holding /zwidth/master, made in this
    process (which also loads the wall kernel once, so the children only read its
    cache)."""
    d = tmp_path_factory.mktemp("analyze_files")
    params = d / "tiny.toml"
    params.write_text(TINY)
    master = d / "master.h5"
    run_zwidth("master", params, joints=[1], out=master, plots=False, workers=1)
    return SimpleNamespace(params=params, master=master)


def _copy(made: SimpleNamespace, tmp_path: Path) -> tuple[Path, bytes]:
    path = Path(shutil.copy(made.master, tmp_path / "a.h5"))
    return path, path.read_bytes()


# ----------------------------------------------------------------------- full disk


def test_full_disk_on_a_new_file_is_one_line_and_leaves_nothing(made, tmp_path):
    """The results (~12 KB) under a 4 KB file-size limit; SIGXFSZ at its default action
    (kill), as a shell leaves it: frfid must ignore it and report EFBIG."""
    out = tmp_path / "new.h5"
    r = _finish(_start(_args(made.params, out), preexec=file_size_limit(4096, True)))
    assert_user_error(r, str(out), "cannot write", "EFBIG", "nothing was changed")
    assert list(tmp_path.iterdir()) == []


def test_full_disk_during_an_update_leaves_the_file_byte_identical(made, tmp_path):
    """The limit lets the copy of the file through but not the new group: the failure
    comes inside the HDF5 write of the temporary copy."""
    path, before = _copy(made, tmp_path)
    limit = len(before) + 1024
    r = _finish(_start(_args(made.params, path), preexec=file_size_limit(limit, True)))
    assert_user_error(r, str(path), "cannot write", "EFBIG")
    assert path.read_bytes() == before
    assert temps(tmp_path) == []


# ----------------------------------------------------------------- killed mid-write


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_killed_mid_write_leaves_the_old_file_whole(made, tmp_path, sig):
    """Killed with its new group half written into the temporary copy: the file is the
    old one byte for byte. SIGTERM removes the temporary file (exit 143, one line);
    after SIGKILL it stays behind until the next write into the folder removes it, and
    that write lands a complete file with both groups."""
    path, before = _copy(made, tmp_path)
    inside = tmp_path / "inside"
    proc = _start(_args(made.params, path), INSIDE=inside, HOLD=tmp_path / "never")
    assert wait_for(inside, proc, timeout_s=180), _finish(proc, timeout_s=1)
    assert len(temps(tmp_path)) == 1
    proc.send_signal(sig)
    r = _finish(proc)
    assert path.read_bytes() == before
    if sig == signal.SIGTERM:
        assert r.exit_code == 143 and "interrupted" in r.stderr, r
        assert "Traceback" not in r.stderr
        assert temps(tmp_path) == []
    else:
        assert r.exit_code == -signal.SIGKILL
        assert len(temps(tmp_path)) == 1  # the dead run's temporary file
    run_zwidth("slave", made.params, joints=[1], out=path, plots=False, workers=1)
    assert temps(tmp_path) == []
    assert _groups(path) == {"zwidth/master", "zwidth/slave"}


# ------------------------------------------------------------- two writers at once


def test_two_analyses_creating_one_file_at_once_both_land(made, tmp_path):
    """Both find no file and write their new file at the same time (each waits inside
    its write for the other): the first lands it, the second adds its group to it."""
    out = tmp_path / "a.h5"
    a_in, b_in = tmp_path / "a_in", tmp_path / "b_in"
    procs = [_start(_args(made.params, out, "master"), INSIDE=a_in, HOLD=b_in),
             _start(_args(made.params, out, "slave"), INSIDE=b_in, HOLD=a_in)]
    results = [_finish(p) for p in procs]
    assert [r.exit_code for r in results] == [0, 0], results
    assert _groups(out) == {"zwidth/master", "zwidth/slave"}
    assert temps(tmp_path) == []


def test_two_analyses_updating_one_file_at_once_lose_nothing(made, tmp_path):
    """A holds the file's lock inside its update until B, which starts its write only
    then, is about to write: B waits for the lock and updates A's result (no lost
    update); the group of an earlier command is kept by both."""
    path = tmp_path / "a.h5"
    write_group(path, "/kept", lambda g: g.create_dataset("x", data=[1.0, 2.0]))
    a_in, b_before = tmp_path / "a_in", tmp_path / "b_before"
    a = _start(_args(made.params, path, "master"), INSIDE=a_in, HOLD=b_before, SLEEP_S=0.5)
    b = _start(_args(made.params, path, "slave"), WAIT=a_in, BEFORE=b_before)
    results = [_finish(a), _finish(b)]
    assert [r.exit_code for r in results] == [0, 0], results
    assert _groups(path) == {"kept/x", "zwidth/master", "zwidth/slave"}
    with h5py.File(path) as f:
        assert list(f["kept/x"][()]) == [1.0, 2.0]
    assert temps(tmp_path) == []


# ------------------------------------------------------------ refused before the work


def test_an_output_the_write_would_refuse_is_refused_before_the_work(made, tmp_path,
                                                                      monkeypatch):
    """A file of another kind, a read-only analysis file, a folder as --out, and a file
    as (or above) the --plot folder: one line, exit 2, before any simulation (the
    bisections are replaced by a function failing the test), and the file untouched."""
    from typer.testing import CliRunner

    import frfid.analyze.workflow as workflow
    from frfid_cli.app import app

    def boom(*a, **k):
        raise AssertionError("the analysis ran before the output was checked")

    monkeypatch.setattr(workflow, "_zwidth_results", boom)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f.attrs["format"] = "frfid"
    read_only, _ = _copy(made, tmp_path)
    os.chmod(read_only, 0o444)
    cases = [(other, "is not an frfid analysis file"), (read_only, "read-only file"),
             (tmp_path, "is a folder")]
    for out, text in cases:
        before = out.read_bytes() if out.is_file() else None
        r = CliRunner().invoke(app, _args(made.params, out))
        assert_user_error(r, str(out), text)
        assert before is None or out.read_bytes() == before
    # the figures' folder: a file, or below a file
    for plot in (other, other / "plots"):
        args = [a for a in _args(made.params, tmp_path / "new.h5") if a != "--no-plot"]
        r = CliRunner().invoke(app, [*args, "--plot", str(plot)])
        assert_user_error(r, f"--plot {plot}", f"{other} exists and is not a folder")
    assert not (tmp_path / "new.h5").exists()


def test_a_figure_that_cannot_be_written_is_one_line_and_no_half_png(made, tmp_path,
                                                                      monkeypatch):
    """The disk fills up while the PNG is written (its first bytes written, then EFBIG):
    one line naming the PNG and saying where the results are; the results file is
    complete, the older PNG is kept byte for byte, no temporary file is left."""
    import errno

    from matplotlib.figure import Figure
    from typer.testing import CliRunner

    from frfid_cli.app import app

    out = tmp_path / "a.h5"
    png = tmp_path / "analyze_plots" / "zwidth_slave.png"
    png.parent.mkdir()
    png.write_bytes(b"an older figure")

    def full(self, path, **kwargs):
        Path(path).write_bytes(b"\x89PNG half")
        raise OSError(errno.EFBIG, "File too large", str(path))

    monkeypatch.setattr(Figure, "savefig", full)
    args = [a for a in _args(made.params, out) if a != "--no-plot"]
    line = assert_user_error(CliRunner().invoke(app, args), str(png), "EFBIG",
                             f"the results were (in {out})")
    assert "nothing was changed" not in line
    assert _groups(out) == {"zwidth/slave"}
    assert png.read_bytes() == b"an older figure"
    assert sorted(p.name for p in png.parent.iterdir()) == ["zwidth_slave.png"]


@pytest.mark.parametrize("command", ["transparency", "delay"])
def test_model_files_in_the_wrong_role_are_refused(tmp_path, command):
    """`--models files` reads /fit and /tune of --master and --slave: one file for both
    roles, or the slave's measurement as --master, is refused as frfid simulate refuses
    it (frfid.simulate.inputs.check_input_roles), before any work; nothing written."""
    from typer.testing import CliRunner

    from frfid_cli.app import app

    slave = Path(shutil.copy(REPO / "tests" / "data" / "format_v2_slave.h5", tmp_path))
    other = Path(shutil.copy(slave, tmp_path / "other.h5"))
    out = tmp_path / "a.h5"
    for master, text in ((slave, "the same file"), (other, "holds the slave's measurement")):
        r = CliRunner().invoke(app, ["analyze", command, "--models", "files", "--master",
                                     str(master), "--slave", str(slave), "--out", str(out),
                                     "--no-plot"])
        assert_user_error(r, f"--master {master}", text)
    assert not out.exists()
