"""The robot physics shared by the measurement rig and the teleoperation simulator.

One function, :func:`joint_torque`, gives the torque that drives joint i's linear model
H_i(s) (the robot file's ``joints``) from the motor torques u, the input coupling M and
the joint's Coulomb friction::

    w_i = sum_j M_ij u_j - coulomb_i tanh(qdot_i / v_f)

Friction acts where it is generated, at the joint whose motion it opposes, after the
coupling: its power -coulomb_i tanh(qdot_i / v_f) qdot_i is never positive, whatever M
(docs/ROBOTS.md). Subtracting it before the coupling, M (u - f_c(qdot)), would let
joint j's friction push joint i through M_ij, and for a non-diagonal M that can feed
energy in. Both numba kernels (:mod:`frfid.measure.rig`, :mod:`frfid.simulate.plant`)
compile this function in; it is plain Python (numba is imported by the callers only).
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
    """Joint i's Coulomb friction coulomb_i tanh(qdot / v_f), N m (0 without friction).

    The friction term of :func:`joint_torque`, by the same operations:
    ``sum_j M[i, j] u[j] - friction_torque(coulomb, vf, qdot, i)`` is
    ``joint_torque(M, u, coulomb, vf, qdot, i)`` to the last bit (x - (-c) is x + c in
    IEEE arithmetic, x - 0.0 is x). The simulator evaluates it once per state and the
    torque part once per torque (:mod:`frfid.simulate.plant`).

    Examples
    --------
    >>> float(friction_torque(np.array([0.3, 0.0]), 0.01, 1.0, 0))
    0.3
    """
    c = coulomb[i]
    if c > 0.0:
        z = qdot / vf
        if z > TANH_SATURATES:
            return c
        if z < -TANH_SATURATES:
            return -c
        return c * math.tanh(z)
    return 0.0
