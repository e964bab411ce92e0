"""Benchmark of the everyday commands in fresh processes (issue 15 item 4).

``python bench/run.py cli``. In a temporary folder, interleaved rounds (medians):

- ``frfid measure --robot slave`` (3 x 100 s at 4 kHz, simulated, file written), a fresh
  process, imports included; target <= 3 s. Baselines: the floor every frfid command
  pays, a fresh ``python -c "import numpy, h5py"``; and the same command run by frfid at
  the commit ``--previous=REV`` (default 53ce868, main before stop 23's start-up work),
  extracted with ``git archive`` (bench/bench_simulate.py's kept trees). Also printed:
  ``python -c "import scipy.signal"`` alone (what the measure path no longer imports),
  every module the command imports in one fresh process (its import floor), the
  measure with two and with one rig worker thread (``FRFID_RIG_THREADS=2`` / ``=1``: the
  experiments run in the workers, each chunk going to the Welch sums and the file in
  the calling thread while the workers compute the next; the default is the row
  "now") and without that pipeline (``FRFID_RIG_PIPELINE=0``: the sink runs in the
  experiment threads). ``--rounds=N`` sets the interleaved rounds (default 3, 1 with
  ``--quick``; each row's best and its CPU time, best and median, are printed beside the
  median). ``--pipeline-previous`` adds the warm pipeline of
  frfid at ``--previous`` (its first run compiles that version's simulator kernel:
  minutes, once per cache folder).
- the warm ``frfid pipeline`` (its measurements reused, as a second run finds them;
  fit, tune, simulate, report and the figures); target <= 10 s. Baseline: the first
  (measuring) run.
- the first run in a new install against a warm run (issue 15 item 3), for
  ``frfid simulate`` and ``frfid pipeline``: with an empty kernel cache folder
  (``FRFID_CACHE_DIR``), install 1 (this one) runs cold (compiles) and warm; then a copy
  of the same source in another folder (what a new venv or a reinstall is) runs for the
  first time; target <= 1.5x the warm run. Left out with ``--quick``.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

FRFID = [sys.executable, "-m", "frfid_cli.app"]


def _run(cmd: list[str], cwd: Path, env: dict | None = None,
         stages: list[dict] | None = None, cpu: list[float] | None = None) -> float:
    """Wall time of ``cmd`` in a fresh process (its CPU time, user + system of the process
    and its threads, appended to ``cpu``)."""
    cpu0 = _children_cpu_s()
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={**os.environ, **(env or {})})
    stdout, stderr = proc.communicate()  # reaps the child: its CPU joins RUSAGE_CHILDREN
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed: {stderr.strip()[-500:]}")
    if cpu is not None:
        cpu.append(_children_cpu_s() - cpu0)
    if stages is not None:  # a --json run: keep the command's own stage times
        stages.append(json.loads(stdout).get("timing_s", {}))
    return wall


def _children_cpu_s() -> float:
    """User + system CPU seconds of this process's reaped children (threads included)."""
    import resource

    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def _frfid_cmd() -> list[str]:
    exe = Path(sys.executable).with_name("frfid")
    return [str(exe)] if exe.exists() else FRFID


def main(argv: list[str] | None = None) -> list[dict]:
    rows: list[dict] = []
    frfid = _frfid_cmd()
    with tempfile.TemporaryDirectory(prefix="frfid-bench-") as tmp:
        tmp = Path(tmp)
        rows += _measure_rows(tmp, frfid, argv or [])

        pipe = frfid + ["pipeline", "--data", str(tmp / "data"), "--out", str(tmp / "r.h5"),
                        "--plot", str(tmp / "plots")]
        first = _run(pipe, tmp)
        stages: list[dict] = []
        cpu: list[float] = []
        warm = float(np.median([_run(pipe + ["--json"], tmp, stages=stages, cpu=cpu)
                                for _ in range(2)]))
        print(f"frfid pipeline: first run (measuring) {first:.1f} s; warm (measurements "
              f"reused) median of 2: {warm:.1f} s (CPU " + ", ".join(f"{x:.1f}" for x in cpu)
              + " s)")
        for st in stages:  # where a warm run's time goes (the pipeline's own timing_s)
            rest = warm - sum(st.values())
            print("  warm stages: " + ", ".join(f"{k} {v:.1f} s" for k, v in st.items())
                  + f"; imports and start-up about {rest:.1f} s")
        rows.append({"task": "pipeline, warm", "frfid": warm, "baseline": first,
                     "baseline_name": "first run"})
        rows[-1]["target_s"] = 10.0
        if "--pipeline-previous" in (argv or []):
            rows.append(_previous_pipeline_row(tmp, warm, argv or []))

        if "--quick" not in (argv or []):
            rows += _new_install_rows(tmp, frfid)
    return rows


