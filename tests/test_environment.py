"""Tests of the virtual environments: force formulas and the holonomic constraint."""

from __future__ import annotations

import numpy as np
import pytest

from frfid.kinematics import kinematics_for
from frfid.robots import load_robot
from frfid.simulate.environment import (
    holonomic_multiplier,
    impedance_force,
    impedance_force_array,
    impedance_force_solved,
)
from frfid.simulate.plant import plant_arrays, rest_state, rk3_step

Y_E = 0.25


def test_impedance_force_hand_values():
    k, b, m = 1e4, 20.0, 0.05
    assert impedance_force(0.2501, -0.1, 0.0, Y_E, k, b, m) == 0.0  # above: no force
    # 1 mm in, at rest: K_e * 1e-3 = 10 N
    assert impedance_force(0.249, 0.0, 0.0, Y_E, k, b, m) == pytest.approx(10.0, rel=1e-12)
    # moving in at 0.05 m/s adds B_e * 0.05 = 1 N; decelerating at 4 m/s^2 removes 0.2 N
    assert impedance_force(0.249, -0.05, 4.0, Y_E, k, b, m) == pytest.approx(10.8, rel=1e-12)
    # leaving fast: 10 N - 20 * 1 N would pull: clipped to zero (a surface cannot pull)
    assert impedance_force(0.249, 1.0, 0.0, Y_E, k, b, m) == 0.0
    arr = impedance_force_array([0.251, 0.249, 0.249], [0.0, -0.05, 1.0], [0.0, 4.0, 0.0],
                                Y_E, k, b, m)
    np.testing.assert_allclose(arr, [0.0, 10.8, 0.0], rtol=1e-12)


def test_impedance_mass_term_solved_consistently():
    """F from the solved form is the impedance law at the acceleration F itself causes."""
    k, b, m, s_inv, a_free = 1e4, 20.0, 0.05, 3.0, -2.0
    f = impedance_force_solved(0.249, -0.01, a_free, s_inv, Y_E, k, b, m)
    assert f == pytest.approx(impedance_force(0.249, -0.01, a_free + s_inv * f, Y_E, k, b, m),
                              rel=1e-12)
    # hand value: (10 + 0.2 + 0.1) / (1 + 0.15)
    assert f == pytest.approx(10.3 / 1.15, rel=1e-12)


def test_holonomic_multiplier_hand_value():
    # c = -1e-4 m, cdot = 0: Baumgarte wants cddot = beta^2 1e-4 = 0.25 m/s^2; free
    # acceleration -1 m/s^2, 2 m/s^2 per N: lambda = (0.25 + 1) / 2
    assert holonomic_multiplier(-1e-4, 0.0, -1.0, 2.0, 50.0, 50.0) == pytest.approx(0.625)


def _slave_on_surface(kind="true", dy=0.0, x=0.28):
    robot = load_robot("slave")
    pa = plant_arrays(robot, [(np.array([j.gain]), np.array([j.tau_s, 1.0, 0.0]))
                              for j in robot.joints], kind)
    kin = kinematics_for(robot)
    q0 = kin.inverse([x, Y_E + dy, 0.0])
    x0 = np.stack([rest_state(pa.A[i], pa.C[i], q0[i]) for i in range(3)])
    return robot, pa, kin, q0, x0


def _run(pa, x, u, steps, h=2.5e-4, alpha=50.0, beta=50.0, layer=1e-4, touching=0):
    env = np.array([Y_E, 1e4, 20.0, 0.0, alpha, beta, layer])
    q = np.einsum("ij,ij->i", pa.C, x)
    y0 = pa.kin_params[0] * np.cos(q[0]) + pa.kin_params[1] * np.cos(q[0] + q[1]) + (
        pa.kin_params[2] * np.cos(q.sum()))
    rs = np.array([0.0, 0.0, y0, 0.0])  # no stored derivative; height at x; at rest
    nx = x.shape[1]
    k1, k2, k3, xt = (np.zeros((3, nx)) for _ in range(4))
    work = np.zeros((7, 3))
    work[4] = 1e9
    out = []
    for _ in range(steps):
        f, touching, c, cdot, _ = rk3_step(
            x, u, h, pa.A, pa.B, pa.C, pa.CA, pa.CA2, pa.CAB, pa.coupling, pa.coulomb,
            pa.friction_velocity, pa.kin_model, pa.kin_params, 1, touching, env,
            k1, k2, k3, xt, work, rs,
        )
        out.append((f, touching, c, cdot))
    return np.array(out)


def test_multiplier_equals_static_force_with_coupling():
    """A slave (true plant: coupled inputs, friction) resting on the surface and pushed by
    tau = -J_c^T F: the multiplier is exactly F (J_c^T lambda cancels tau whatever the
    coupling), the constraint holds and the robot does not move."""
    _, pa, kin, q0, x = _slave_on_surface("true")
    jc = kin.constraint_jacobian(q0)
    out = _run(pa, x, -jc * 12.0, 2000)
    np.testing.assert_allclose(out[:, 0], 12.0, rtol=1e-9)
    assert np.all(out[:, 1] == 1)
    assert np.max(np.abs(out[:, 2])) < 1e-12


