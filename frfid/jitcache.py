"""numba in one place: frfid's jit decorators and where the compiled kernels are cached.

Every numba kernel of frfid (the measurement rig, the Welch estimator, the teleoperation
simulator, the Z-width wall loop of frfid.analyze and the helpers they compile in) is
made by this module:

- :func:`maybe_jit` decorates a function at import time (the simulator's helpers);
- :func:`compiled` compiles a function on first use (the rig and the estimator, so that
  ``import frfid.measure`` does not import numba);
- :func:`numba_enabled` says whether the compiled path is used (``FRFID_NO_NUMBA=1``
  runs every kernel as plain Python, with the same numbers).

All of them use ``numba.njit(cache=True)`` with a cache locator (:func:`register`) that
puts frfid's machine code into

    ``$FRFID_CACHE_DIR`` or ``$NUMBA_CACHE_DIR/frfid`` or ``$XDG_CACHE_HOME/frfid`` or
    ``~/.cache/frfid``, then ``/numba/<group>-<digest>/<subpackage>/``

(``FRFID_NUMBA_USER_CACHE=0``: the package's own ``__pycache__/numba-<group>-<digest>``
folders). ``<group>`` is the kernel group of the function's source file
(:data:`KERNEL_GROUPS`: ``simulate``, ``rig``, ``welch``, ``lti``, ``local``, ``zwidth``) and
``<digest>`` (:func:`group_digest`) hashes the content of that group's source files (the
kernels' own files, every file of a function they compile in and every file a
compiled-in constant is defined in), numba's and Python's versions. numba's own cache
checks only the file of the function it compiles, not the helpers from other files that
it compiles in (numba issue #1833), so an edit of, say, the inverse kinematics would
leave a stale simulator kernel; with the digest any edit of a group's sources gets that
group a fresh folder (the other groups keep theirs: an edit of the LPM does not recompile
the simulator), and any install of the same source (a new venv, a reinstall elsewhere)
finds the kernels another one compiled (numba 0.68 checks a file's content hash, not its
time stamp). Folders unused for :data:`STALE_DAYS` days are removed. An unwritable cache
folder falls back to numba's default locators.

numba writes a cache entry as its index entry then its data file, each to a temporary
name replaced atomically (``os.replace``), and a reader that finds an index entry without
its data file compiles: a process killed while compiling, or two processes compiling the
same kernel at once, leave no half-written entry (the last writer's copy wins; a digest
folder never holds another source's data files). Two processes rarely compile the same
kernel at once: the first to miss it holds a lock until it has saved it, and the others
wait for that entry (:func:`_compile_once`).

numba has no public API for this; the locator follows the documented
``numba.core.caching._CacheLocator`` interface (written by hand for that reason).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
import time
from collections.abc import Callable
from contextlib import suppress
from functools import cache, lru_cache
from pathlib import Path
from typing import Any

__all__ = [
    "KERNEL_GROUPS",
    "KERNEL_SOURCES",
    "NUMBA_ENABLED",
    "STALE_DAYS",
    "cache_root",
    "COMPILE_WAIT_S",
    "compile_wait_s",
    "compiled",
    "digest_sources",
    "file_groups",
    "folder_name",
    "group_digest",
    "maybe_jit",
    "numba_enabled",
    "register",
    "source_digest",
]

_OFF = ("1", "true", "yes")
# read once at import: the decorators below decide when frfid's modules are imported
NUMBA_ENABLED = os.environ.get("FRFID_NO_NUMBA", "") not in _OFF

STALE_DAYS = 14
STALE_S = STALE_DAYS * 86400.0
# The files the compiled kernels are made of (relative to frfid/), per kernel group: every
# module that defines a group's kernels, every function they compile in and every global
# constant they freeze lives in one of its files (tests/test_jitcache.py walks each group's
# call graphs and constants to check it). A group's cache folder is keyed by its files
# alone, so an edit of one group's sources recompiles that group's kernels and keeps the
# others' (the simulator's ~3.5 min of CPU is not paid again for an edit of the LPM); an
# edit anywhere else (plots, stores, readers) keeps every cache.
KERNEL_GROUPS: dict[str, tuple[str, ...]] = {
    "simulate": (  # the teleoperation simulator (frfid.simulate.engine._kernel)
        "kinematics/common.py",
        "kinematics/parallel3.py",
        "kinematics/serial3r.py",
        "physics.py",
        "simulate/channel.py",
        "simulate/controllers.py",
        "simulate/engine.py",
        "simulate/environment.py",
        "simulate/packed.py",
        "simulate/plant.py",
    ),
    "rig": ("measure/rig.py", "physics.py"),  # the closed-loop rig (measure.rig)
    "welch": ("measure/welch.py",),  # the Welch estimator's segment products
    "lti": ("measure/lti.py",),  # the SOS filter cascade (measure's scipy.signal-free path)
    "local": ("measure/local_kernel.py",),  # LPM / LRM per-line solves
    "zwidth": ("analyze/zwidth.py",),  # the Z-width wall loop
}
# every kernel source (a file in several groups, physics.py, is in each)
KERNEL_SOURCES = tuple(sorted({f for files in KERNEL_GROUPS.values() for f in files}))
_PACKAGE = Path(__file__).resolve().parent
# the options of every frfid kernel: nogil so that the two environments of a scenario
# run in parallel threads (frfid.pipeline); numpy's error model (no Python exception
# checks on division)
_OPTIONS = {"cache": True, "nogil": True, "error_model": "numpy"}


def numba_enabled(use_numba: bool = True) -> bool:
    """Whether the compiled kernels are used: ``use_numba`` and not ``FRFID_NO_NUMBA=1``
    (read at each call, so a test can switch it)."""
    return bool(use_numba) and os.environ.get("FRFID_NO_NUMBA", "") not in _OFF


def maybe_jit(func: Callable | None = None, *, inline: bool = False,
              refcounts: bool = True, contract: bool = False) -> Any:
    """Decorator: ``numba.njit(cache=True, nogil=True)`` unless ``FRFID_NO_NUMBA=1``.

    Parameters
    ----------
    func : callable, optional
        The function (``@maybe_jit`` or ``@maybe_jit(inline=True)``).
    inline : bool
        Inline the function into its numba callers (hot helpers: saves the call, which
        passes every array argument as its unpacked fields, and the reference counting
        of array arguments). The function is compiled on its own, once per argument
        types, without reference counting (it must not allocate), and marked for LLVM
        to inline at every call site (numba's ``forceinline``: LLVM's ``alwaysinline``).
        numba's own inlining (``inline="always"``) does it on numba's IR instead and
        re-runs the helper's front end at every call site, nested helpers included: that
        was 61 % of the simulator kernel's compile (and its SSA reconstruction of the
        grown function another 17 %), 5-6x the CPU of this form, for the same machine
        code (the simulator's outputs are bit-identical).
    refcounts : bool
        False compiles the function without numba's reference counting (``_nrt=False``):
        for loops that allocate nothing and only index arrays their callers keep alive.
        numba counts every array argument, view and inlined argument with an atomic
        increment and decrement that its pruning pass often cannot remove inside loops
        (a quarter of the simulator's time before).
    contract : bool
        Let LLVM fuse a multiply and an add into one fused multiply-add (numba's
        ``fastmath={"contract"}``, nothing else of fast-math: no reassociation, NaN and
        infinity as IEEE): one rounding instead of two, so results move at round-off
        level (the uncompiled path, ``FRFID_NO_NUMBA=1``, rounds twice).

    Returns
    -------
    callable
        The numba dispatcher, or ``func`` itself when numba is disabled.
    """
    if func is None:
        return lambda f: maybe_jit(f, inline=inline, refcounts=refcounts, contract=contract)
    if not NUMBA_ENABLED:
        return func
    import numba

    register()
    extra = {"fastmath": {"contract"}} if contract else {}
    if inline:  # compiled once per signature, inlined by LLVM (see the docstring)
        return _deferred_extensions(
            numba.njit(**_OPTIONS, **extra, _nrt=False, forceinline=True)(func))
    options = dict(_OPTIONS) if refcounts else {**_OPTIONS, "_nrt": False}
    return _deferred_extensions(numba.njit(**options, **extra)(func))


_COMPILED: dict[tuple, Callable] = {}


def compiled(func: Callable, signature: Any = None, *, helpers: tuple[str, ...] = (),
             **options: Any) -> Callable:
    """``func`` compiled with numba on first request (numba imported only then).

    Parameters
    ----------
    func : callable
        A plain-Python kernel.
    signature : numba signature, optional
        Explicit signature (compiles it at once, for exactly these types).
    helpers : tuple of str
        Names of plain-Python functions in ``func``'s module that it calls: each is
        compiled (inlined into ``func``) and its module global rebound to the compiled
        version first, so a module can share a helper with a kernel without importing
        numba when it is imported (the rig shares :func:`frfid.physics.joint_torque`).
    **options
        More ``numba.njit`` options (e.g. ``fastmath``), on top of frfid's
        ``cache=True, nogil=True, error_model="numpy"``.

    Returns
    -------
    callable
        The dispatcher, the same object for the same arguments.
    """
    key = (func, str(signature), helpers,
           tuple(sorted((k, str(v)) for k, v in options.items())))
    hit = _COMPILED.get(key)
    if hit is None:
        import numba

        register()
        for name in helpers:
            helper = func.__globals__[name]
            if not hasattr(helper, "py_func"):
                func.__globals__[name] = numba.njit(**_OPTIONS, inline="always")(helper)
        opts = {**_OPTIONS, **options}
        jit = numba.njit(signature, **opts) if signature is not None else numba.njit(**opts)
        hit = _COMPILED[key] = _deferred_extensions(jit(func))
    return hit


def _deferred_extensions(dispatcher: Any) -> Any:
    """Skip numba's scan for extension packages at this dispatcher's first call.

    numba's dispatcher calls ``numba.core.entrypoints.init_all`` before typing its first
    call's arguments: it reads the entry points of every installed distribution
    (``importlib.metadata``; ~0.05-0.1 s with this machine's ~150 packages), the largest
    sizeable part of loading a cached kernel. A kernel loaded from the cache
    (:func:`_load_without_refresh`) needs no extension, and a compile runs the scan
    anyway (the compiler's registry refresh calls ``init_all``), so frfid's
    dispatchers leave it to the compile. This is the per-call
    hook of ``Dispatcher`` (``_compilation_chain_init_hook``, private: no public API
    does this), shadowed per instance.
    """
    dispatcher._compilation_chain_init_hook = _no_hook
    return dispatcher


def _no_hook() -> None:
    """The per-dispatcher hook of :func:`_deferred_extensions`."""


def cache_root() -> Path:
    """The folder holding one sub-folder per frfid source digest."""
    base = os.environ.get("FRFID_CACHE_DIR")
    if not base and os.environ.get("NUMBA_CACHE_DIR"):
        base = os.path.join(os.environ["NUMBA_CACHE_DIR"], "frfid")
    if not base:
        base = os.path.join(
            os.environ.get("XDG_CACHE_HOME") or os.path.join(Path.home(), ".cache"), "frfid"
        )
    return Path(base) / "numba"


def digest_sources(package: Path = _PACKAGE, group: str | None = None) -> list[Path]:
    """The source files a digest covers under ``package``: one group's
    (:data:`KERNEL_GROUPS`), or every kernel source (:data:`KERNEL_SOURCES`) for ``None``."""
    names = KERNEL_SOURCES if group is None else KERNEL_GROUPS[group]
    return sorted(package / name for name in names)


def _digest_files(package: Path, names: Any) -> str:
    import numba

    h = hashlib.sha256(f"{numba.__version__} {sys.version}".encode())
    for path in sorted(package / name for name in names):
        h.update(str(path.relative_to(package)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def _digest(package: Path, group: str | None = None) -> str:
    return _digest_files(package, KERNEL_SOURCES if group is None else KERNEL_GROUPS[group])


@lru_cache(maxsize=1)
def source_digest() -> str:
    """sha256 (16 hex digits) of every kernel source (:func:`digest_sources`), numba's
    and Python's versions."""
    return _digest(_PACKAGE)


@cache
def group_digest(group: str) -> str:
    """:func:`source_digest` of one kernel group's sources (:data:`KERNEL_GROUPS`)."""
    return _digest(_PACKAGE, group)


def file_groups(relative: str) -> tuple[str, ...]:
    """The kernel groups of a source file (path relative to frfid/, ``/``-separated):
    the groups that list it, or every group for a file none lists (so that an
    unlisted kernel module is never served a stale kernel)."""
    groups = tuple(name for name, files in KERNEL_GROUPS.items() if relative in files)
    return groups or tuple(KERNEL_GROUPS)


@cache
def folder_name(relative: str) -> str:
    """The cache folder of the kernels defined in a source file: ``<group>-<digest>``
    (``rig+simulate-<digest>`` over both groups' files for a file of two groups)."""
    groups = file_groups(relative)
    if len(groups) == 1:
        return f"{groups[0]}-{group_digest(groups[0])}"
    names = {f for g in groups for f in KERNEL_GROUPS[g]}
    return "+".join(sorted(groups)) + "-" + _digest_files(_PACKAGE, names)


def _prune(root: Path, keep: str | set[str]) -> None:
    """Mark the folders ``keep`` as used now and remove folders unused for STALE_DAYS
    days (by age, not by count: several checkouts of different sources share the root)."""
    keep = {keep} if isinstance(keep, str) else set(keep)
    now = time.time()
    try:
        for name in keep:
            (root / name).mkdir(parents=True, exist_ok=True)
            os.utime(root / name, (now, now))
        for old in root.iterdir():
            if old.is_dir() and old.name not in keep and now - old.stat().st_mtime > STALE_S:
                shutil.rmtree(old, ignore_errors=True)
    except OSError:
        return


def _relative(py_file: str) -> tuple[Path, str]:
    """(folder of ``py_file``, its path relative to frfid/ with ``/``)."""
    path = Path(py_file).resolve()
    return path.parent, path.relative_to(_PACKAGE).as_posix()


def _cache_path(py_file: str) -> str:
    """Where the kernels of one frfid source file go (see the module docstring)."""
    folder, relative = _relative(py_file)
    name = folder_name(relative)
    if os.environ.get("FRFID_NUMBA_USER_CACHE", "1") == "0":
        return str(folder / "__pycache__" / f"numba-{name}")
    sub = folder.relative_to(_PACKAGE)
    return str(cache_root() / name / (str(sub).replace(os.sep, "_") or "frfid"))


_REGISTERED: list[type] = []
_UNSAVED: list[str] = []
_UNREADABLE: list[str] = []  # cache index files found unreadable (removed)


def _keep_running_when_unsaved(cache_class: type, locator: type) -> None:
    """A cache folder that cannot be written (full disk, ``ulimit -f``, read-only) costs
    the cache, not the run: numba's ``save_overload`` raises the OSError out of the
    kernel's first call (a traceback, or an output file blamed for it); for frfid's
    kernels it becomes one line on stderr per process and the kernel, compiled in
    memory, runs."""
    save = cache_class.save_overload

    def save_overload(self, sig, data):  # noqa: ANN001, ANN202
        try:
            save(self, sig, data)
        except OSError as exc:
            impl = getattr(self, "_impl", None)
            if not isinstance(getattr(impl, "locator", None), locator):
                raise
            if not _UNSAVED:
                sys.stderr.write(f"frfid: numba cache {impl.locator.get_cache_path()}: cannot"
                                 f" write ({exc.strerror or exc}); the kernel is compiled for"
                                 " this run only\n")
            _UNSAVED.append(str(exc))

    cache_class.save_overload = save_overload


#: numba's private ``Cache`` members :func:`_load_without_refresh` calls (numba 0.59-0.68;
#: also the instance attributes ``_enabled``, ``_cache_file``, ``_impl``);
#: when one is missing the patch is not applied (a missing one would otherwise be an
#: AttributeError taken for an unreadable entry: a compile on every run).
_PRIVATE_LOAD_API = ("load_overload", "_index_key", "_guard_against_spurious_io_errors")


def _load_without_refresh(cache_class: type, locator: type) -> None:
    """Load frfid's cached kernels without numba's registry refresh.

    numba's ``Cache.load_overload`` refreshes the target context before it reads a cache
    entry: it imports and installs every typing and lowering registry numba has (the
    CPython builtins, numpy, typed containers, jitclass, ...) and refreshes the typing
    context, about 0.3 s of CPU on the development machine (numba 0.68), the largest
    part of a kernel's first use in a process. Rebuilding a cached kernel needs none of
    them: its machine code is complete (numba caches the linked object code) and refers
    only to the symbols the context's initialisation and the NRT (``rtsys.initialize``,
    which the refresh would also run) install, and to the hash secret of
    ``numba.cpython.hashing`` (imported here, as the refresh would). A kernel that is
    compiled instead (a cache miss) is refreshed by numba's compiler itself
    (``CompilerBase.__init__``), and other packages' kernels keep numba's path.
    """
    if not all(hasattr(cache_class, name) for name in _PRIVATE_LOAD_API):
        return  # another numba than the one this was written for: keep its own load
    try:
        import numba.cpython.hashing  # noqa: F401 - imported by the load below
        from numba.core.runtime import rtsys  # noqa: F401 - started by the load if needed
    except ImportError:
        return
    load = cache_class.load_overload

    def load_overload(self, sig, target_context):  # noqa: ANN001, ANN202
        impl = getattr(self, "_impl", None)
        if not isinstance(getattr(impl, "locator", None), locator):
            return load(self, sig, target_context)
        import numba.cpython.hashing  # noqa: F401 - its symbols, as the refresh would

        try:
            with self._guard_against_spurious_io_errors():
                return _rebuild_entry(self, sig, target_context)
        except Exception as exc:  # noqa: BLE001 - any unreadable entry: compile instead
            return _unreadable_entry(self, exc)

    cache_class.load_overload = load_overload


def _rebuild_entry(cache: Any, sig: Any, target_context: Any) -> Any:
    """numba's ``Cache._load_overload`` (index key, data file, rebuild), with numba's
    runtime started only for machine code that calls it.

    ``rtsys.initialize`` (the NRT: ~0.05-0.08 s of CPU, it compiles the runtime's helper
    module) is needed by code that allocates or counts references; a kernel compiled
    ``_nrt=False`` (the rig's, the SOS filter's) refers to none of the runtime's symbols
    (``NRT_*``, ``nrt_*``), and an entry whose object code is not there to look at is
    treated as needing it. The check reads the cached object code itself, not the
    options a kernel was compiled with (numba's index key does not include them).
    """
    from numba.core.runtime import rtsys

    if not all(hasattr(cache, name) for name in ("_enabled", "_cache_file", "_impl")):
        rtsys.initialize(target_context)  # another numba's Cache: its own load
        return cache._load_overload(sig, target_context)
    if not cache._enabled:
        return None
    data = cache._cache_file.load(cache._index_key(sig, target_context.codegen()))
    if data is None:
        return None
    if _calls_runtime(data):
        rtsys.initialize(target_context)
    return cache._impl.rebuild(target_context, data)


def _calls_runtime(payload: Any) -> bool:
    """Whether a cache entry's machine code refers to numba's runtime (NRT). The payload
    is numba's reduced compile result, its first item the library's serialized state
    ``(name, "object", (object code, bitcode))``; any other shape counts as yes."""
    try:
        name, kind, (code, _bitcode) = payload[0]
    except (TypeError, ValueError, IndexError):
        return True
    if kind != "object" or not isinstance(code, bytes):
        return True
    return b"nrt_" in code.lower()


def _unreadable_entry(cache: Any, exc: Exception) -> None:
    """A cache entry numba cannot read (a truncated, emptied or overwritten ``.nbi`` index
    or ``.nbc`` data file: numba raises the unpickler's error): its index is removed, so
    that the kernel compiles and numba saves a fresh entry over it. One stderr line per
    process.

    numba's atomic writes (``os.replace``) never leave such a file; a disk error, a
    partial copy of the cache folder or a user's edit does. A data file whose pickle is
    intact but whose machine code is damaged is not detected (numba keeps no checksum).
    """
    index = Path(cache._cache_file._index_path)
    with suppress(OSError):
        index.unlink()
    if not _UNREADABLE:
        sys.stderr.write(f"frfid: numba cache {index.parent}: {index.name} or its data file"
                         f" is unreadable ({type(exc).__name__}); compiling again\n")
    _UNREADABLE.append(str(index))


#: Longest wait for another process's compile of a kernel before compiling it here, s
#: (``FRFID_COMPILE_WAIT_S``; a cold simulator kernel took up to ~7 min of wall time on a
#: loaded 2-core machine before stop 26).
COMPILE_WAIT_S = 900.0
_HELD: dict[str, int] = {}  # lock file -> open descriptor holding its flock (this process)


def compile_wait_s() -> float:
    """:data:`COMPILE_WAIT_S` or ``FRFID_COMPILE_WAIT_S`` (s, >= 0)."""
    try:
        return max(0.0, float(os.environ.get("FRFID_COMPILE_WAIT_S", COMPILE_WAIT_S)))
    except ValueError:
        return COMPILE_WAIT_S


def _lock_path(cache: Any, sig: Any) -> Path | None:
    """The lock file of one signature of a cached function: ``<its index file>.<12 hex
    digits of the signature's sha256>.lock``, beside numba's index (``None`` for a cache
    not laid out as numba 0.59-0.68's)."""
    try:
        index = Path(cache._cache_file._index_path)
    except (AttributeError, TypeError):
        return None
    tag = hashlib.sha256(str(sig).encode()).hexdigest()[:12]
    return index.with_name(f"{index.name}.{tag}.lock")


def _try_lock(path: Path, wait_s: float) -> bool | None:
    """Take the exclusive ``flock`` of ``path`` for this process (kept in :data:`_HELD`).

    Returns True (taken at once), False (taken after another process released it: it
    was compiling the function) or None (no lock: no ``fcntl``, the folder cannot hold
    the file, already held here, or ``wait_s`` passed first).
    """
    key = str(path)
    if key in _HELD:
        return None
    try:
        import fcntl
    except ImportError:  # not POSIX: compile without waiting (as before)
        return None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(key, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError:
        return None
    waited = False
    deadline = time.monotonic() + wait_s
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            if time.monotonic() >= deadline:
                os.close(fd)
                return None
            waited = True
            time.sleep(0.05)
            continue
        except OSError:  # a file system without flock
            os.close(fd)
            return None
        _HELD[key] = fd
        return not waited


def _unlock(path: Path | None) -> None:
    fd = _HELD.pop(str(path), None) if path is not None else None
    if fd is not None:
        with suppress(OSError):
            os.close(fd)  # releases the flock


def _compile_once(cache_class: type, locator: type) -> None:
    """One process compiles a kernel, the others wait for its cache entry.

    numba compiles a function that its cache lacks in every process that asks for it: two
    frfid runs started together on a machine that never ran frfid compiled the simulator
    (~40 s of CPU each) twice, on the same two cores, and a kernel split over processes
    (:mod:`frfid.precompile`: its order-4 robot period in one, the rest in another)
    would be compiled again by the process that reaches it second. Here a cache miss of an
    frfid kernel takes an exclusive ``flock`` on ``<index>.lock`` beside numba's index,
    held until the entry is saved (``save_overload``): a process that finds it taken
    waits (at most :func:`compile_wait_s`, polling), then loads the entry the other saved.
    A process killed while compiling releases its lock with its descriptors (the waiter
    then finds no entry and compiles); so does a process whose compile raised (at its
    exit). No deadlock: a compile waits only for the functions (and signatures) it
    calls (frfid's kernels do not recurse) and, inside one process, numba compiles one
    function at a time (its global compiler lock, held here). Folders that cannot hold
    the lock file, or systems without ``fcntl``, compile as before.
    """
    load, save = cache_class.load_overload, cache_class.save_overload

    def load_overload(self, sig, target_context):  # noqa: ANN001, ANN202
        impl = getattr(self, "_impl", None)
        if not isinstance(getattr(impl, "locator", None), locator):
            return load(self, sig, target_context)
        hit = load(self, sig, target_context)
        if hit is not None or not getattr(self, "_enabled", True):
            return hit
        path = _lock_path(self, sig)
        if path is None:
            return None
        taken = _try_lock(path, compile_wait_s())
        if taken is False:  # another process had it: its entry is there now (or it died)
            hit = load(self, sig, target_context)
            if hit is not None:
                _unlock(path)
        return hit  # None: compile, holding the lock until save_overload

    def save_overload(self, sig, data):  # noqa: ANN001, ANN202
        try:
            save(self, sig, data)
        finally:
            impl = getattr(self, "_impl", None)
            if isinstance(getattr(impl, "locator", None), locator):
                _unlock(_lock_path(self, sig))

    cache_class.load_overload = load_overload
    cache_class.save_overload = save_overload


def register() -> None:
    """Put frfid's numba kernels into the digest-keyed cache folders (idempotent; called
    by :func:`maybe_jit` and :func:`compiled` before any kernel is made)."""
    if _REGISTERED:
        return
    from numba.core import caching

    class FrfidCacheLocator(caching._SourceFileBackedLocatorMixin, caching._CacheLocator):
        """frfid's kernels: one folder per kernel group and digest of its sources."""

        def __init__(self, py_func, py_file) -> None:  # noqa: ANN001
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            self._cache_path = _cache_path(py_file)

        def get_cache_path(self) -> str:
            return self._cache_path

        @classmethod
        def from_function(cls, py_func, py_file):  # noqa: ANN001, ANN206
            try:
                Path(py_file).resolve().relative_to(_PACKAGE)
            except (ValueError, OSError):
                return None  # not frfid's: numba's own locators
            return super().from_function(py_func, py_file)  # None if unwritable

    classes = caching.CacheImpl._locator_classes
    classes.insert(0, FrfidCacheLocator)  # before numba's, NUMBA_CACHE_DIR's included
    _REGISTERED.append(FrfidCacheLocator)
    _keep_running_when_unsaved(caching.Cache, FrfidCacheLocator)
    _load_without_refresh(caching.Cache, FrfidCacheLocator)
    _compile_once(caching.Cache, FrfidCacheLocator)
    if os.environ.get("FRFID_NUMBA_USER_CACHE", "1") != "0":
        _prune(cache_root(), {folder_name(f) for f in KERNEL_SOURCES})
