"""Which modules the everyday commands import (issue 15 item 4: start-up time).

Not a timed test (the times live in ``python bench/run.py cli``): each test runs a fresh
interpreter and checks the set of loaded modules against an explicit list, so an import
that brings a heavy package back onto a command's path (python-control, matplotlib,
pandas, scipy.signal with scipy.stats, ...) fails here. The lists say what each command
needs; a new dependency of the measure path is added to them deliberately.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

#: Top-level packages that no step of ``frfid measure --robot`` uses.
NOT_ON_MEASURE_PATH = {
    "control", "matplotlib", "pandas", "dask", "distributed", "pyarrow", "playwright",
    "PIL", "sklearn", "sympy",
}

#: Every scipy subpackage ``frfid measure --robot slave`` may load, and why.
MEASURE_SCIPY = {
    "scipy._lib",  # scipy's own helpers, loaded by every subpackage
    "scipy.linalg",  # the rig model: matrix exponential of the plant (zero-order hold)
}  # (Welch's rfft is numpy's since stop 26: scipy.fft and its scipy.special are not loaded)

_DUMP = """
import atexit, json, sys
def _dump(path=sys.argv[1]):
    with open(path, "w") as f:
        json.dump(sorted(sys.modules), f)
atexit.register(_dump)
sys.argv = sys.argv[:1] + sys.argv[2:]
"""


def _modules_after(code: str, out: Path, *args: str) -> set[str]:
    """The names in ``sys.modules`` when a fresh interpreter running ``code`` exits."""
    env = {k: v for k, v in os.environ.items() if k != "FRFID_NO_NUMBA"}  # the real path
    proc = subprocess.run(
        [sys.executable, "-c", _DUMP + code, str(out), *args],
        capture_output=True, text=True, cwd=out.parent, timeout=600, env=env,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    return set(json.loads(out.read_text()))


def _tops(modules: set[str]) -> set[str]:
    return {m.split(".")[0] for m in modules}


def _scipy_subpackages(modules: set[str]) -> set[str]:
    return {".".join(m.split(".")[:2]) for m in modules
            if m.startswith("scipy.") and not m.split(".")[1].startswith("__")
            and m.split(".")[1] not in ("_distributor_init", "_cyutility", "version")}


def test_import_frfid_loads_no_numerics(tmp_path: Path) -> None:
    mods = _modules_after("import frfid; frfid.__all__", tmp_path / "m.json")
    assert not _tops(mods) & {"numpy", "scipy", "h5py", "numba", "control", "matplotlib"}


def test_help_loads_no_numerics(tmp_path: Path) -> None:
    code = ("from frfid_cli.app import main\n"
            "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n")
    mods = _modules_after(code, tmp_path / "m.json")
    assert not _tops(mods) & {"scipy", "numba", "control", "matplotlib"}


@pytest.mark.parametrize("robot", ["slave"])
def test_measure_command_import_set(tmp_path: Path, robot: str) -> None:
    code = ("from frfid_cli.app import main\n"
            "try:\n    main()\nexcept SystemExit as e:\n    assert not e.code, e.code\n")
    args = ("measure", "--robot", robot, "--fs", "1000", "--duration", "4", "--out",
            str(tmp_path / "s.h5"), "--json", "--force")
    _modules_after(code, tmp_path / "m.json", *args)  # a first run compiles (a fresh cache)
    mods = _modules_after(code, tmp_path / "m.json", *args)  # the kernels from the cache
    assert (tmp_path / "s.h5").is_file()
    assert not _tops(mods) & NOT_ON_MEASURE_PATH
    assert _scipy_subpackages(mods) <= MEASURE_SCIPY, sorted(
        _scipy_subpackages(mods) - MEASURE_SCIPY)
    # every kernel on the path allocates nothing (compiled _nrt=False): loading them from
    # the cache imports no numba array-allocation module (a kernel that allocates brings
    # numba.np.arrayobj, charseq and unicode back: ~0.15 s of CPU, and the NRT start-up)
    assert "numba" in _tops(mods) and "numba.np.arrayobj" not in mods
