"""The strict part of every HDF5 read: the file's shape checked before its content is used.

:func:`check_file` runs when :func:`frfid.fileformat.open_for_reading` opens a file, so
every stage's reader gets it:

- a ``format_version`` newer than this frfid reads (:data:`frfid.fileformat.FORMAT_VERSION`)
  is refused with a message (frfid would otherwise rewrite it as an older version);
- external links (data in another file), soft links that do not resolve (dangling or
  looping) and hard-link cycles are refused;
- a dataset declaring more data than its file could plausibly hold (a 20 KB file that
  declares 2**40 lines) is refused before anything is allocated, as is one above
  :data:`MAX_DATASET_BYTES`.

Inside :func:`check_session` (every CLI command and every ``run_<stage>`` call holds one)
a file is checked once: a later open of the same file (same device, inode, size, mtime
and ctime, taken from the open descriptor) skips the walk. frfid replaces files
atomically (a new inode), so a file frfid changed is checked again; the stage workflows
open one file many times (the warm pipeline opened its three files 41 times, 2-3 s).

The typed accessors (:func:`attr_float`, :func:`attr_text`, :func:`read_array`) validate
type, shape, dtype, finiteness and size, and name ``file: /group/member`` in the error.
"""

from __future__ import annotations

import contextvars
import functools
import math
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, ParamSpec, TypeVar

import h5py
import numpy as np

from frfid import schema
from frfid.errors import FrfidError

__all__ = [
    "MAX_DATASET_BYTES",
    "MAX_MEMBERS",
    "attr_float",
    "attr_text",
    "check_dataset",
    "check_file",
    "check_frf_group",
    "check_session",
    "in_check_session",
    "read_array",
]

#: Largest dataset frfid reads or accepts in a file, bytes (64 GiB: a 3000 s record at
#: 4 kHz of 12 float64 channels is 1.2 GB).
MAX_DATASET_BYTES = 64 * 2**30
#: A dataset may declare at most this many times its file's size (a compressed dataset
#: of constant values is the legitimate extreme), or _SPARSE_FLOOR_BYTES, whichever is larger.
SPARSE_FACTOR = 4096
_SPARSE_FLOOR_BYTES = 256 * 2**20
#: Most groups + datasets walked in one file (frfid files hold a few hundred).
MAX_MEMBERS = 100_000
_MAX_DEPTH = 32


#: Identities of the files checked in the current :func:`check_session` (None: outside one).
_CHECKED: contextvars.ContextVar[set[tuple[int, ...]] | None] = contextvars.ContextVar(
    "frfid_h5check_checked", default=None
)


@contextmanager
def check_session() -> Iterator[None]:
    """Within the block, :func:`check_file` checks each distinct file once.

    A file is the same when the descriptor HDF5 opened has the same device, inode, size,
    mtime and ctime (nanoseconds) as one already checked; any change to the file, or its
    replacement, checks it again. Sessions nest (the outermost one holds the record); a
    thread started inside does not share it. Outside a session every open is checked.

    Examples
    --------
    >>> with check_session():
    ...     pass  # open_for_reading(...) calls here check each file once
    """
    if _CHECKED.get() is not None:
        yield
        return
    token = _CHECKED.set(set())
    try:
        yield
    finally:
        _CHECKED.reset(token)


_P = ParamSpec("_P")
_R = TypeVar("_R")


def in_check_session(func: Callable[_P, _R]) -> Callable[_P, _R]:
    """Decorator: run ``func`` inside a :func:`check_session` (the stage workflows use it)."""

    @functools.wraps(func)
    def wrapper(*args: _P.args, **kwargs: _P.kwargs) -> _R:
        with check_session():
            return func(*args, **kwargs)

    return wrapper


def _identity(f: h5py.File) -> tuple[int, ...] | None:
    """The open file's (device, inode, size, mtime ns, ctime ns), or None if unknown."""
    try:
        st = os.fstat(f.id.get_vfd_handle())
    except (OSError, TypeError, ValueError, RuntimeError):
        return None
    return (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)


def check_file(f: h5py.File, path: str | Path) -> None:
    """Refuse newer format versions, external/broken links and impossible datasets.

    Inside a :func:`check_session`, a file already checked there is not walked again.

    Raises
    ------
    FrfidError
        The message names the file and the member.
    """
    checked = _CHECKED.get()
    key = _identity(f) if checked is not None else None
    if key is not None and key in checked:
        return
    _check_file(f, path)
    if key is not None:
        checked.add(key)


