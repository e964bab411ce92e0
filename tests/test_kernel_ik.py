"""The simulator loop's inverse kinematics (frfid.simulate.plant.inverse_cached, #15 item
2: one atan2 and no sin/cos of the elbow, phi's sin/cos from a Taylor reference cache)
against the kinematics module's vectorised inverse, for both robots and both elbows: the
same angles to round-off (mod 2 pi), poses reproduced by the forward kinematics, the
same reachability."""

from __future__ import annotations

import numpy as np
import pytest

from frfid.kinematics import kinematics_for
from frfid.robots import load_robot
from frfid.simulate.plant import inverse_cached, plant_arrays


def _wrap(a):
    return (a + np.pi) % (2.0 * np.pi) - np.pi


@pytest.mark.parametrize("name", ["master", "slave"])
@pytest.mark.parametrize("elbow", [1, -1])
def test_loop_inverse_is_the_kinematics_inverse(name, elbow):
    robot = load_robot(name)
    kin = kinematics_for(robot)
    pa = plant_arrays(robot)
    rng = np.random.default_rng(7)
    # poses along a random walk (small steps: phi's sin/cos from the Taylor cache; and
    # jumps: refreshed), from angles near the robot's start
    q = np.cumsum(rng.normal(0.0, 2e-4, (400, 3)), axis=0)
    q[200:] += rng.normal(0.0, 0.05, (200, 3))
    q += kin.inverse(np.array([[0.28, 0.22, 0.0]]), elbow=elbow)[0]
    poses = kin.forward(q)
    trig = np.zeros((3, 3))
    trig[0] = 1e9
    got = []
    for x, y, phi in poses:
        t1, t2, t3, ok = inverse_cached(pa.kin_model, pa.kin_params, elbow, x, y, phi, trig)
        assert ok
        got.append((t1, t2, t3))
    got = np.array(got)
    np.testing.assert_allclose(kin.forward(got), poses, rtol=0, atol=1e-12)
    ref = kin.inverse(poses, elbow=elbow)
    np.testing.assert_allclose(_wrap(got - ref), 0.0, atol=1e-10)
    # out of reach: not ok
    far = poses[0] + np.array([5.0, 5.0, 0.0])
    assert not inverse_cached(pa.kin_model, pa.kin_params, elbow, *far, trig)[3]
