"""The simulator kernel's first compile in a background process (``frfid pipeline``).

On a machine whose numba cache does not hold the simulator kernel yet, ``frfid pipeline``
starts :func:`start` before it measures: a child process (``python -m frfid.precompile``)
compiles the kernel into numba's on-disk cache (:mod:`frfid.jitcache`) while the parent
measures, fits and tunes, which do not need it, on the other core. Before simulating the
parent waits for the child (:meth:`Background.wait`), then loads the kernel from the
cache. numba's cache stays the one store: the child only fills it.

The child splits the compile over the two cores: it starts a grandchild for the kernel's
order-4 robot period (:func:`start_part`, ``python -m frfid.precompile period4``) and
compiles the rest itself; when its compile reaches that period it waits for the
grandchild's cache entry instead of compiling it again (:mod:`frfid.jitcache`: one
process compiles a kernel, the others wait). ``frfid simulate`` on a cold cache starts the
same part child and compiles the rest in its own process (docs/SIMULATE.md "Numba").

Whatever happens to the child, the parent never hangs and never reads a half-written
kernel: numba writes each cache file to a temporary name and renames it, and a cache entry
whose data file is missing is compiled again. A child that fails, is killed or runs past
``timeout_s`` is reported in one line and the parent compiles the kernel itself (as
without the background compile). Two frfid processes compiling at once each write the
same entry; the last rename wins.

The child never outlives its parent for long: it polls its parent's PID (passed as
``FRFID_PRECOMPILE_PARENT``) and exits within ``PARENT_POLL_S`` once the parent is gone,
whether the parent exited, was SIGTERMed or SIGINTed (the CLI's signal exit is
``os._exit``, which skips the parent's ``atexit`` stop) or SIGKILLed. A cache entry the
child was writing is left as numba leaves a killed compile (compiled again next time).

``FRFID_BACKGROUND_COMPILE=0`` turns the background compile off.

Examples
--------
>>> background_enabled({"FRFID_BACKGROUND_COMPILE": "0"})
False
"""

from __future__ import annotations

import atexit
import contextlib
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

__all__ = ["PARTS", "Background", "background_enabled", "compile_part", "compile_simulator",
           "exit_with_parent", "start", "start_part"]

_OFF = ("0", "false", "no")
# a child that has not finished after this long is killed (the parent then compiles):
# a cold compile took 3.5-7 min of wall time on a loaded 2-core machine
DEFAULT_TIMEOUT_S = 1800.0
# the child checks this often whether its parent is still there, s
PARENT_POLL_S = 0.25
_PARENT_ENV = "FRFID_PRECOMPILE_PARENT"


def background_enabled(environ: Mapping[str, str] = os.environ) -> bool:
    """Whether :func:`start` may start a child (``FRFID_BACKGROUND_COMPILE`` not 0)."""
    return environ.get("FRFID_BACKGROUND_COMPILE", "1").strip().lower() not in _OFF


class Background:
    """A running background compile of the simulator kernel.

    Parameters
    ----------
    proc : subprocess.Popen
        The child (``python -m frfid.precompile``).
    log : Path
        File receiving the child's stderr (read for the failure line, then removed).
    timeout_s : float
        Longest wait, counted from the start, s.
    """

    def __init__(self, proc: subprocess.Popen, log: Path, timeout_s: float) -> None:
        self.proc = proc
        self.log = log
        self.timeout_s = float(timeout_s)
        self.started = time.monotonic()
        atexit.register(self.stop)  # never outlive the parent

    def elapsed_s(self) -> float:
        """Seconds since the child started."""
        return time.monotonic() - self.started

    def running(self) -> bool:
        """The child has not exited yet."""
        return self.proc.poll() is None

    def wait(self, poll_s: float = 0.25) -> tuple[bool, str]:
        """Wait for the child (at most until ``timeout_s`` after its start).

        Returns
        -------
        ok : bool
            The child compiled the kernel (exit code 0).
        why : str
            For a failure, one line: the exit code or the timeout, and the child's last
            line of stderr.
        """
        try:
            while self.proc.poll() is None:
                if self.elapsed_s() > self.timeout_s:
                    self.stop()
                    return False, f"no result after {self.timeout_s:.0f} s: stopped"
                time.sleep(poll_s)
            code = self.proc.returncode
            if code == 0:
                atexit.unregister(self.stop)
                return True, ""
            return False, f"exit code {code}" + _last_line(self.log)
        finally:
            self._cleanup()

    def stop(self) -> None:
        """Kill the child if it is still running (the parent stops or gives up)."""
        if self.proc.poll() is None:
            self.proc.kill()
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(timeout=10)
        self._cleanup()

    def _cleanup(self) -> None:
        if self.proc.poll() is not None:
            with contextlib.suppress(OSError):
                self.log.unlink()


