"""The robot physics shared by the measurement rig and the teleoperation simulator.

One function, :func:`joint_torque`, gives the torque that drives joint i's linear model
H_i(s) (the robot file's ``joints``) from the motor torques u, the input coupling M and
the joint's Coulomb friction::

    w_i = sum_j M_ij u_j - coulomb_i tanh(qdot_i / v_f)

Friction acts where it is generated, at the joint whose motion it opposes, after the
coupling: its power -coulomb_i tanh(qdot_i / v_f) qdot_i is never positive, whatever M
(docs/ROBOTS.md). Subtracting it before the coupling, M (u - f_c(qdot)), would let
joint j's friction push joint i through M_ij, and for a non-diagonal M that can feed
energy in. The rig's numba kernel (:mod:`frfid.measure.rig`) compiles this function in;
the simulator's (:mod:`frfid.simulate.plant`) computes the same w_i as
``sum_j M_ij u_j - friction_torque(...)`` (the friction once per state, its tanh from one
exp, within 2.3e-16 of libm's). Plain Python (numba is imported by the callers only).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["TANH_SATURATES", "friction_torque", "joint_torque"]

# tanh(z) is exactly +-1 in double precision for |z| > 19.1: skip the libm call there
TANH_SATURATES = 19.1


def joint_torque(M: np.ndarray, u: np.ndarray, coulomb: np.ndarray, vf: float, qdot: float,
                 i: int) -> float:
    """Torque w_i driving joint i's linear model, N m.

    Parameters
    ----------
    M : ndarray, shape (n, n)
        Input coupling (dimensionless).
    u : ndarray, shape (n,)
        Motor torques, N m.
    coulomb : ndarray, shape (n,)
        Coulomb friction levels, N m (0: none).
    vf : float
        Friction velocity v_f of the tanh, rad/s (> 0).
    qdot : float
        Joint i's velocity, rad/s.
    i : int
        The joint.

    Returns
    -------
    float
        ``sum_j M[i, j] u[j] - coulomb[i] tanh(qdot / vf)``.

    Examples
    --------
    >>> M = np.array([[1.0, 0.5], [0.0, 1.0]])
    >>> float(joint_torque(M, np.array([1.0, 2.0]), np.array([0.3, 0.0]), 0.01, 1.0, 0))
    1.7
    """
    w = 0.0
    for j in range(u.shape[0]):
        w += M[i, j] * u[j]
    c = coulomb[i]
    if c > 0.0:
        z = qdot / vf
        if z > TANH_SATURATES:
            w -= c
        elif z < -TANH_SATURATES:
            w += c
        else:
            w -= c * math.tanh(z)
    return w


def friction_torque(coulomb: np.ndarray, vf: float, qdot: float, i: int) -> float:
    """Joint i's Coulomb friction coulomb_i tanh(qdot / v_f), N m (0 without friction):
    the simulator's (:mod:`frfid.simulate.plant`), which evaluates it once per state.

    tanh from one ``exp``: tanh|z| = (1 - e^(-2|z|)) / (1 + e^(-2|z|)), odd, in [0, 1]
    (so the friction never feeds energy in), within 2.3e-16 of libm's tanh everywhere
    (absolute; a friction error of a few 1e-18 N m here) at a third of its cost (libm's tanh
    is an expm1 and a division: a fifth of the simulator's time before). The rig keeps
    :func:`joint_torque` with libm's tanh (its measurements are unchanged).

    Examples
    --------
    >>> float(friction_torque(np.array([0.3, 0.0]), 0.01, 1.0, 0))
    0.3
    >>> bool(abs(friction_torque(np.array([2.0]), 0.01, 0.004, 0) - 2.0 * math.tanh(0.4)) < 1e-15)
    True
    """
    c = coulomb[i]
    if c > 0.0:
        z = qdot / vf
        if z > TANH_SATURATES:
            return c
        if z < -TANH_SATURATES:
            return -c
        t = math.exp(-2.0 * abs(z))
        th = (1.0 - t) / (1.0 + t)
        return c * th if z >= 0.0 else -c * th
    return 0.0
