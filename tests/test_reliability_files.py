"""Reliability of frfid.fileformat's writes (issue 14, docs/RELIABILITY.md).

Full disk (RLIMIT_FSIZE in a child process), concurrent updates (processes racing for the
lock), signals during a write (SIGTERM/SIGINT: temp removed, exit 143/130), stale temps
of killed runs, modes, symbolic links, read-only files and files of another kind.
"""

from __future__ import annotations

import os
import resource
import signal
import stat
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from hostile import REPO, file_size_limit, temps
from hostile import run_code as _run

from frfid.errors import FrfidError
from frfid.fileformat import (
    check_output,
    locked,
    remove_stale_temps,
    update_file,
    write_new_file,
)


def _fill(f: h5py.File, n: int = 8) -> None:
    f.attrs["format"] = "frfid"
    f.attrs["format_version"] = 1
    g = f.create_group("frf")
    g["freq"] = np.linspace(1, 4, n)
    g["H"] = np.ones((1, 1, n), complex)


# ------------------------------------------------------------------------- identity


def test_update_keeps_mode(tmp_path) -> None:
    path = write_new_file(tmp_path / "a.h5", _fill)
    os.chmod(path, 0o600)
    update_file(path, lambda f: f.create_group("fit"))
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    with h5py.File(path) as f:
        assert "fit" in f


def test_update_through_a_symlink_updates_the_target(tmp_path) -> None:
    target = write_new_file(tmp_path / "real.h5", _fill)
    link = tmp_path / "link.h5"
    link.symlink_to(target.name)
    update_file(link, lambda f: f.create_group("fit"))
    assert link.is_symlink() and os.readlink(link) == "real.h5"
    with h5py.File(target) as f:
        assert "fit" in f


def test_read_only_file_is_refused_and_untouched(tmp_path) -> None:
    path = write_new_file(tmp_path / "a.h5", _fill)
    os.chmod(path, 0o444)
    before = path.read_bytes()
    with pytest.raises(FrfidError, match="read-only file"):
        update_file(path, lambda f: f.create_group("fit"))
    with pytest.raises(FrfidError, match="read-only file"):
        write_new_file(path, _fill, force=True)
    assert path.read_bytes() == before
    assert temps(tmp_path) == []


def test_update_keeps_owner_and_group(tmp_path) -> None:
    """A file of another user (here: chowned to nobody by root) keeps its owner and mode."""
    if os.getuid() != 0:
        pytest.skip("needs root to chown")
    path = write_new_file(tmp_path / "a.h5", _fill)
    os.chown(path, 65534, 65534)
    os.chmod(path, 0o640)
    update_file(path, lambda f: f.create_group("fit"))
    st = path.stat()
    assert (st.st_uid, st.st_gid, stat.S_IMODE(st.st_mode)) == (65534, 65534, 0o640)


# --------------------------------------------------------------------------- kinds


def test_a_file_of_another_kind_is_never_replaced(tmp_path) -> None:
    meas = write_new_file(tmp_path / "m.h5", _fill, kind="measurement")
    with pytest.raises(FrfidError, match="refusing to replace it with a results file"):
        check_output(meas, "results", force=True)
    text = tmp_path / "notes.h5"
    text.write_text("my notes")
    with pytest.raises(FrfidError, match="not an frfid file"):
        write_new_file(text, _fill, force=True, kind="measurement")
    assert text.read_text() == "my notes"
    with pytest.raises(FrfidError, match="exists; use `force=True`"):
        check_output(meas, "measurement")
    with pytest.raises(FrfidError, match="is a folder"):
        check_output(tmp_path, "results")
    with pytest.raises(FrfidError, match="input file"):
        check_output(meas, "measurement", force=True, inputs=(meas,))


def test_new_file_is_not_landed_over_one_written_meanwhile(tmp_path) -> None:
    path = tmp_path / "a.h5"

    def fill(f: h5py.File) -> None:
        _fill(f)
        write_new_file(path, _fill)  # another command lands the same name first

    with pytest.raises(FrfidError, match="written meanwhile"):
        write_new_file(path, fill)
    assert temps(tmp_path) == []


# ----------------------------------------------------------------------- full disk


