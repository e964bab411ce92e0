"""The analyses' results file (HDF5, default ``results/analyze.h5``).

One group per analysis and subject, e.g. ``/zwidth/master/rate_1000hz/joint1``; writing
a group replaces only that group (the file is created or changed atomically through
:func:`frfid.fileformat.write_new_file` / :func:`frfid.fileformat.update_file`). Layout
in docs/FORMAT.md, section "results/analyze.h5".
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import h5py

from frfid.errors import FrfidError
from frfid.fileformat import (
    check_output,
    check_updatable,
    open_for_reading,
    read_json_attr,
    update_file,
    write_json_attr,
    write_new_file,
)
from frfid.util import attr_text

__all__ = ["ANALYSIS_FORMAT", "check_out", "read_group_attrs", "write_group"]

ANALYSIS_FORMAT = "frfid-analysis"


def write_group(path: str | Path, group: str, fill: Callable[[h5py.Group], None],
                attrs: dict[str, Any] | None = None) -> Path:
    """Write (or replace) ``group`` of the analysis file at ``path``.

    Parameters
    ----------
    path : str or Path
        The HDF5 file; created if absent.
    group : str
        Absolute group name, e.g. ``"/zwidth/master"``.
    fill : callable
        ``fill(group)`` writes the datasets into the new, empty group.
    attrs : dict, optional
        JSON attributes of the group (each key one attribute).

    Returns
    -------
    Path
    """
    def change(f: h5py.File) -> None:
        if group in f:
            del f[group]
        g = f.require_group(group)
        for key, value in (attrs or {}).items():
            write_json_attr(g, key, value)
        fill(g)

    path = Path(path)

    def create(f: h5py.File) -> None:
        from frfid import __version__

        f.attrs["format"] = ANALYSIS_FORMAT
        f.attrs["frfid_version"] = __version__
        change(f)

    if not path.exists():
        try:
            return write_new_file(path, create)
        except FrfidError:
            if not path.exists():
                raise
            # another analysis landed the file meanwhile: add this group to it instead
    _check_analysis_file(path)
    return update_file(path, change)


def check_out(path: str | Path) -> Path:
    """Refuse, before any work, an output :func:`write_group` would refuse.

    Parameters
    ----------
    path : str or Path
        The analysis file (``--out``).

    Returns
    -------
    Path

    Raises
    ------
    FrfidError
        An existing file that is not an analysis file, or read-only; a folder; a new
        file whose name is not ``.h5``/``.hdf5`` or whose folder cannot be written.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        _check_analysis_file(path)
        check_updatable(path)
    else:
        check_output(path, "results")
    return path


def _check_analysis_file(path: Path) -> None:
    with open_for_reading(path) as f:
        fmt = f.attrs.get("format")
    if attr_text(fmt) != ANALYSIS_FORMAT:
        raise FrfidError(f"out {path}: exists and is not an frfid analysis file "
                         f"(format {fmt!r}); expected one written by frfid analyze",
                         parameter="out")


def read_group_attrs(path: str | Path, group: str) -> dict[str, Any]:
    """The JSON attributes of one group (for tests and reports)."""
    with open_for_reading(path) as f:
        g = f[group]
        return {k: read_json_attr(g, k) for k in g.attrs}
