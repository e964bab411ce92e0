"""Tests of frfid.kinematics.constraint: surface constraint Jacobian, JSOM, singularity."""

from __future__ import annotations

import numpy as np
import pytest

from frfid.errors import FrfidError
from frfid.kinematics import constraint, parallel3, serial3r

LS = (0.30, 0.25, 0.10)
LM = (0.20, 0.20)


def test_constraint_jacobian_is_d_y_d_q_by_finite_differences():
    rng = np.random.default_rng(21)
    q = rng.uniform(-np.pi, np.pi, (30, 3))
    jc = constraint.surface_constraint_jacobian(serial3r.jacobian(q, LS))
    h = 1e-6
    for j in range(3):
        dq = np.zeros(3)
        dq[j] = h
        fd = (serial3r.forward(q + dq, LS)[:, 1] - serial3r.forward(q - dq, LS)[:, 1]) / (2 * h)
        assert np.max(np.abs(jc[:, j] - fd)) < 1e-8  # central differences, see serial3r tests


def test_jsom_projector_properties():
    rng = np.random.default_rng(22)
    q = rng.uniform(-np.pi, np.pi, (40, 3))
    jc = constraint.surface_constraint_jacobian(parallel3.jacobian(q, LM))
    P = constraint.jsom_projector(jc)
    assert P.shape == (40, 3, 3)
    # symmetric, idempotent, annihilates J_c^T, rank n - 1 (all to rounding, 1e-14)
    assert np.allclose(P, np.swapaxes(P, -1, -2), atol=1e-14)
    assert np.allclose(P @ P, P, atol=1e-14)
    assert np.allclose(np.einsum("kij,kj->ki", P, jc), 0.0, atol=1e-14)
    assert np.all(np.linalg.matrix_rank(P) == 2)


def test_jsom_removes_a_normal_force_and_keeps_orthogonal_torques():
    q = np.array([0.1, 0.9, -0.3])
    J = serial3r.jacobian(q, LS)
    jc = constraint.surface_constraint_jacobian(J)
    P = constraint.jsom_projector(jc)
    tau_normal = J.T @ np.array([0.0, 7.0, 0.0])  # torque from a force along the normal
    assert np.allclose(P @ tau_normal, 0.0, atol=1e-14)
    # a torque orthogonal to J_c (in joint space) passes unchanged
    t = np.cross(jc, [1.0, 0.0, 0.0])
    assert np.allclose(P @ t, t, atol=1e-14)


def test_multi_row_projector_matches_the_formula_and_the_single_row_one():
    jc = np.array([0.3, -0.2, 0.5])
    P1 = constraint.jsom_projector(jc)
    Pm = constraint.jsom_projector_multi(jc[None, :])
    assert np.allclose(P1, Pm, atol=1e-15)
    A = np.array([[1.0, 2.0, 0.5], [0.0, 1.0, -1.0]])
    P = constraint.jsom_projector_multi(A)
    ref = np.eye(3) - A.T @ np.linalg.inv(A @ A.T) @ A
    assert np.allclose(P, ref, atol=1e-14)


def test_jsom_undefined_for_zero_row():
    with pytest.raises(FrfidError, match="JSOM"):
        constraint.jsom_projector([0.0, 0.0, 0.0])
    with pytest.raises(FrfidError, match="singular"):
        constraint.jsom_projector_multi(np.array([[1.0, 0, 0], [2.0, 0, 0]]))


def test_manipulability_matches_the_analytic_determinants():
    rng = np.random.default_rng(23)
    q = rng.uniform(-np.pi, np.pi, (30, 3))
    w_s = constraint.manipulability(serial3r.jacobian(q, LS))
    assert np.allclose(w_s, LS[0] * LS[1] * np.abs(np.sin(q[:, 1])), atol=1e-14)
    w_m = constraint.manipulability(parallel3.jacobian(q, LM))
    assert np.allclose(w_m, LM[0] * LM[1] * np.abs(np.sin(q[:, 2] - q[:, 1])), atol=1e-14)


def test_is_singular_detects_the_singular_configurations():
    qs = np.array([[0.7, 0.0, -0.4], [0.7, np.pi, 0.2], [0.7, 1.0, -0.4]])
    assert constraint.is_singular(serial3r.jacobian(qs, LS)).tolist() == [True, True, False]
    qm = np.array([[0.1, 0.8, 0.8], [0.1, 0.8, 0.8 - np.pi], [0.1, 0.8, -0.5]])
    assert constraint.is_singular(parallel3.jacobian(qm, LM)).tolist() == [True, True, False]
    # near but not at the singularity: sin t2 = 1e-3 is well above the default 1e-6
    assert not constraint.is_singular(serial3r.jacobian([0.7, 1e-3, 0.0], LS))
