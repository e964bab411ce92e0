"""Where numba caches frfid's compiled kernels: a user cache folder keyed by frfid's source.

numba's default (``cache=True``) writes the machine code into ``__pycache__`` next to each
source file, so every new install (a new venv, a reinstall into another site-packages)
starts cold and compiles the rig and simulator kernels again (tens of seconds on a 2-core
machine). :func:`register` adds a cache locator that puts frfid's kernels into

    ``$FRFID_CACHE_DIR`` or ``$XDG_CACHE_HOME/frfid`` or ``~/.cache/frfid``
    ``/numba/<digest>/<subpackage>/``

where ``<digest>`` hashes the content of every ``.py`` file of the subpackages the kernels
are made of (:data:`KERNEL_PACKAGES`), numba's and Python's versions: any install of the
same frfid source finds the kernels compiled by another (the first run in a new venv is
as fast as a warm one), and any edit of those sources (the simulator kernel inlines
helpers from several modules) gets a fresh folder, never a stale kernel. Folders unused for
:data:`STALE_DAYS` days are removed. ``NUMBA_CACHE_DIR`` still takes precedence
(numba's own locator comes first), and an unwritable cache folder falls back to numba's
default.

numba has no public API for this; the locator follows the documented
``numba.core.caching._CacheLocator`` interface (written by hand for that reason).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
import time
from functools import lru_cache
from pathlib import Path

__all__ = ["STALE_DAYS", "KERNEL_PACKAGES", "cache_root", "register", "source_digest"]

STALE_DAYS = 14
STALE_S = STALE_DAYS * 86400.0
# The subpackages whose sources the compiled kernels are made of (the simulator kernel
# inlines helpers from simulate/ and kinematics/; numba itself checks each function's own
# file, so an edit elsewhere in frfid needs no recompilation).
KERNEL_PACKAGES = ("measure", "simulate", "kinematics")
_PACKAGE = Path(__file__).resolve().parent


def cache_root() -> Path:
    """The folder holding one sub-folder per frfid source digest."""
    base = os.environ.get("FRFID_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(Path.home(), ".cache"), "frfid"
    )
    return Path(base) / "numba"


@lru_cache(maxsize=1)
def source_digest() -> str:
    """sha256 (16 hex digits) of the kernels' ``.py`` sources (:data:`KERNEL_PACKAGES`),
    numba's and Python's versions."""
    import numba

    h = hashlib.sha256(f"{numba.__version__} {sys.version}".encode())
    files = (p for sub in KERNEL_PACKAGES for p in (_PACKAGE / sub).rglob("*.py"))
    for path in sorted(files):
        h.update(str(path.relative_to(_PACKAGE)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def _prune(root: Path, keep: str) -> None:
    """Mark ``keep`` as used now and remove digest folders unused for STALE_DAYS days
    (by age, not by count: several checkouts of different sources share the folder)."""
    now = time.time()
    try:
        (root / keep).mkdir(parents=True, exist_ok=True)
        os.utime(root / keep, (now, now))
        for old in root.iterdir():
            if old.is_dir() and old.name != keep and now - old.stat().st_mtime > STALE_S:
                shutil.rmtree(old, ignore_errors=True)
    except OSError:
        return


_REGISTERED: list[type] = []


def register() -> None:
    """Put frfid's numba kernels into the shared user cache (idempotent; call before
    ``numba.njit(cache=True)`` creates a kernel). ``FRFID_NUMBA_USER_CACHE=0`` turns it
    off (numba's default ``__pycache__``)."""
    if _REGISTERED or os.environ.get("FRFID_NUMBA_USER_CACHE", "1") == "0":
        return
    from numba.core import caching

    digest = source_digest()
    root = cache_root()

    class FrfidCacheLocator(caching._SourceFileBackedLocatorMixin, caching._CacheLocator):
        """frfid's kernels: ``cache_root() / digest / <subpackage>``."""

        def __init__(self, py_func, py_file) -> None:  # noqa: ANN001
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            sub = Path(py_file).resolve().parent.relative_to(_PACKAGE)
            self._cache_path = str(root / digest / (str(sub).replace(os.sep, "_") or "frfid"))

        def get_cache_path(self) -> str:
            return self._cache_path

        @classmethod
        def from_function(cls, py_func, py_file):  # noqa: ANN001, ANN206
            try:
                Path(py_file).resolve().relative_to(_PACKAGE)
            except (ValueError, OSError):
                return None  # not frfid's: numba's own locators
            return super().from_function(py_func, py_file)

    classes = caching.CacheImpl._locator_classes
    # after numba's NUMBA_CACHE_DIR locator, before its in-tree one
    classes.insert(1 if classes and classes[0] is caching.UserProvidedCacheLocator else 0,
                   FrfidCacheLocator)
    _REGISTERED.append(FrfidCacheLocator)
    _prune(root, digest)
