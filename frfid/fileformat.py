"""The frfid HDF5 file (format version 2, documented in ``docs/FORMAT.md``).

Version 2 (this one) differs from version 1 in the ``/tune`` margins (``modulus_margin``
is 1/Ms, the peak of |S| is ``peak_sensitivity_db``) and adds ``/experiment`` attr
``input_kind``; the readers of every stage still read version-1 files.

Every write is atomic: the new content goes to a temporary file in the same folder,
which then replaces the target with :func:`os.replace`. A later stage updates a file by
copying it, adding its group to the copy and replacing the original, so the raw
measurement data is never rewritten and a failure leaves the original untouched.

The guarantees (``docs/RELIABILITY.md``):

- a write failure (disk full, file too large, no permission, read-only file system) is a
  one-line :class:`FrfidError` naming the file; the temporary file is removed and the
  original is untouched. HDF5 writes go through a guarded Python file object, so a failed
  write never leaves the HDF5 library with a half-closed file (which segfaulted at exit);
- a read-modify-write update holds an exclusive lock (``fcntl.flock`` on the target
  itself) from the copy to the replace: concurrent updates are serialised, none is lost;
  a lock not obtained within :data:`LOCK_TIMEOUT_S` is a one-line "busy" error;
- updates keep the target's mode (and owner), refuse read-only files and update the
  target of a symbolic link (the link stays a link);
- temporary files carry the writer's PID (``.<name>.<pid>.<random>.tmp.h5``, figures
  ``.<name>.<pid>.tmp.png``); the next write into that folder removes those whose process
  is gone (a run killed by SIGKILL);
- a file of another kind (a measurement, a results file, a file that is not frfid's) is
  never replaced by a write of one kind (:func:`check_output`).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import re
import shutil
import signal
import stat
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from frfid import schema
from frfid.errors import FrfidError, named_in
from frfid.frf import FRF
from frfid.h5check import read_array
from frfid.inputkind import read_input_kind
from frfid.util import json_default

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "LOCK_TIMEOUT_S",
    "Interrupted",
    "check_output",
    "check_updatable",
    "content_stamp",
    "feed_content",
    "file_kind",
    "file_version",
    "install_signal_handlers",
    "locked",
    "mark_format_version",
    "memory_file",
    "open_for_reading",
    "os_error_reason",
    "read_frf",
    "read_frf_units",
    "read_json_attr",
    "remove_stale_temps",
    "signal_received",
    "unchanged_by",
    "update_file",
    "write_error",
    "write_json_attr",
    "write_new_file",
    "write_root_attrs",
]

FORMAT_NAME = "frfid"
FORMAT_VERSION = 3
_FRF_OPTIONAL = ("H_sens", "S", "PS", "coherence", "H_std")

#: Seconds an update waits for another frfid command's lock on the same file before it
#: gives up with a "busy" error (environment variable ``FRFID_LOCK_TIMEOUT`` overrides).
LOCK_TIMEOUT_S = 30.0

_TEMP_RES = (
    re.compile(r"^\..+\.(\d+)\.[A-Za-z0-9]+\.tmp\.h5$"),
    re.compile(r"^\..+\.(\d+)\.tmp\.png$"),  # figures (frfid.figcache, frfid.analyze)
)


# ----------------------------------------------------------------------------- signals


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived; unwinds (removing temporary files) to the CLI's exit.

    A :class:`KeyboardInterrupt` (so no ``except Exception`` on the way swallows it, and
    click turns it into its abort like Ctrl-C); ``signum`` says which signal.
    """

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


_received: list[int] = []


def _on_signal(signum: int, frame: Any) -> None:  # noqa: ARG001
    _received.append(signum)
    raise Interrupted(signum)


def install_signal_handlers() -> None:
    """SIGINT/SIGTERM raise :class:`Interrupted`; SIGXFSZ is ignored (writes get EFBIG).

    Called by the CLI's entry point (main thread only). Every write helper here removes
    its temporary file on the way out, and checks :func:`signal_received` before it
    replaces a target, so a signal during a write never lands a file nor is swallowed.
    """
    import threading

    if threading.current_thread() is not threading.main_thread():
        return
    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    if hasattr(signal, "SIGXFSZ"):
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)


def signal_received() -> int | None:
    """The first SIGINT/SIGTERM received by this process (None if none)."""
    return _received[0] if _received else None


def _check_signals() -> None:
    if _received:
        raise Interrupted(_received[0])


# ------------------------------------------------------------------------ write errors


