"""The numba kernels' user cache (frfid.jitcache): a second install of the same frfid
source (a new venv, a reinstall elsewhere) loads the kernels instead of compiling them."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import frfid

PROBE = (
    "from frfid.measure import welch, rig\n"
    "import frfid, frfid.jitcache as j\n"
    "if not rig.numba_enabled(): raise SystemExit(3)\n"
    "w, p = welch._kernels(True)\n"
    "print(frfid.__file__, j.source_digest(), sum(w.stats.cache_hits.values()),"
    " sum(w.stats.cache_misses.values()), w.stats.cache_path)\n"
)


def _probe(pythonpath: Path, cache: Path, cwd: Path) -> list[str]:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(FRFID_CACHE_DIR=str(cache), PYTHONPATH=str(pythonpath))
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, cwd=cwd, capture_output=True,
                         text=True, timeout=600)
    if out.returncode == 3:
        pytest.skip("numba disabled (FRFID_NO_NUMBA)")
    assert out.returncode == 0, out.stderr
    return out.stdout.split()


def test_a_second_install_loads_the_kernels_from_the_user_cache(tmp_path):
    src = Path(frfid.__file__).resolve().parent
    cache = tmp_path / "cache"
    installs = []
    for name in ("venv1", "venv2"):  # two installs of the same source in different places
        dest = tmp_path / name / "frfid"
        shutil.copytree(src, dest, ignore=shutil.ignore_patterns("__pycache__"))
        installs.append(dest.parent)
    first = _probe(installs[0], cache, tmp_path)
    second = _probe(installs[1], cache, tmp_path)
    assert first[0].startswith(str(installs[0])) and second[0].startswith(str(installs[1]))
    assert first[1] == second[1]  # same source, same digest
    assert (int(first[2]), int(first[3])) == (0, 1)  # compiled once
    assert (int(second[2]), int(second[3])) == (1, 0)  # loaded by the other install
    assert second[4].startswith(str(cache / "numba" / first[1]))
    # an edit of any source gives a new folder (no stale kernel)
    (installs[1] / "frfid" / "simulate" / "plant.py").write_text(
        (installs[1] / "frfid" / "simulate" / "plant.py").read_text() + "\n# edited\n")
    third = _probe(installs[1], cache, tmp_path)
    assert third[1] != first[1] and (int(third[2]), int(third[3])) == (0, 1)


def test_prune_removes_only_long_unused_digest_folders(tmp_path):
    """Other checkouts' folders in use are kept; one unused for weeks goes."""
    import time

    from frfid.jitcache import STALE_S, _prune

    old, recent = tmp_path / "old", tmp_path / "recent"
    old.mkdir()
    recent.mkdir()
    past = time.time() - STALE_S - 3600
    os.utime(old, (past, past))
    _prune(tmp_path, "mine")
    assert not old.exists() and recent.is_dir() and (tmp_path / "mine").is_dir()
