"""The operator's force PID: engaged from the first desired force of a touch to the
commanded release (frfid.simulate.engine._operator_force_gate), so that the master stays
on the surface through the "pause on surface" (F_d = 0) and leaves with the lift-off."""

from __future__ import annotations

import numpy as np
import pytest

from frfid.robots import load_robot
from frfid.simulate import load_scenario, models_from_robots, run_scenario
from frfid.simulate.engine import _operator_force_gate
from frfid.simulate.scenario import scenario_trajectory

REPORT = load_scenario("report")


def test_gate_covers_the_force_phases_and_the_pause_before_each_release():
    traj = scenario_trajectory(REPORT, 1000.0)
    gate = _operator_force_gate(traj.t, traj.force, traj.events) > 0
    f = traj.force
    assert np.all(gate[f > 0])  # wherever a force is asked for
    for t_touch, t_release in zip(traj.events["touch"], traj.events["release"], strict=True):
        phase = (traj.t >= t_touch) & (traj.t < t_release)
        first = np.flatnonzero(phase & (f > 0))[0]
        # from the first F_d > 0 after the touch up to the release, without a gap
        assert np.all(gate[first:np.searchsorted(traj.t, t_release - 1e-9)])
        assert not gate[np.searchsorted(traj.t, t_release)]  # off at the lift-off
        assert not np.any(gate[phase & (np.arange(f.size) < first)])  # not before the push
    # the pause on the surface (F_d = 0 before the release) is inside the gate
    assert np.any(gate & (f == 0))


@pytest.mark.parametrize("env", ["impedance", "holonomic"])
def test_master_stays_on_the_surface_until_the_commanded_release(env):
    m, s = load_robot("master"), load_robot("slave")
    res = run_scenario(REPORT, m, s, models_from_robots(m, s), env)
    on = (res.contact & 1) != 0
    off_edges = res.t[1:][on[:-1] & ~on[1:]]
    for t_release in res.events["release"]:
        after_touch = off_edges[off_edges > t_release - 5.0]
        # the first lift-off follows the commanded release (before: 0.5 s earlier, when
        # F_d reached 0 and the PID let go)
        assert after_touch[0] > t_release