def _check_file(f: h5py.File, path: str | Path) -> None:
    from frfid.fileformat import FORMAT_NAME, FORMAT_VERSION

    path = Path(path)
    fmt = f.attrs.get("format")
    fmt = fmt.decode(errors="replace") if isinstance(fmt, bytes) else fmt
    if fmt == FORMAT_NAME and "format_version" in f.attrs:
        raw = f.attrs["format_version"]
        try:
            version = int(np.asarray(raw).item())
            ok = float(np.asarray(raw).item()) == version
        except (TypeError, ValueError, OverflowError):
            ok = False
        if not ok:
            raise FrfidError(f"{path}: format_version: expected an integer, got {raw!r}")
        if version > FORMAT_VERSION:
            raise FrfidError(
                f"{path}: format_version {version} is newer than this frfid reads"
                f" ({FORMAT_VERSION}); upgrade frfid to use this file"
            )
        if version < 1:
            raise FrfidError(f"{path}: format_version: expected >= 1, got {version}")
    try:
        size = os.path.getsize(path)
    except OSError:
        size = 0
    limit = min(MAX_DATASET_BYTES, max(SPARSE_FACTOR * size, _SPARSE_FLOOR_BYTES))
    _walk(f, path, limit, set(), [0], 0)
    _check_schema(f, path)


# What the stages read, checked for type before any stage uses it: the names are the
# schema's (frfid.schema, docs/FORMAT.md).
_GROUPS = schema.GROUPS
_JSON_ATTRS = schema.JSON_ATTRS
_POSITIVE_ATTRS = schema.POSITIVE_ATTRS
_NUMBER_ATTRS = schema.NUMBER_ATTRS
_POLY_DATASETS = schema.POLY_DATASETS


def _check_schema(f: h5py.File, path: Path) -> None:
    for name in _GROUPS:
        if name in f and not isinstance(f[name], h5py.Group):
            raise FrfidError(f"{path}: /{name}: expected a group, got a dataset")
    if "robot" in f:
        _check_robot_text(f["robot"], path)
    for name in _GROUPS:
        if name not in f:
            continue
        g = f[name]
        _check_attrs(g, path)
        if name == "frf":
            check_frf_group(g, path)
        for member in g.values():
            if isinstance(member, h5py.Group):
                _check_attrs(member, path)
                if name in (schema.FIT, schema.TUNE, schema.CONTROLLER):
                    for key in _POLY_DATASETS:
                        if key in member:
                            read_array(member, key, ndim=1)


def _check_robot_text(obj: Any, path: Path) -> None:
    import tomllib

    if not isinstance(obj, h5py.Dataset) or obj.shape != () or obj.dtype.kind not in "OSU":
        raise FrfidError(f"{path}: /robot: expected the robot description as one string")
    raw = obj[()]
    try:
        text = raw.decode() if isinstance(raw, bytes) else str(raw)
        tomllib.loads(text)
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise FrfidError(f"{path}: /robot: not a robot description (TOML: {exc})") from None


def _check_attrs(g: h5py.Group, path: Path) -> None:
    import json

    for key in g.attrs:
        where = f"{path}: {g.name}.attrs[{key!r}]"
        if key in _POSITIVE_ATTRS:
            value = g.attrs[key]
            if key in ("fs", "fs_hz") and g.name.startswith("/controller"):
                if not _is_real(value):  # NaN: the controller was continuous
                    raise FrfidError(f"{where}: expected a number, got {_short(value)}")
                continue
            attr_float(g, key, positive=True)
        elif key in _NUMBER_ATTRS:
            if not _is_real(g.attrs[key]):
                raise FrfidError(f"{where}: expected a number, got {_short(g.attrs[key])}")
        elif key in _JSON_ATTRS:
            raw = g.attrs[key]
            if isinstance(raw, bytes):
                raw = raw.decode(errors="replace")
            if not isinstance(raw, str):
                continue  # a plain numeric attr of that name (e.g. a 2-element band)
            try:
                value = json.loads(raw)
            except (json.JSONDecodeError, RecursionError) as exc:
                raise FrfidError(f"{where}: not valid JSON ({exc})") from None
            want = _JSON_ATTRS[key]
            if value is not None and not isinstance(value, want):
                kind = "object" if want is dict else "array"
                raise FrfidError(f"{where}: expected a JSON {kind}, got {_short(value)}")


def _is_real(value: Any) -> bool:
    arr = np.asarray(value)
    return arr.size == 1 and arr.dtype.kind in "biuf"