_BIG_WRITE = """
    import sys, numpy as np
    from frfid.errors import FrfidError
    from frfid.fileformat import update_file, write_new_file
    def fill(f):
        f.create_dataset("raw", data=np.random.default_rng(0).standard_normal(2_000_000))
    try:
        if sys.argv[1] == "new":
            write_new_file(sys.argv[2], fill, force=True)
        else:
            update_file(sys.argv[2], lambda f: fill(f.create_group("fit")))
    except FrfidError as exc:
        print(exc)
        sys.exit(2)
"""


@pytest.mark.parametrize("how", ["new", "update"])
def test_full_disk_is_one_line_and_leaves_the_original(tmp_path, how) -> None:
    """RLIMIT_FSIZE (EFBIG, like ``ulimit -f``): no segfault, no temp, original untouched.

    Before the guarded HDF5 writer, the HDF5 library's close after a failed write crashed
    the interpreter at exit (exit 139)."""
    path = write_new_file(tmp_path / "a.h5", _fill)
    before = path.read_bytes()
    r = _run(_BIG_WRITE, how, str(path), preexec=file_size_limit(1_000_000))
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert "cannot write" in r.stdout and "EFBIG" in r.stdout and str(path) in r.stdout
    assert "Traceback" not in r.stderr
    assert path.read_bytes() == before
    assert temps(tmp_path) == []


def test_guarded_writer_survives_enospc(tmp_path) -> None:
    """A disk that fills up mid-write (ENOSPC from the OS) gives one error, no crash."""
    code = """
        import errno, io, sys, numpy as np, h5py
        from frfid import fileformat as ff
        class Full(io.FileIO):
            def write(self, b):
                if self.tell() + len(b) > 300_000:
                    raise OSError(errno.ENOSPC, "No space left on device")
                return super().write(b)
        ff.open = lambda p, m: Full(p, m.replace("b", ""))
        try:
            ff.write_new_file(sys.argv[1], lambda f: f.create_dataset("x", data=np.zeros(10**6)))
        except ff.FrfidError as exc:
            print(exc); sys.exit(2)
    """
    r = _run(code, str(tmp_path / "a.h5"))
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert "ENOSPC" in r.stdout
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------- locking


_ADD_GROUP = """
    import sys, time
    from frfid.fileformat import update_file
    def change(f):
        time.sleep(0.3)
        f.create_group(sys.argv[2])
    update_file(sys.argv[1], change)
"""


def test_concurrent_updates_lose_nothing(tmp_path) -> None:
    path = write_new_file(tmp_path / "a.h5", _fill)
    names = [f"joint{i}" for i in range(4)]
    procs = [
        subprocess.Popen([sys.executable, "-c", textwrap.dedent(_ADD_GROUP), str(path), n],
                         cwd=REPO, stderr=subprocess.PIPE)
        for n in names
    ]
    for p in procs:
        assert p.wait(timeout=60) == 0, p.stderr.read()
    with h5py.File(path) as f:
        assert all(n in f for n in names)
    assert temps(tmp_path) == []


def test_busy_after_the_bounded_wait(tmp_path) -> None:
    path = write_new_file(tmp_path / "a.h5", _fill)
    code = """
        import sys
        from frfid.errors import FrfidError
        from frfid.fileformat import update_file
        try:
            update_file(sys.argv[1], lambda f: f.create_group("fit"))
        except FrfidError as exc:
            print(exc); sys.exit(2)
    """
    with locked(path):
        t0 = time.monotonic()
        r = _run(code, str(path), env={"FRFID_LOCK_TIMEOUT": "0.5"})
        waited = time.monotonic() - t0
    assert r.returncode == 2 and "busy" in r.stdout, (r.stdout, r.stderr)
    assert waited >= 0.5
    with h5py.File(path) as f:
        assert "fit" not in f


# ------------------------------------------------------------------------- signals


