"""One robot physics for the rig and the simulator (frfid.physics, #10 item 4): the
joint torque by hand, and the two simulators' joint responses to the same torques."""

from __future__ import annotations

import numpy as np
import pytest

from frfid.measure import rig
from frfid.physics import TANH_SATURATES, friction_torque, joint_torque
from frfid.robots import load_robot
from frfid.simulate.plant import (
    ENV_SIZE,
    ENV_SURFACE_Y,
    RS_SIZE,
    companion_form,
    joint_state_space,
    plant_arrays,
    pose_cached,
    pose_scalar,
    rk3_step,
)

FS = 1000.0
N = 100  # 0.1 s: every joint keeps moving (friction saturated at +-coulomb)
SUBSTEPS = 20


def test_joint_torque_by_hand():
    M = np.array([[1.0, 0.2, 0.0], [0.1, 1.0, 0.3], [0.0, 0.0, 2.0]])
    u = np.array([1.0, -2.0, 0.5])
    c = np.array([0.1, 0.2, 0.0])
    # joint 1: 0.1*1 + 1*(-2) + 0.3*0.5 = -1.75, moving at +5 v_f: friction -0.2 tanh(5)
    assert joint_torque(M, u, c, 1e-3, 5e-3, 1) == pytest.approx(-1.75 - 0.2 * np.tanh(5.0),
                                                                  rel=1e-15)
    # saturated friction is exactly the Coulomb level; no friction, no tanh
    assert joint_torque(M, u, c, 1e-3, -1.0, 0) == pytest.approx(0.6 + 0.1, rel=1e-15)
    assert joint_torque(M, u, c, 1e-3, 1.0, 2) == 1.0



def test_simulator_friction_is_coulomb_tanh_to_round_off():
    """The simulator's friction (tanh from one exp) against numpy's tanh: within 2.3e-16
    of the Coulomb level over the whole unsaturated range and at the saturation, odd,
    never above the level (so never feeding energy in), 0 without friction."""
    c = np.array([0.005, 0.0])
    z = np.concatenate([np.linspace(-25.0, 25.0, 20001), np.geomspace(1e-12, 1.0, 300)])
    got = np.array([friction_torque(c, 1e-3, 1e-3 * v, 0) for v in z])
    # 2.3e-16 for the tanh, plus the rounding of the products
    assert np.max(np.abs(got - c[0] * np.tanh(z))) <= 4e-16 * c[0]
    assert np.all(np.abs(got) <= c[0]) and np.all(np.sign(got) == np.sign(z))
    assert friction_torque(c, 1e-3, 1e-3 * (TANH_SATURATES + 1.0), 0) == c[0]
    assert friction_torque(c, 1e-3, -1e-3 * 0.7, 0) == -friction_torque(c, 1e-3, 1e-3 * 0.7, 0)
    assert friction_torque(c, 1e-3, 0.5, 1) == 0.0


def test_companion_form_detects_tf2ss_realisations():
    """scipy's tf2ss gives rows 1.. of A the shift and B = e_0 (the plant's fast A x path);
    a similarity-transformed realisation is not in that form."""
    A, B, _ = joint_state_space([2.0, 50.0], [0.01, 0.2, 30.0, 1.0, 0.0])
    assert companion_form(A[None], B[None])
    T = np.eye(4) + 0.1 * np.ones((4, 4))
    assert not companion_form((np.linalg.solve(T, A) @ T)[None], np.linalg.solve(T, B)[None])
    pa = plant_arrays(load_robot("slave"), kind="true")
    assert companion_form(pa.A, pa.B)


@pytest.mark.parametrize("name", ["master", "slave"])
def test_cached_pose_is_the_forward_kinematics(name):
    """The loop's pose from the sin/cos reference cache (angle addition with Taylor series
    below 1e-3 rad, libm above) against the plain forward kinematics along a random walk
    with small and large steps: equal to round-off."""
    pa = plant_arrays(load_robot(name), kind="true")
    rng = np.random.default_rng(3)
    steps = rng.standard_normal((400, 3)) * np.where(rng.random((400, 1)) < 0.8, 2e-4, 0.05)
    q = np.array([0.3, 1.2, -0.4]) + np.cumsum(steps, axis=0)
    trig = np.zeros((3, 3))
    trig[0] = 1e9
    for qk in q:
        got = pose_cached(pa.kin_model, pa.kin_params, qk[0], qk[1], qk[2], trig)
        want = pose_scalar(pa.kin_model, pa.kin_params, qk[0], qk[1], qk[2])
        np.testing.assert_allclose(got, want, rtol=0, atol=2e-15)

