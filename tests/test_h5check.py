"""frfid.h5check: check_session checks a file once, and again after any change."""

from __future__ import annotations

import os

import h5py
import numpy as np
import pytest

from frfid import h5check
from frfid.errors import FrfidError
from frfid.fileformat import (
    FORMAT_NAME,
    FORMAT_VERSION,
    open_for_reading,
    update_file,
    write_new_file,
)


def _fill(f: h5py.File) -> None:
    f.attrs["format"] = FORMAT_NAME
    f.attrs["format_version"] = FORMAT_VERSION
    f.create_dataset("x", data=np.arange(4.0))


@pytest.fixture
def counted(monkeypatch) -> list[str]:
    """The paths whose content check ran (the walk, not the memo lookup)."""
    calls: list[str] = []
    real = h5check._check_file

    def spy(f, path):
        calls.append(str(path))
        real(f, path)

    monkeypatch.setattr(h5check, "_check_file", spy)
    return calls


def _open_twice(path) -> None:
    for _ in range(2):
        with open_for_reading(path) as f:
            assert f["x"].shape == (4,)


def test_outside_a_session_every_open_is_checked(tmp_path, counted) -> None:
    path = write_new_file(tmp_path / "a.h5", _fill)
    _open_twice(path)
    assert len(counted) == 2


def test_inside_a_session_a_file_is_checked_once(tmp_path, counted) -> None:
    a = write_new_file(tmp_path / "a.h5", _fill)
    b = write_new_file(tmp_path / "b.h5", _fill)
    with h5check.check_session():
        _open_twice(a)
        _open_twice(b)
        with h5check.check_session():  # nested: shares the outer record
            _open_twice(a)
    assert sorted(counted) == sorted([str(a), str(b)])
    with h5check.check_session():  # a new session starts empty
        _open_twice(a)
    assert len(counted) == 3


def test_a_replaced_file_is_checked_again(tmp_path, counted) -> None:
    path = write_new_file(tmp_path / "a.h5", _fill)
    with h5check.check_session():
        _open_twice(path)
        update_file(path, lambda f: f.attrs.__setitem__("note", "changed"))  # new inode
        _open_twice(path)
    # update_file's own read of the old file is the memo's second hit, the new file a check
    assert len(counted) == 2


def test_a_file_changed_in_place_is_checked_again_and_refused(tmp_path) -> None:
    path = write_new_file(tmp_path / "a.h5", _fill)
    hour_ago = os.stat(path).st_mtime - 3600
    os.utime(path, (hour_ago, hour_ago))  # so the in-place change below moves the mtime
    with h5check.check_session():
        with open_for_reading(path):
            pass
        with h5py.File(path, "r+") as f:  # another program edits it in place
            f.attrs["format_version"] = FORMAT_VERSION + 1
        with pytest.raises(FrfidError, match="newer than this frfid reads"), \
                open_for_reading(path):
            pass


def test_a_refused_file_stays_refused_inside_a_session(tmp_path, counted) -> None:
    def newer(f: h5py.File) -> None:
        _fill(f)
        f.attrs["format_version"] = FORMAT_VERSION + 1

    path = write_new_file(tmp_path / "new.h5", newer)
    with h5check.check_session():
        for _ in range(2):
            with pytest.raises(FrfidError, match="newer than this frfid reads"), \
                    open_for_reading(path):
                pass
    assert len(counted) == 2


def test_in_check_session_wraps_a_function(tmp_path, counted) -> None:
    path = write_new_file(tmp_path / "a.h5", _fill)

    @h5check.in_check_session
    def stage() -> None:
        _open_twice(path)

    stage()
    stage()
    assert len(counted) == 2  # one check per call
