#!/usr/bin/env python3
"""Hostile-case battery of issue 14 (not a benchmark; ``bench/run.py`` does not run it).

usage (as root: it mounts two small tmpfs, a nearly full one and a read-only one):

    python bench/battery.py .venv/bin/frfid /tmp/frfid-battery [CASE_PREFIX...]

About 118 cases (items 1-11 of issue 14: clobbering, names as paths, full disks, lost
updates, file identity, roles, malformed content, late checks, values, silent nonsense,
signals); each runs in a fresh folder (fixtures measured once by the frfid under test
into WORKDIR/fixtures, copied in), with a 90 s timeout and a 12 GiB address-space cap,
and is classified as one of:
  ok          one-line 'frfid: error:' on stderr and exit 2 (or the expected success)
  traceback   a Python traceback on stderr
  segfault    killed by a signal / exit 139
  hang        the timeout expired
  silent      exit 0 (or another code) where a refusal was due, or a wrong result
  loss        a file that had to stay untouched changed / a group was lost
  outside     a file written outside the chosen folder
  late        the right error, but only after the long work: slower than 1.5 x a
              trivially failing command (`frfid show /nonexistent.h5`, re-timed right
              after the case, so a loaded machine does not make errors "late") + 12 s
  multiline   exit 2 but not a single error line
  temps       a temporary file left behind
WORKDIR/results.json has every case and the tally; the last line printed is the tally.
``FRFID_REPO`` (default: this repository) supplies data/robots/slave.toml.
"""

from __future__ import annotations

import hashlib
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import h5py
import numpy as np

FRFID = sys.argv[1]
WORK = Path(sys.argv[2]).resolve()
ONLY = sys.argv[3:]
HERE = Path(__file__).resolve().parent
REPO = HERE.parent
TIMEOUT = 90
LATE_S = 12.0
ESCAPE = Path("/tmp/i14-escape")
TMPFS = Path("/tmp/i14-battery-tmpfs")
ROFS = Path("/tmp/i14-battery-rofs")

results: list[dict] = []


def sh(cmd: str, cwd: Path | None = None) -> None:
    subprocess.run(cmd, shell=True, check=True, cwd=cwd, stdout=subprocess.DEVNULL)


def digest(p: Path) -> str | None:
    return hashlib.sha256(p.read_bytes()).hexdigest() if p.exists() else None


def groups(p: Path) -> set[str]:
    try:
        with h5py.File(p, "r", locking=False) as f:
            out = set()
            f.visit(out.add)
            return out
    except Exception:  # noqa: BLE001
        return set()


def _limits(fsize: int | None):
    def pre() -> None:
        os.setsid()
        resource.setrlimit(resource.RLIMIT_AS, (12 * 2**30, 12 * 2**30))
        if fsize is not None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (fsize, fsize))
    return pre


def run(args: list[str], cwd: Path, fsize: int | None = None, signal_after: float | None = None,
        sig: int = signal.SIGTERM, background: bool = False):
    t0 = time.monotonic()
    proc = subprocess.Popen([FRFID, *args], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=_limits(fsize))
    if background:
        return proc
    try:
        if signal_after is not None:
            try:
                out, err = proc.communicate(timeout=signal_after)
            except subprocess.TimeoutExpired:
                proc.send_signal(sig)
                out, err = proc.communicate(timeout=TIMEOUT)
        else:
            out, err = proc.communicate(timeout=TIMEOUT)
        rc = proc.returncode
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        rc = "timeout"
    return rc, out, err, time.monotonic() - t0


def classify(rc, err: str, elapsed: float, expect: str = "error") -> str:
    if rc == "timeout":
        return "hang"
    if isinstance(rc, int) and (rc < 0 or rc in (134, 139)):
        return "segfault"
    if "Traceback (most recent call last)" in err:
        return "traceback"
    if expect == "error":
        if rc != 2:
            return "silent"
        lines = [ln for ln in err.strip().splitlines() if ln.startswith("frfid: error:")]
        if len(lines) != 1:
            return "multiline"
        return "late" if elapsed > late_s() and elapsed > late_s(fresh=True) else "ok"
    if expect == "success":
        return "ok" if rc == 0 else "silent"
    return "ok"


_BASE: list[float] = []