def _moving_start(pa, v0):
    """Plant states at angle 0 with joint velocities v0 (rad/s)."""
    x = np.zeros_like(pa.C)
    for i in range(3):
        rows = np.stack([pa.C[i], pa.CA[i]])
        x[i] = np.linalg.lstsq(rows, np.array([0.0, v0[i]]), rcond=None)[0]
    return x


def _rig_response(robot, d, excited, x0):
    """The measurement rig's kernel with its controllers switched off: u = d on one joint."""
    pa_, pb, pcy, pcv, nx, M, ka, kb, kc, kd, nz, coulomb, v0, sat, quant = rig._build_model(
        robot, FS, True)
    kd, nz = np.zeros_like(kd), np.zeros_like(nz)  # open loop
    sat, quant = np.full(3, np.inf), np.zeros(3)
    u_out, y_out = np.zeros((d.size, 3)), np.zeros((d.size, 3))
    x = x0[:, : pa_.shape[1]].copy()
    rig._kernel(True)(pa_, pb, pcy, pcv, nx, M, ka, kb, kc, kd, nz, coulomb, v0, sat, quant,
                      d, excited, np.zeros((d.size, 3)), u_out, y_out, x, np.zeros(kb.shape),
                      np.zeros((5, max(3, pa_.shape[1], kb.shape[1]))))  # the kernel's scratch
    return y_out, (pcy, pcv)


def _simulator_response(pa, d, excited, x0):
    """The teleoperation plant (ode3 substeps, torques held), surface out of reach."""
    env = np.zeros(ENV_SIZE)
    env[ENV_SURFACE_Y] = -10.0
    x = x0.copy()
    k1, k2, k3, xt = (np.zeros_like(x) for _ in range(4))
    work = np.zeros((7, 3))
    work[4] = 1e9
    rs = np.zeros(RS_SIZE)
    q = np.zeros((d.size, 3))
    u = np.zeros(3)
    for k in range(d.size):
        q[k] = np.einsum("ij,ij->i", pa.C, x)
        u[:] = 0.0
        u[excited] = d[k]
        rs[0] = 0.0
        for _ in range(SUBSTEPS):
            rk3_step(x, u, 1.0 / (FS * SUBSTEPS), pa.A, pa.B, pa.C, pa.CA, pa.CA2, pa.CAB,
                     pa.coupling, pa.coulomb, pa.friction_velocity, pa.kin_model,
                     pa.kin_params, 0, 0, env, k1, k2, k3, xt, work, rs)
    return q


@pytest.mark.parametrize("name", ["slave", "master"])
def test_rig_and_simulator_give_the_same_joint_response(name):
    """The same torques (a step plus a sine on joint 1, coupled into the others by M) from
    the same moving start: the rig (exact ZOH of the linear part, friction held over each
    sample) and the simulator (ode3) agree to the integration error, 1e-9 rad, because
    friction stays saturated at +-coulomb (every joint keeps moving). Friction applied
    before the coupling, M (u - f_c), would differ by M_ij f_c,j: checked to be far
    beyond that tolerance."""
    robot = load_robot(name)
    pa = plant_arrays(robot, kind="true")
    x0 = _moving_start(pa, np.array([0.8, -0.6, 0.5]))
    t = np.arange(N) / FS
    d = 0.05 + 0.03 * np.sin(2 * np.pi * 7.0 * t)
    y_rig, (pcy, pcv) = _rig_response(robot, d, 0, x0)
    m = pcy.shape[1]
    np.testing.assert_array_equal(pcy, pa.C[:, :m])  # one state-space realisation
    np.testing.assert_allclose(pcv, pa.CA[:, :m], rtol=1e-12, atol=1e-12)
    q_sim = _simulator_response(pa, d, 0, x0)
    moved = np.abs(y_rig[-1] - y_rig[0])
    assert np.all(moved > 0.01)
    np.testing.assert_allclose(q_sim, y_rig, rtol=0, atol=1e-9)
    # the other friction model, M (u - f_c): with every joint moving, f_c = coulomb * sign
    # is constant, so it equals this model with the friction levels (M f_c) * sign
    sign = np.sign(np.array([0.8, -0.6, 0.5]))
    before = (pa.coupling @ (pa.coulomb * sign)) * sign
    assert np.all(before > 0)  # still friction levels: the same model code runs
    q_before = _simulator_response(pa._replace(coulomb=before), d, 0, x0)
    assert np.max(np.abs(q_before - y_rig)) > 100 * 1e-9
