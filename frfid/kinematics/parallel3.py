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
    acos_checked,
    as_pose_array,
    shift_near,
    wrap_to_pi,
)

__all__ = [
    "forward",
    "forward_scalar",
    "inverse",
    "inverse_scalar",
    "jacobian",
    "jacobian_determinant",
    "jacobian_fill",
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
    x0, y0 = _offset(offset)
    q = _joint_array(q)
    t2, t3 = q[..., 1], q[..., 2]
    x = l1 * np.cos(t2) + l2 * np.cos(t3) + x0
    y = l1 * np.sin(t2) + l2 * np.sin(t3) + y0
    return np.stack([x, y, q[..., 0].astype(float)], axis=-1)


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
    t2, t3 = q[..., 1], q[..., 2]
    zero = np.zeros_like(t2)
    one = np.ones_like(t2)
    rows = [
        [zero, -l1 * np.sin(t2), -l2 * np.sin(t3)],
        [zero, l1 * np.cos(t2), l2 * np.cos(t3)],
        [one, zero, zero],
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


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
    u = pose[..., 0] - x0
    v = pose[..., 1] - y0
    c = (u * u + v * v - l1 * l1 - l2 * l2) / (2 * l1 * l2)
    reach = (
        f"distance from the frame offset ({x0:.4g}, {y0:.4g}) m must lie in "
        f"[{abs(l1 - l2):.4g}, {l1 + l2:.4g}] m"
    )
    d = elbow * acos_checked(c, pose, "master (parallel3)", reach)
    t2 = np.arctan2(v, u) + np.arctan2(l2 * np.sin(d), l1 + l2 * np.cos(d))
    t3 = t2 - d
    t1 = pose[..., 2]
    q = np.stack([t1, t2, t3], axis=-1)
    if q_near is None:
        return wrap_to_pi(q)
    return shift_near(q, np.broadcast_to(np.asarray(q_near, dtype=float), q.shape))


# --- scalar versions (plain math; wrap with numba.njit if wanted) -------------------------


def forward_scalar(
    t1: float, t2: float, t3: float, l1: float, l2: float, x0: float, y0: float
) -> tuple[float, float, float]:
    """Scalar :func:`forward`: returns (x m, y m, phi rad)."""
    return (
        l1 * math.cos(t2) + l2 * math.cos(t3) + x0,
        l1 * math.sin(t2) + l2 * math.sin(t3) + y0,
        t1,
    )


def inverse_scalar(
    x: float, y: float, phi: float, l1: float, l2: float, x0: float, y0: float, elbow: int
) -> tuple[float, float, float, bool]:
    """Scalar :func:`inverse`: returns (t1, t2, t3, ok); ``ok`` False when out of reach."""
    u = x - x0
    v = y - y0
    c = (u * u + v * v - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    if not (abs(c) <= 1.0 + ACOS_SLACK):  # also False for NaN
        return 0.0, 0.0, 0.0, False
    d = elbow * math.acos(min(1.0, max(-1.0, c)))
    t2 = math.atan2(v, u) + math.atan2(l2 * math.sin(d), l1 + l2 * math.cos(d))
    return phi, t2, t2 - d, True


def jacobian_fill(t1: float, t2: float, t3: float, l1: float, l2: float, out: np.ndarray) -> None:
    """Scalar :func:`jacobian`: writes the (3, 3) Jacobian into ``out`` (numba-friendly)."""
    out[0, 0] = 0.0
    out[0, 1] = -l1 * math.sin(t2)
    out[0, 2] = -l2 * math.sin(t3)
    out[1, 0] = 0.0
    out[1, 1] = l1 * math.cos(t2)
    out[1, 2] = l2 * math.cos(t3)
    out[2, 0] = 1.0
    out[2, 1] = 0.0
    out[2, 2] = 0.0
