"""Tests of frfid.robots: loading, validation messages, and the true FRF."""

from __future__ import annotations

import re

import numpy as np
import pytest

from frfid.errors import FrfidError
from frfid.robots import load_robot, parse_robot


@pytest.fixture(scope="module")
def slave_text() -> str:
    return load_robot("slave").source_text


def test_builtin_robots_load() -> None:
    for name in ("master", "slave"):
        robot = load_robot(name)
        assert robot.name == name
        assert robot.n_joints == 3


def test_robot_loads_from_path(tmp_path, slave_text) -> None:
    path = tmp_path / "copy.toml"
    path.write_text(slave_text.replace('name = "slave"', 'name = "copy"'))
    assert load_robot(path).name == "copy"


def test_true_frf_is_diag_times_coupling() -> None:
    # Independent truth: the joint model evaluated by hand, K / (jw (tau jw + 1)) * M_ij.
    robot = load_robot("slave")
    f = np.array([0.5, 3.0, 40.0])
    H = robot.true_frf(f)
    w = 2 * np.pi * f
    for i, joint in enumerate(robot.joints):
        hand = joint.gain / (1j * w * (1j * w * joint.tau_s + 1))
        for j in range(3):
            np.testing.assert_allclose(H[i, j], hand * robot.coupling[i, j], rtol=1e-12)


def test_master_has_a_resonance_the_slave_has_not() -> None:
    f = np.linspace(5, 100, 2000)
    for name, expect_peak in (("master", True), ("slave", False)):
        robot = load_robot(name)
        H = robot.true_frf(f)
        # Magnitude times w^2 is flat for a double integrator; a resonance makes a peak.
        shaped = np.abs(H[1, 1]) * (2 * np.pi * f) ** 2
        has_peak = np.any((shaped[1:-1] > shaped[:-2]) & (shaped[1:-1] > shaped[2:]))
        assert has_peak == expect_peak, name


def test_physical_parameters() -> None:
    joint = load_robot("slave").joints[0]
    assert joint.inertia == pytest.approx(joint.tau_s / joint.gain)
    assert joint.damping == pytest.approx(1 / joint.gain)


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        ("tau_s = 0.10", "tau_s = -0.10", "joints[0].tau_s"),
        ('model = "serial3r"', 'model = "delta"', "kinematics.model"),
        ("link_lengths_m = [0.30, 0.25, 0.10]", "link_lengths_m = [0.30, 0.25]",
         "kinematics.link_lengths_m"),
        ("[0.04, 1.00, 0.02],", "[0.04, 1.00],", "rig.coupling"),
        ("gain = 1.25", "gain_typo = 1.25", "joints[0].gain"),
    ],
)
def test_bad_robot_names_the_field(slave_text, old, new, field) -> None:
    assert old in slave_text
    with pytest.raises(FrfidError, match=re.escape(f"bad.toml: {field}")):
        parse_robot(slave_text.replace(old, new, 1), "bad.toml")


def test_unknown_robot_and_missing_file(tmp_path) -> None:
    with pytest.raises(FrfidError, match="expected one of master, slave or a .toml file"):
        load_robot("nosuch")
    with pytest.raises(FrfidError, match="robot file not found"):
        load_robot(tmp_path / "missing.toml")


def test_invalid_toml_is_one_line_error() -> None:
    with pytest.raises(FrfidError, match="not valid TOML"):
        parse_robot("name = [", "broken.toml")
