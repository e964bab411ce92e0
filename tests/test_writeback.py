"""fileformat's write-back while a file is filled (issue 15 item 4): a long write sends its
data to the disk as it goes, so that the final fsync before the atomic rename waits only for
the rest; the helper never outlives the write and its errors are left to the final fsync."""

from __future__ import annotations

import errno
import os
import threading
import time

import h5py
import numpy as np
import pytest

import frfid.fileformat as ff
from frfid.errors import FrfidError


def _slow_fill(seconds: float):
    def fill(f: h5py.File) -> None:
        ds = f.create_dataset("x", shape=(8, 10000), dtype=float)
        for i in range(8):
            ds[i] = np.arange(10000.0) + i
            time.sleep(seconds / 8)
    return fill


def test_a_long_write_syncs_as_it_goes_and_the_helper_ends(tmp_path, monkeypatch) -> None:
    calls: list[int] = []
    real = getattr(os, "fdatasync", os.fsync)
    monkeypatch.setattr(ff, "WRITEBACK_PERIOD_S", 0.05)
    monkeypatch.setattr(os, "fdatasync", lambda fd: (calls.append(fd), real(fd))[1],
                        raising=False)
    ff.write_new_file(tmp_path / "m.h5", _slow_fill(0.8))
    assert len(calls) >= 2  # ~16 periods of 0.05 s in a 0.8 s fill (a loaded machine: fewer)
    assert not any(t.name == "frfid-writeback" for t in threading.enumerate())
    with h5py.File(tmp_path / "m.h5") as f:
        assert np.array_equal(f["x"][7], np.arange(10000.0) + 7)


def test_a_failing_early_sync_fails_the_write(tmp_path, monkeypatch) -> None:
    """An early sync's error fails the write (Linux reports a write-back error to one
    fsync of a descriptor only: the final fsync would then succeed, and it used to land
    the file); a failing final fsync is reported too; nothing is left, the helper ends."""
    seen = threading.Event()
    real = getattr(os, "fdatasync", os.fsync)

    def broken(fd: int) -> None:
        seen.set()
        raise OSError(errno.EIO, "Input/output error")

    def fill(f: h5py.File) -> None:  # until the helper has synced once (no timing)
        f["x"] = np.arange(1000.0)
        assert seen.wait(60)

    monkeypatch.setattr(ff, "WRITEBACK_PERIOD_S", 0.01)
    monkeypatch.setattr(os, "fdatasync", broken, raising=False)
    with pytest.raises(FrfidError, match="cannot write .*EIO"):
        ff.write_new_file(tmp_path / "early.h5", fill)
    monkeypatch.setattr(os, "fdatasync", real, raising=False)
    monkeypatch.setattr(os, "fsync", broken)  # the final one fails: reported, nothing left
    with pytest.raises(FrfidError, match="cannot write"):
        ff.write_new_file(tmp_path / "bad.h5", _slow_fill(0.1))
    assert sorted(p.name for p in tmp_path.iterdir()) == []
    assert not any(t.name == "frfid-writeback" for t in threading.enumerate())
