"""The whole bench side by side with an older commit, in one run (issue 10's "done when").

``python bench/side_by_side.py [REV] [stage ...] [--quick] [--rounds=N] [--noise=F]
[--workdir=DIR] [other --flags for the benches]``

REV (default 99348de, the main the architecture review was written against, before the
consolidation pass) is extracted with ``git archive`` into a folder of its own; the first
positional argument is REV unless it names a bench stage. For each stage present in both
trees (``bench/bench_<stage>.py``; all of them, or the ones named), each tree's own
``bench/run.py <stage> [flags]`` runs in a fresh ``python -P`` process whose
``PYTHONPATH`` holds only that tree's ``frfid``, ``frfid_cli`` and ``frfid_data`` (the
install of this checkout does not leak in: every process checks where it imported them
from first), with its own ``NUMBA_CACHE_DIR`` and an empty working folder (so no
``data/*.h5`` of a checkout changes what a bench measures). The runs alternate (now,
REV, now, REV, ...) for ``--rounds`` rounds (default 3) so that a change of the
machine's load falls on both trees alike.

What is compared: the rows of the summary table of ``bench/run.py`` (trees that have
one) and the timings that the benches print as text (99348de's ``run.py`` has no table;
``bench_fit`` and ``bench_tune`` print no rows in either tree): :data:`TEXT_TIMINGS`
names them. Per task the best time over the rounds of each tree, their ratio, and the
task's own noise: the largest spread (slowest / fastest round - 1) of either tree, and
now/REV divided by that of the stage's controls (code both trees run alike in the same
process: python-control, frfid's unchanged Levy solve), which cancels a load that
differed between the two trees' rounds. A task is flagged SLOWER (faster) when both
now/REV and that quotient are beyond ``--noise`` (default 0.10: the benches report the
best of 3-20 repeats, and on a quiet machine rounds of the same code differ by a few
per cent) and beyond the task's own spread (on a loaded machine the spread, often 30 % to
90 %, is the honest bar). Stages or tasks found in one tree only are "no counterpart".

``--quick`` (and any other ``--flag``) is passed to both ``run.py`` (99348de's takes no
flags and ignores them). The extracted tree and the numba caches stay in ``--workdir``
(default ``$TMPDIR/frfid-side-by-side``) so that a second run does not compile the
kernels again; ``--fresh`` extracts again. Raw outputs: ``<workdir>/logs``.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
DEFAULT_REV = "99348de"
DEFAULT_ROUNDS = 3
DEFAULT_NOISE = 0.10
# the installed names of the three top-level folders (pyproject's package-dir)
PACKAGES = {"frfid": "frfid", "frfid_cli": "cli", "frfid_data": "data"}
_MS = 1e-3
# Timings printed as text: (stage, regex, task, scale to s, control?). The regexes match
# both 99348de's and today's wording; a task of the same name in the summary table of a
# tree replaces the text figure. Controls time code that is the same in both trees
# (python-control; frfid's Levy solve, unchanged since 99348de) in the same process as
# the stage's frfid timings: their ratio is the load's difference between the rounds.
TEXT_TIMINGS: tuple[tuple[str, str, str, float, bool], ...] = (
    ("fit", r"^frfid fit \(SK \+ refinement, 1/H_std\): median\s+([\d.]+) ms",
     "fit_frf default SISO", _MS, False),
    ("fit", r"^plain Levy \(linear LS, baseline\)\s*: median\s+([\d.]+) ms",
     "plain Levy LS", _MS, True),
    ("fit", r"^dense grid \(0\.02 Hz, 100000 lines.*: median ([\d.]+) ms",
     "fit_frf dense grid 100k lines", _MS, False),
    ("measure", r"^rig (\w+): 3 x 100 s at 4 kHz \(numba, warm[^)]*\): ([\d.]+) s",
     "rig {0} 3x100 s (warm)", 1.0, False),
    ("measure", r"interpreted kernel:? ([\d.]+) s for 3 x",
     "rig {robot}: interpreted 3x0.5 s", 1.0, False),
    ("simulate", r"^frfid (impedance|holonomic)\s*: ([\d.]+) s wall",
     "{0} (1 thread)", 1.0, False),
    ("simulate", r"^frfid both environments in parallel threads.*?: ([\d.]+) s:",
     "2 envs (2 threads)", 1.0, False),
    ("simulate", r"^python-control input_output_response, slave loop.*?: ([\d.]+) s wall",
     "python-control slave loop", 1.0, True),
    ("simulate", r"^engine without numba \(2 s slice, holonomic\): ([\d.]+) s wall",
     "interpreted 2 s slice", 1.0, False),
)
# bench_tune's per-joint table: joint, design, tune_joint, frfid margins, python-control (ms)
_TUNE_ROW = re.compile(r"^(slave|master) (joint\d)\s+([\d.]+)\s+([\d.]+)\s+([\d.]+)\s+([\d.]+)"
                       r"\s+[\d.]+$")
_TUNE_COLUMNS = (("design_on_model, 6 joints", False), ("tune_joint, 6 joints", False),
                 ("margins_from_model, 6 joints", False),
                 ("control.stability_margins, 6 joints", True))


@dataclass
class Tree:
    """One frfid source tree and how its benches are run."""

    label: str
    root: Path  # has bench/ (and the packages under their folder names)
    path: Path  # the PYTHONPATH entry: frfid, frfid_cli, frfid_data
    numba_cache: Path
    cwd: Path
    stages: list[str] = field(default_factory=list)

    def env(self) -> dict[str, str]:
        env = {k: v for k, v in os.environ.items()
               if k not in ("PYTHONPATH", "FRFID_CACHE_DIR", "PYTHONHOME")}
        env.update(PYTHONPATH=str(self.path), NUMBA_CACHE_DIR=str(self.numba_cache),
                   PYTHONDONTWRITEBYTECODE="")
        return env


def _fail(message: str) -> None:
    """A one-line error on stderr, exit status 2."""
    print(message, file=sys.stderr)
    raise SystemExit(2)


def _git(*args: str) -> str:
    return subprocess.run(["git", "-C", str(REPO), *args], capture_output=True, text=True,
                          check=True).stdout.strip()


def _link_packages(root: Path, path: Path) -> None:
    """``path``/frfid, frfid_cli, frfid_data as links to ``root``'s frfid, cli, data."""
    path.mkdir(parents=True, exist_ok=True)
    for name, folder in PACKAGES.items():
        link = path / name
        if link.is_symlink() and Path(os.readlink(link)) != root / folder:
            link.unlink()  # a workdir used from another checkout before
        if not link.is_symlink():
            link.symlink_to(root / folder, target_is_directory=True)