def _trivial_s() -> float:
    t0 = time.monotonic()
    subprocess.run([FRFID, "show", "/nonexistent.h5"], capture_output=True)
    return time.monotonic() - t0


def late_s(fresh: bool = False) -> float:
    """Later than a trivially failing command by more than LATE_S (timed once, or now)."""
    if not _BASE:
        _BASE.append(_trivial_s())
    return 1.5 * (_trivial_s() if fresh else _BASE[0]) + LATE_S


def temps_in(*folders: Path) -> list[str]:
    out = []
    for folder in folders:
        if folder.exists():
            out += [str(p) for p in folder.rglob("*.tmp.h5")]
    return out


def case(name: str, item: int):
    def deco(fn):
        if ONLY and not any(name.startswith(p) for p in ONLY):
            return fn
        d = WORK / "cases" / name
        shutil.rmtree(d, ignore_errors=True)
        d.mkdir(parents=True)
        for f in (WORK / "fixtures").iterdir():
            if f.is_file():
                shutil.copy2(f, d / f.name)
        try:
            verdict, detail = fn(d)
        except Exception as exc:  # noqa: BLE001 - battery bug, not frfid's
            verdict, detail = "battery-error", repr(exc)
        results.append({"case": name, "item": item, "verdict": verdict, "detail": detail[:400]})
        print(f"{verdict:10s} {name}: {detail[:160]}", flush=True)
        return fn
    return deco


def expect_error(d: Path, args: list[str], keep: tuple[str, ...] = (), fsize=None,
                 extra_folders: tuple[Path, ...] = ()) -> tuple[str, str]:
    before = {k: digest(d / k) for k in keep}
    rc, out, err, el = run(args, d, fsize=fsize)
    verdict = classify(rc, err, el)
    for k in keep:
        if digest(d / k) != before[k] and verdict not in ("segfault",):
            verdict = "loss"
    left = temps_in(d, *extra_folders)
    if verdict == "ok" and left:
        verdict = "temps"
    return verdict, f"rc={rc} {el:.1f}s {last(err)}"