def test_multiplier_of_a_general_torque_matches_the_weighted_pseudo_inverse():
    """Decoupled fitted plant at rest, any torque tau: the first multiplier is
    lambda = -(J_c G tau) / (J_c G J_c^T) with G = diag(K/tau) (the force that cancels
    the normal acceleration), computed here from the robot file alone."""
    robot, pa, kin, q0, x = _slave_on_surface("fitted")
    jc = kin.constraint_jacobian(q0)
    tau = np.array([1.5, 0.7, -0.2])
    G = np.array([j.gain / j.tau_s for j in robot.joints])
    want = -(jc @ (G * tau)) / (jc @ (G * jc))
    out = _run(pa, x, tau, 1)
    assert want > 0
    assert out[0, 0] == pytest.approx(want, rel=1e-10)


def test_baumgarte_returns_critically_damped():
    """Starting 50 um inside the surface at rest, pushed with a constant normal torque:
    with alpha = beta the constraint obeys c(t) = c0 (1 + beta t) exp(-beta t)."""
    _, pa, kin, q0, x = _slave_on_surface("fitted", dy=-5e-5)
    jc = kin.constraint_jacobian(q0)
    h, steps, beta = 2.5e-4, 400, 50.0
    out = _run(pa, x, -jc * 5.0, steps, h=h, alpha=beta, beta=beta)
    t = np.arange(steps) * h
    c_exact = -5e-5 * (1 + beta * t) * np.exp(-beta * t)
    # the kinematics are nonlinear, but the Baumgarte law is imposed on c exactly; the
    # only error is ode3's O(h^3) per step: 1e-9 m against a 5e-5 m transient
    np.testing.assert_allclose(out[:, 2], c_exact, atol=1e-9)


def test_contact_is_unilateral_and_released_above_the_layer():
    """Lifted by the motors, the surface does not hold the robot: zero multiplier, and the
    touching flag drops once it leaves the boundary layer."""
    _, pa, kin, q0, x = _slave_on_surface("fitted")
    jc = kin.constraint_jacobian(q0)
    out = _run(pa, x, jc * 2.0, 2000, layer=1e-4)
    assert np.all(out[:, 0] == 0.0)
    assert out[0, 1] == 1 and out[-1, 1] == 0
    left = np.argmax(out[:, 1] == 0)
    assert out[left, 2] > 1e-4 and out[left - 1, 2] <= 1e-4


def _rigid_slave_from_rest(h, steps, u, K=2.0, tau=0.1):
    """Fitted rigid joints K/(s(tau s+1)) under constant torques u, far from the surface."""
    robot = load_robot("slave")
    pa = plant_arrays(robot, [([K], [tau, 1.0, 0.0])] * 3, "fitted")
    x = np.stack([rest_state(pa.A[i], pa.C[i], 0.1) for i in range(3)])
    env = np.array([-10.0, 1e4, 20.0, 0.0, 50.0, 50.0, 1e-4])  # surface out of reach
    rs = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    nx = x.shape[1]
    k1, k2, k3, xt = (np.zeros((3, nx)) for _ in range(4))
    work = np.zeros((7, 3))
    work[4] = 1e9
    for _ in range(steps):
        rk3_step(x, u, h, pa.A, pa.B, pa.C, pa.CA, pa.CA2, pa.CAB, pa.coupling, pa.coulomb,
                 pa.friction_velocity, pa.kin_model, pa.kin_params, 0, 0, env,
                 k1, k2, k3, xt, work, rs)
    qd = np.einsum("ij,ij->i", pa.CA, x)
    return qd, rs


def test_energy_balance_of_a_rigid_joint_against_the_analytic_solution():
    """From rest under a constant torque u: qdot = K u (1 - e^{-t/tau}) exactly, so the
    kinetic energy V = sum tau/(2K) qdot^2 and the integrated power balance
    int (u qdot - qdot^2/K) dt are known in closed form; the accumulated drift is
    V_numerical - int(power, the method's stages) and converges at third order."""
    K, tau, T = 2.0, 0.1, 0.5
    u = np.array([0.5, -1.0, 0.25])
    qd_exact = K * u * (1 - np.exp(-T / tau))
    v_exact = np.sum(tau / (2 * K) * qd_exact**2)
    # int_0^T u qd - qd^2/K dt with qd = K u (1 - e^-t/tau), term by term
    e, e2 = np.exp(-T / tau), np.exp(-2 * T / tau)
    i1 = T - tau * (1 - e)  # int (1 - e^-t/tau)
    i2 = T - 2 * tau * (1 - e) + tau / 2 * (1 - e2)  # int (1 - e^-t/tau)^2
    work_exact = np.sum(K * u**2 * i1 - K * u**2 * i2)
    assert work_exact == pytest.approx(v_exact, rel=1e-12)  # the identity itself
    drifts = []
    for h in (1e-3, 5e-4):
        qd, rs = _rigid_slave_from_rest(h, int(round(T / h)), u, K, tau)
        np.testing.assert_allclose(qd, qd_exact, rtol=1e-6)
        v_num = np.sum(tau / (2 * K) * qd**2)  # 1/G = tau/K: V is the kinetic energy
        # V - drift is the method's quadrature of the power: both near the exact value
        assert v_num - rs[4] == pytest.approx(work_exact, rel=1e-6)
        assert abs(rs[4]) < 1e-6 * v_exact
        assert rs[5] == pytest.approx(v_exact, rel=1e-6)  # monotone spin-up: |V'| = V'
        drifts.append(abs(rs[4]))
    # third order: halving h divides the drift by about 2^3 (6..10 allows for the
    # higher-order terms at h tau^-1 = 0.01)
    assert 6.0 < drifts[0] / drifts[1] < 10.0