def extract(rev: str, workdir: Path, fresh: bool = False) -> Tree:
    """``rev``'s frfid, cli, data and bench into ``workdir/<sha>`` (kept for re-runs)."""
    try:
        sha = _git("rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}")
    except subprocess.CalledProcessError:
        _fail(f"error: {rev}: neither a commit of {REPO} nor a bench stage "
              f"(stages: {', '.join(_stages(REPO))})")
    base = workdir / sha[:12]
    root = base / "tree"
    if fresh or not (base / "complete").exists():
        shutil.rmtree(base, ignore_errors=True)
        root.mkdir(parents=True)
        tar = subprocess.run(["git", "-C", str(REPO), "archive", sha], capture_output=True,
                             check=True).stdout
        with tempfile.TemporaryFile() as fh:
            fh.write(tar)
            fh.seek(0)
            with tarfile.open(fileobj=fh) as t:
                t.extractall(root, filter="data")
        (base / "complete").write_text(sha + "\n")
    _link_packages(root, base / "path")
    (base / "cwd").mkdir(exist_ok=True)
    return Tree(rev, root, base / "path", base / "numba", base / "cwd", _stages(root))


def current(workdir: Path) -> Tree:
    """This checkout (its working tree, uncommitted edits included)."""
    head = _git("rev-parse", "--short", "HEAD")
    dirty = "+edits" if _git("status", "--porcelain", "--untracked-files=no") else ""
    base = workdir / "now"
    _link_packages(REPO, base / "path")
    (base / "cwd").mkdir(parents=True, exist_ok=True)
    cache = Path(os.environ.get("NUMBA_CACHE_DIR") or base / "numba")
    return Tree(f"now ({head}{dirty})", REPO, base / "path", cache, base / "cwd",
                _stages(REPO))


def tree_state() -> str:
    """HEAD and the uncommitted edits of this checkout (its benches run from it in place:
    a checkout, rebase or edit during a run changes what the later rounds time)."""
    return _git("rev-parse", "HEAD") + _git("diff", "HEAD")


def _stages(root: Path) -> list[str]:
    return sorted(p.stem.removeprefix("bench_") for p in (root / "bench").glob("bench_*.py"))


