"""3-DOF parallel robot on a rotating base (the master): kinematics and Jacobian.

SPEC section 2 reconstruction (the report's constraint Jacobian [0, l1 cos t2, l2 cos t3]
fixes the height equation). t1 is the base rotation, t2 and t3 the absolute angles of the
lower and upper arm of the parallelogram, measured from the +x axis (positive toward +y):

    x   = l1 cos t2 + l2 cos t3 + x0
    y   = l1 sin t2 + l2 sin t3 + y0
    phi = t1                     (the base rotation commands the slave's orientation)

(x0, y0) puts the master's frame on the slave's. Angles in rad, lengths in m.

Inverse kinematics: with u = x - x0, v = y - y0, d = t2 - t3 = elbow * acos((u^2 + v^2 -
l1^2 - l2^2) / (2 l1 l2)); t2 = atan2(v, u) + atan2(l2 sin d, l1 + l2 cos d); t3 = t2 - d;
t1 = phi. elbow +1 is the t2 >= t3 branch (lower arm above the upper arm's direction, the
usual posture of a parallelogram master).

det J = l1 l2 sin(t3 - t2): singular when the two arms are parallel (t2 = t3 mod pi:
stretched or folded).
"""

from __future__ import annotations

import math

import numpy as np

from frfid.errors import FrfidError
from frfid.kinematics.common import (
    ACOS_SLACK,
    as_pose_array,
    check_reachable,
    shift_near,
    wrap_to_pi,
)

__all__ = [
    "TRIG_ANGLES",
    "forward",
    "forward_scalar",
    "forward_trig",
    "height_scalar",
    "inverse",
    "inverse_scalar",
    "inverse_trig",
    "jacobian",
    "jacobian_determinant",
    "jacobian_scalar",
    "trig_angles",
]


def _lengths(lengths) -> tuple[float, float]:
    ls = tuple(float(v) for v in np.asarray(lengths, dtype=float).reshape(-1))
    if len(ls) != 2 or not all(v > 0 for v in ls):
        raise FrfidError(f"parallel3: link lengths: expected 2 positive numbers (m), got {ls}")
    return ls  # type: ignore[return-value]


def _offset(offset) -> tuple[float, float]:
    off = tuple(float(v) for v in np.asarray(offset, dtype=float).reshape(-1))
    if len(off) != 2:
        raise FrfidError(f"parallel3: offset: expected 2 numbers (x0, y0) in m, got {off}")
    return off  # type: ignore[return-value]


