"""Tests of the scenario file loader and the operator's trajectories."""

from __future__ import annotations

import numpy as np
import pytest

from frfid.errors import FrfidError
from frfid.simulate.scenario import load_scenario, parse_scenario, scenario_trajectory


@pytest.fixture(scope="module")
def report():
    return load_scenario("report")


def test_report_scenario_values(report):
    assert report.cycles == 2
    assert set(report.gains) == {"impedance", "holonomic"}
    assert report.gains["impedance"].operator_position.n == 3
    # the report's story: 3 cm lift, 10 N then 15 N, a 6 cm slide, orientation vertical
    ends = np.array([seg.end for seg in report.segments])
    assert np.isclose(ends[:, 1].max() - report.start[1], 0.03)
    assert sorted(set(ends[:, 3])) == [0.0, 10.0, 15.0]
    assert np.isclose(ends[:, 0].max() - report.start[0], 0.06)
    assert np.all(ends[:, 2] == 0.0)


def test_trajectory_hits_its_key_frames(report):
    """At every segment end the sampled trajectory equals the key frame (its last control
    point), with zero velocity there (the quintic shape repeats its end points 3 times)."""
    rate = 1000.0
    traj = scenario_trajectory(report, rate)
    t_end = report.settle_s
    for _cycle in range(report.cycles):
        for seg in report.segments:
            t_end += seg.duration_s
            k = int(round(t_end * rate))
            want = np.array(seg.end)
            got = np.concatenate([traj.pose[k], [traj.force[k]]])
            # exact up to rounding of the sample time: 1e-12 m / N
            np.testing.assert_allclose(got, want, atol=1e-12)
            if k + 1 < traj.t.size:
                vel = (np.concatenate([traj.pose[k + 1], [traj.force[k + 1]]]) - got) * rate
                # a rest-to-rest quintic moves 10 D (dt/T)^3 in the first sample: with
                # D <= 15 N, T >= 0.5 s that is < 1.2e-3 per s, against mid-segment speeds
                # of 1.875 D / T ~ 10 (N or mm) per s
                assert np.all(np.abs(vel) < 1.2e-3)
    assert np.isclose(traj.t[-1], report.duration_s)


def test_events_are_segment_ends(report):
    traj = scenario_trajectory(report, 100.0)
    assert len(traj.events["touch"]) == report.cycles
    assert len(traj.events["release"]) == report.cycles
    upto = [s.event for s in report.segments].index("touch") + 1
    first_touch = report.settle_s + sum(s.duration_s for s in report.segments[:upto])
    assert np.isclose(traj.events["touch"][0], first_touch)


def test_bezier_shape_is_used():
    text = _minimal(shape="[0.0, 1.0]")  # linear progress
    sc = parse_scenario(text, "lin.toml")
    traj = scenario_trajectory(sc, 10.0)
    # halfway through the 1 s segment: halfway between the key frames (linear Bezier)
    np.testing.assert_allclose(traj.pose[5, 1], sc.surface_y_m + 0.005, atol=1e-12)


@pytest.mark.parametrize(
    ("change", "field"),
    [
        (("y_m = 0.25", "y_m = 'high'"), "surface.y_m"),
        (("alpha_per_s = 50.0", "alpha_per_s = -1.0"), "holonomic.alpha_per_s"),
        (("shape = [0.0, 0.0, 0.0, 1.0, 1.0, 1.0]", "shape = [0.5, 1.0]"), "trajectory.shape"),
        (("duration_s = 1.0", "duration_s = 0.0"), "trajectory.segments[0].duration_s"),
        (("kp = [1.0, 1.0, 1.0]", "kp = [1.0, 1.0]"), "operator_position.kp"),
        (("cycles = 1", "cycles = 2"), "trajectory.segments"),
        # a misspelt optional key is an error, not silently the default
        (("damping_n_s_per_m = 10.0", "damping_n_s_per_m = 10.0\ndampin = 1.0"),
         "impedance.dampin: unknown key"),
        (("dy_m = 0.01", "dy_m = 0.01\nforce = 3.0"), "trajectory.segments[0].force: unknown"),
        (("[gains.impedance.slave_force]\nkp = 0.1", "[gains.impedance.slave_force]\nkp = 0.1\n"
          "feedfoward = 1.0"), "gains.impedance.slave_force.feedfoward: unknown"),
    ],
)
def test_bad_fields_are_named(change, field):
    text = _minimal().replace(*change)
    with pytest.raises(FrfidError, match=field.replace("[", r"\[").replace("]", r"\]")):
        parse_scenario(text, "bad.toml")


def test_unknown_scenario_name():
    with pytest.raises(FrfidError, match="no built-in scenario"):
        load_scenario("no_such_scenario")


def _minimal(shape: str = "[0.0, 0.0, 0.0, 1.0, 1.0, 1.0]") -> str:
    gains = ""
    for env in ("impedance", "holonomic"):
        gains += f"""
[gains.{env}.operator_position]
kp = [1.0, 1.0, 1.0]
[gains.{env}.operator_force]
kp = 0.1
[gains.{env}.master_force]
kp = 0.1
[gains.{env}.slave_force]
kp = 0.1
"""
    return f"""
format_version = 1
[surface]
y_m = 0.25
x_start_m = 0.25
[impedance]
stiffness_n_per_m = 1e4
damping_n_s_per_m = 10.0
mass_kg = 0.0
[holonomic]
alpha_per_s = 50.0
beta_per_s = 50.0
boundary_layer_m = 1e-4
[internal_model]
compensation = 0.5
lowpass_hz = 10.0
lowpass_order = 2
[integrator]
substeps = 2
{gains}
[trajectory]
cycles = 1
shape = {shape}
[trajectory.start]
dy_m = 0.0
[[trajectory.segments]]
duration_s = 1.0
dy_m = 0.01
"""
