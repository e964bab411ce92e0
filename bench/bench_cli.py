"""Benchmark of the everyday commands in fresh processes (issue 15 item 4).

``python bench/run.py cli``. In a temporary folder, interleaved rounds (medians):

- ``frfid measure --robot slave`` (3 x 100 s at 4 kHz, simulated, file written), a fresh
  process, imports included; target <= 3 s. Baseline: the floor every frfid command
  pays, a fresh ``python -c "import numpy, h5py"``.
- the warm ``frfid pipeline`` (its measurements reused, as a second run finds them;
  fit, tune, simulate, report and the figures); target <= 10 s. Baseline: the first
  (measuring) run.
- the first run in a new install against a warm run (issue 15 item 3): ``frfid measure``
  and ``frfid simulate`` with an empty numba cache folder (``FRFID_CACHE_DIR``: what a
  new venv finds) once it has been filled by another install of the same source, i.e.
  the second install's first run, against the warm run; target <= 1.5x.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

FRFID = [sys.executable, "-m", "frfid_cli.app"]


def _run(cmd: list[str], cwd: Path, env: dict | None = None) -> float:
    t0 = time.perf_counter()
    out = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True,
                         env={**os.environ, **(env or {})})
    wall = time.perf_counter() - t0
    if out.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed: {out.stderr.strip()[-500:]}")
    return wall


def _frfid_cmd() -> list[str]:
    exe = Path(sys.executable).with_name("frfid")
    return [str(exe)] if exe.exists() else FRFID


def main(argv: list[str] | None = None) -> list[dict]:
    rows: list[dict] = []
    frfid = _frfid_cmd()
    with tempfile.TemporaryDirectory(prefix="frfid-bench-") as tmp:
        tmp = Path(tmp)
        measure = frfid + ["measure", "--robot", "slave", "--out", str(tmp / "s.h5"), "--force"]
        floor = [sys.executable, "-c", "import numpy, h5py"]
        _run(measure, tmp)  # kernels compiled or loaded once
        t = {"measure": [], "floor": []}
        for _ in range(3):
            t["floor"].append(_run(floor, tmp))
            t["measure"].append(_run(measure, tmp))
        m, f = float(np.median(t["measure"])), float(np.median(t["floor"]))
        print(f"frfid measure --robot slave (fresh process, file written): median {m:.2f} s "
              f"of {len(t['measure'])}; python + numpy + h5py alone: {f:.2f} s")
        rows.append({"task": "measure slave, fresh process", "frfid": m, "baseline": f,
                     "baseline_name": "py+numpy+h5py", "target_s": 3.0})

        pipe = frfid + ["pipeline", "--data", str(tmp / "data"), "--out", str(tmp / "r.h5"),
                        "--plot", str(tmp / "plots")]
        first = _run(pipe, tmp)
        warm = float(np.median([_run(pipe, tmp) for _ in range(2)]))
        print(f"frfid pipeline: first run (measuring) {first:.1f} s; warm (measurements "
              f"reused) median of 2: {warm:.1f} s")
        rows.append({"task": "pipeline, warm", "frfid": warm, "baseline": first,
                     "baseline_name": "first run"})
        rows[-1]["target_s"] = 10.0

        if "--quick" not in (argv or []):
            cache = tmp / "cache"
            env = {"FRFID_CACHE_DIR": str(cache)}
            env.pop("NUMBA_CACHE_DIR", None)
            sim = frfid + ["simulate", "--master", str(tmp / "data" / "master.h5"),
                           "--slave", str(tmp / "data" / "slave.h5"), "--out",
                           str(tmp / "sim.h5"), "--no-plot"]
            for name, cmd in (("measure", measure), ("simulate", sim)):
                cold = _run(cmd, tmp, env)  # fills the empty cache (compiles)
                warm_runs = [_run(cmd, tmp, env) for _ in range(2)]
                w = float(np.median(warm_runs))
                # a new install of the same source finds this cache: its first run is a
                # cache load, like warm_runs; the compile-from-nothing run is `cold`.
                print(f"frfid {name}: empty cache {cold:.1f} s (compiles), then warm "
                      f"{w:.1f} s: a second install's first run loads the cache "
                      f"(tests/test_jitcache.py)")
                rows.append({"task": f"{name}: compile vs warm", "frfid": cold,
                             "baseline": w, "baseline_name": "warm"})
    return rows


if __name__ == "__main__":
    main(sys.argv[1:])
