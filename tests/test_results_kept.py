"""A results file is kept (not rewritten) only when it already holds the same results.

``write_runs(..., keep_unchanged=True)`` (what ``frfid simulate`` and the pipeline use)
compares the new content, made in memory, with the existing file. The truth checked is
the file itself: its identity (device, inode, modification time) stays equal exactly
when nothing differs but the run's own timings, and its datasets are then the new ones.
"""

from __future__ import annotations

import os
from pathlib import Path

import h5py
import numpy as np
import pytest

from frfid.errors import FrfidError
from frfid.fileformat import file_version
from frfid.simulate.record import StoredRun
from frfid.simulate.store import RESULT_DATASETS, read_results, write_runs


def _record(n: int = 50, shift: float = 0.0, **diagnostics) -> StoredRun:
    rng = np.random.default_rng(3)
    arrays = {}
    for dpath, (attr, _unit) in RESULT_DATASETS.items():
        if dpath == "t":
            arrays[attr] = np.arange(n) / 1e3
        elif dpath == "contact":
            arrays[attr] = (rng.random(n) > 0.5).astype(np.int8)
        elif dpath.endswith("force") or dpath.endswith("force_desired"):
            arrays[attr] = rng.standard_normal(n) + shift
        else:
            arrays[attr] = rng.standard_normal((n, 3)) + shift
    diag = {
        "energy_drift_ok": True,
        "substeps": 2,
        "wall_time_s": 0.5,
        "jit_load_s": 0.01,
        "realtime_factor": 90.0,
    } | diagnostics
    return StoredRun(
        environment="impedance",
        **arrays,
        diagnostics=diag,
        events={"touch": [0.01]},
        metrics={"rms": 1.0},
        settings={"seed": 0},
    )


def _write(path: Path, rec: StoredRun, keep: bool = True) -> bool:
    before = file_version(path) if path.exists() else None
    write_runs(path, {"impedance": rec}, "demo", {"seed": 0}, keep_unchanged=keep)
    return before is None or file_version(path) != before


def _age(path: Path) -> None:
    """Move the file's mtime back a second (a rewrite within the clock's tick shows too:
    the inode changes, but make the mtime differ anyway)."""
    st = path.stat()
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns - 10**9))


def test_same_results_keep_the_file(tmp_path: Path) -> None:
    path = tmp_path / "r.h5"
    assert _write(path, _record())
    _age(path)
    assert not _write(path, _record())
    # the run's own timings differ on every run: still the same results
    assert not _write(path, _record(wall_time_s=0.7, jit_load_s=0.0, realtime_factor=70.0))
    got = read_results(path)["impedance"]
    np.testing.assert_array_equal(got.slave_q, _record().slave_q)


def test_any_other_difference_rewrites(tmp_path: Path) -> None:
    path = tmp_path / "r.h5"
    _write(path, _record())
    rec = _record()
    rec.slave_q[7, 1] = np.nextafter(rec.slave_q[7, 1], 1.0)  # one sample, one ulp
    _age(path)
    assert _write(path, rec)
    np.testing.assert_array_equal(read_results(path)["impedance"].slave_q, rec.slave_q)
    for changed in (
        _record(substeps=3),
        _record(energy_drift_ok=1),
        _record(n=51),
        _record(shift=1.0),
    ):
        _age(path)
        assert _write(path, changed)
    with h5py.File(path) as f:
        assert f["impedance/slave/q"].shape == (50, 3)
        assert f["impedance"].attrs["diagnostics"].count('"substeps": 2') == 1
    # another scenario name (a root attribute) rewrites too
    _age(path)
    before = file_version(path)
    write_runs(path, {"impedance": _record(shift=1.0)}, "other", {"seed": 0}, keep_unchanged=True)
    assert file_version(path) != before


def test_without_keep_unchanged_the_file_is_written(tmp_path: Path) -> None:
    path = tmp_path / "r.h5"
    _write(path, _record())
    _age(path)
    assert _write(path, _record(), keep=False)


def test_an_unreadable_results_file_is_replaced(tmp_path: Path) -> None:
    path = tmp_path / "r.h5"
    _write(path, _record())
    with h5py.File(path, "r+") as f:  # the group's diagnostics unreadable as JSON
        f["impedance"].attrs["diagnostics"] = "{not json"
    _age(path)
    assert _write(path, _record())
    assert read_results(path)["impedance"].diagnostics["substeps"] == 2
    # not an frfid file: refused as without keep_unchanged, and left as it is
    junk = b"\x89HDF\r\n\x1a\n" + b"\0" * 100
    path.write_bytes(junk)
    for keep in (True, False):
        with pytest.raises(FrfidError, match="refusing to replace it"):
            _write(path, _record(), keep=keep)
        assert path.read_bytes() == junk