def check_imports(tree: Tree) -> None:
    """Fail unless a process run as the benches are imports the tree's own packages."""
    code = ("import json, frfid, frfid_cli, frfid_data; print(json.dumps("
            "[m.__path__[0] for m in (frfid, frfid_cli, frfid_data)]))")
    out = subprocess.run([sys.executable, "-P", "-c", code], env=tree.env(), cwd=tree.cwd,
                         capture_output=True, text=True, check=True).stdout
    for name, got in zip(PACKAGES, json.loads(out), strict=True):
        if Path(got) != tree.path / name or not (tree.path / name).resolve().is_relative_to(
                tree.root.resolve()):
            _fail(f"error: {tree.label} imports {name} from {got}, not {tree.path / name}")


def run_stage(tree: Tree, stage: str, flags: list[str], log: Path) -> tuple[str, float]:
    """stdout of the tree's ``bench/run.py stage flags`` and its wall time (s)."""
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-P", str(tree.root / "bench" / "run.py"), stage,
                          *flags], env=tree.env(), cwd=tree.cwd, capture_output=True,
                         text=True)
    wall = time.perf_counter() - t0
    log.write_text(out.stdout + "\n--- stderr ---\n" + out.stderr)
    if out.returncode != 0:
        tail = out.stderr.strip().splitlines()[-1:] or ["(no output)"]
        raise RuntimeError(f"{tree.label} bench/run.py {stage} failed "
                           f"(rc {out.returncode}, log {log}): {tail[0]}")
    return out.stdout, wall


def table_rows(text: str) -> dict[str, float]:
    """task -> frfid s of a ``bench/run.py`` summary table (empty when there is none)."""
    rows: dict[str, float] = {}
    lines = text.splitlines()
    start = next((i for i, line in enumerate(lines)
                  if line.startswith("task") and "frfid s" in line), None)
    if start is None:
        return rows
    for line in lines[start + 2:]:
        if line.startswith("ratio = ") or not line.strip():
            break
        task, value = line[:34].strip(), line[34:].split()[0]
        if value != "-":
            rows[task] = float(value)
    return rows


def text_timings(stage: str, text: str) -> dict[str, tuple[float, bool]]:
    """task -> (s, baseline?) of the timings a stage's bench prints as text."""
    found: dict[str, tuple[float, bool]] = {}
    robot = ""
    tune = [0.0] * len(_TUNE_COLUMNS)
    tune_rows = 0
    for line in text.splitlines():
        if m := re.match(r"^rig (\w+):", line):
            robot = m.group(1)
        for st, pattern, task, scale, base in TEXT_TIMINGS:
            if st == stage and (m := re.search(pattern, line)):
                *names, value = m.groups()
                found[task.format(*names, robot=robot)] = (float(value) * scale, base)
        if stage == "tune" and (m := _TUNE_ROW.match(line)):
            tune_rows += 1
            for k, v in enumerate(m.groups()[2:]):
                tune[k] += float(v) * _MS
    if tune_rows:
        for (task, base), v in zip(_TUNE_COLUMNS, tune, strict=True):
            found[task] = (v, base)
    return found


def timings(stage: str, text: str) -> dict[str, tuple[float, bool]]:
    """Every timing of one run of a stage: the text ones, then the table's rows."""
    found = text_timings(stage, text)
    for task, value in table_rows(text).items():
        found[task] = (value, found.get(task, (0.0, False))[1])
    return found


def _option(argv: list[str], name: str, default: str | None) -> str | None:
    prefix = f"--{name}="
    return next((a[len(prefix):] for a in argv if a.startswith(prefix)), default)


def compare(stage: str, now: list[dict], old: list[dict], noise: float) -> list[str]:
    """Lines of the side-by-side table of one stage (best of the rounds per tree)."""
    lines = []
    tasks = list(dict.fromkeys([t for r in now for t in r] + [t for r in old for t in r]))
    best = {}
    for task in tasks:
        a = [r[task][0] for r in now if task in r]
        b = [r[task][0] for r in old if task in r]
        if a and b and min(a) > 0 and min(b) > 0:
            spread = max(max(a) / min(a), max(b) / min(b)) - 1
            best[task] = (min(a), min(b), spread)
    # the stage's controls (code both trees run alike): their ratio is how much the load
    # differed between the two trees' rounds
    controls = [best[t][0] / best[t][1] for t in best
                if any(r[t][1] for r in now + old if t in r)]
    control = math.exp(sum(map(math.log, controls)) / len(controls)) if controls else None
    for task in tasks:
        is_control = any(r[task][1] for r in now + old if task in r)
        name = f"{stage}: {task}" + (" [control]" if is_control else "")
        if task not in best:
            a = [r[task][0] for r in now if task in r]
            b = [r[task][0] for r in old if task in r]
            lines.append(f"{name[:60]:60s} {_s(a):>9s} {_s(b):>9s}   no counterpart "
                         f"(only in {'now' if a else 'REV'})")
            continue
        best_a, best_b, spread = best[task]
        ratio = best_a / best_b
        rel = ratio / control if control and not is_control else None
        bar = max(noise, spread)
        if is_control:
            verdict = "control"
        elif ratio - 1 > bar and (rel is None or rel - 1 > bar):
            verdict = "SLOWER"
        elif 1 - ratio > bar and (rel is None or 1 - rel > bar):
            verdict = "faster"
        else:
            verdict = "same within noise"
        rel_text = "-" if rel is None else f"{rel:.3f}"
        lines.append(f"{name[:60]:60s} {best_a:9.4g} {best_b:9.4g} {ratio:7.3f} "
                     f"{rel_text:>7s} {spread:6.1%}  {verdict}")
    return lines


