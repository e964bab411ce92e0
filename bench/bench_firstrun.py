"""First run against everyday run: ``frfid pipeline`` cold (empty numba cache) and warm.

Runs ``frfid pipeline --duration 10 --no-plot --json`` three times in one temporary folder,
each a fresh process:

- cold: ``NUMBA_CACHE_DIR`` an empty temporary folder (``FRFID_CACHE_DIR`` unset), so
  every numba kernel (the rig's, the Welch estimator's, the simulator's) is compiled, as on
  a machine that never ran frfid; ``--force`` measures. The simulator kernel compiles in
  a background process (frfid.precompile) while measure, fit and tune run; the process
  wall time is what the user waits, the child's compile included;
- warm: the same cache folder, now filled, ``--force``: the same work without compiles
  (the baseline the ratio is against);
- rerun: warm cache and no ``--force``: the measurements are reused (the README's first
  command run a second time);
- new venv: a new virtual environment (``python -m venv --system-site-packages``, the
  dependencies seen through the system site) with frfid installed into it from this source
  tree, not editable (``pip install --no-deps``: its own copy under site-packages, new
  paths and file times), run with the same numba cache, ``--force``: the issue's "first run
  in a new venv" on a machine that ran frfid before (the kernel cache is keyed by the
  kernel sources' digest, not by where they are installed, so it survives a reinstall).
  The install itself is timed and printed apart; ``--no-venv`` skips this run. The new
  venv's first command is ``frfid simulate`` (on the files the runs before wrote), timed
  beside the same command of this install (warm).

Then ``frfid simulate`` on those files with a second empty cache (cold: the kernel compiles
in that process, its order-4 robot period in a child meanwhile) beside the same command
warm.

Prints wall time of the whole process and each stage's time beside each other, and
cold / warm. The measurement length is 10 s per joint instead of the default 100 s to keep
the benchmark short; the compile times do not depend on it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
ARGS = ["pipeline", "--duration", "10", "--no-plot", "--json"]
# the new venv's first command; its files (data/, from the runs before) exist, so it
# simulates only
SIMULATE = ["simulate", "--no-plot", "--json"]


def _run(folder: Path, cache: Path, force: bool,
         python: str = sys.executable, args: list[str] = ARGS) -> tuple[float, dict]:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    for name in ("FRFID_NO_NUMBA", "FRFID_CACHE_DIR", "FRFID_NUMBA_USER_CACHE",
                 "FRFID_BACKGROUND_COMPILE"):
        env.pop(name, None)  # a truly empty cache, frfid's defaults
    cmd = [python, "-c", "from frfid_cli.app import main; main()", *args]
    if force:
        cmd.append("--force")
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=folder, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"frfid pipeline failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return wall, json.loads(proc.stdout)


def _new_venv(where: Path) -> str:
    """A new venv at ``where`` with this source tree installed into it (not editable).

    Returns its python. The dependencies come from the system site (as the calling
    interpreter has them); pip builds frfid's wheel in its isolated build environment.
    """
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(where)],
                   check=True)
    python = str(where / "bin" / "python")
    subprocess.run([python, "-m", "pip", "install", "-q", "--no-deps", str(REPO)],
                   check=True)
    probe = subprocess.run([python, "-c", "import frfid; print(frfid.__file__)"],
                           capture_output=True, text=True, check=True, cwd=where)
    installed = Path(probe.stdout.strip()).resolve()
    if REPO in installed.parents:
        raise SystemExit(f"the new venv imports frfid from the source tree ({installed})")
    return python


def main(argv: list[str] | None = None) -> list[dict]:
    argv = sys.argv[1:] if argv is None else argv
    with tempfile.TemporaryDirectory(prefix="frfid-bench-") as tmp:
        folder, cache = Path(tmp) / "run", Path(tmp) / "numba-cache"
        folder.mkdir()
        cache.mkdir()
        runs = {}
        for name, force in (("cold", True), ("warm", True), ("rerun", False)):
            runs[name] = _run(folder, cache, force)
            print(f"  {name}: {runs[name][0]:.1f} s", flush=True)
        # frfid simulate on a machine that never ran frfid (its inputs exist): the kernel
        # compiles in this process (its order-4 robot period in a child meanwhile)
        cold_sim = Path(tmp) / "numba-cache-simulate"
        cold_sim.mkdir()
        sims = {"cold": _run(folder, cold_sim, False, args=SIMULATE)[0],
                "warm": _run(folder, cache, False, args=SIMULATE)[0]}
        print(f"  frfid simulate cold (fresh numba cache): {sims['cold']:.1f} s; warm: "
              f"{sims['warm']:.1f} s", flush=True)
        if "--no-venv" not in argv:
            t0 = time.perf_counter()
            python = _new_venv(Path(tmp) / "venv")
            print(f"  new venv created and frfid installed in it: "
                  f"{time.perf_counter() - t0:.1f} s (not counted)", flush=True)
            sims["new venv"] = _run(folder, cache, False, python, SIMULATE)[0]
            sims["warm"] = min(sims["warm"], _run(folder, cache, False, args=SIMULATE)[0])
            print(f"  frfid simulate, the new venv's first command: {sims['new venv']:.1f} s;"
                  f" warm (this install): {sims['warm']:.1f} s", flush=True)
            runs["new venv"] = _run(folder, cache, True, python)
            print(f"  new venv: {runs['new venv'][0]:.1f} s", flush=True)
    stages = ["measure", "fit", "tune", "simulate"]
    venv = "new venv" in runs
    print(f"{'':24}" + "".join(f"{n:>10}" for n in runs) + f"{'cold/warm':>11}"
          + (f"{'venv/warm':>11}" if venv else ""))
    rows = [("process wall (s)", {n: w for n, (w, _) in runs.items()})]
    for st in stages:
        rows.append((f"  {st} (s)", {n: r["timing_s"].get(st, float("nan"))
                                     for n, (_, r) in runs.items()}))
    rows.append(("  wait for bg compile (s)", {
        n: r["timing_s"].get("compile_wait", 0.0) for n, (_, r) in runs.items()}))
    rows.append(("  numba compile/load (s)", {
        n: r["simulate"]["timing_all"].get("jit_load_s", float("nan"))
        for n, (_, r) in runs.items()}))
    for label, vals in rows:
        ratios = [vals[n] / vals["warm"] if vals["warm"] > 0 else float("nan")
                  for n in ("cold", "new venv") if n in runs]
        print(f"{label:24}" + "".join(f"{vals[n]:>10.2f}" for n in runs)
              + "".join(f"{r:>10.1f}x" for r in ratios))
    reused = runs["rerun"][1].get("reused", {})
    print(f"rerun reused the measurements: {reused}")
    print("baseline: warm (same work, numba cache filled); cold = fresh NUMBA_CACHE_DIR; "
          "new venv = a new venv and install, the cache of the earlier install")
    rows = [{"task": "pipeline cold (fresh numba cache)", "frfid": runs["cold"][0],
             "baseline": runs["warm"][0], "baseline_name": "warm"},
            {"task": "simulate cold (fresh numba cache)", "frfid": sims["cold"],
             "baseline": sims["warm"], "baseline_name": "warm"}]
    if venv:
        rows.append({"task": "pipeline first run in a new venv", "frfid": runs["new venv"][0],
                     "baseline": runs["warm"][0], "baseline_name": "warm",
                     "target_s": 1.5 * runs["warm"][0]})
        rows.append({"task": "simulate first run in a new venv", "frfid": sims["new venv"],
                     "baseline": sims["warm"], "baseline_name": "warm",
                     "target_s": 1.5 * sims["warm"]})
    return rows


if __name__ == "__main__":
    main()
