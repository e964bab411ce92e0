"""Progress of long work: the heartbeat (fake clock), compile notices, a piped ``frfid``."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from frfid import progress
from frfid.progress import Heartbeat, compile_notice, format_elapsed, is_compile_notice


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_heartbeat_never_silent_longer_than_the_interval() -> None:
    clock = FakeClock()
    beat = Heartbeat(interval_s=10.0, clock=clock)
    beat.said("[4/4] simulate: the report scenario")
    printed = []
    # poll once a second over 95 s, with one stage line of our own at t = 33 s
    for second in range(1, 96):
        clock.now = 100.0 + second
        if second == 33:
            beat.said("[4/4] simulate: wrote results/report.h5")
            printed.append(clock.now)
        beat.update(second / 95)
        line = beat.poll()
        if line is not None:
            printed.append(clock.now)
            assert line.startswith("still working: ")
            assert f"{format_elapsed(second)} elapsed" in line
            assert "[4/4] simulate" in line
    gaps = [b - a for a, b in zip([100.0, *printed], printed, strict=False)]
    assert max(gaps) <= 10.0
    assert len(printed) == 10  # 10, 20, 30, 33 (ours), 43, ... 93
    assert 133.0 in printed and 130.0 in printed and 136.0 not in printed


def test_heartbeat_fraction_and_interval_from_environment(monkeypatch) -> None:
    clock = FakeClock()
    monkeypatch.setenv("FRFID_PROGRESS_INTERVAL_S", "2.5")
    beat = Heartbeat(clock=clock)
    assert beat.interval_s == 2.5
    clock.now += 2.4
    assert beat.poll() is None
    clock.now += 0.2
    assert beat.poll() == "still working: 3 s elapsed"
    beat.update(1.7)  # clamped
    clock.now += 2.5
    assert beat.poll().startswith("still working: 100 % done")
    monkeypatch.setenv("FRFID_PROGRESS_INTERVAL_S", "soon")
    assert Heartbeat().interval_s == 10.0


def test_format_elapsed() -> None:
    assert format_elapsed(0.4) == "0 s"
    assert format_elapsed(59.6) == "1 min 00 s"
    assert format_elapsed(3725) == "62 min 05 s"


@pytest.mark.parametrize(
    ("state", "fragments"),
    [
        ("cold", ("compiling the teleoperation simulator kernel", "once", "about 50 s")),
        ("cached", ("loading the teleoperation simulator kernel", "cache")),
        ("unknown", ("compiling (or loading)", "once")),
    ],
)
def test_compile_notice_says_what_once_and_how_long(monkeypatch, state, fragments) -> None:
    monkeypatch.setattr(progress, "kernel_state", lambda name: state)
    text = compile_notice("simulate")
    for fragment in fragments:
        assert fragment in text
    assert is_compile_notice(text)  # so the heartbeat drops it once the work moves on


@pytest.mark.parametrize("state", ["ready", "disabled"])
def test_no_notice_when_nothing_is_compiled(monkeypatch, state) -> None:
    monkeypatch.setattr(progress, "kernel_state", lambda name: state)
    assert compile_notice("rig") is None


def test_kernel_state_follows_numba_cache(tmp_path) -> None:
    """A fresh NUMBA_CACHE_DIR makes the rig kernel 'cold'; after one call it is cached."""
    code = (
        "from frfid.progress import kernel_state\n"
        "from frfid.measure import rig\n"
        "print(kernel_state('rig'))\n"
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    env.pop("FRFID_NO_NUMBA", None)
    env.pop("FRFID_CACHE_DIR", None)  # it would take precedence over NUMBA_CACHE_DIR
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True).stdout.split()
    assert out == ["cold"]
    env["FRFID_NO_NUMBA"] = "1"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True).stdout.split()
    assert out == ["disabled"]


def test_piped_measure_prints_a_line_at_least_every_interval(tmp_path: Path) -> None:
    """``frfid measure`` through a pipe: stage lines, then heartbeats while it works."""
    interval = 0.3
    env = {**os.environ, "FRFID_PROGRESS_INTERVAL_S": str(interval)}
    cmd = [sys.executable, "-c", "from frfid_cli.app import main; main()", "measure",
           "--robot", "slave", "--duration", "20", "--out", str(tmp_path / "s.h5")]
    proc = subprocess.Popen(cmd, env=env, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL,
                            text=True, bufsize=1)
    stamped = [(time.monotonic(), line.rstrip("\n")) for line in proc.stderr]
    assert proc.wait() == 0
    lines = [line for _, line in stamped]
    assert all(line.startswith("frfid: ") for line in lines), lines
    beats = [line for line in lines if line.startswith("frfid: still working: ")]
    assert beats, lines
    times = [t for t, _ in stamped]
    # one poll per interval/4; a loaded CI machine gets generous slack
    assert max(b - a for a, b in zip(times, times[1:], strict=False)) < interval + 2.0


def test_heartbeat_names_a_kernel_notice_only_until_the_work_moves_on() -> None:
    clock = FakeClock()
    beat = Heartbeat(interval_s=10.0, clock=clock)
    beat.said("simulate: the report scenario (48.5 s) with both environments")
    beat.update(0.3)
    notice = (
        "compiling the teleoperation simulator kernel (simulate) with numba: this happens"
        " once")
    assert is_compile_notice(notice)
    beat.said(notice)
    clock.now += 11.0
    beat.update(0.3)  # compiling: no progress yet, the notice is still what happens
    assert "compiling the teleoperation" in beat.poll()
    beat.update(0.31)  # the simulation runs: the notice is over (the stop-23 complaint)
    clock.now += 11.0
    line = beat.poll()
    assert "(simulate: the report scenario" in line and "compiling" not in line
    beat.said("simulate: wrote results/report.h5")  # an ordinary line is the stage at once
    beat.update(0.95)
    clock.now += 11.0
    assert "(simulate: wrote results/report.h5)" in beat.poll()