def write_error(path: str | Path, exc: OSError) -> FrfidError:
    """One line for a failed write: the file, and what the OS said (ENOSPC, EFBIG, ...)."""
    return FrfidError(f"{path}: cannot write ({os_error_reason(exc)}); nothing was changed")


def os_error_reason(exc: OSError) -> str:
    """What the OS said about a failed write, with a hint and the errno's name:
    ``No space left on device: the disk is full, ENOSPC`` (:func:`write_error`'s reason)."""
    code = errno.errorcode.get(exc.errno or 0, "")
    reason = exc.strerror or str(exc).split("(")[0].strip() or type(exc).__name__
    hint = {
        errno.ENOSPC: "the disk is full",
        errno.EFBIG: "file size limit reached",
        errno.EDQUOT: "disk quota exceeded",
        errno.EACCES: "permission denied",
        errno.EPERM: "permission denied",
        errno.EROFS: "read-only file system",
    }.get(exc.errno or 0)
    text = reason if hint is None or hint.lower() in reason.lower() else f"{reason}: {hint}"
    return f"{text}{', ' + code if code else ''}"


class _GuardedFile:
    """A binary file object for h5py that remembers the first OS error instead of failing.

    After a failed write, later writes are dropped, so the HDF5 library can still close the
    file (it flushes metadata on close; with the plain driver that second failure left the
    library with a half-closed file and crashed the interpreter at exit). The caller raises
    :attr:`error` after closing and deletes the temporary file.
    """

    def __init__(self, raw: Any) -> None:
        self.raw = raw
        self.error: OSError | None = None

    def _guard(self, call: Callable[[], Any], fallback: Any) -> Any:
        if self.error is not None:
            return fallback
        try:
            return call()
        except OSError as exc:
            self.error = exc
            return fallback

    def seek(self, offset: int, whence: int = 0) -> int:
        return self._guard(lambda: self.raw.seek(offset, whence), offset)

    def tell(self) -> int:
        return self._guard(self.raw.tell, 0)

    def read(self, size: int = -1) -> bytes:
        return self.raw.read(size)

    def readinto(self, buffer: Any) -> int:
        return self.raw.readinto(buffer)

    def write(self, data: Any) -> int:
        return self._guard(lambda: self.raw.write(data), len(memoryview(data)))

    def truncate(self, size: int | None = None) -> int | None:
        return self._guard(lambda: self.raw.truncate(size), size)

    def flush(self) -> None:
        self._guard(self.raw.flush, None)


def _write_hdf5(tmp: Path, mode: str, fill: Callable[[h5py.File], None]) -> None:
    """Open ``tmp`` (mode ``"w"`` or ``"r+"``), run ``fill``, close, flush to disk."""
    with open(tmp, "w+b" if mode == "w" else "r+b") as raw:
        guard = _GuardedFile(raw)
        with h5py.File(guard, mode, locking=False) as f, _written_back(raw.fileno()) as early:
            fill(f)
        if guard.error is None and early:  # reported once per descriptor: see _written_back
            guard.error = early[0]
        if guard.error is None:
            guard._guard(lambda: (raw.flush(), os.fsync(raw.fileno())), None)
        if guard.error is not None:
            raise guard.error


WRITEBACK_PERIOD_S = 0.4  # how often a long write's data written so far goes to the disk


@contextmanager
def _written_back(fd: int) -> Iterator[list[OSError]]:
    """While a file is being filled, send what is written so far to the disk every
    :data:`WRITEBACK_PERIOD_S` (``os.fdatasync`` in a helper thread, which holds no lock
    and touches nothing but the descriptor), so that the final ``fsync`` (the write's last
    step before the atomic rename) waits only for the rest: a 100 s measurement writes
    ~77 MB, whose ``fsync`` at the end cost ~0.15 s of waiting (issue 15 item 4); a write
    shorter than one period never syncs early.

    Yields the list that receives the helper's error (it stops at the first), which the
    caller must treat as a failed write: Linux reports a write-back error (EIO, ENOSPC
    on thin or network storage) to one ``fsync``/``fdatasync`` of a descriptor only, so
    after the helper has seen it the final ``fsync`` of the same descriptor succeeds and
    a file with lost pages would be landed (hos26; it used to be left to the final
    ``fsync``)."""
    import threading

    done = threading.Event()
    datasync = getattr(os, "fdatasync", os.fsync)  # macOS has no fdatasync
    errors: list[OSError] = []

    def sync() -> None:
        while not done.wait(WRITEBACK_PERIOD_S):
            try:
                datasync(fd)
            except OSError as exc:
                errors.append(exc)
                return

    helper = threading.Thread(target=sync, name="frfid-writeback", daemon=True)
    helper.start()
    try:
        yield errors
    finally:
        done.set()
        helper.join()


