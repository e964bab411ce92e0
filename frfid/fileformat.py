"""The frfid HDF5 file (format version 1, documented in ``docs/FORMAT.md``).

Every write is atomic: the new content goes to a temporary file in the same folder,
which then replaces the target with :func:`os.replace`. A later stage updates a file by
copying it, adding its group to the copy and replacing the original, so the raw
measurement data is never rewritten and a failure leaves the original untouched.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from frfid.errors import FrfidError
from frfid.frf import FRF

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "open_for_reading",
    "read_frf",
    "read_frf_units",
    "read_json_attr",
    "update_file",
    "write_json_attr",
    "write_new_file",
    "write_root_attrs",
]

FORMAT_NAME = "frfid"
FORMAT_VERSION = 1
_FRF_OPTIONAL = ("H_sens", "S", "PS", "coherence", "H_std")


@contextmanager
def open_for_reading(path: str | Path) -> Iterator[h5py.File]:
    """Open an HDF5 file read-only, with a one-line error if it is missing or not HDF5."""
    path = Path(path)
    if not path.is_file():
        raise FrfidError(f"{path}: file not found")
    try:
        f = h5py.File(path, "r")
    except OSError:
        raise FrfidError(f"{path}: not an HDF5 file") from None
    try:
        yield f
    finally:
        f.close()


def _temp_path(target: Path) -> Path:
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp.h5", dir=target.parent)
    os.close(fd)
    # mkstemp creates the file 0600; the replaced target should get the usual mode (umask).
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(name, 0o666 & ~umask)
    return Path(name)


def write_new_file(
    path: str | Path, fill: Callable[[h5py.File], None], force: bool = False
) -> Path:
    """Create an HDF5 file atomically.

    Parameters
    ----------
    path : str or Path
        Target file; its folder is created if needed.
    fill : callable
        ``fill(h5file)`` writes the content into the open (temporary) file.
    force : bool
        Replace an existing file; otherwise an existing target is an error.

    Returns
    -------
    Path
        The target path.
    """
    path = Path(path)
    if path.exists() and not force:
        raise FrfidError(f"{path}: exists; use --force to replace it")
    tmp = _temp_path(path)
    try:
        with h5py.File(tmp, "w") as f:
            fill(f)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def update_file(path: str | Path, change: Callable[[h5py.File], None]) -> Path:
    """Change an existing HDF5 file atomically (copy, change the copy, replace).

    ``change(h5file)`` receives the copy opened read/write. If it raises, the original
    file is left exactly as it was.
    """
    path = Path(path)
    with open_for_reading(path):
        pass
    tmp = _temp_path(path)
    try:
        shutil.copyfile(path, tmp)
        with h5py.File(tmp, "r+") as f:
            change(f)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def write_root_attrs(f: h5py.File, robot: str) -> None:
    """Write the root attributes every frfid file carries."""
    from frfid import __version__

    f.attrs["format"] = FORMAT_NAME
    f.attrs["format_version"] = FORMAT_VERSION
    f.attrs["robot"] = robot
    f.attrs["created"] = datetime.now(UTC).isoformat(timespec="seconds")
    f.attrs["frfid_version"] = __version__


def write_json_attr(obj: h5py.Group | h5py.Dataset, name: str, value: Any) -> None:
    """Store a JSON-serialisable value as a string attribute."""
    obj.attrs[name] = json.dumps(value, default=_json_default)


def read_json_attr(obj: h5py.Group | h5py.Dataset, name: str, default: Any = None) -> Any:
    """Read an attribute written by :func:`write_json_attr`."""
    if name not in obj.attrs:
        return default
    raw = obj.attrs[name]
    return json.loads(raw.decode() if isinstance(raw, bytes) else str(raw))


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def read_frf_units(path: str | Path) -> str | None:
    """The ``units`` attr of ``/frf/H`` (e.g. ``"rad/(N m)"``), or None when absent.

    Examples
    --------
    >>> read_frf_units("data/slave.h5")  # doctest: +SKIP
    'rad/(N m)'
    """
    with open_for_reading(path) as f:
        ds = f.get("frf/H")
        units = None if ds is None else ds.attrs.get("units")
    if isinstance(units, bytes):
        units = units.decode()
    return str(units) if units else None


def read_frf(path: str | Path) -> FRF:
    """Read the ``/frf`` group of an frfid (or analyser-exported) HDF5 file.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    FRF

    Raises
    ------
    FrfidError
        Not HDF5, no ``/frf`` group, missing ``freq``/``H``, wrong shapes, or
        non-finite values (the message names the dataset).
    """
    path = Path(path)
    with open_for_reading(path) as f:
        if "frf" not in f:
            raise FrfidError(f"{path}: /frf: missing (expected an FRF group; run frfid measure)")
        g = f["frf"]
        for key in ("freq", "H"):
            if key not in g:
                raise FrfidError(f"{path}: /frf/{key}: missing")
        freq = np.asarray(g["freq"][()], dtype=float)
        H = np.asarray(g["H"][()])
        if freq.ndim != 1 or freq.size < 1:
            raise FrfidError(f"{path}: /frf/freq: expected a 1-D array of frequencies in Hz")
        if H.ndim != 3 or H.shape[2] != freq.size:
            raise FrfidError(
                f"{path}: /frf/H: expected shape (n_out, n_in, {freq.size}), got {H.shape}"
            )
        if not np.all(np.isfinite(freq)) or np.any(freq <= 0) or np.any(np.diff(freq) <= 0):
            raise FrfidError(f"{path}: /frf/freq: expected finite, positive, increasing Hz")
        extra = {}
        for key in _FRF_OPTIONAL:
            if key in g:
                extra[key] = np.asarray(g[key][()])
    return FRF(freq, H, **extra)
