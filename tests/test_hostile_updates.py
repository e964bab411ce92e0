"""Hostile cases against stop 25's update bookkeeping (hos26): ``keep_unchanged``'s
member-by-member compare (936ff46) on valid members the old digest walk took, and two
``fit``/``tune`` runs at once without --force (the existence check outside the lock).
Each failure case failed before its fix (docs/RELIABILITY.md); none depends on timings.
"""

from __future__ import annotations

import os
import shutil
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path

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


# ------------------------------------------------------- fit/tune: a group landed meanwhile


@contextmanager
def _another_command_first(monkeypatch, other):
    """fileformat.locked, with ``other()`` run once just before the lock is taken: another
    command whose update won the race for the lock while this one checked the file."""
    import frfid.fileformat as ff

    real = ff.locked
    pending = [other]

    @contextmanager
    def racing(target, timeout_s=None):
        if pending:
            pending.pop()()
        with real(target, timeout_s) as t:
            yield t

    monkeypatch.setattr(ff, "locked", racing)
    yield


def test_a_fit_landed_while_waiting_for_the_lock_is_not_replaced(
    slave_h5, tmp_path, monkeypatch
) -> None:
    """Two ``frfid fit FILE`` (no --force) at once: the second checked that there was no
    /fit before the first landed its own; under the lock it used to delete the first's
    /fit and write its own, and both said 'wrote'. Now the second is refused."""
    from frfid.errors import FrfidError
    from frfid.fileformat import content_stamp
    from frfid.workflow import FitOptions, run_fit

    path = Path(shutil.copy(slave_h5, tmp_path / "s.h5"))
    landed = []

    def other() -> None:
        run_fit(path, FitOptions(fmax=20.0))
        landed.append(content_stamp(path, ("fit",)))

    with (
        _another_command_first(monkeypatch, other),
        pytest.raises(FrfidError, match=r"/fit: exists \(written meanwhile by another command\)"),
    ):
        run_fit(path)
    assert landed and content_stamp(path, ("fit",)) == landed[0]


def test_a_tune_landed_while_waiting_for_the_lock_is_not_replaced(
    slave_h5, tmp_path, monkeypatch
) -> None:
    from frfid.errors import FrfidError
    from frfid.fileformat import content_stamp
    from frfid.workflow import TuneOptions, run_fit, run_tune

    path = Path(shutil.copy(slave_h5, tmp_path / "s.h5"))
    run_fit(path)
    landed = []

    def other() -> None:
        run_tune(path, TuneOptions(bandwidth_hz=3.5))
        landed.append(content_stamp(path, ("tune",)))

    with (
        _another_command_first(monkeypatch, other),
        pytest.raises(
            FrfidError, match=r"/tune/joint\d: exists \(written meanwhile by another command\)"
        ),
    ):
        run_tune(path, TuneOptions(bandwidth_hz=3.0))
    assert landed and content_stamp(path, ("tune",)) == landed[0]