_SLOW_CLI = """
    import sys, time
    from pathlib import Path
    import numpy as np
    from frfid.fileformat import write_new_file
    from frfid_cli.app import app, main

    @app.command("slowwrite")
    def slowwrite(path: str) -> None:
        def fill(f):
            f["x"] = np.zeros(1000)
            Path(path + ".ready").write_text("")
            time.sleep(30)
        write_new_file(path, fill)

    main(["slowwrite", sys.argv[1]])
"""


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_signal_during_a_write_removes_the_temp(tmp_path, sig, code) -> None:
    out = tmp_path / "a.h5"
    proc = subprocess.Popen([sys.executable, "-c", textwrap.dedent(_SLOW_CLI), str(out)],
                            cwd=REPO, stderr=subprocess.PIPE, text=True)
    ready = Path(str(out) + ".ready")
    deadline = time.monotonic() + 60
    while not ready.exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert ready.exists(), proc.stderr.read() if proc.poll() is not None else "not ready"
    assert len(temps(tmp_path)) == 1
    proc.send_signal(sig)
    assert proc.wait(timeout=20) == code
    err = proc.stderr.read()
    assert "interrupted" in err and "Traceback" not in err
    assert not out.exists()
    assert temps(tmp_path) == []


def test_stale_temps_of_dead_processes_are_removed(tmp_path) -> None:
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".a.h5.{dead.pid}.0a1b2c3d.tmp.h5"
    live = tmp_path / f".a.h5.{os.getppid()}.0a1b2c3d.tmp.h5"
    stale.write_bytes(b"half")
    live.write_bytes(b"running")
    write_new_file(tmp_path / "b.h5", _fill)
    assert not stale.exists() and live.exists()
    assert remove_stale_temps(tmp_path) == []


def test_fit_and_tune_refuse_a_read_only_file_before_the_work(tmp_path, slave_h5,
                                                              monkeypatch) -> None:
    """Battery 05b: `fit --force` on a 0444 file was refused only at the write, after the
    fit. Now the one-line error comes before any fit or design runs (frfid.workflow's
    run_fit / run_tune; both replaced here by a function that fails the test if called)."""
    import shutil

    from cli_errors import assert_user_error
    from typer.testing import CliRunner

    import frfid.fit.api
    import frfid.tune.evaluate
    from frfid.workflow.fit import FitOptions, run_fit
    from frfid_cli.app import app

    path = Path(shutil.copy(slave_h5, tmp_path / "s.h5"))
    run_fit(path, FitOptions())  # a /fit for tune to read
    os.chmod(path, 0o444)
    before = path.read_bytes()

    def boom(*a, **k):
        raise AssertionError("the work ran before the read-only check")

    monkeypatch.setattr(frfid.fit.api, "fit_file", boom)
    monkeypatch.setattr(frfid.tune.evaluate, "tune_joint", boom)
    for args in (["fit", str(path), "--force"], ["tune", str(path), "--force"]):
        assert_user_error(CliRunner().invoke(app, args), "read-only file (mode 0444)")
    assert path.read_bytes() == before


def test_results_that_cannot_fit_are_refused_before_simulating(tmp_path, monkeypatch) -> None:
    """Battery 03a/03f: `simulate --out` onto a nearly full disk or under `ulimit -f`
    failed only at the write, after the simulation (minutes when the kernel compiles:
    the battery's two "hangs"). The lower bound of the results' size is now checked in
    check_simulate_request, before anything runs."""
    import shutil as _shutil

    from frfid.limits import MIN_RESULT_BYTES_PER_SAMPLE, check_results_space

    need = 4001 * 2 * MIN_RESULT_BYTES_PER_SAMPLE  # the battery's 4 s scenario
    assert check_results_space(4001, 2, tmp_path / "r.h5") == pytest.approx(need)
    real = _shutil.disk_usage
    monkeypatch.setattr(_shutil, "disk_usage",
                        lambda p: real(p)._replace(free=int(need) - 1))
    with pytest.raises(FrfidError, match=r"^out .*r\.h5: the results need at least"
                       r" 0\.277 MiB and .* MiB free; nothing was simulated"):
        check_results_space(4001, 2, tmp_path / "r.h5")
    monkeypatch.undo()
    res = _run("""
        import sys
        from frfid.limits import check_results_space
        from frfid.errors import FrfidError
        try:
            check_results_space(4001, 2, sys.argv[1])
        except FrfidError as exc:
            print(exc)
        """, str(tmp_path / "r.h5"),
        preexec=lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (100_000, 100_000)))
    assert "above the file size limit (ulimit -f) of 0.0954 MiB" in res.stdout, res