def _s(values: list[float]) -> str:
    return f"{min(values):.4g}" if values else "-"


def main(argv: list[str]) -> int:
    own = ("--rounds=", "--noise=", "--workdir=", "--fresh")
    flags = [a for a in argv if a.startswith("--") and not a.startswith(own)]
    words = [a for a in argv if not a.startswith("--")]
    rounds = int(_option(argv, "rounds", str(DEFAULT_ROUNDS)))
    noise = float(_option(argv, "noise", str(DEFAULT_NOISE)))
    workdir = Path(_option(argv, "workdir", None)
                   or Path(tempfile.gettempdir()) / "frfid-side-by-side")
    now_stages = _stages(REPO)
    rev = words.pop(0) if words and words[0] not in now_stages else DEFAULT_REV
    workdir.mkdir(parents=True, exist_ok=True)
    now, old = current(workdir), extract(rev, workdir, "--fresh" in argv)
    for tree in (now, old):
        check_imports(tree)
    wanted = words or sorted(set(now.stages) | set(old.stages))
    unknown = [s for s in wanted if s not in now.stages and s not in old.stages]
    if unknown:
        print(f"error: no bench stage {', '.join(unknown)} (stages: "
              f"{', '.join(sorted(set(now.stages) | set(old.stages)))})", file=sys.stderr)
        return 2
    both = [s for s in wanted if s in now.stages and s in old.stages]
    logs = workdir / "logs"
    logs.mkdir(exist_ok=True)
    results: dict[str, tuple[list[dict], list[dict]]] = {s: ([], []) for s in both}
    t_start, load0, state = time.perf_counter(), os.getloadavg(), tree_state()
    failed: dict[str, str] = {}
    for stage in both:
        for k in range(rounds * 2):
            tree, store = (now, results[stage][0]) if k % 2 == 0 else (old, results[stage][1])
            tag = "now" if tree is now else rev
            try:
                out, wall = run_stage(tree, stage, flags, logs / f"{stage}-{tag}-{k // 2 + 1}.txt")
            except RuntimeError as exc:  # the other stages still run
                failed[stage] = str(exc)
                break
            store.append(timings(stage, out))
            print(f"  {stage} round {k // 2 + 1}/{rounds} {tag}: {wall:.1f} s", file=sys.stderr,
                  flush=True)
    load = os.getloadavg()
    print(f"frfid {now.label} vs frfid {rev} ({_git('rev-parse', '--short', rev)}): "
          f"{rounds} interleaved rounds, flags {' '.join(flags) or '(none)'}, "
          f"{time.perf_counter() - t_start:.0f} s; load average (1, 5, 15 min) at the start "
          f"{load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}, at the end {load[0]:.2f} "
          f"{load[1]:.2f} {load[2]:.2f}")
    if tree_state() != state:
        print("WARNING: this checkout changed during the run (commit, rebase or edit): the "
              "rounds of 'now' did not all time the same code")
    print(f"{'task':60s} {'now s':>9s} {'REV s':>9s} {'now/REV':>7s} {'/ctrl':>7s} "
          f"{'spread':>6s}  verdict")
    for stage in both:
        if stage in failed:
            print(f"{'stage ' + stage:60s} FAILED: {failed[stage]}")
        else:
            print("\n".join(compare(stage, *results[stage], noise)))
    for stage in wanted:
        if stage not in both:
            print(f"{'stage ' + stage:60s} no counterpart (bench_{stage}.py only in "
                  f"{'now' if stage in now.stages else rev})")
    print(f"best of the rounds per tree; spread = slowest/fastest round - 1 (worse tree); "
          f"[control]: third-party or unchanged code both trees run alike in the same "
          f"process; /ctrl = now/REV over the stage's controls' (geometric mean); "
          f"SLOWER/faster when now/REV and /ctrl are both beyond max({noise:g}, spread)")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