def _joint_array(q) -> np.ndarray:
    arr = np.asarray(q, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != 3:
        raise FrfidError(f"parallel3: q: expected an array of shape (..., 3), got {arr.shape}")
    return arr


def forward(q, lengths, offset=(0.0, 0.0)) -> np.ndarray:
    """Forward kinematics of the parallel master.

    Parameters
    ----------
    q : array_like, shape (..., 3)
        Joint angles (t1 base, t2 lower arm, t3 upper arm), rad; t2, t3 absolute from +x.
    lengths : array_like, shape (2,)
        (l1, l2), m.
    offset : array_like, shape (2,)
        (x0, y0), m.

    Returns
    -------
    pose : ndarray, shape (..., 3)
        ``[x m, y m, phi rad]`` with phi = t1.

    Examples
    --------
    >>> forward([0.0, np.pi / 2, 0.0], [0.2, 0.2], [0.15, 0.0])
    array([0.35, 0.2 , 0.  ])
    """
    l1, l2 = _lengths(lengths)
    q = _joint_array(q).astype(float)
    x, y, phi = forward_scalar(q[..., 0], q[..., 1], q[..., 2], l1, l2, *_offset(offset))
    return np.stack(np.broadcast_arrays(x, y, phi), axis=-1)


def jacobian(q, lengths, offset=(0.0, 0.0)) -> np.ndarray:
    """Pose Jacobian d(x, y, phi)/d(t1, t2, t3) (the offset does not enter).

    Parameters
    ----------
    q : array_like, shape (..., 3)
        Joint angles, rad.
    lengths : array_like, shape (2,)
        (l1, l2), m.
    offset : array_like, shape (2,), optional
        Accepted for symmetry with :func:`forward`; unused.

    Returns
    -------
    J : ndarray, shape (..., 3, 3)
        ``[[0, -l1 sin t2, -l2 sin t3], [0, l1 cos t2, l2 cos t3], [1, 0, 0]]``; row 1 is
        the surface constraint Jacobian of the report.

    Examples
    --------
    >>> np.round(jacobian([0.0, np.pi / 2, 0.0], [0.2, 0.2])[1], 12)
    array([0. , 0. , 0.2])
    """
    l1, l2 = _lengths(lengths)
    q = _joint_array(q)
    rows = jacobian_scalar(q[..., 0], q[..., 1], q[..., 2], l1, l2)
    return np.stack(np.broadcast_arrays(*rows), axis=-1).reshape(q.shape + (3,))


def jacobian_determinant(q, lengths) -> np.ndarray:
    """det J = l1 l2 sin(t3 - t2), shape (...), m^2/rad^2; zero when t2 = t3 (mod pi)."""
    l1, l2 = _lengths(lengths)
    q = _joint_array(q)
    return l1 * l2 * np.sin(q[..., 2] - q[..., 1])


def inverse(pose, lengths, offset=(0.0, 0.0), elbow: int = 1, q_near=None) -> np.ndarray:
    """Inverse kinematics of the parallel master.

    Parameters
    ----------
    pose : array_like, shape (..., 3)
        ``[x m, y m, phi rad]``.
    lengths : array_like, shape (2,)
        (l1, l2), m.
    offset : array_like, shape (2,)
        (x0, y0), m.
    elbow : {1, -1}
        +1: t2 - t3 in [0, pi]; -1: t2 - t3 in [-pi, 0].
    q_near : array_like, shape (..., 3), optional
        Shift every angle by whole turns to the value nearest these; otherwise all three
        are wrapped to (-pi, pi].

    Returns
    -------
    q : ndarray, shape (..., 3)
        (t1, t2, t3), rad.

    Raises
    ------
    UnreachablePoseError
        The point is farther than l1 + l2 or nearer than |l1 - l2| to (x0, y0), or not
        finite; the message names the first offending pose and its index.

    Examples
    --------
    >>> q = inverse([0.35, 0.15, 0.0], [0.2, 0.2], [0.15, 0.0])
    >>> np.round(forward(q, [0.2, 0.2], [0.15, 0.0]), 12)
    array([0.35, 0.15, 0.  ])
    """
    if elbow not in (1, -1):
        raise FrfidError(f"parallel3: elbow: expected 1 or -1, got {elbow!r}")
    l1, l2 = _lengths(lengths)
    x0, y0 = _offset(offset)
    pose = as_pose_array(pose)
    t1, t2, t3, ok = inverse_scalar(pose[..., 0], pose[..., 1], pose[..., 2], l1, l2, x0, y0,
                                    elbow)
    reach = (
        f"distance from the frame offset ({x0:.4g}, {y0:.4g}) m must lie in "
        f"[{abs(l1 - l2):.4g}, {l1 + l2:.4g}] m"
    )
    check_reachable(ok, pose, "master (parallel3)", reach)
    q = np.stack(np.broadcast_arrays(t1, t2, t3), axis=-1)
    if q_near is None:
        return wrap_to_pi(q)
    return shift_near(q, np.broadcast_to(np.asarray(q_near, dtype=float), q.shape))


# --- the scalar core ----------------------------------------------------------------------
# As in frfid.kinematics.serial3r: numpy ufuncs, run on arrays by the functions above and
# compiled for scalars by the numba kernels; arguments (angles or pose, lengths, offset
# [, elbow]) in the same order as serial3r's.


def forward_scalar(t1, t2, t3, l1, l2, x0=0.0, y0=0.0):  # noqa: ANN001, ANN201
    """Forward kinematics of joint angles (rad): returns (x m, y m, phi rad).

    Examples
    --------
    >>> [float(round(v, 12)) for v in forward_scalar(0.0, np.pi / 2, 0.0, 0.2, 0.2, 0.15, 0.0)]
    [0.35, 0.2, 0.0]
    """
    x = l1 * np.cos(t2) + l2 * np.cos(t3) + x0
    y = l1 * np.sin(t2) + l2 * np.sin(t3) + y0
    return x, y, t1



def forward_trig(sn2, cs2, sn3, cs3, t1, l1, l2, x0, y0):  # noqa: ANN001, ANN201
    """:func:`forward_scalar` from the sines and cosines of t2 and t3 (t1 the base angle,
    rad): (x m, y m, phi rad). Its own copy of the two sums: numba compiles each scalar
    function of this module on its own."""
    x = l1 * cs2 + l2 * cs3 + x0
    y = l1 * sn2 + l2 * sn3 + y0
    return x, y, t1

def inverse_scalar(x, y, phi, l1, l2, x0, y0, elbow):  # noqa: ANN001, ANN201
    """Inverse kinematics of a pose (m, m, rad): returns (t1, t2, t3, ok), rad.

    ``ok`` is False where the point is out of reach (the angles there are those of the
    nearest boundary point); the angles are not wrapped.

    Examples
    --------
    >>> t1, t2, t3, ok = inverse_scalar(0.35, 0.15, 0.0, 0.2, 0.2, 0.15, 0.0, 1)
    >>> bool(ok), [float(round(v, 12)) for v in forward_scalar(t1, t2, t3, 0.2, 0.2, 0.15, 0.0)]
    (True, [0.35, 0.15, 0.0])
    """
    u = x - x0
    v = y - y0
    c = (u * u + v * v - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    ok = np.abs(c) <= 1.0 + ACOS_SLACK  # also False for NaN
    d = elbow * np.arccos(np.minimum(1.0, np.maximum(-1.0, c)))
    t2 = np.arctan2(v, u) + np.arctan2(l2 * np.sin(d), l1 + l2 * np.cos(d))
    return phi, t2, t2 - d, ok


def inverse_trig(x, y, phi, l1, l2, x0, y0, elbow):  # noqa: ANN001, ANN201
    """:func:`inverse_scalar` of one pose (floats: m, m, rad) for the simulator's loop:
    sin d and cos d from the clamped cosine and t2 as one angle (one atan2 and no sin/cos
    where inverse_scalar has two and two). The same angles to round-off, t2 (and t3)
    possibly 2 pi apart: returns (t1, t2, t3, ok), rad, not wrapped.

    Examples
    --------
    >>> t1, t2, t3, ok = inverse_trig(0.35, 0.15, 0.0, 0.2, 0.2, 0.15, 0.0, 1)
    >>> bool(ok), [float(round(v, 12)) for v in forward_scalar(t1, t2, t3, 0.2, 0.2, 0.15, 0.0)]
    (True, [0.35, 0.15, 0.0])
    """
    u = x - x0
    v = y - y0
    c = (u * u + v * v - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    ok = abs(c) <= 1.0 + ACOS_SLACK  # also False for NaN
    cc = min(1.0, max(-1.0, c))
    d = elbow * math.acos(cc)
    a = l1 + l2 * cc
    b = l2 * elbow * math.sqrt((1.0 - cc) * (1.0 + cc))
    # atan2(v, u) + atan2(b, a): the angle with (sin, cos) along (v a + u b, u a - v b)
    t2 = math.atan2(v * a + u * b, u * a - v * b)
    return phi, t2, t2 - d, ok


def jacobian_scalar(t1, t2, t3, l1, l2):  # noqa: ANN001, ANN201
    """Pose Jacobian d(x, y, phi)/d(t1, t2, t3): its 9 entries, row by row (m/rad, rad/rad)."""
    zero = 0.0 * t2
    return (zero, -l1 * np.sin(t2), -l2 * np.sin(t3), zero, l1 * np.cos(t2), l2 * np.cos(t3),
            1.0 + zero, zero, zero)


# the angles whose sine and cosine height_scalar takes (t1 enters only through phi)
TRIG_ANGLES = "t1, t2, t3"


def trig_angles(t1, t2, t3):  # noqa: ANN001, ANN201
    """The three angles of :data:`TRIG_ANGLES`, rad."""
    return t1, t2, t3


def height_scalar(sn1, cs1, sn2, cs2, sn3, cs3, qd1, qd2, qd3, l1, l2, y0):  # noqa: ANN001, ANN201
    """Tip height and the horizontal surface's constraint kinematics.

    Parameters
    ----------
    sn1, cs1, sn2, cs2, sn3, cs3 : float
        sin and cos of the angles of :func:`trig_angles` (sn1, cs1 unused: the base
        rotation does not move the height).
    qd1, qd2, qd3 : float
        Joint rates, rad/s.
    l1, l2, y0 : float
        Arm lengths and frame height offset, m.

    Returns
    -------
    y : float
        Tip height, m.
    jc1, jc2, jc3 : float
        J_c = dy/dq, m/rad.
    ydot : float
        m/s.
    djqd : float
        dJ_c/dt qdot, m/s^2.
    """
    s2, s3 = l1 * sn2, l2 * sn3
    y = s2 + s3 + y0
    jc1 = 0.0
    jc2 = l1 * cs2
    jc3 = l2 * cs3
    djqd = -(s2 * qd2 * qd2 + s3 * qd3 * qd3)
    return y, jc1, jc2, jc3, jc1 * qd1 + jc2 * qd2 + jc3 * qd3, djqd
