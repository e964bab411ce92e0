"""Tests of frfid.simulate.bezier: Bezier polynomials and piecewise trajectories."""

from __future__ import annotations

from math import comb, factorial

import numpy as np
import pytest

from frfid.errors import FrfidError
from frfid.simulate.bezier import (
    Segment,
    Trajectory,
    bezier,
    bezier_derivative,
    soft_segment,
)


def _de_casteljau(P, s):
    """Independent evaluation by repeated linear interpolation (de Casteljau)."""
    out = []
    for si in s:
        pts = np.array(P, dtype=float)
        while len(pts) > 1:
            pts = (1 - si) * pts[:-1] + si * pts[1:]
        out.append(pts[0])
    return np.array(out)


@pytest.mark.parametrize("n", [0, 1, 2, 3, 5, 8])
def test_endpoints_interpolated_and_de_casteljau_agrees(n):
    rng = np.random.default_rng(40 + n)
    P = rng.normal(size=(n + 1, 3))
    s = np.linspace(0, 1, 21)
    B = bezier(P, s)
    assert np.allclose(B[0], P[0], atol=1e-15) and np.allclose(B[-1], P[-1], atol=1e-15)
    assert np.allclose(B, _de_casteljau(P, s), atol=1e-13)  # rounding of order-8 sums


def test_order_one_is_linear_and_order_two_the_hand_formula():
    s = np.linspace(0, 1, 11)
    assert np.allclose(bezier([[1.0, 2.0], [3.0, -2.0]], s), [[1 + 2 * t, 2 - 4 * t] for t in s])
    P0, P1, P2 = 1.0, 4.0, -2.0
    hand = (1 - s) ** 2 * P0 + 2 * (1 - s) * s * P1 + s**2 * P2
    assert np.allclose(bezier([P0, P1, P2], s).ravel(), hand, atol=1e-15)
    dhand = 2 * (1 - s) * (P1 - P0) + 2 * s * (P2 - P1)
    assert np.allclose(bezier_derivative([P0, P1, P2], s).ravel(), dhand, atol=1e-14)
    assert np.allclose(bezier_derivative([P0, P1, P2], s, 2).ravel(), 2 * (P2 - 2 * P1 + P0))
    assert np.allclose(bezier_derivative([P0, P1, P2], s, 3), 0.0)


def test_bernstein_weights_sum_to_one():
    # a constant control polygon gives the constant, for any order
    for n in range(0, 10):
        assert np.allclose(bezier(np.full((n + 1, 1), 2.5), np.linspace(0, 1, 7)), 2.5)
    assert comb(5, 2) == 10


@pytest.mark.parametrize("order", [1, 2, 3])
def test_derivatives_match_central_differences(order):
    rng = np.random.default_rng(50 + order)
    P = rng.normal(size=(7, 2))  # order 6
    s = np.linspace(0.05, 0.95, 19)
    h = 1e-3
    lower = lambda u: bezier_derivative(P, u, order - 1)  # noqa: E731
    fd = (lower(s + h) - lower(s - h)) / (2 * h)
    # truncation error h^2/6 max|B^(k+2)|; B^(k+2) is a Bezier polynomial on the (k+2)-th
    # differences times n!/(n-k-2)!, so it is bounded by that times max|diff(P, k+2)|
    n = P.shape[0] - 1
    bound3 = factorial(n) / factorial(n - order - 2) * np.max(np.abs(np.diff(P, order + 2, 0)))
    exact = bezier_derivative(P, s, order)
    assert np.max(np.abs(exact - fd)) < h**2 / 6 * bound3 + 1e-9