PREVIOUS = "53ce868"  # main before stop 23's start-up work (issue 15 item 4)
# every module `frfid measure --robot` imports (its import floor: the row "imports")
MEASURE_IMPORTS = ("import frfid_cli.app, frfid_cli.measure, frfid.workflow.measure, "
                   "typer._adapters, numba, scipy.linalg")  # (no scipy.fft since stop 26)
# a tree's frfid, run as the console script runs it; -P keeps the working folder off sys.path
AS_SCRIPT = "import sys; from frfid_cli.app import main; sys.argv[0] = 'frfid'; main()"


def _previous_tree(rev: str) -> Path:
    """frfid at ``rev``, extracted once and kept (bench/bench_simulate.py's trees)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "bench_simulate", Path(__file__).with_name("bench_simulate.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module._tree(rev)


def _measure_rows(tmp: Path, frfid: list[str], argv: list[str]) -> list[dict]:
    """``frfid measure --robot slave`` in fresh processes: now, at ``--previous``, and the
    floors, interleaved rounds (medians)."""
    rev = next((a.split("=", 1)[1] for a in argv if a.startswith("--previous=")), PREVIOUS)
    args = ["measure", "--robot", "slave", "--out", str(tmp / "s.h5"), "--force"]
    old = _previous_tree(rev)
    cmds = {
        "now": (frfid + args, None),
        "2 threads": (frfid + args, {"FRFID_RIG_THREADS": "2"}),
        "1 thread": (frfid + args, {"FRFID_RIG_THREADS": "1"}),
        "no pipeline": (frfid + args, {"FRFID_RIG_PIPELINE": "0"}),
        "previous": ([sys.executable, "-P", "-c", AS_SCRIPT, *args], {"PYTHONPATH": str(old)}),
        "numpy+h5py": ([sys.executable, "-c", "import numpy, h5py"], None),
        "imports": ([sys.executable, "-c", MEASURE_IMPORTS], None),
        "scipy.signal": ([sys.executable, "-c", "import scipy.signal"], None),
    }
    for name in ("now", "previous"):  # kernels compiled or loaded once
        _run(cmds[name][0], tmp, cmds[name][1])
    t: dict[str, list[float]] = {name: [] for name in cmds}
    c: dict[str, list[float]] = {name: [] for name in cmds}
    rounds = next((int(a.split("=", 1)[1]) for a in argv if a.startswith("--rounds=")),
                  1 if "--quick" in argv else 3)
    for _ in range(rounds):
        for name, (cmd, env) in cmds.items():
            t[name].append(_run(cmd, tmp, env, cpu=c[name]))
    med = {name: float(np.median(v)) for name, v in t.items()}
    print(f"frfid measure --robot slave (fresh process, file written), median of "
          f"{len(t['now'])} interleaved rounds: {med['now']:.2f} s (FRFID_RIG_THREADS=2, two "
          f"rig workers: {med['2 threads']:.2f} s; =1: {med['1 thread']:.2f} s; the sink "
          f"in the rig's threads, FRFID_RIG_PIPELINE=0: {med['no pipeline']:.2f} s); frfid "
          f"{rev}: {med['previous']:.2f} s; python + numpy + h5py alone "
          f"{med['numpy+h5py']:.2f} s; python + every module the command imports "
          f"{med['imports']:.2f} s; python + import scipy.signal alone "
          f"{med['scipy.signal']:.2f} s")
    for name, v in t.items():
        print(f"  {name:13s} best {min(v):.2f}: " + " ".join(f"{x:.2f}" for x in v)
              + f"   CPU best {min(c[name]):.2f}, median {float(np.median(c[name])):.2f}")
    return [
        {"task": "measure slave, fresh process", "frfid": med["now"],
         "baseline": med["previous"], "baseline_name": f"frfid {rev}", "target_s": 3.0},
        {"task": "measure slave vs import floor", "frfid": med["now"],
         "baseline": med["numpy+h5py"], "baseline_name": "py+numpy+h5py", "target_s": 3.0},
        {"task": "measure slave vs its imports", "frfid": med["now"],
         "baseline": med["imports"], "baseline_name": "its imports alone", "target_s": 3.0},
    ]


def _previous_pipeline_row(tmp: Path, warm: float, argv: list[str]) -> dict:
    """The warm pipeline of frfid at ``--previous`` in its own folders (a first run, which
    compiles that version's simulator kernel once per cache folder, then two warm runs)."""
    rev = next((a.split("=", 1)[1] for a in argv if a.startswith("--previous=")), PREVIOUS)
    env = {"PYTHONPATH": str(_previous_tree(rev))}
    pipe = [sys.executable, "-P", "-c", AS_SCRIPT, "pipeline", "--data", str(tmp / "data-old"),
            "--out", str(tmp / "r-old.h5"), "--plot", str(tmp / "plots-old")]
    first = _run(pipe, tmp, env)
    old = float(np.median([_run(pipe, tmp, env) for _ in range(2)]))
    print(f"frfid {rev} pipeline: first run {first:.1f} s; warm median of 2: {old:.1f} s "
          f"(now {warm:.1f} s)")
    return {"task": "pipeline warm vs previous", "frfid": warm, "baseline": old,
            "baseline_name": f"frfid {rev}", "target_s": 10.0}


def _copy_install(dest: Path) -> Path:
    """frfid, frfid_cli and frfid_data copied to ``dest`` (a second install of the same
    source in another place, as a new venv has it)."""
    import frfid
    import frfid_cli
    import frfid_data

    for mod in (frfid, frfid_cli, frfid_data):
        src = Path(mod.__file__).resolve().parent
        skip = shutil.ignore_patterns("__pycache__", "*.h5")
        shutil.copytree(src, dest / mod.__name__, ignore=skip)
    return dest


def _new_install_rows(tmp: Path, frfid: list[str]) -> list[dict]:
    """First run of a second install vs a warm run, with an empty kernel cache to start."""
    rows = []
    env = {"FRFID_CACHE_DIR": str(tmp / "cache"), "NUMBA_CACHE_DIR": ""}
    other = _copy_install(tmp / "install2")
    other_cmd = [sys.executable, "-c", "import sys; from frfid_cli.app import main; "
                 "sys.argv[0] = 'frfid'; main()"]
    env_other = {**env, "PYTHONPATH": str(other)}
    data = tmp / "data"
    jobs = {
        "simulate": ["simulate", "--master", str(data / "master.h5"), "--slave",
                     str(data / "slave.h5"), "--out", str(tmp / "sim.h5"), "--no-plot"],
        "pipeline": ["pipeline", "--data", str(data), "--out", str(tmp / "r2.h5"),
                     "--plot", str(tmp / "plots2")],
    }
    for name, args in jobs.items():
        cold = _run(frfid + args, tmp, env)  # install 1, empty cache: compiles
        warm = _run(frfid + args, tmp, env)  # install 1 again
        first = _run(other_cmd + args, tmp, env_other)  # install 2's first run
        warm2 = _run(frfid + args, tmp, env)
        w = float(np.median([warm, warm2]))
        print(f"frfid {name}: empty cache {cold:.1f} s (compiles); warm {w:.1f} s; "
              f"first run of a second install (same source, other folder) {first:.1f} s "
              f"= {first / w:.2f}x warm (target <= 1.5x)")
        rows.append({"task": f"{name}: new install 1st run", "frfid": first, "baseline": w,
                     "baseline_name": "warm run", "limit": w, "target": 1.5})
    return rows


if __name__ == "__main__":
    main(sys.argv[1:])