def _last_line(log: Path) -> str:
    try:
        lines = [ln for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return f": {lines[-1].strip()[:200]}" if lines else ""


def start(timeout_s: float = DEFAULT_TIMEOUT_S,
          state: Callable[[str], str] | None = None,
          argv: list[str] | None = None) -> Background | None:
    """Start compiling the simulator kernel in a child process, if it needs compiling.

    Parameters
    ----------
    timeout_s : float
        See :class:`Background`.
    state : callable, optional
        :func:`frfid.progress.kernel_state` (tests pass a fake one).
    argv : list of str, optional
        The child's command (default ``python -m frfid.precompile``; tests pass others).

    Returns
    -------
    Background or None
        ``None`` when the kernel is already compiled or cached (or numba is off, or
        ``FRFID_BACKGROUND_COMPILE=0``, or the child cannot be started).
    """
    if not background_enabled():
        return None
    if state is None:
        from frfid.progress import kernel_state as state
    if state("simulate") != "cold":
        return None
    env = dict(os.environ)
    env[_PARENT_ENV] = str(os.getpid())
    # the child imports the same frfid source as this process (so the same cache folder):
    # a checkout or PYTHONPATH entry goes first on its path; an installed frfid is found
    # by the same interpreter anyway (its site-packages is not put before the child's own)
    root = Path(__file__).resolve().parent.parent
    if root.name not in ("site-packages", "dist-packages"):
        env["PYTHONPATH"] = str(root) + (os.pathsep + env["PYTHONPATH"]
                                         if env.get("PYTHONPATH") else "")
    fd, name = tempfile.mkstemp(prefix="frfid-precompile-", suffix=".log")
    try:
        proc = subprocess.Popen(argv or [sys.executable, "-m", "frfid.precompile"], env=env,
                                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=fd)
    except OSError:
        os.unlink(name)
        return None
    finally:
        os.close(fd)
    return Background(proc, Path(name), timeout_s)


#: The parts of the simulator kernel a child can compile on its own (``python -m
#: frfid.precompile period4``): the order-4 robot period (the master's true plant), the
#: largest piece that the kernel's other parts do not need (~9 s of the kernel's ~37 s of
#: CPU, docs/SIMULATE.md "Numba"). The process compiling the kernel waits for it when it
#: reaches it (frfid.jitcache: one process compiles a kernel, the others wait for its
#: cache entry) and compiles the rest meanwhile, on the other core.
_PART_KERNELS = {"period4": "robot_period_4"}  # part -> its frfid.simulate.packed kernel
PARTS = tuple(_PART_KERNELS)


def start_part(part: str = "period4", timeout_s: float = DEFAULT_TIMEOUT_S,
               state: Callable[[str], str] | None = None) -> Background | None:
    """Start compiling one part of the simulator kernel (:data:`PARTS`) in a child, if
    the kernel needs compiling and the part is not cached; ``None`` otherwise (as
    :func:`start`). The caller compiles the kernel as before: its compile waits for the
    child's part instead of compiling it too."""
    if part not in PARTS:
        raise ValueError(f"part {part!r}: expected one of {PARTS}")
    if state is None:
        from frfid.progress import kernel_state as state
    if state("simulate") != "cold" or _part_cached(part):
        return None
    return start(timeout_s, state=lambda name: "cold",
                 argv=[sys.executable, "-m", "frfid.precompile", part])


def _part_dispatcher(part: str) -> Any:
    from frfid.simulate import packed

    return getattr(packed, _PART_KERNELS[part])


def _part_cached(part: str) -> bool:
    """The part's kernel is compiled or in numba's cache (progress.dispatcher_state); also
    True when numba is off or its cache cannot be inspected: nothing to start."""
    from frfid.progress import dispatcher_state

    try:
        disp = _part_dispatcher(part)
    except ImportError:
        return True
    return dispatcher_state(disp) != "cold"


def compile_part(part: str = "period4") -> float:
    """Compile (or load) one part (:data:`PARTS`) in this process, for the argument types
    the kernel calls it with (a record of the built-in master, the report scenario's
    settings); returns seconds. tests/test_precompile.py checks that a run afterwards
    adds no signature."""
    import numpy as np

    from frfid.robots import load_robot
    from frfid.simulate import load_scenario, models_from_robots
    from frfid.simulate.engine import _prepare_run
    from frfid.simulate.packed import pack_robot, record_size
    from frfid.simulate.plant import ENV_HOLONOMIC, companion_form

    t0 = time.perf_counter()
    master, slave = load_robot("master"), load_robot("slave")
    run = _prepare_run(load_scenario("report"), master, slave,
                       models_from_robots(master, slave), "impedance", "true", 1000.0, 0,
                       0.002)
    pa, x = run.master, run.state.x_master
    R = np.zeros(record_size(x.shape[1]))
    pack_robot(R, pa, x, run.state.rs_master, run.settings.env, companion_form(pa.A, pa.B))
    st = run.settings
    _part_dispatcher(part)(R, st.dt / st.substeps, 0, pa.kin_model, st.env_mode,
                           st.env_mode == ENV_HOLONOMIC, 0)
    return time.perf_counter() - t0


def compile_simulator() -> float:
    """Compile (or load) the simulator kernel in this process, as a run does: a run of
    the built-in scenario's first sample with the built-in robots, whose arrays have the
    types of every run's (a run's first kernel call compiles it). Returns seconds."""
    from frfid.robots import load_robot
    from frfid.simulate import load_scenario, models_from_robots, run_scenario

    t0 = time.perf_counter()
    master, slave = load_robot("master"), load_robot("slave")
    run_scenario(load_scenario("report"), master, slave, models_from_robots(master, slave),
                 "impedance", duration_s=0.002)
    return time.perf_counter() - t0


def exit_with_parent(environ: Mapping[str, str] = os.environ) -> None:
    """In the child of :func:`start`: end this process (exit code 3) as soon as the
    parent named by ``FRFID_PRECOMPILE_PARENT`` is no longer its parent (a daemon thread
    polling every ``PARENT_POLL_S``; numba's compile releases the GIL in LLVM)."""
    try:
        parent = int(environ.get(_PARENT_ENV, ""))
    except ValueError:
        return

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_S)
        os._exit(3)

    threading.Thread(target=watch, name="frfid-precompile-parent", daemon=True).start()


if __name__ == "__main__":  # the child of start()
    exit_with_parent()
    if len(sys.argv) > 1:  # a part (start_part)
        compile_part(sys.argv[1])
        sys.exit(0)
    # the whole kernel (start), its order-4 robot period in a grandchild meanwhile
    part = start_part()
    compile_simulator()
    if part is not None:
        part.wait()
    sys.exit(0)
