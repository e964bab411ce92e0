"""Hostile cases of frfid's numba cache (frfid.jitcache): an unreadable cache entry.

Before: a truncated, emptied or overwritten ``.nbi`` index or ``.nbc`` data file in
frfid's cache folder (a disk error, a partial copy of ``~/.cache/frfid``) gave numba's
``UnpicklingError``/``EOFError``/``UnicodeDecodeError`` traceback at the kernel's first
use, in every later run too. Now the entry is dropped, the kernel compiles (the same
bits as the interpreted function) and a fresh entry is saved; one stderr line.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from hostile import REPO

PROBE = (
    "import numpy as np\n"
    "import frfid.jitcache as j\n"
    "from frfid.measure import lti\n"
    "if not j.numba_enabled(): raise SystemExit(3)\n"
    "k = j.compiled(lti._sosfilt)\n"
    "sos = np.array([[0.2, 0.4, 0.2, 1.0, -0.5, 0.25], [1.0, -1.0, 0.0, 1.0, -0.9, 0.0]])\n"
    "x = np.sin(np.arange(500) * 0.37)\n"
    "y, zk = x.copy(), np.zeros((2, 2))\n"
    "k(sos, y, zk)\n"
    "yp, zp = x.copy(), np.zeros((2, 2))\n"
    "lti._sosfilt(sos, yp, zp)  # the interpreted function\n"
    "print(y.tobytes() == yp.tobytes() and zk.tobytes() == zp.tobytes(),"
    " sum(k.stats.cache_hits.values()))\n"
)


def _probe(cache: Path) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(FRFID_CACHE_DIR=str(cache))
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, cwd=REPO,
                         capture_output=True, text=True, timeout=600)
    if out.returncode == 3:
        pytest.skip("numba disabled (FRFID_NO_NUMBA)")
    return out


def _halve(p: Path) -> None:
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])


def _garbage(p: Path) -> None:
    p.write_bytes(b"\x80\x04not a pickle" * 7)


def _empty(p: Path) -> None:
    p.write_bytes(b"")


@pytest.fixture(scope="module")
def compiled_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    cache = tmp_path_factory.mktemp("cache")
    out = _probe(cache)
    assert out.returncode == 0 and out.stdout.split() == ["True", "0"], out.stderr
    return cache


def _object_code_junk(p: Path) -> None:
    """A data file that unpickles to the payload's shape, its object code junk without a
    runtime symbol: jitcache's NRT check (4023b8d) passes it on to the rebuild, which
    must fail cleanly (hos26: held)."""
    import pickle

    p.write_bytes(pickle.dumps((("lib", "object", (b"\x7fELF" + b"\0" * 60, b"")),)))


@pytest.mark.parametrize(("suffix", "damage"), [(".nbi", _halve), (".nbi", _garbage),
                                                (".nbc", _empty), (".nbc", _halve),
                                                (".nbc", _object_code_junk)])
def test_an_unreadable_entry_compiles_again_with_one_line(
        compiled_cache: Path, tmp_path: Path, suffix: str, damage: Callable) -> None:
    import shutil

    cache = tmp_path / "cache"
    shutil.copytree(compiled_cache, cache)
    files = sorted(cache.rglob(f"lti._sosfilt*{suffix}"))
    assert files
    for p in files:
        damage(p)
    out = _probe(cache)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["True", "0"]  # compiled, the interpreted function's bits
    assert "Traceback" not in out.stderr
    lines = [s for s in out.stderr.splitlines() if "numba cache" in s]
    assert len(lines) == 1 and "unreadable" in lines[0], out.stderr
    if damage is _halve:
        again = _probe(cache)  # the fresh entry numba saved loads
        assert again.returncode == 0 and again.stdout.split() == ["True", "1"], again.stderr
        assert "unreadable" not in again.stderr