# ---------------------------------------------------------------------- temporary files


def _pid_alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_temps(folder: str | Path) -> list[Path]:
    """Remove ``.<name>.<pid>.<random>.tmp.h5`` and ``.<name>.<pid>.tmp.png`` files of
    processes that are gone.

    Returns
    -------
    list of Path
        The files removed (a folder that cannot be listed gives an empty list).
    """
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for entry in entries:
        m = next((m for r in _TEMP_RES if (m := r.match(entry.name))), None)
        if m is None or int(m.group(1)) == os.getpid() or _pid_alive(int(m.group(1))):
            continue
        with contextlib.suppress(OSError):
            os.unlink(entry.path)
            removed.append(Path(entry.path))
    return removed


def _temp_path(target: Path, mode: int | None = None) -> Path:
    """A new empty temporary file next to ``target``, named with this process's PID."""
    remove_stale_temps(target.parent)
    for _ in range(100):
        name = target.parent / f".{target.name}.{os.getpid()}.{os.urandom(4).hex()}.tmp.h5"
        try:
            fd = os.open(name, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600)
        except FileExistsError:
            continue
        os.close(fd)
        if mode is None:  # a new file gets the usual mode (umask)
            umask = os.umask(0)
            os.umask(umask)
            mode = 0o666 & ~umask
        os.chmod(name, mode)
        return name
    raise FrfidError(f"{target}: cannot create a temporary file next to it")


# ------------------------------------------------------------------------------ locking


def _lock_timeout() -> float:
    try:
        return max(0.0, float(os.environ.get("FRFID_LOCK_TIMEOUT", LOCK_TIMEOUT_S)))
    except ValueError:
        return LOCK_TIMEOUT_S


@contextmanager
def locked(target: str | Path, timeout_s: float | None = None) -> Iterator[Path]:
    """Hold the exclusive ``fcntl.flock`` lock of an existing file.

    The lock is on the file itself (no lock files left around). A writer replaces the
    file with a new inode, so after obtaining the lock this checks that the path still
    names the locked inode, and locks the new one otherwise. Waits up to ``timeout_s``
    (default :data:`LOCK_TIMEOUT_S`, or the environment variable ``FRFID_LOCK_TIMEOUT``).

    Raises
    ------
    FrfidError
        Not obtained in time ("busy"), or the file cannot be opened.
    """
    target = Path(target)
    wait = _lock_timeout() if timeout_s is None else timeout_s
    deadline = time.monotonic() + wait
    while True:
        try:
            fd = os.open(target, os.O_RDONLY)
        except OSError as exc:
            raise FrfidError(f"{target}: cannot open to lock it ({exc.strerror})") from None
        try:
            while True:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    if time.monotonic() >= deadline:
                        raise FrfidError(
                            f"{target}: busy: another frfid command is changing it (waited"
                            f" {wait:g} s); try again when it has finished"
                        ) from None
                    time.sleep(0.05)
            try:
                same = os.stat(target).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                yield target
                return
        finally:
            os.close(fd)  # releases the lock


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


# --------------------------------------------------------------------- output checking


def file_kind(path: str | Path) -> str:
    """What an existing file is: ``"measurement"``, ``"results"``, ``"frfid"`` (another
    frfid file), ``"hdf5"`` (not frfid's), ``"other"`` (not HDF5) or ``"missing"``."""
    path = Path(path)
    if not path.exists():
        return "missing"
    if not path.is_file() or not h5py.is_hdf5(path):
        return "other"
    try:
        with h5py.File(path, "r", locking=False) as f:
            if _text(f.attrs.get("kind")) == "results":
                return "results"
            if "experiment" in f or "frf" in f:
                return "measurement"
            return "frfid" if _text(f.attrs.get("format")) == FORMAT_NAME else "hdf5"
    except (OSError, KeyError, ValueError, TypeError):
        return "other"


def _text(value: Any) -> str | None:
    if isinstance(value, bytes):
        return value.decode(errors="replace")
    return value if isinstance(value, str) else None


