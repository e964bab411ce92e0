"""Hostile cases against stop 25's update bookkeeping (hos26): ``keep_unchanged``'s
member-by-member compare (936ff46) on valid members the old digest walk took, and two
``fit``/``tune`` runs at once without --force (the existence check outside the lock).
Each failure case failed before its fix (docs/RELIABILITY.md); none depends on timings.
"""

from __future__ import annotations

import os
from datetime import UTC, datetime

import h5py
import numpy as np
import pytest

# ------------------------------------------------ keep_unchanged's member-by-member compare


def _measurement_with(extra):
    def fill(f: h5py.File) -> None:
        f.attrs["format"] = "frfid"
        f.create_group("experiment").create_group("joint1")["y"] = np.arange(1000.0)
        g = f.create_group("frf")
        g["freq"] = np.linspace(1, 4, 4)
        g["H"] = np.ones((1, 1, 4), complex)
        extra(f)

    return fill


def _fit(value: float):
    def change(f: h5py.File) -> None:
        if "fit" in f:
            del f["fit"]
        g = f.create_group("fit")
        g.attrs["created"] = datetime.now(UTC).isoformat(timespec="microseconds")
        g.create_group("joint1")["params"] = np.array([value, 0.5])

    return change


@pytest.mark.parametrize(
    "extra",
    [
        lambda f: f.__setitem__("frf/units_type", np.dtype("f8")),  # a named datatype
        lambda f: f.__setitem__("frf/raw_d", h5py.SoftLink("/experiment/joint1/y")),
    ],
    ids=["named-datatype", "soft-link-into-experiment"],
)
def test_keep_unchanged_on_files_the_hash_compare_took(tmp_path, extra) -> None:
    """Valid HDF5 members outside /experiment that stop 24's digest walk took: a named
    datatype (the member compare iterated it: 'malformed frfid file ('Datatype' object is
    not iterable)') and a soft link into /experiment (followed, it dangles in the dry
    run's copy: KeyError, 'malformed'). A re-run giving the same content keeps the file;
    a real change is written."""
    from frfid.fileformat import update_file, write_new_file

    path = write_new_file(tmp_path / "m.h5", _measurement_with(extra))
    update_file(path, _fit(1.5), keep_unchanged=True)
    before = (path.read_bytes(), os.stat(path).st_mtime_ns)
    update_file(path, _fit(1.5), keep_unchanged=True)
    assert (path.read_bytes(), os.stat(path).st_mtime_ns) == before
    update_file(path, _fit(2.5), keep_unchanged=True)
    with h5py.File(path) as f:
        assert f["fit/joint1/params"][0] == 2.5
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.h5"]


def test_keep_unchanged_compares_links_as_links(tmp_path) -> None:
    """A change that only re-points a soft link is a change (written); the same link
    again is none."""
    from frfid.fileformat import unchanged_by, write_new_file

    def add_link(f: h5py.File) -> None:
        f["frf/alias"] = h5py.SoftLink("/frf/H")

    path = write_new_file(tmp_path / "m.h5", _measurement_with(add_link))

    def relink(target: str):
        def change(f: h5py.File) -> None:
            del f["frf/alias"]
            f["frf/alias"] = h5py.SoftLink(target)

        return change

    assert unchanged_by(path, relink("/frf/H"))
    assert not unchanged_by(path, relink("/frf/freq"))