def _walk(g: h5py.Group, path: Path, limit: int, seen: set[int], count: list[int],
          depth: int) -> None:
    if depth > _MAX_DEPTH:
        raise FrfidError(f"{path}: {g.name}: nested deeper than {_MAX_DEPTH} groups")
    addr = h5py.h5o.get_info(g.id).addr
    if addr in seen:
        raise FrfidError(f"{path}: {g.name}: a hard link loop (a group contains itself)")
    seen.add(addr)
    for name in g:
        count[0] += 1
        if count[0] > MAX_MEMBERS:
            raise FrfidError(f"{path}: more than {MAX_MEMBERS} groups and datasets")
        where = f"{g.name.rstrip('/')}/{name}"
        link = g.get(name, getlink=True)
        if isinstance(link, h5py.ExternalLink):
            raise FrfidError(
                f"{path}: {where}: an external link (to {link.filename}:{link.path});"
                " frfid reads only data inside the file"
            )
        try:
            obj = g.get(name)
        except (KeyError, RuntimeError, OSError, ValueError):
            obj = None
        if obj is None:
            raise FrfidError(f"{path}: {where}: a link that does not resolve (dangling or a loop)")
        if isinstance(link, h5py.SoftLink):
            continue  # its target is walked where it is hard-linked
        if isinstance(obj, h5py.Group):
            _walk(obj, path, limit, seen, count, depth + 1)
        elif isinstance(obj, h5py.Dataset):
            _check_dataset(obj, path, where, limit)


def _check_dataset(ds: h5py.Dataset, path: Path, where: str, limit: int) -> None:
    shape = ds.shape
    if shape is None:  # empty (null dataspace)
        return
    itemsize = max(int(ds.dtype.itemsize), 1)
    declared = math.prod(int(n) for n in shape) * itemsize
    if declared > limit:
        raise FrfidError(
            f"{path}: {where}: declares shape {shape} ({declared / 2**30:.3g} GiB), more"
            f" than the file can hold; refusing to read it"
        )


def _name(obj: h5py.HLObject) -> str:
    return f"{obj.file.filename}: {obj.name}"


def attr_float(obj: h5py.HLObject, key: str, *, positive: bool = False,
               default: Any = ..., lo: float | None = None, hi: float | None = None) -> float:
    """A finite real scalar attribute (``obj.attrs[key]``), range-checked.

    Raises
    ------
    FrfidError
        ``file: /group.attrs[key]: expected ..., got ...``.
    """
    where = f"{_name(obj)}.attrs[{key!r}]"
    if key not in obj.attrs:
        if default is ...:
            raise FrfidError(f"{where}: missing")
        return default
    raw = obj.attrs[key]
    try:
        arr = np.asarray(raw)
        value = float(arr.item()) if arr.size == 1 and arr.dtype.kind in "biuf" else None
    except (TypeError, ValueError, OverflowError):
        value = None
    ok = value is not None and math.isfinite(value)
    if ok and positive:
        ok = value > 0
    if ok and lo is not None:
        ok = value >= lo
    if ok and hi is not None:
        ok = value <= hi
    if not ok:
        kind = "a positive finite number" if positive else "a finite number"
        rng = "" if lo is None and hi is None else f" in [{lo}, {hi}]"
        raise FrfidError(f"{where}: expected {kind}{rng}, got {_short(raw)}")
    return value  # type: ignore[return-value]


def attr_text(obj: h5py.HLObject, key: str, default: Any = ...) -> str:
    """A string attribute (bytes decoded as UTF-8)."""
    where = f"{_name(obj)}.attrs[{key!r}]"
    if key not in obj.attrs:
        if default is ...:
            raise FrfidError(f"{where}: missing")
        return default
    raw = obj.attrs[key]
    if isinstance(raw, bytes):
        try:
            return raw.decode()
        except UnicodeDecodeError:
            raise FrfidError(f"{where}: expected UTF-8 text") from None
    if isinstance(raw, str):
        return raw
    raise FrfidError(f"{where}: expected a string, got {_short(raw)}")


