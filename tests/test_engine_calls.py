"""How the simulator's kernel is driven (frfid.simulate.engine, #15 item 2): the numbers
do not depend on it.

* Several one-second epochs per kernel call give what one call per epoch (the engine
  before) gives, bit for bit, through contact (the epoch restarts the caches the same way).
* The channel's packet histories are rings for the ideal link and for delays with jitter
  and loss: the run equals one with every packet kept (the engine before), bit for bit;
  the ring is larger than the longest lag of the schedules.
* The outputs share one allocation, each field its own writable region; the result's t,
  desired pose and force are copies of the shared trajectory.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from frfid.robots import load_robot
from frfid.simulate import engine, load_scenario, models_from_robots, run_scenario
from frfid.simulate.channel import ChannelParams

MASTER, SLAVE = load_robot("master"), load_robot("slave")
MODELS = models_from_robots(MASTER, SLAVE)
REPORT = load_scenario("report")
FIELDS = ("master_q", "slave_q", "master_pose", "slave_pose", "master_force", "slave_force",
          "master_torque", "slave_torque", "operator_torque", "contact")
SECONDS = 9.5  # through the first contact (~7.6 s) of both robots


def _equal(a, b):
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    for key in ("energy_drift_j", "step_penetration_m", "contact_starts",
                "max_constraint_violation_m"):
        assert a.diagnostics[key] == b.diagnostics[key], key


@pytest.mark.parametrize("env", ["impedance", "holonomic"])
def test_epochs_per_call_do_not_change_the_numbers(monkeypatch, env):
    many = run_scenario(REPORT, MASTER, SLAVE, MODELS, env, duration_s=SECONDS)
    assert engine.CALL_EPOCHS > 1
    monkeypatch.setattr(engine, "CALL_EPOCHS", 1)  # one kernel call per epoch
    one = run_scenario(REPORT, MASTER, SLAVE, MODELS, env, duration_s=SECONDS)
    assert one.contact.any()
    _equal(many, one)


def test_history_rows_cover_the_longest_lag():
    n = 1000
    rng = np.random.default_rng(3)
    for delay, jitter, loss in ((0.0, 0.0, 0.0), (0.002, 0.0, 0.0), (0.05, 0.01, 0.2),
                                (0.0, 0.003, 0.5)):
        recv = [engine.receive_schedule(n, 1000.0, delay, jitter, loss, rng) for _ in range(2)]
        rows, mask = engine._history_rows(recv, n, keep_all=False)
        k = np.arange(n)
        lag = max(int(np.max((k - r)[r >= 0], initial=0)) for r in recv)
        assert rows > lag and rows & (rows - 1) == 0 and mask == rows - 1
        assert rows <= 2 * lag + 1 or rows == 1
        for r in recv:  # a packet read is the one in its row: no newer one overwrote it
            ok = r >= 0
            assert np.all((k[ok] - r[ok]) < rows)
    assert engine._history_rows(recv, n, keep_all=True) == (n, -1)


@pytest.mark.parametrize("channel", [
    ChannelParams(),
    ChannelParams(delay_s=0.035, jitter_s=0.004, loss=0.05, passivity="tdpa"),
])
def test_ring_histories_give_the_full_histories_numbers(monkeypatch, channel):
    sc = replace(REPORT, channel=channel)
    ring = run_scenario(sc, MASTER, SLAVE, MODELS, "holonomic", duration_s=SECONDS)
    monkeypatch.setattr(engine, "_history_rows", lambda schedules, n, keep_all: (n, -1))
    full = run_scenario(sc, MASTER, SLAVE, MODELS, "holonomic", duration_s=SECONDS)
    _equal(ring, full)
    assert ring.diagnostics["channel_energy_j"] == full.diagnostics["channel_energy_j"]


def test_result_arrays_are_the_runs_own():
    """The outputs share one allocation (engine._outputs): each field is its own region,
    writable, and writing into a result changes neither the cached trajectory nor the
    next run (the copies of t, the desired pose and force are copies)."""
    a = run_scenario(REPORT, MASTER, SLAVE, MODELS, "impedance", duration_s=0.5)
    fields = [*FIELDS, "t", "pose_desired", "force_desired"]
    arrays = [getattr(a, f) for f in fields]
    for i, x in enumerate(arrays):
        assert x.flags.writeable and x.flags.c_contiguous and x.shape[0] == a.t.size
        for y in arrays[i + 1:]:
            assert not np.shares_memory(x, y)
    t, pose, force = a.t.copy(), a.pose_desired.copy(), a.force_desired.copy()
    a.t[:] = -1.0
    a.pose_desired[:] = -1.0
    a.force_desired[:] = -1.0
    b = run_scenario(REPORT, MASTER, SLAVE, MODELS, "impedance", duration_s=0.5)
    np.testing.assert_array_equal(b.t, t)
    np.testing.assert_array_equal(b.pose_desired, pose)
    np.testing.assert_array_equal(b.force_desired, force)
