"""Benchmark of ``frfid simulate``: the report scenario in both environments.

Prints, measured in this run:

- the wall time of :func:`frfid.simulate.run_scenario` for the report scenario in each
  environment and both together (everything: trajectory, inverse kinematics, the
  time-stepping kernel), and the ratio to real time (issue 15 target: at least 1000x per
  environment on one core, 2000x for both on two threads); the kernel's own ratio from
  the run's diagnostics;
- the baseline: python-control's ``input_output_response`` on the slave loop alone, i.e.
  the three slave joints' fitted plants (zero-order-hold discretised at the control rate)
  in closed loop with the same tuned controllers (discretised at the same rate, Tustin),
  tracking the same slave joint set points (the slave's inverse kinematics of the master
  pose of the impedance run). The baseline is linear, without the master, the
  environment, friction or the Bogacki-Shampine substeps, so it does less work than
  frfid: the speed ratio printed is a lower bound of the like-for-like ratio.
- the pure-numpy (no numba) path of the engine on a 2 s slice, to show what the
  compiled kernel buys;
- both environments in two processes started at once (no GIL) against the same
  processes one after the other: how far two threads could scale on this machine;
- the previous versions: the same scenario and models (the robot files' second-order
  parts) run by frfid at the commits ``--previous REV[,REV...]`` (default 2e011fb, main
  before stop 25's kernel work, 4990a1c, main before stop 24's, and 99348de, the commit
  issue 15 measured; older baselines: 456bbe2, main before stop 20, 03d55d6, stop 21),
  extracted with ``git archive`` into a folder per commit under
  ``$XDG_CACHE_HOME/frfid-bench/trees`` (kept, so that numba's cache beside an old
  tree's sources survives and the old kernels are compiled once, not at every run) and
  run in a subprocess beside the current code, per environment, interleaved; wall time
  and the thread's CPU time (which the machine's load changes much less: the rows
  "simulate CPU/env vs REV").

Models: data/master.h5 and data/slave.h5 when both exist (their /fit and /tune), else
the robot files' second-order parts with the engine's analytic controllers (printed).
Run: ``python bench/run.py simulate`` or ``python bench/bench_simulate.py``;
``--quick`` times one round where three are the default, keeps only the first
``--previous`` commit and leaves out the two-process and no-numba rows.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tarfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import control
import numpy as np

from frfid.kinematics import kinematics_for
from frfid.robots import load_robot
from frfid.simulate import load_scenario, models_from_robots, run_scenario
from frfid.simulate.inputs import read_stored_inputs

RATE_HZ = 1000.0
TARGET_RATIO = 1000.0  # issue 15: per environment on one core (2x that on two threads)
PREVIOUS = "99348de"
# main before issue 15's kernel work of stop 20 (c10b's kernel): the second baseline
SESSION_START = "456bbe2"
# main before stop 21's (sim15b's)
STOP_START = "03d55d6"
# main before stop 24's packed records (sim15e) and before stop 25's (sim15f): the defaults
STOP24_START = "4990a1c"
STOP25_START = "2e011fb"
TREES = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "frfid-bench" / "trees"
REPO = Path(__file__).resolve().parent.parent
# one timing of the report scenario per environment, robot-file models, best of ROUNDS:
# wall time and the thread's CPU time (the latter barely depends on the machine's load)
TIMING = """
import json, sys, time
from frfid.robots import load_robot
from frfid.simulate import load_scenario, models_from_robots, run_scenario
m, s = load_robot("master"), load_robot("slave")
sc, models = load_scenario("report"), models_from_robots(m, s)
out = {}
for env in ("impedance", "holonomic"):
    run_scenario(sc, m, s, models, env, duration_s=0.05)
    wall = cpu = float("inf")
    for _ in range(int(sys.argv[1])):
        t0, c0 = time.perf_counter(), time.thread_time()
        run_scenario(sc, m, s, models, env)
        wall = min(wall, time.perf_counter() - t0)
        cpu = min(cpu, time.thread_time() - c0)
    out[env] = wall
    out[env + "_cpu"] = cpu
print(json.dumps(out))
"""
# one environment's full run started at a given wall-clock time (argv: env, start time),
# for two processes at once: the two-thread figure without the GIL
AT_ONCE = """
import json, sys, time
from frfid.robots import load_robot
from frfid.simulate import load_scenario, models_from_robots, run_scenario
m, s = load_robot("master"), load_robot("slave")
sc, models = load_scenario("report"), models_from_robots(m, s)
run_scenario(sc, m, s, models, sys.argv[1], duration_s=0.05)
while time.time() < float(sys.argv[2]):
    time.sleep(0.001)