def last(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    tb = [ln for ln in lines if ln.startswith(("frfid: error", "MemoryError", "Segmentation"))]
    return (tb or lines or [""])[-1][:200]


def edit_h5(path: Path, code: str) -> None:
    with h5py.File(path, "r+") as f:  # noqa: F841 - used by exec
        exec(textwrap.dedent(code), {"f": f, "np": np, "h5py": h5py})


SIM = ["simulate", "--scenario", "short.toml", "--no-plot"]
TINY = ["--duration", "2", "--fs", "500"]

# ------------------------------------------------------------------------- fixtures


def fixtures() -> None:
    fx = WORK / "fixtures"
    if (fx / "done").exists():
        return
    shutil.rmtree(fx, ignore_errors=True)
    fx.mkdir(parents=True)
    shutil.copy(HERE / "battery_short.toml", fx / "short.toml")
    for r in ("master", "slave"):
        sh(f"{FRFID} measure --robot {r} --duration 20 --fs 1000 --out {r}.h5", fx)
        sh(f"{FRFID} fit {r}.h5", fx)
    sh(f"{FRFID} tune slave.h5", fx)
    sh(f"{FRFID} measure --robot slave --duration 20 --fs 1000 --out meas.h5 --seed 3", fx)
    rng = np.random.default_rng(1)
    n = 20000
    dd = rng.standard_normal(n)
    u = dd.copy()
    y = np.convolve(u, np.exp(-np.arange(200) / 30.0) / 30.0)[:n]
    t = np.arange(n) / 1000.0
    np.savetxt(fx / "rec.csv", np.column_stack([t, dd, u, y]), delimiter=",",
               header="t,d,u,y", comments="")
    sh(f"{FRFID} measure --from rec.csv --excitation d --input u --output y --out imported.h5",
       fx)
    sh(f"{FRFID} simulate --scenario short.toml --master master.h5 --slave slave.h5"
       " --out results.h5 --no-plot", fx)
    (fx / "done").write_text("")


def robot_toml(d: Path, name: str, replace: dict[str, str] | None = None,
               add: str = "") -> Path:
    src = Path(os.environ.get("FRFID_REPO", REPO)) / "data" / "robots" / "slave.toml"
    text = src.read_text()
    text = text.replace('name = "slave"', f'name = {json.dumps(name)}', 1)
    for a, b in (replace or {}).items():
        assert a in text, a
        text = text.replace(a, b, 1)
    p = d / "evil.toml"
    p.write_text(text + add)
    return p


def scenario_toml(d: Path, name: str = "short", replace: dict[str, str] | None = None) -> Path:
    text = (d / "short.toml").read_text().replace('name = "short"', f"name = {json.dumps(name)}")
    for a, b in (replace or {}).items():
        assert a in text, a
        text = text.replace(a, b, 1)
    p = d / "evil_scen.toml"
    p.write_text(text)
    return p


def main() -> None:  # noqa: C901, PLR0915 - a list of cases
    WORK.mkdir(parents=True, exist_ok=True)
    fixtures()
    shutil.rmtree(ESCAPE, ignore_errors=True)

    # ---- 1 clobbering
    @case("01a-sim-out-is-slave", 1)
    def _(d):
        return expect_error(d, [*SIM, "--master", "master.h5", "--slave", "slave.h5",
                                "--out", "slave.h5"], keep=("slave.h5",))

    @case("01b-sim-out-is-master", 1)
    def _(d):
        return expect_error(d, [*SIM, "--master", "master.h5", "--slave", "slave.h5",
                                "--out", "master.h5"], keep=("master.h5",))

    @case("01c-scenario-name-dotdot-data-slave", 1)
    def _(d):
        (d / "data").mkdir()
        shutil.copy(d / "slave.h5", d / "data" / "slave.h5")
        scenario_toml(d, "../data/slave")
        before = digest(d / "data" / "slave.h5")
        v, det = expect_error(d, ["simulate", "--scenario", "evil_scen.toml", "--master",
                                  "master.h5", "--slave", "slave.h5", "--no-plot"])
        if digest(d / "data" / "slave.h5") != before:
            v = "loss"
        return v, det

    @case("01d-measure-force-over-results", 1)
    def _(d):
        return expect_error(d, ["measure", "--robot", "slave", *TINY, "--out", "results.h5",
                                "--force"], keep=("results.h5",))

    @case("01e-measure-force-over-text-file", 1)
    def _(d):
        (d / "notes.h5").write_text("my notes, not HDF5")
        return expect_error(d, ["measure", "--robot", "slave", *TINY, "--out", "notes.h5",
                                "--force"], keep=("notes.h5",))

    @case("01f-import-out-is-input", 1)
    def _(d):
        return expect_error(d, ["measure", "--from", "imported.h5", "--excitation", "d",
                                "--input", "u", "--output", "y", "--out", "imported.h5",
                                "--force"], keep=("imported.h5",))

    @case("01g-measure-out-existing-no-force", 1)
    def _(d):
        return expect_error(d, ["measure", "--robot", "slave", *TINY, "--out", "meas.h5"],
                            keep=("meas.h5",))

    # ---- 2 names are paths
    def escaped(d: Path, pattern: str) -> bool:
        return (ESCAPE.exists() or any(d.parent.glob(pattern))
                or any(d.parent.parent.glob(pattern)))

    @case("02a-robot-name-dotdot", 2)
    def _(d):
        robot_toml(d, "../../escaped_robot")
        v, det = expect_error(d, ["measure", "--robot", "evil.toml", *TINY])
        if escaped(d, "escaped_robot*"):
            v = "outside"
            for p in [*d.parent.glob("escaped_robot*"), *d.parent.parent.glob("escaped_robot*")]:
                p.unlink()
        return v, det

    @case("02b-robot-name-absolute", 2)
    def _(d):
        robot_toml(d, str(ESCAPE / "robot"))
        v, det = expect_error(d, ["measure", "--robot", "evil.toml", *TINY])
        if ESCAPE.exists():
            v = "outside"
            shutil.rmtree(ESCAPE)
        return v, det

    @case("02c-scenario-name-absolute", 2)
    def _(d):
        scenario_toml(d, str(ESCAPE / "scen"))
        v, det = expect_error(d, ["simulate", "--scenario", "evil_scen.toml", "--master",
                                  "master.h5", "--slave", "slave.h5"])
        if ESCAPE.exists():
            v = "outside"
            shutil.rmtree(ESCAPE)
        return v, det

    @case("02d-robot-name-with-slash", 2)
    def _(d):
        robot_toml(d, "sub/dir")
        v, det = expect_error(d, ["measure", "--robot", "evil.toml", *TINY])
        if (d / "data" / "sub").exists():
            v = "outside"
        return v, det

    @case("02e-robot-name-empty", 2)
    def _(d):
        robot_toml(d, "")
        return expect_error(d, ["measure", "--robot", "evil.toml", *TINY])

    # ---- 3 disk full
    def full_tmpfs() -> Path:
        if not TMPFS.exists() or not os.path.ismount(TMPFS):
            TMPFS.mkdir(exist_ok=True)
            sh(f"mount -t tmpfs -o size=4m tmpfs {TMPFS}")
        for p in TMPFS.iterdir():
            p.unlink() if p.is_file() else shutil.rmtree(p)
        free = shutil.disk_usage(TMPFS).free
        (TMPFS / "filler").write_bytes(b"\0" * max(free - 150_000, 0))  # a nearly full disk
        return TMPFS

    @case("03a-sim-out-full-disk", 3)
    def _(d):
        t = full_tmpfs()
        return expect_error(d, [*SIM, "--master", "master.h5", "--slave", "slave.h5",
                                "--out", str(t / "r.h5")], extra_folders=(t,))

    @case("03b-measure-out-full-disk", 3)
    def _(d):
        t = full_tmpfs()
        return expect_error(d, ["measure", "--robot", "slave", "--duration", "20", "--fs",
                                "1000", "--out", str(t / "m.h5")], extra_folders=(t,))

    @case("03c-measure-ulimit-f", 3)
    def _(d):
        return expect_error(d, ["measure", "--robot", "slave", "--duration", "20", "--fs",
                                "1000", "--out", "m.h5"], fsize=1_000_000)

    @case("03d-fit-ulimit-f", 3)
    def _(d):
        return expect_error(d, ["fit", "meas.h5"], keep=("meas.h5",), fsize=1_000_000)

    @case("03e-tune-ulimit-f", 3)
    def _(d):
        return expect_error(d, ["tune", "slave.h5", "--force"], keep=("slave.h5",),
                            fsize=1_000_000)

    @case("03f-sim-ulimit-f", 3)
    def _(d):
        return expect_error(d, [*SIM, "--master", "master.h5", "--slave", "slave.h5",
                                "--out", "r.h5"], fsize=100_000)

    # ---- 4 lost updates
    @case("04a-concurrent-tune-joints", 4)
    def _(d):
        lost = 0
        for _ in range(4):
            shutil.copy(d / "master.h5", d / "c.h5")  # fitted, no /tune
            a = run(["tune", "c.h5", "--joint", "1", "--bandwidth", "2"], d, background=True)
            b = run(["tune", "c.h5", "--joint", "2", "--bandwidth", "2"], d, background=True)
            ea, eb = a.communicate(timeout=TIMEOUT)[1], b.communicate(timeout=TIMEOUT)[1]
            g = groups(d / "c.h5")
            said = [p.returncode == 0 for p in (a, b)]
            got = ["tune/joint1" in g, "tune/joint2" in g]
            if any(s and not h for s, h in zip(said, got, strict=True)):
                lost += 1
            if "Traceback" in ea + eb:
                return "traceback", last(ea + eb)
        return ("loss" if lost else "ok"), f"{lost}/4 runs lost a joint said to be written"

    @case("04b-fit-force-races-tune-force", 4)
    def _(d):
        lost = 0
        for _ in range(3):
            shutil.copy(d / "slave.h5", d / "c.h5")
            a = run(["fit", "c.h5", "--force"], d, background=True)
            b = run(["tune", "c.h5", "--force"], d, background=True)
            ea, eb = a.communicate(timeout=TIMEOUT)[1], b.communicate(timeout=TIMEOUT)[1]
            with h5py.File(d / "c.h5", "r", locking=False) as f:
                created_fit = f["fit"].attrs.get("created") if "fit" in f else None
                has_tune = "tune" in f
            with h5py.File(d / "slave.h5", "r", locking=False) as f:
                old_fit = f["fit"].attrs.get("created")
            if a.returncode == 0 and created_fit == old_fit:
                lost += 1
            if b.returncode == 0 and not has_tune:
                lost += 1
            if "Traceback" in ea + eb:
                return "traceback", last(ea + eb)
        return ("loss" if lost else "ok"), f"{lost} lost groups in 3 races"

    # ---- 5 identity
    @case("05a-fit-keeps-mode-600", 5)
    def _(d):
        os.chmod(d / "slave.h5", 0o600)
        rc, out, err, el = run(["fit", "slave.h5", "--force"], d)
        v = classify(rc, err, el, "success")
        mode = os.stat(d / "slave.h5").st_mode & 0o777
        return ("silent" if v == "ok" and mode != 0o600 else v), f"rc={rc} mode={mode:o}"

    @case("05b-fit-read-only-file", 5)
    def _(d):
        os.chmod(d / "slave.h5", 0o444)
        return expect_error(d, ["fit", "slave.h5", "--force"], keep=("slave.h5",))

    @case("05c-fit-through-symlink", 5)
    def _(d):
        os.symlink("meas.h5", d / "link.h5")
        rc, out, err, el = run(["fit", "link.h5"], d)
        v = classify(rc, err, el, "success")
        ok = (d / "link.h5").is_symlink() and "fit" in groups(d / "meas.h5")
        return ("silent" if v == "ok" and not ok else v), f"rc={rc} link kept+target fitted={ok}"

    # ---- 6 roles
    @case("06a-sim-swapped-roles", 6)
    def _(d):
        return expect_error(d, [*SIM, "--master", "slave.h5", "--slave", "master.h5"],
                            keep=("slave.h5", "master.h5"))

    @case("06b-sim-slave-imported", 6)
    def _(d):
        return expect_error(d, [*SIM, "--master", "master.h5", "--slave", "imported.h5"],
                            keep=("imported.h5",))

    @case("06c-sim-master-is-slave-measurement", 6)
    def _(d):
        return expect_error(d, [*SIM, "--master", "meas.h5", "--slave", "slave.h5"],
                            keep=("meas.h5", "slave.h5"))

    @case("06d-sim-slave-is-results", 6)
    def _(d):
        return expect_error(d, [*SIM, "--master", "master.h5", "--slave", "results.h5"],
                            keep=("results.h5",))

    # ---- 7 malformed content
    def bad_file(d: Path, code: str, src: str = "slave.h5") -> str:
        shutil.copy(d / src, d / "bad.h5")
        edit_h5(d / "bad.h5", code)
        return "bad.h5"

    malformed = {
        # format 3 names the rate fs_hz; the v2 name on a v3 file is refused as well
        "fs-abc": 'f["experiment"].attrs["fs"] = "abc"',
        "fs_hz-array": 'f["experiment"].attrs["fs_hz"] = np.arange(3.0)',
        "json-broken": 'f["frf"].attrs["settings"] = "{not json"',
        "fit-params-string": 'f["fit/joint1"].attrs["params"] = "oops"',
        "fit-num-string": 'del f["fit/joint1/num"]; f["fit/joint1/num"] = "abc"',
        "H_std-1d": 'del f["frf/H_std"]; f["frf/H_std"] = np.ones(5)',
        "H-string": 'del f["frf/H"]; f["frf/H"] = "text"',
        "freq-2d": 'del f["frf/freq"]; f["frf/freq"] = np.ones((3, 3))',
        "external-link": 'f["frf/ext"] = h5py.ExternalLink("other.h5", "/x")',
        "link-loop": 'f["frf/l1"] = h5py.SoftLink("/frf/l2");'
                     ' f["frf/l2"] = h5py.SoftLink("/frf/l1")',
        "format-99": 'f.attrs["format_version"] = 99',
        "format-str": 'f.attrs["format_version"] = "one"',
        "tune-num-nan": 'f["tune/joint1/num"][0] = np.nan',
        "robot-text-bad": 'del f["robot"]; f["robot"] = "this is not toml ["' ,
        "frf-is-dataset": 'del f["frf"]; f["frf"] = np.ones(3)',
    }
    for key, code in malformed.items():
        cmds = (["show"], ["fit", "--force"], ["tune", "--force"])
        for cmd in cmds:  # show, fit and tune on every malformed file
            @case(f"07-{key}-{cmd[0]}", 7)
            def _(d, code=code, cmd=cmd):
                name = bad_file(d, code)
                return expect_error(d, [cmd[0], name, *cmd[1:]], keep=(name,))

    @case("07-sim-with-malformed-slave", 7)
    def _(d):
        name = bad_file(d, 'f["tune/joint1"].attrs["bandwidth_hz"] = "fast"')
        return expect_error(d, [*SIM, "--master", "master.h5", "--slave", name], keep=(name,))

    @case("07-huge-declared-dataset", 7)
    def _(d):
        with h5py.File(d / "huge.h5", "w") as f:
            f.attrs["format"] = "frfid"
            f.attrs["format_version"] = 1
            g = f.create_group("frf")
            g.create_dataset("freq", shape=(2**40,), dtype="f8", chunks=(1024,))
            g.create_dataset("H", shape=(1, 1, 2**40), dtype="c16", chunks=(1, 1, 1024))
        size = (d / "huge.h5").stat().st_size
        v, det = expect_error(d, ["fit", "huge.h5"], keep=("huge.h5",))
        return v, f"{size} B file; {det}"

    @case("07-truncated-h5", 7)
    def _(d):
        (d / "trunc.h5").write_bytes((d / "slave.h5").read_bytes()[:20000])
        return expect_error(d, ["fit", "trunc.h5"], keep=("trunc.h5",))

    @case("07-random-bytes-h5", 7)
    def _(d):
        (d / "rand.h5").write_bytes(np.random.default_rng(0).bytes(5000))
        return expect_error(d, ["show", "rand.h5"])

    @case("07-show-folder", 7)
    def _(d):
        (d / "dir.h5").mkdir()
        return expect_error(d, ["show", "dir.h5"])

    # ---- 8 late checks
    @case("08a-sim-out-read-only-folder", 8)
    def _(d):
        if not os.path.ismount(ROFS):
            ROFS.mkdir(exist_ok=True)
            sh(f"mount -t tmpfs -o ro,size=1m tmpfs {ROFS}")
        return expect_error(d, [*SIM, "--master", "master.h5", "--slave", "slave.h5",
                                "--out", str(ROFS / "r.h5")])

    @case("08b-sim-out-is-folder", 8)
    def _(d):
        (d / "out.h5").mkdir()
        return expect_error(d, [*SIM, "--master", "master.h5", "--slave", "slave.h5",
                                "--out", "out.h5"])

    @case("08c-tune-plot-file", 8)
    def _(d):
        (d / "plot.png").write_text("x")
        shutil.copy(d / "master.h5", d / "c.h5")
        v, det = expect_error(d, ["tune", "c.h5", "--bandwidth", "2", "--plot", "plot.png"],
                              keep=("c.h5", "plot.png"))
        return v, det

    @case("08d-sim-plot-file", 8)
    def _(d):
        (d / "plot.png").write_text("x")
        v, det = expect_error(d, ["simulate", "--scenario", "short.toml", "--master",
                                  "master.h5", "--slave", "slave.h5", "--out", "r.h5",
                                  "--plot", "plot.png"], keep=("plot.png",))
        if v == "ok" and (d / "r.h5").exists():
            v = "silent"
        return v, det

    @case("08e-measure-plot-file", 8)
    def _(d):
        (d / "plot.png").write_text("x")
        return expect_error(d, ["measure", "--robot", "slave", *TINY, "--out", "m.h5",
                                "--plot", "plot.png"], keep=("plot.png",))

    @case("08f-measure-out-read-only-folder", 8)
    def _(d):
        if not os.path.ismount(ROFS):
            ROFS.mkdir(exist_ok=True)
            sh(f"mount -t tmpfs -o ro,size=1m tmpfs {ROFS}")
        return expect_error(d, ["measure", "--robot", "slave", "--duration", "20", "--fs",
                                "1000", "--out", str(ROFS / "m.h5")])

    # ---- 9 values that crash or hang
    values = {
        "seed-neg": ["measure", "--robot", "slave", *TINY, "--seed", "-1", "--out", "m.h5"],
        "seed-2p70": ["measure", "--robot", "slave", *TINY, "--seed", str(2**70), "--out", "m.h5"],
        "fs-1e9": ["measure", "--robot", "slave", "--fs", "1e9", "--out", "m.h5"],
        "fs-1e300": ["measure", "--robot", "slave", "--fs", "1e300", "--out", "m.h5"],
        "fs-neg": ["measure", "--robot", "slave", "--fs", "-5", "--out", "m.h5"],
        "fs-nan": ["measure", "--robot", "slave", "--fs", "nan", "--out", "m.h5"],
        "duration-1e6": ["measure", "--robot", "slave", "--duration", "1e6", "--out", "m.h5"],
        "duration-inf": ["measure", "--robot", "slave", "--duration", "inf", "--out", "m.h5"],
        "period-1e-9": ["measure", "--robot", "slave", *TINY, "--excitation-kind", "multisine",
                        "--period", "1e-9", "--out", "m.h5"],
        "amplitude-1e300": ["measure", "--robot", "slave", *TINY, "--amplitude", "1e300",
                            "--out", "m.h5"],
        "nperseg-huge": ["measure", "--robot", "slave", *TINY, "--nperseg", str(2**40),
                         "--out", "m.h5"],
        "rate-1e7": [*SIM, "--master", "master.h5", "--slave", "slave.h5", "--rate", "1e7"],
        "rate-nan": [*SIM, "--master", "master.h5", "--slave", "slave.h5", "--rate", "nan"],
        "sim-seed-neg": [*SIM, "--master", "master.h5", "--slave", "slave.h5", "--seed", "-1"],
        "tune-bw-1e300": ["tune", "slave.h5", "--force", "--bandwidth", "1e300"],
        "tune-bw-nan": ["tune", "slave.h5", "--force", "--bandwidth", "nan"],
        "pipeline-duration-1e7": ["pipeline", "--duration", "1e7", "--data", "pdata", "--no-plot"],
    }
    for key, args in values.items():
        @case(f"09-{key}", 9)
        def _(d, args=args):
            return expect_error(d, args, keep=("slave.h5",))

    @case("09-csv-header-only", 9)
    def _(d):
        (d / "h.csv").write_text("t,d,u,y\n")
        return expect_error(d, ["measure", "--from", "h.csv", "--excitation", "d", "--input",
                                "u", "--output", "y", "--out", "h.h5"])

    @case("09-csv-one-row", 9)
    def _(d):
        (d / "h.csv").write_text("t,d,u,y\n0,1,2,3\n")
        return expect_error(d, ["measure", "--from", "h.csv", "--excitation", "d", "--input",
                                "u", "--output", "y", "--out", "h.h5"])

    @case("09-csv-garbage", 9)
    def _(d):
        (d / "h.csv").write_bytes(np.random.default_rng(2).bytes(3000))
        return expect_error(d, ["measure", "--from", "h.csv", "--excitation", "d", "--input",
                                "u", "--output", "y", "--out", "h.h5"])

    @case("09-scenario-substeps-1e5", 9)
    def _(d):
        scenario_toml(d, "short", {"substeps = 2": "substeps = 100000"})
        return expect_error(d, ["simulate", "--scenario", "evil_scen.toml", "--master",
                                "master.h5", "--slave", "slave.h5", "--no-plot"])

    @case("09-scenario-duration-1e7", 9)
    def _(d):
        scenario_toml(d, "short", {"duration_s = 3.0": "duration_s = 1e7"})
        return expect_error(d, ["simulate", "--scenario", "evil_scen.toml", "--master",
                                "master.h5", "--slave", "slave.h5", "--no-plot"])

    # ---- 10 silent nonsense
    @case("10a-robot-flexx", 10)
    def _(d):
        robot_toml(d, "evil", add="")
        text = (d / "evil.toml").read_text().replace("[joints.controller]",
                                                     "[joints.flexx]\nresonance_hz = 30.0\n"
                                                     "[joints.controller]", 1)
        (d / "evil.toml").write_text(text)
        return expect_error(d, ["measure", "--robot", "evil.toml", *TINY, "--out", "m.h5"])

    @case("10b-robot-elbo", 10)
    def _(d):
        robot_toml(d, "evil", {"elbow = 1": "elbo = -1"})
        return expect_error(d, ["measure", "--robot", "evil.toml", *TINY, "--out", "m.h5"])

    @case("10c-robot-gain-1e300", 10)
    def _(d):
        robot_toml(d, "evil", {"gain = 1.25": "gain = 1e300"})
        return expect_error(d, ["measure", "--robot", "evil.toml", *TINY, "--out", "m.h5"])

    @case("10d-robot-unknown-top-key", 10)
    def _(d):
        robot_toml(d, "evil", {"format_version = 1": "format_version = 1\ncolour = 'red'"})
        return expect_error(d, ["measure", "--robot", "evil.toml", *TINY, "--out", "m.h5"])

    @case("10e-csv-x1e300", 10)
    def _(d):
        a = np.loadtxt(d / "rec.csv", delimiter=",", skiprows=1)
        a[:, 1:] *= 1e300
        np.savetxt(d / "big.csv", a, delimiter=",", header="t,d,u,y", comments="")
        return expect_error(d, ["measure", "--from", "big.csv", "--excitation", "d", "--input",
                                "u", "--output", "y", "--out", "big.h5"])

    @case("10f-csv-16-samples", 10)
    def _(d):
        a = np.loadtxt(d / "rec.csv", delimiter=",", skiprows=1)[:16]
        np.savetxt(d / "s.csv", a, delimiter=",", header="t,d,u,y", comments="")
        rc, out, err, el = run(["measure", "--from", "s.csv", "--excitation", "d", "--input",
                                "u", "--output", "y", "--out", "s.h5", "--json"], d)
        if rc == 0:
            try:
                coh = json.loads(out)["joints"][0].get("median_coherence")
            except Exception:  # noqa: BLE001
                coh = None
            return ("silent" if coh is not None and coh > 0.999 else "ok"), f"rc=0 coh={coh}"
        return classify(rc, err, el), f"rc={rc} {last(err)}"

    @case("10g-robot-coupling-nan", 10)
    def _(d):
        robot_toml(d, "evil", {"[1.00, 0.03, 0.01]": "[1.00, nan, 0.01]"})
        return expect_error(d, ["measure", "--robot", "evil.toml", *TINY, "--out", "m.h5"])

    @case("10h-scenario-unknown-key", 10)
    def _(d):
        scenario_toml(d, "short", {"cycles = 1": "cycles = 1\ncyclez = 3"})
        return expect_error(d, ["simulate", "--scenario", "evil_scen.toml", "--master",
                                "master.h5", "--slave", "slave.h5", "--no-plot"])

    @case("10i-robot-not-toml", 10)
    def _(d):
        (d / "evil.toml").write_text("name = [unclosed")
        return expect_error(d, ["measure", "--robot", "evil.toml", *TINY, "--out", "m.h5"])

    # ---- 11 signals
    for sig, code in ((signal.SIGTERM, 143), (signal.SIGINT, 130)):
        @case(f"11-{signal.Signals(sig).name}-during-measure", 11)
        def _(d, sig=sig, code=code):
            rc, out, err, el = run(["measure", "--robot", "slave", "--duration", "40", "--fs",
                                    "1000", "--out", "m.h5"], d, signal_after=6.0, sig=sig)
            left = temps_in(d)
            if rc == "timeout":
                return "hang", ""
            if "Traceback" in err:
                return "traceback", last(err)
            if left:
                return "temps", f"rc={rc} left {left}"
            if rc == 0:
                return "silent", "exit 0 after a signal"
            return ("ok" if rc == code else "silent"), f"rc={rc} (want {code})"

    @case("11c-stale-temp-removed", 11)
    def _(d):
        dead = subprocess.Popen(["true"])
        dead.wait()
        stale = d / f".m.h5.{dead.pid}.deadbeef.tmp.h5"
        stale.write_bytes(b"left by a killed run")
        rc, out, err, el = run(["measure", "--robot", "slave", *TINY, "--out", "m.h5"], d)
        v = classify(rc, err, el, "success")
        kept = stale.exists()
        return ("temps" if v == "ok" and kept else v), f"rc={rc} stale kept={kept}"

    @case("11d-sigkill-then-next-run", 11)
    def _(d):
        p = run(["measure", "--robot", "slave", "--duration", "40", "--fs", "1000", "--out",
                 "m.h5"], d, background=True)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not temps_in(d) and p.poll() is None:
            time.sleep(0.02)
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()
        made = temps_in(d)
        rc, out, err, el = run(["measure", "--robot", "slave", *TINY, "--out", "m2.h5"], d)
        left = temps_in(d)
        v = classify(rc, err, el, "success")
        return ("temps" if v == "ok" and left else v), f"temp made={bool(made)} left={left}"

    summary: dict[str, int] = {}
    for r in results:
        summary[r["verdict"]] = summary.get(r["verdict"], 0) + 1
    (WORK / "results.json").write_text(json.dumps({"summary": summary, "cases": results},
                                                  indent=1))
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