def test_soft_segment_rest_to_rest_and_smootherstep():
    seg = soft_segment([0.3, 0.2, 0.0], [0.36, 0.15, 0.0], 2.0)
    t = np.array([0.0, 2.0])
    v, dv, ddv = seg.sample(t)
    assert np.allclose(v, [[0.3, 0.2, 0.0], [0.36, 0.15, 0.0]], atol=1e-15)
    assert np.allclose(dv, 0.0, atol=1e-15) and np.allclose(ddv, 0.0, atol=1e-15)
    tt = np.linspace(0, 2, 41)
    s = tt / 2.0
    smooth = 10 * s**3 - 15 * s**4 + 6 * s**5
    assert np.allclose(seg.sample(tt).value[:, 0], 0.3 + 0.06 * smooth, atol=1e-15)
    # chain rule: velocity in m/s = (1/T) d/ds; peak 1.875 * 0.06 / 2 at the middle
    assert seg.sample([1.0]).velocity[0, 0] == pytest.approx(1.875 * 0.06 / 2.0)


def test_trajectory_joins_and_physical_time_derivatives():
    traj = Trajectory(
        [
            soft_segment([0.0], [0.03], 1.0),  # lift 3 cm
            Segment(0.5, [[0.03], [0.03]]),  # hold
            soft_segment([0.03], [-0.01], 2.0),
        ],
        t0=0.5,
    )
    assert traj.duration_s == 3.5 and traj.t_end == 4.0 and traj.dim == 1
    t = np.linspace(0.0, 4.5, 4501)
    v, dv, ddv = traj.sample(t)
    assert np.all(v[t < 0.5] == 0.0) and np.all(v[t > 4.0] == -0.01)
    # velocity and acceleration vs finite differences of the sampled trajectory
    dt = t[1] - t[0]
    fd_v = np.gradient(v[:, 0], dt)
    fd_a = np.gradient(dv[:, 0], dt)
    # second-order differences with dt = 1 ms: error ~ dt^2 |v'''| / 6 < 1e-6 here
    assert np.max(np.abs(fd_v[1:-1] - dv[1:-1, 0])) < 1e-5
    assert np.max(np.abs(fd_a[1:-1] - ddv[1:-1, 0])) < 1e-3
    # continuity at the joins (t = 1.5, 2.0)
    for tj in (1.5, 2.0):
        val, vel, acc = traj.sample([tj - 1e-9, tj + 1e-9])
        assert np.allclose(val[0], val[1], atol=1e-9)
        assert np.allclose(vel, 0.0, atol=1e-9) and np.allclose(acc, 0.0, atol=1e-6)


def test_trajectory_rejects_a_jump_and_bad_segments():
    with pytest.raises(FrfidError, match="segment 1 starts"):
        Trajectory([soft_segment([0.0], [1.0], 1.0), soft_segment([0.5], [0.0], 1.0)])
    with pytest.raises(FrfidError, match="duration_s"):
        Segment(0.0, [[0.0], [1.0]])
    with pytest.raises(FrfidError, match="same dimension"):
        Trajectory([Segment(1.0, [[0.0], [1.0]]), Segment(1.0, [[1.0, 0.0], [1.0, 0.0]])])
    with pytest.raises(FrfidError, match="order"):
        bezier_derivative([[0.0], [1.0]], [0.5], order=-1)


def test_from_points_and_from_records():
    traj = Trajectory.from_points([[0.0, 0.0], [0.0, 10.0], [0.0, 15.0]], [1.0, 1.0])
    assert np.allclose(traj.value([0.0, 1.0, 2.0]), [[0, 0], [0, 10], [0, 15]])
    recs = [
        {"duration_s": 1.0, "points": [0, 0, 0, 10, 10, 10]},
        {"duration_s": 2.0, "points": [10, 10, 15, 15]},
    ]
    tr = Trajectory.from_records(recs, "report.toml: force", dim=1)
    assert tr.duration_s == 3.0
    assert tr.value([1.0, 3.0]).ravel().tolist() == [10.0, 15.0]
    with pytest.raises(FrfidError, match=r"report.toml: force\[1\].points: missing"):
        Trajectory.from_records([recs[0], {"duration_s": 1.0}], "report.toml: force")
    with pytest.raises(FrfidError, match=r"force\[0\]: segment: duration_s"):
        Trajectory.from_records([{"duration_s": -1, "points": [0, 1]}], "force")
    with pytest.raises(FrfidError, match=r"force: trajectory: segment 1"):
        Trajectory.from_records([recs[0], {"duration_s": 1, "points": [0, 1]}], "force")