t0 = time.time()
run_scenario(sc, m, s, models, sys.argv[1])
print(json.dumps([t0, time.time()]))
"""


def _inputs():  # noqa: ANN202
    m, s = Path("data/master.h5"), Path("data/slave.h5")
    if m.exists() and s.exists():
        inputs = read_stored_inputs(m, s)
        return inputs.master, inputs.slave, inputs.models, f"{m}, {s}"
    master, slave = load_robot("master"), load_robot("slave")
    return master, slave, models_from_robots(master, slave), "robot files (no data/*.h5)"


def _best_of(n: int, fn):  # noqa: ANN001, ANN202
    """Best wall time of n calls, with the output of that best call."""
    best, out = np.inf, None
    for _ in range(n):
        t0 = time.perf_counter()
        value = fn()
        wall = time.perf_counter() - t0
        if wall < best:
            best, out = wall, value
    return best, out


def slave_loop_baseline(slave, models, pose: np.ndarray, t: np.ndarray) -> tuple[float, float]:  # noqa: ANN001
    """Wall time of python-control's input_output_response on the slave loop, and the
    RMS tracking error (rad) it gives (a sanity figure: the loop does track)."""
    dt = 1.0 / RATE_HZ
    q_ref = kinematics_for(slave).inverse(pose)
    loops = []
    for (pn, pd), (cn, cd) in zip(models.slave_fit, models.slave_controllers, strict=True):
        plant = control.c2d(control.tf(pn, pd), dt, method="zoh")
        ctrl = control.c2d(control.tf(cn, cd), dt, method="tustin")
        loops.append(control.ss(control.feedback(ctrl * plant, 1)))
    system = control.append(*loops)
    # start at rest on the first set point: subtract it and add it back (linear loop)
    u = (q_ref - q_ref[0]).T
    t0 = time.perf_counter()
    resp = control.input_output_response(system, t, u)
    wall = time.perf_counter() - t0
    err = resp.outputs + q_ref[0][:, None] - q_ref.T
    return wall, float(np.sqrt(np.mean(err**2)))


def _extract(rev: str, dest: Path) -> None:
    """frfid, its CLI and data packages at ``rev`` into ``dest`` (importable as installed)."""
    tar = subprocess.run(["git", "-C", str(REPO), "archive", rev, "frfid", "cli", "data"],
                         capture_output=True, check=True).stdout
    archive = dest / "src.tar"
    archive.write_bytes(tar)
    with tarfile.open(archive) as t:
        t.extractall(dest, filter="data")
    (dest / "cli").rename(dest / "frfid_cli")
    (dest / "data").rename(dest / "frfid_data")


def _timed(pythonpath: Path | None, rounds: int) -> dict[str, float]:
    env = dict(os.environ)
    if pythonpath is not None:
        env["PYTHONPATH"] = str(pythonpath)
    # -P: without it ``python -c`` puts the working folder (this repository) first on
    # sys.path, and every "previous version" ran the current code
    out = subprocess.run([sys.executable, "-P", "-c", TIMING, str(rounds)], env=env, cwd=REPO,
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def two_processes(delay_s: float = 6.0) -> tuple[float, float]:
    """Wall time (s) of both environments run by two processes at once (started at the same
    wall-clock time after their imports and compile), and of the two one after the other
    (each process alone): what two cores give without the GIL."""
    def run(envs: tuple[str, ...]) -> float:
        start = time.time() + delay_s
        procs = [subprocess.Popen([sys.executable, "-P", "-c", AT_ONCE, env, str(start)],
                                  cwd=REPO, stdout=subprocess.PIPE, text=True)
                 for env in envs]
        spans = [json.loads(p.communicate()[0].strip().splitlines()[-1]) for p in procs]
        return max(b for _, b in spans) - min(a for a, _ in spans)

    both = min(run(("impedance", "holonomic")) for _ in range(2))
    alone = sum(min(run((env,)) for _ in range(2)) for env in ("impedance", "holonomic"))
    return both, alone


def _tree(rev: str) -> Path:
    """The folder holding frfid at ``rev`` (extracted once per commit and kept)."""
    sha = subprocess.run(["git", "-C", str(REPO), "rev-parse", f"{rev}^{{commit}}"],
                         capture_output=True, text=True, check=True).stdout.strip()
    dest = TREES / sha[:12]
    if (dest / ".complete").exists():
        return dest
    # extracted beside it, then renamed: a run killed mid-extraction leaves no tree that
    # looks complete, and of two runs at once the second's rename fails harmlessly
    tmp = TREES / f".{sha[:12]}.{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    _extract(rev, tmp)
    (tmp / ".complete").touch()
    try:
        tmp.rename(dest)
    except OSError:
        shutil.rmtree(tmp, ignore_errors=True)
    return dest


def previous_version(revs: list[str], rounds: int = 3,
                     repeats: int = 2) -> tuple[dict, dict[str, dict]]:
    """Best wall and CPU time per environment (keys ``env`` and ``env_cpu``, s) of the
    current code and of frfid at each of ``revs``, each in its own process, alternated
    ``repeats`` times: (now, {rev: old})."""
    now: dict[str, float] = {}
    olds: dict[str, dict[str, float]] = {rev: {} for rev in revs}
    paths = {rev: _tree(rev) for rev in revs}
    for _ in range(repeats):
        runs = [(olds[rev], path) for rev, path in paths.items()] + [(now, None)]
        for store, path in runs:
            for key, t in _timed(path, rounds).items():
                store[key] = min(t, store.get(key, float("inf")))
    return now, olds


def main(argv: list[str] | None = None) -> list[dict]:
    argv = sys.argv[1:] if argv is None else argv
    revs = next((a.split("=", 1)[1] for a in argv if a.startswith("--previous=")),
                f"{STOP25_START},{STOP24_START},{PREVIOUS}").split(",")
    quick = "--quick" in argv
    if quick:
        revs = revs[:1]
    rev = revs[0]
    rounds = 1 if quick else 3
    master, slave, models, source = _inputs()
    scenario = load_scenario("report")
    duration = scenario.duration_s
    print(f"models: {source}; scenario report: {duration:g} s simulated at {RATE_HZ:g} Hz")
    for env in ("impedance", "holonomic"):  # compile (or load the numba cache) first
        run_scenario(scenario, master, slave, models, env, rate_hz=RATE_HZ, duration_s=0.05)
    walls = {}
    runs = {}
    for env in ("impedance", "holonomic"):
        walls[env], runs[env] = _best_of(rounds, lambda env=env: run_scenario(
            scenario, master, slave, models, env, rate_hz=RATE_HZ))
        kernel = runs[env].diagnostics.get("realtime_factor")
        met = "meets" if duration / walls[env] >= TARGET_RATIO else "MISSES"
        print(f"frfid {env:9s}: {walls[env]:.3f} s wall, {duration / walls[env]:.0f}x real time"
              f" ({met} the {TARGET_RATIO:g}x target)"
              + (f" (time-stepping kernel alone: {kernel:.0f}x)" if kernel else ""))
    total = sum(walls.values())
    print(f"frfid both environments one after the other: {total:.3f} s for "
          f"{2 * duration:g} s simulated: {2 * duration / total:.0f}x real time")

    def both_in_parallel() -> list:
        with ThreadPoolExecutor(max_workers=2) as pool:
            return list(pool.map(lambda env: run_scenario(
                scenario, master, slave, models, env, rate_hz=RATE_HZ),
                ("impedance", "holonomic")))

    w_par, par_runs = _best_of(rounds, both_in_parallel)
    same = all(np.array_equal(r.slave_pose, runs[r.environment].slave_pose) for r in par_runs)
    ratio = 2 * duration / w_par
    verdict = "meets" if ratio >= 2 * TARGET_RATIO else "MISSES"
    print(f"frfid both environments in parallel threads (as frfid simulate runs them): "
          f"{w_par:.3f} s: {ratio:.0f}x real time ({verdict} the {2 * TARGET_RATIO:g}x target; "
          f"results identical to the sequential runs: {same}); {total / w_par:.2f}x the "
          "sequential runs (2 would be both cores)")
    if not quick:
        both, alone = two_processes()
        print(f"frfid both environments in two processes at once (no GIL): {both:.3f} s, "
              f"{2 * duration / both:.0f}x real time; one after the other {alone:.3f} s: "
              f"{alone / both:.2f}x (what the machine's two cores give)")

    imp = runs["impedance"]
    base_wall, base_rms = slave_loop_baseline(slave, models, imp.master_pose, imp.t)
    per_env = total / 2
    print(f"python-control input_output_response, slave loop only ({duration:g} s): "
          f"{base_wall:.3f} s wall, {duration / base_wall:.0f}x real time "
          f"(tracking RMS {base_rms:.2e} rad)")
    print(f"ratio: frfid full teleoperation loop is {base_wall / per_env:.1f}x faster than "
          "python-control on the slave loop alone (per environment)")

    if not quick:
        t_slice = 2.0
        w_py, _ = _best_of(1, lambda: run_scenario(
            scenario, master, slave, models, "holonomic", rate_hz=RATE_HZ, duration_s=t_slice,
            use_numba=False))
        w_nb, _ = _best_of(3, lambda: run_scenario(
            scenario, master, slave, models, "holonomic", rate_hz=RATE_HZ, duration_s=t_slice))
        print(f"engine without numba ({t_slice:g} s slice, holonomic): {w_py:.3f} s wall, "
              f"{t_slice / w_py:.1f}x real time; numba is {w_py / w_nb:.0f}x faster")
    repeats = 1 if quick else 2
    now, olds = previous_version(revs, rounds, repeats)
    for r, old in olds.items():
        for env in ("impedance", "holonomic"):
            cpu, cpu_old = now[env + "_cpu"], old[env + "_cpu"]
            print(f"previous version (frfid {r}) {env:9s}: {old[env]:.3f} s, "
                  f"{duration / old[env]:.0f}x real time; now {now[env]:.3f} s, "
                  f"{duration / now[env]:.0f}x: {old[env] / now[env]:.2f}x faster; CPU "
                  f"{cpu_old:.3f} s vs {cpu:.3f} s ({cpu / (duration * RATE_HZ) * 1e6:.2f} "
                  f"us/sample): {cpu_old / cpu:.2f}x, {duration / cpu:.0f}x real time per CPU "
                  f"second (robot-file models, own processes, best of {repeats} x {rounds})")
    old = olds[rev]
    # issue 16: the same scenario through a 350 ms (each way) channel with jitter and loss
    # and each passivity control (time-domain, wave variables), against the ideal link;
    # interleaved (ideal, tdpa, wave; best of 3 rounds) so that a change of the machine's
    # load between the runs does not enter the ratios
    from dataclasses import replace

    from frfid.simulate.channel import ChannelParams

    cases = {"ideal": scenario}
    for pc in ("tdpa", "wave"):
        cases[pc] = replace(scenario, channel=ChannelParams(
            delay_s=0.35, jitter_s=0.005, loss=0.01, passivity=pc))
        run_scenario(cases[pc], master, slave, models, "holonomic", rate_hz=RATE_HZ,
                     duration_s=0.05)
    w_ch = dict.fromkeys(cases, np.inf)
    for _ in range(rounds):
        for name, sc in cases.items():
            w, _ = _best_of(1, lambda sc=sc: run_scenario(
                sc, master, slave, models, "holonomic", rate_hz=RATE_HZ))
            w_ch[name] = min(w_ch[name], w)
    w_ideal = w_ch.pop("ideal")
    for pc, w in w_ch.items():
        slower = w / w_ideal
        print(f"frfid holonomic with channel (350 ms each way, jitter, loss) and passivity "
              f"control {pc}: {w:.3f} s wall, {duration / w:.0f}x real time, {slower:.2f}x "
              f"the ideal link's {w_ideal:.3f} s (interleaved; "
              f"{'meets' if slower <= 1.5 else 'MISSES'} the 1.5x limit)")
    # table rows: the issue 15 targets, 1000x real time per environment on one core and
    # 2000x for both on two threads; the limit is a compiled allocation-free 1 kHz loop of
    # ~40 states, ~10^4 x real time (the estimate, not measured here)
    envs = ("impedance", "holonomic")
    per_now, per_old = (sum(d[e] for e in envs) / 2 for d in (now, old))
    cpu_now = sum(now[e + "_cpu"] for e in envs) / 2
    cpu_rows = [
        {"task": f"simulate CPU/env vs {r}", "frfid": cpu_now,
         "baseline": sum(o[e + "_cpu"] for e in envs) / 2, "baseline_name": f"frfid {r}",
         "limit": duration / 1e4, "target_s": duration / 1000}
        for r, o in olds.items()
    ]
    return [
        {"task": "simulate vs previous, per env", "frfid": per_now, "baseline": per_old,
         "baseline_name": f"frfid {rev}", "limit": duration / 1e4,
         "target_s": duration / 1000},
        *cpu_rows,
        {"task": "simulate, per env (1 thread)", "frfid": per_env, "baseline": base_wall,
         "baseline_name": "python-control", "limit": duration / 1e4,
         "target_s": duration / 1000},
        {"task": "simulate, 2 envs (2 threads)", "frfid": w_par, "baseline": 2 * base_wall,
         "baseline_name": "python-control x2", "limit": 2 * duration / 2e4,
         "target_s": 2 * duration / 2000},
    ] + [
        {"task": f"simulate, channel+{pc}", "frfid": w, "baseline": w_ideal,
         "baseline_name": "ideal link", "limit": w_ideal, "target_s": 1.5 * w_ideal}
        for pc, w in w_ch.items()
    ]


if __name__ == "__main__":
    main()
