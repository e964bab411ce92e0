"""One process compiles a kernel, the others wait for its cache entry
(frfid.jitcache._compile_once, #15 item 3): two first runs at once on a machine that never
ran frfid compiled every kernel twice on the same two cores, and the simulator kernel split
over two processes (frfid.precompile) relies on it.

A process that finds another compiling the same kernel (and signature) waits, then loads
the entry the other saved (no compile of its own); a holder killed while compiling, or
one that takes longer than ``FRFID_COMPILE_WAIT_S``, leaves the waiter to compile it. The
holder below is a real compile paused just before numba saves its entry (the lock is
held from the cache miss to the save).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from hostile import REPO

# the LTI filter's kernel (small: ~1 s to compile), compiled and compared with scipy
_USE = """
import numpy as np
from scipy import signal
from frfid.measure.lti import butter_sos, sosfiltfilt
sos = butter_sos(4, 10.0, "lowpass", 1000.0)
x = np.random.default_rng(0).standard_normal(2000)
assert np.array_equal(sosfiltfilt(sos, x), signal.sosfiltfilt(sos, x))
"""
_HOLD = (
    """
import sys
from numba.core import caching
save = caching.Cache._save_overload
def paused(self, sig, data):
    print("holding", flush=True)  # compiled, the lock held, the entry not saved yet
    sys.stdin.readline()
    save(self, sig, data)
caching.Cache._save_overload = paused
"""
    + _USE
    + "print('saved', flush=True)\n"
)
_WAIT = (
    """
from numba.core import event
compiles = []
class Count(event.Listener):
    def on_start(self, ev):
        pass
    def on_end(self, ev):
        compiles.append(ev.data["dispatcher"].py_func.__name__)
event.register("numba:compile", Count())
"""
    + _USE
    + "print('compiled:', compiles.count('_sosfilt'), flush=True)\n"
)


def _env(tmp_path: Path, **extra: str) -> dict[str, str]:
    env = {**os.environ, "FRFID_CACHE_DIR": str(tmp_path / "cache"), "FRFID_NO_NUMBA": "0", **extra}
    env.pop("NUMBA_CACHE_DIR", None)
    return env


def _start(code: str, env: dict[str, str], stdin: int | None = None) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", code],
        cwd=REPO,
        env=env,
        text=True,
        stdin=stdin,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )


def _holder(tmp_path: Path) -> subprocess.Popen:
    hold = _start(_HOLD, _env(tmp_path), stdin=subprocess.PIPE)
    line = hold.stdout.readline()
    assert line.strip() == "holding", (line, hold.stderr.read() if hold.poll() else "")
    return hold


def _result(proc: subprocess.Popen, timeout: float = 120) -> str:
    out, err = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, err[-2000:]
    return out


def test_a_second_process_waits_for_the_first_compile_and_loads_it(tmp_path):
    hold = _holder(tmp_path)
    try:
        wait = _start(_WAIT, _env(tmp_path, FRFID_COMPILE_WAIT_S="120"))
        time.sleep(3.0)
        assert wait.poll() is None, "the second process did not wait for the first compile"
        hold.stdin.write("go\n")
        hold.stdin.flush()
        assert "saved" in _result(hold)
        assert "compiled: 0" in _result(wait)  # loaded the first one's entry
    finally:
        hold.kill()
        hold.wait()


def test_a_holder_killed_while_compiling_leaves_the_waiter_to_compile(tmp_path):
    hold = _holder(tmp_path)
    try:
        wait = _start(_WAIT, _env(tmp_path, FRFID_COMPILE_WAIT_S="120"))
        time.sleep(2.0)
        assert wait.poll() is None
        hold.send_signal(signal.SIGKILL)  # its flock goes with its descriptors
        t0 = time.monotonic()
        assert "compiled: 1" in _result(wait)
        assert time.monotonic() - t0 < 60
    finally:
        hold.kill()
        hold.wait()


def test_the_wait_is_bounded(tmp_path):
    hold = _holder(tmp_path)  # never lets go
    try:
        t0 = time.monotonic()
        out = _result(_start(_WAIT, _env(tmp_path, FRFID_COMPILE_WAIT_S="1")))
        assert "compiled: 1" in out and time.monotonic() - t0 < 60
    finally:
        hold.kill()
        hold.wait()