def read_array(
    obj: h5py.Group,
    key: str,
    *,
    ndim: int | tuple[int, ...] | None = None,
    kinds: str = "biuf",
    finite: bool = True,
    max_bytes: int = MAX_DATASET_BYTES,
) -> np.ndarray:
    """Read a numeric dataset after checking its dtype, rank and size (before allocating).

    Parameters
    ----------
    obj : h5py.Group
    key : str
        Member name.
    ndim : int or tuple of int, optional
        Allowed ranks.
    kinds : str
        Allowed numpy dtype kinds (``"biuf"`` real, ``"c"`` complex).
    finite : bool
        Refuse NaN/inf.
    max_bytes : int
        Refuse larger datasets.

    Raises
    ------
    FrfidError
        Missing, not a dataset, wrong dtype/rank, too large or non-finite.
    """
    where = f"{obj.file.filename}: {obj.name.rstrip('/')}/{key}"
    ds = check_dataset(obj, key, ndim=ndim, kinds=kinds, max_bytes=max_bytes)
    arr = ds[()]
    arr = np.asarray(arr)
    if finite and arr.dtype.kind in "fc" and not np.all(np.isfinite(arr)):
        raise FrfidError(f"{where}: expected a finite array (found NaN or inf)")
    return arr


def check_dataset(
    obj: h5py.Group,
    key: str,
    *,
    ndim: int | tuple[int, ...] | None = None,
    kinds: str = "biuf",
    max_bytes: int = MAX_DATASET_BYTES,
) -> h5py.Dataset:
    """Check a numeric dataset's dtype, rank and size from its metadata (nothing is read).

    Parameters are those of :func:`read_array`.

    Returns
    -------
    h5py.Dataset
        The dataset, unread.

    Raises
    ------
    FrfidError
        Missing, not a dataset, wrong dtype/rank or too large.
    """
    where = f"{obj.file.filename}: {obj.name.rstrip('/')}/{key}"
    if key not in obj:
        raise FrfidError(f"{where}: missing")
    ds = obj[key]
    if not isinstance(ds, h5py.Dataset):
        raise FrfidError(f"{where}: expected a dataset, got a group")
    if ds.dtype.kind not in kinds:
        want = {"biuf": "real numbers", "biufc": "numbers", "c": "complex numbers"}.get(
            kinds, f"dtype kind in {kinds!r}")
        raise FrfidError(f"{where}: expected {want}, got dtype {ds.dtype}")
    shape = ds.shape or ()
    allowed = (ndim,) if isinstance(ndim, int) else ndim
    if allowed is not None and len(shape) not in allowed:
        raise FrfidError(f"{where}: expected {' or '.join(map(str, allowed))}-D, got shape {shape}")
    nbytes = math.prod(shape) * ds.dtype.itemsize
    if nbytes > max_bytes:
        raise FrfidError(f"{where}: {nbytes / 2**30:.3g} GiB is more than frfid reads"
                         f" ({max_bytes / 2**30:.3g} GiB)")
    return ds


#: Optional ``/frf`` datasets: those with H's shape, and those with only H's line count
#: (``S``, ``PS`` are n x n and n x m).
FRF_SAME_SHAPE = ("H_sens", "coherence", "H_std", "H_std_noise", "H_std_nonlinear")
FRF_SAME_LINES = ("S", "PS")


def check_frf_group(g: h5py.Group, path: str | Path) -> None:
    """Check the ``/frf`` datasets' dtypes and shapes against ``freq`` and ``H`` (metadata only).

    ``freq`` must be 1-D real (Hz), ``H`` 3-D numeric ``(n_out, n_in, n_freq)`` with
    ``n_freq = freq.size``, the optional datasets :data:`FRF_SAME_SHAPE` exactly H's
    shape and :data:`FRF_SAME_LINES` 3-D with ``n_freq`` lines. Missing ``freq``/``H``
    are the readers' to report (a file may hold an FRF group without them).

    Raises
    ------
    FrfidError
        ``PATH: /frf/NAME: expected ..., got ...``.
    """
    freq = check_dataset(g, "freq", ndim=1) if "freq" in g else None
    H = check_dataset(g, "H", ndim=3, kinds="biufc") if "H" in g else None
    if H is None:
        return
    if freq is not None and H.shape[2] != freq.shape[0]:
        raise FrfidError(
            f"{path}: /frf/H: expected shape (n_out, n_in, {freq.shape[0]}), got {H.shape}")
    for key in (*FRF_SAME_SHAPE, *FRF_SAME_LINES):
        if key not in g:
            continue
        arr = check_dataset(g, key, kinds="biufc")
        if key in FRF_SAME_SHAPE and arr.shape != H.shape:
            raise FrfidError(f"{path}: /frf/{key}: expected shape {H.shape}, got {arr.shape}")
        if key in FRF_SAME_LINES and (len(arr.shape) != 3 or arr.shape[2] != H.shape[2]):
            raise FrfidError(
                f"{path}: /frf/{key}: expected shape (n, m, {H.shape[2]}), got {arr.shape}")


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