def check_output(
    path: str | Path,
    kind: str,
    *,
    force: bool = False,
    option: str = "out",
    inputs: tuple[str | Path, ...] = (),
) -> Path:
    """Check an output file before any long work; returns the path a write will replace.

    Parameters
    ----------
    path : str or Path
        The output file (a symbolic link is followed: its target is written).
    kind : {"measurement", "results"}
        What will be written. An existing file is replaced only when it is of the same
        kind, and a measurement only with ``force`` (results are always replaced).
    force : bool
    option : str
        The option named in errors.
    inputs : tuple of paths
        Input files of the command; the output may not be one of them.

    Raises
    ------
    FrfidError
        A folder, not ``.h5``, an input, a file of another kind, an existing measurement
        without ``force``, a read-only file, or a folder that cannot be written.
    """
    given = Path(path)
    if given.is_dir():
        raise FrfidError(f"{option} {given}: is a folder; expected a file name", **named_in(option))
    if given.suffix.lower() not in (".h5", ".hdf5"):
        raise FrfidError(f"{option} {given}: expected an .h5 or .hdf5 file name",
                         **named_in(option))
    target = Path(os.path.realpath(given))
    for inp in inputs:
        if Path(inp).exists() and target == Path(os.path.realpath(inp)):
            raise FrfidError(f"{option} {given}: is an input file of this command; choose"
                             " another name", **named_in(option))
    have = file_kind(target)
    if have != "missing":
        if have != kind:
            what = {"frfid": "an frfid file of another kind", "hdf5": "an HDF5 file not"
                    " written by frfid", "other": "not an frfid file"}.get(have, f"a {have} file")
            raise FrfidError(f"{option} {given}: exists and is {what}; refusing to replace it"
                             f" with a {kind} file (choose another name)", **named_in(option))
        if kind == "measurement" and not force:
            raise FrfidError(f"{given}: exists; use `force=True` to replace it")
        _check_writable_file(target, given)
    parent = target.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise FrfidError(f"{option} {given}: cannot write ({parent} is not a folder)",
                         **named_in(option))
    if not os.access(parent, os.W_OK | os.X_OK):
        reason = "read-only file system" if _read_only_fs(parent) else "permission denied"
        raise FrfidError(f"{option} {given}: cannot write into {parent} ({reason})",
                         **named_in(option))
    return target


def _read_only_fs(folder: Path) -> bool:
    try:
        return bool(os.statvfs(folder).f_flag & os.ST_RDONLY)
    except OSError:
        return False


def _check_writable_file(target: Path, given: Path | None = None) -> None:
    st = target.stat()
    if not st.st_mode & (stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH) or not os.access(
        target, os.W_OK
    ):
        raise FrfidError(
            f"{given or target}: read-only file (mode {stat.S_IMODE(st.st_mode):04o});"
            " refusing to change it (chmod u+w to allow)"
        )


def _keep_identity(tmp: Path, target: Path) -> None:
    """Give the temporary file the target's mode and (when allowed) owner."""
    st = target.stat()
    os.chmod(tmp, stat.S_IMODE(st.st_mode))
    if st.st_uid != os.getuid() or st.st_gid != os.getgid():
        with contextlib.suppress(OSError):
            os.chown(tmp, st.st_uid, st.st_gid)
            os.chmod(tmp, stat.S_IMODE(st.st_mode))  # chown may clear setuid bits


# ------------------------------------------------------------------------------ reading


@contextmanager
def open_for_reading(path: str | Path) -> Iterator[h5py.File]:
    """Open an HDF5 file read-only, with a one-line error if it is missing or not HDF5.

    The file is checked first (:func:`frfid.h5check.check_file`): newer format versions,
    external links, dangling or looping links and datasets declaring more data than the
    file could hold are refused. Inside the ``with`` block, a malformed member that makes
    the reader fail (a missing key, a value of the wrong type) becomes a one-line
    :class:`FrfidError` naming the file.
    """
    from frfid.h5check import check_file

    path = Path(path)
    if not path.is_file():
        raise FrfidError(f"{path}: file not found")
    try:
        # HDF5's own flock is off: frfid never changes a file in place, and an update
        # holds its own exclusive lock on the target (see locked()).
        f = h5py.File(path, "r", locking=False)
    except (OSError, RuntimeError, ValueError):
        raise FrfidError(f"{path}: not an HDF5 file (or a corrupt one)") from None
    try:
        try:
            check_file(f, path)
            yield f
        except FrfidError:  # already one line (a FrfidError is a ValueError: not malformed)
            raise
        except (KeyError, ValueError, TypeError, IndexError, AttributeError, RuntimeError,
                json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise FrfidError(f"{path}: malformed frfid file ({_brief(exc)})") from None
        except OSError as exc:
            raise FrfidError(f"{path}: cannot read ({_brief(exc)})") from None
        except MemoryError:
            raise FrfidError(f"{path}: a dataset is too large to read into memory") from None
    finally:
        f.close()


def _brief(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= 160 else text[:157] + "..."


# ------------------------------------------------------------------------------ writing


def write_new_file(
    path: str | Path,
    fill: Callable[[h5py.File], None],
    force: bool = False,
    kind: str | None = None,
) -> Path:
    """Create an HDF5 file atomically.

    Parameters
    ----------
    path : str or Path
        Target file; its folder is created if needed. A symbolic link is followed.
    fill : callable
        ``fill(h5file)`` writes the content into the open (temporary) file.
    force : bool
        Replace an existing file; otherwise an existing target is an error.
    kind : {"measurement", "results"}, optional
        What is written: with it, :func:`check_output` refuses to replace a file of
        another kind.

    Returns
    -------
    Path
        The target path.

    Raises
    ------
    FrfidError
        The target exists (without ``force``), is of another kind or read-only, or the
        write failed (the message names the file; nothing is left behind).
    """
    path = Path(path)
    if kind is not None:
        target = check_output(path, kind, force=force, option=str(path) + ":")
    else:
        if path.exists() and not force:
            raise FrfidError(f"{path}: exists; use `force=True` to replace it")
        target = Path(os.path.realpath(path))
        if target.exists():
            _check_writable_file(target, path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise write_error(target.parent, exc) from None
    with locked(target) if target.exists() else contextlib.nullcontext(target):
        tmp = None
        try:
            tmp = _temp_path(target)
            if target.exists():
                _keep_identity(tmp, target)
            _write_hdf5(tmp, "w", fill)
            _check_signals()
            _land(tmp, target, replace=force)
        except OSError as exc:
            raise write_error(path, exc) from None
        finally:
            if tmp is not None:
                tmp.unlink(missing_ok=True)
    return path


def _land(tmp: Path, target: Path, replace: bool) -> None:
    """Move the finished temporary file onto the target.

    Without ``replace`` the target must still be absent: a hard link creates it only if
    it does not exist (two concurrent runs cannot both land a new measurement).
    """
    if replace:
        os.replace(tmp, target)
        return
    try:
        os.link(tmp, target)
    except FileExistsError:
        raise FrfidError(f"{target}: exists (written meanwhile by another command); use"
                         " `force=True` to replace it") from None
    except OSError as exc:
        if exc.errno not in (errno.EPERM, errno.ENOTSUP, errno.EXDEV, errno.EMLINK):
            raise
        if target.exists():
            raise FrfidError(f"{target}: exists; use `force=True` to replace it") from None
        os.replace(tmp, target)


def check_updatable(path: str | Path) -> Path:
    """Refuse, before any work, a file that :func:`update_file` would refuse as read-only.

    Commands that compute and then update an input (``fit``, ``tune``) call this first,
    so a read-only file is a one-line error at once, not after the computation.

    Returns
    -------
    Path
        The file the update would write (a symbolic link resolved).

    Raises
    ------
    FrfidError
        Missing, or read-only (no write bit, or not writable by this user).
    """
    path = Path(path)
    target = Path(os.path.realpath(path))
    if not target.is_file():
        raise FrfidError(f"{path}: file not found")
    _check_writable_file(target, path)
    return target


def update_file(path: str | Path, change: Callable[[h5py.File], None],
                keep_unchanged: bool = False) -> Path:
    """Change an existing HDF5 file atomically (lock, copy, change the copy, replace).

    ``change(h5file)`` receives the copy opened read/write, taken while the lock is held,
    so concurrent updates of one file are serialised and none is lost. If it raises, the
    original file is left exactly as it was. The file keeps its mode and owner; a
    symbolic link is followed (the target is updated, the link kept); a read-only file
    is refused.

    With ``keep_unchanged``, ``change`` first runs (under the same lock) on an in-memory
    copy of everything but the raw records (``/experiment``); when that gives the file's
    own content again, every dataset and attribute equal except the ``created``
    timestamps (:func:`unchanged_by`), nothing is written: the file, its timestamps and
    its modification time are kept. This spares a re-run that computes the same numbers
    (a warm ``frfid pipeline``) the copy of the whole file (70 MB for a 100 s measurement:
    about 0.25 s of copy and fsync per update). A ``change`` that reads the raw records
    takes the ordinary path.

    Raises
    ------
    FrfidError
        Missing, not HDF5, malformed, read-only, busy, or the write failed.
    """
    path = Path(path)
    target = Path(os.path.realpath(path))
    with open_for_reading(path):
        pass
    _check_writable_file(target, path)
    with locked(target):
        if keep_unchanged and unchanged_by(target, change):
            return path
        tmp = None
        try:
            tmp = _temp_path(target, stat.S_IMODE(target.stat().st_mode))
            shutil.copyfile(target, tmp)
            _keep_identity(tmp, target)
            _write_hdf5(tmp, "r+", change)
            _check_signals()
            os.replace(tmp, target)
        except OSError as exc:
            raise write_error(path, exc) from None
        finally:
            if tmp is not None:
                tmp.unlink(missing_ok=True)
    return path


#: Attributes and datasets an update rewrites with the same meaning on every run.
_TIMESTAMPS = frozenset({"created"})


def file_version(path: str | Path) -> tuple[int, int, int]:
    """An identity of a file's current version: (device, inode, modification time in ns).

    :func:`update_file` replaces a file by a new one (another inode), so the identity taken
    before and after an update differs exactly when the update wrote the file; an update
    that ``keep_unchanged`` found to give the same content leaves it equal. A symbolic link
    is followed, as :func:`update_file` follows it.

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.NamedTemporaryFile() as f:
    ...     file_version(f.name) == file_version(f.name)
    True
    """
    st = os.stat(path)
    return st.st_dev, st.st_ino, st.st_mtime_ns


def feed_content(h: Any, source: h5py.Group, roots: tuple[str, ...] | None = None, *,
                 skip_attrs: frozenset[str] = frozenset({"created", "frfid_version"}),
                 skip_members: frozenset[str] = frozenset(), data_skip_prefix: str = "") -> None:
    """Feed a :mod:`hashlib` object with an HDF5 tree's content: every member's name, its
    attributes (sorted; but ``skip_attrs``), each dataset's dtype, shape and bytes.

    The one walker behind :func:`content_stamp`, :func:`unchanged_by` and
    :func:`frfid.figcache.hdf5_digest` (each with its own rules of what does not count).

    Parameters
    ----------
    h : hashlib hash
        Updated in place.
    source : h5py.Group
        An open file or group.
    roots : tuple of str, optional
        Only these top-level members (missing ones are skipped); None: the root's
        attributes and every top-level member but ``skip_members``.
    skip_attrs : frozenset of str
        Attributes rewritten with the same meaning on every run.
    skip_members : frozenset of str
        Top-level members left out (with ``roots`` None).
    data_skip_prefix : str
        Datasets whose path starts with it are fed by name and attributes only (the raw
        records, most of a measurement file's bytes).

    Examples
    --------
    >>> import hashlib
    >>> with h5py.File("frfid-doc.h5", "w", driver="core", backing_store=False) as f:
    ...     f["frf/H"] = [1.0, 2.0]
    ...     f["frf"].attrs["created"] = "2026-12-17"
    ...     a = hashlib.sha256(); feed_content(a, f, ("frf",))
    ...     f["frf"].attrs["created"] = "2026-12-18"
    ...     b = hashlib.sha256(); feed_content(b, f, ("frf",))
    >>> a.hexdigest() == b.hexdigest()
    True
    """
    def feed(name: str, obj: Any) -> None:
        h.update(f"{name}|".encode())
        _feed_attrs(h, obj, skip_attrs)
        if isinstance(obj, h5py.Dataset) and not (
                data_skip_prefix and name.startswith(data_skip_prefix)):
            _feed_value(h, obj[()])

    if roots is None:
        _feed_attrs(h, source, skip_attrs)
        roots = tuple(sorted(n for n in source if n not in skip_members))
    for root in roots:
        if root in source:
            feed(root, source[root])
            if isinstance(source[root], h5py.Group):
                source[root].visititems(lambda name, obj, r=root: feed(f"{r}/{name}", obj))


def _feed_attrs(h: Any, obj: Any, skip: frozenset[str]) -> None:
    for key in sorted(set(obj.attrs) - skip):
        h.update(f"{key}=".encode())
        _feed_value(h, obj.attrs[key])


def _feed_value(h: Any, value: Any) -> None:
    """dtype, shape and bytes; an object array (h5py's variable-length strings) by its
    items' repr, since its buffer holds pointers that differ on every read."""
    arr = np.asarray(value)
    h.update(f"{arr.dtype.str}{arr.shape}|".encode())
    h.update(repr(arr.tolist()).encode() if arr.dtype.kind == "O" else arr.tobytes())


def content_stamp(source: str | Path | h5py.Group, groups: tuple[str, ...] = ("frf",)) -> str:
    """BLAKE2b (hex, 32 bytes) of what a stage reads from a file: the ``groups``' every member's
    name, attributes but ``created``/``frfid_version``, dataset dtype, shape and bytes
    (:func:`feed_content`).

    ``source`` is a path or an open file. ``frfid fit`` takes it of ``/frf`` before it
    reads the FRF and :func:`frfid.fit.store.write_fits` compares it under the update's
    lock (``frfid tune``: ``/frf`` and ``/fit``, :func:`frfid.tune.store.write_tunes`), so
    a measurement or fit that landed meanwhile is never overwritten by a stale result.
    The stamp is compared within one process, never stored: BLAKE2b rather than SHA-256
    for speed (1.6-1.8x here; a measurement's ``/frf`` is 6 MB, stamped twice per stage).
    """
    if not isinstance(source, h5py.Group):
        with open_for_reading(source) as f:
            return content_stamp(f, groups)
    import hashlib

    h = hashlib.blake2b(digest_size=32)
    feed_content(h, source, groups)
    return h.hexdigest()


def memory_file() -> h5py.File:
    """A new empty HDF5 file in memory only (never written to disk), for dry runs whose
    content is compared with a file's (:func:`unchanged_by`, the results store)."""
    import uuid

    return h5py.File(f"frfid-dry-{uuid.uuid4().hex}.h5", "w", driver="core",
                     backing_store=False)


def unchanged_by(path: str | Path, change: Callable[[h5py.File], None]) -> bool:
    """Whether ``change`` would leave the file's content as it is (see :func:`update_file`'s
    ``keep_unchanged``): ``change`` runs on an in-memory copy of every group and attribute
    but ``/experiment``, which is then compared with the file, ``created`` ignored.

    False when ``change`` needs what the copy leaves out (it raises there; the ordinary
    update then runs it on the whole file) or when anything differs.
    """
    with open_for_reading(path) as src, memory_file() as mem:
        for key, value in src.attrs.items():
            mem.attrs[key] = value
        for name in src:
            if name != schema.EXPERIMENT:
                src.copy(src[name], mem, name=name)
        try:
            change(mem)
        except Exception:  # noqa: BLE001 - the real update reports it, on the whole file
            return False
        return _same_content(src, mem, skip=frozenset({schema.EXPERIMENT}))


def _same_content(a: h5py.Group, b: h5py.Group, skip: frozenset[str] = frozenset()) -> bool:
    """Equal members, attributes and dataset bytes (dtype and shape too), ignoring
    :data:`_TIMESTAMPS` and the top-level members named in ``skip``: what equal
    :func:`feed_content` digests mean, compared member by member (and stopping at the
    first difference) instead of hashing both trees: SHA-256 of a measurement's 6 MB
    ``/frf`` twice cost ~0.1 s of CPU per update of a warm pipeline (issue 15 item 4)."""
    if not _same_attrs(a, b):
        return False
    names = sorted(n for n in a if n not in skip)
    return names == sorted(n for n in b if n not in skip) and _same_children(a, b, names)


def _same_children(a: h5py.Group, b: h5py.Group, names: list[str]) -> bool:
    """The members ``names`` of two groups, equal. A soft (or external) link is compared
    as a link, by its path, never followed (:func:`feed_content`'s walk does not follow
    links either; in the dry run's copy a link into ``/experiment`` dangles)."""
    for n in names:
        la, lb = a.get(n, getlink=True), b.get(n, getlink=True)
        if _link_key(la) != _link_key(lb):
            return False
        if type(la) is h5py.HardLink and not _same_member(a[n], b[n]):
            return False
    return True


def _link_key(link: Any) -> tuple:
    """A link as compared: its kind, and for a soft or external link where it points."""
    return type(link), getattr(link, "path", None), getattr(link, "filename", None)


def _same_member(a: Any, b: Any) -> bool:
    """One member of :func:`_same_content`: a group's attributes and members, a dataset's
    attributes and value (:func:`_same_value`), a named datatype's attributes and type."""
    if type(a) is not type(b):
        return False
    if isinstance(a, h5py.Group):
        return _same_content(a, b)
    if not _same_attrs(a, b):
        return False
    if isinstance(a, h5py.Dataset):
        return _same_value(a[()], b[()])
    return isinstance(a, h5py.Datatype) and a.dtype == b.dtype


def _same_attrs(a: Any, b: Any) -> bool:
    keys = sorted(set(a.attrs) - _TIMESTAMPS)
    return keys == sorted(set(b.attrs) - _TIMESTAMPS) and all(
        _same_value(a.attrs[k], b.attrs[k]) for k in keys)


def _same_value(a: Any, b: Any) -> bool:
    """What :func:`_feed_value` feeds, equal: dtype, shape and bytes (an object array, i.e.
    variable-length strings, by its items' repr)."""
    x, y = np.asarray(a), np.asarray(b)
    if x.dtype.str != y.dtype.str or x.shape != y.shape:
        return False
    if x.dtype.kind == "O":
        return repr(x.tolist()) == repr(y.tolist())
    return x.tobytes() == y.tobytes()


def write_root_attrs(f: h5py.File, robot: str) -> None:
    """Write the root attributes every frfid file carries."""
    from frfid import __version__

    f.attrs["format"] = FORMAT_NAME
    f.attrs["format_version"] = FORMAT_VERSION
    f.attrs["robot"] = robot
    f.attrs["created"] = datetime.now(UTC).isoformat(timespec="seconds")
    f.attrs["frfid_version"] = __version__


def mark_format_version(f: h5py.File) -> None:
    """Set an frfid file's root ``format_version`` to this version (a stage that writes a
    version-2 group into an older file upgrades its label; files without frfid root
    attrs, e.g. an analyser export holding only ``/frf``, are left without them)."""
    if f.attrs.get("format") in (FORMAT_NAME, FORMAT_NAME.encode()):
        f.attrs["format_version"] = FORMAT_VERSION


def write_json_attr(obj: h5py.Group | h5py.Dataset, name: str, value: Any) -> None:
    """Store a JSON-serialisable value as a string attribute."""
    obj.attrs[name] = json.dumps(value, default=json_default)


def read_json_attr(obj: h5py.Group | h5py.Dataset, name: str, default: Any = None) -> Any:
    """Read an attribute written by :func:`write_json_attr`.

    Raises
    ------
    FrfidError
        Not text, or not valid JSON (the message names the file, the object, the attr).
    """
    if name not in obj.attrs:
        return default
    raw = obj.attrs[name]
    where = f"{obj.file.filename}: {obj.name}.attrs[{name!r}]"
    if isinstance(raw, bytes):
        try:
            raw = raw.decode()
        except UnicodeDecodeError:
            raise FrfidError(f"{where}: expected UTF-8 JSON text") from None
    if not isinstance(raw, str):
        raise FrfidError(f"{where}: expected JSON text, got {type(raw).__name__}")
    try:
        return json.loads(raw)
    except (json.JSONDecodeError, RecursionError) as exc:
        raise FrfidError(f"{where}: not valid JSON ({exc})") from None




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


def read_frf(path: str | Path, extras: bool = False) -> FRF:
    """Read the ``/frf`` group of an frfid (or analyser-exported) HDF5 file.

    Parameters
    ----------
    path : str or Path
    extras : bool
        Also read the estimators' further datasets (``FRF.extras``: ``transient_u``, ...;
        any dataset of ``/frf`` not named above).

    Returns
    -------
    FRF
        With ``fs_hz`` (``/experiment`` attr ``fs``) and ``input_kind``
        (:func:`frfid.inputkind.read_input_kind`), so ``FRF.hold_delay_s`` is the hold
        delay the fit removes.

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
        freq = read_array(g, "freq", ndim=1).astype(float)
        H = read_array(g, "H", ndim=3, kinds="biufc", finite=False)  # NaN lines: fit skips them
        if freq.size < 1:
            raise FrfidError(f"{path}: /frf/freq: expected a 1-D array of frequencies in Hz")
        if not np.all(np.isfinite(freq)) or np.any(freq <= 0) or np.any(np.diff(freq) <= 0):
            raise FrfidError(f"{path}: /frf/freq: expected finite, positive, increasing Hz")
        # Shapes against freq and H: checked when the file was opened (check_frf_group).
        extra = {key: read_array(g, key, kinds="biufc", finite=False)
                 for key in _FRF_OPTIONAL if key in g}
        more = {key: read_array(g, key, kinds="biufc", finite=False) for key in g
                if extras and key not in (*_FRF_OPTIONAL, "freq", "H")
                and isinstance(g[key], h5py.Dataset)}
        kind, _ = read_input_kind(f)
        fs = None
        if "experiment" in f:
            exp = f["experiment"].attrs
            fs = exp.get(schema.stored_name(exp, schema.EXPERIMENT, "fs_hz"))
    try:
        fs_hz = float(np.asarray(fs, dtype=float).reshape(()))
    except (TypeError, ValueError):
        fs_hz = None
    if fs_hz is not None and not (np.isfinite(fs_hz) and fs_hz > 0):
        fs_hz = None
    return FRF(freq, H, **extra, fs_hz=fs_hz, input_kind=kind, extras=more)

