"""Planar 3R serial arm (the slave): forward and inverse kinematics and the Jacobian.

Task frame: x horizontal, y vertical (up), phi measured from the vertical (+y) axis,
positive toward +x (clockwise seen with x to the right and y up). With absolute link
angles a1 = t1, a2 = t1 + t2, a3 = t1 + t2 + t3 (SPEC section 2):

    x   = x0 + l1 sin a1 + l2 sin a2 + l3 sin a3
    y   = y0 + l1 cos a1 + l2 cos a2 + l3 cos a3
    phi = a3

(x0, y0) is the base position in the task frame (the robot file's ``offset_m``; zero for
the built-in slave). Angles in rad, lengths in m.

Inverse kinematics (the arm is redundant for the tip position; the orientation phi
resolves the redundancy): wrist xw = x - x0 - l3 sin phi, yw = y - y0 - l3 cos phi,
t2 = elbow * acos((xw^2 + yw^2 - l1^2 - l2^2) / (2 l1 l2)),
t1 = atan2(xw, yw) - atan2(l2 sin t2, l1 + l2 cos t2), t3 = phi - t1 - t2.

The Jacobian determinant is -l1 l2 sin t2: the arm is singular at t2 = 0 (stretched) and
t2 = pi (folded), independent of t1 and t3.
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
    "orientation",
    "trig_angles",
]

ORIENTATION_MODES = ("vertical", "horizontal", "radial")


def _lengths(lengths) -> tuple[float, float, float]:
    ls = tuple(float(v) for v in np.asarray(lengths, dtype=float).reshape(-1))
    if len(ls) != 3 or not all(v > 0 for v in ls):
        raise FrfidError(f"serial3r: link lengths: expected 3 positive numbers (m), got {ls}")
    return ls  # type: ignore[return-value]


def _offset(offset) -> tuple[float, float]:
    off = tuple(float(v) for v in np.asarray(offset, dtype=float).reshape(-1))
    if len(off) != 2:
        raise FrfidError(f"serial3r: offset: expected (x0, y0) in m, got {off}")
    return off  # type: ignore[return-value]


def _joint_array(q) -> np.ndarray:
    arr = np.asarray(q, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != 3:
        raise FrfidError(f"serial3r: q: expected an array of shape (..., 3), got {arr.shape}")
    return arr


def forward(q, lengths, offset=(0.0, 0.0)) -> np.ndarray:
    """Forward kinematics of the planar 3R arm.

    Parameters
    ----------
    q : array_like, shape (..., 3)
        Joint angles (t1, t2, t3), rad (relative angles: t2 from link 1, t3 from link 2).
    lengths : array_like, shape (3,)
        Link lengths (l1, l2, l3), m.
    offset : array_like, shape (2,), optional
        Base position (x0, y0) in the task frame, m.

    Returns
    -------
    pose : ndarray, shape (..., 3)
        ``[x m, y m, phi rad]``, phi = t1 + t2 + t3 from the vertical.

    Examples
    --------
    >>> forward([0.0, 0.0, 0.0], [0.3, 0.25, 0.1])
    array([0.  , 0.65, 0.  ])
    """
    l1, l2, l3 = _lengths(lengths)
    q = _joint_array(q)
    x, y, phi = forward_scalar(q[..., 0], q[..., 1], q[..., 2], l1, l2, l3, *_offset(offset))
    return np.stack(np.broadcast_arrays(x, y, phi), axis=-1)


def jacobian(q, lengths) -> np.ndarray:
    """Pose Jacobian d(x, y, phi)/d(t1, t2, t3).

    Parameters
    ----------
    q : array_like, shape (..., 3)
        Joint angles, rad.
    lengths : array_like, shape (3,)
        Link lengths, m.

    Returns
    -------
    J : ndarray, shape (..., 3, 3)
        Rows x (m/rad), y (m/rad), phi (rad/rad); columns t1, t2, t3.
        Row 1 (d y / d q) is the constraint Jacobian of a horizontal surface.

    Examples
    --------
    >>> jacobian([0.0, 0.0, 0.0], [0.3, 0.25, 0.1])[0]
    array([0.65, 0.35, 0.1 ])
    """
    l1, l2, l3 = _lengths(lengths)
    q = _joint_array(q)
    rows = jacobian_scalar(q[..., 0], q[..., 1], q[..., 2], l1, l2, l3)
    return np.stack(np.broadcast_arrays(*rows), axis=-1).reshape(q.shape + (3,))


def jacobian_determinant(q, lengths) -> np.ndarray:
    """det J = -l1 l2 sin t2, shape (...), m^2/rad^2; zero at t2 = 0 and t2 = pi."""
    l1, l2, _ = _lengths(lengths)
    return -l1 * l2 * np.sin(_joint_array(q)[..., 1])


def orientation(x, y, mode: str | float = "vertical", offset=(0.0, 0.0)) -> np.ndarray:
    """Orientation phi (rad from vertical) that resolves the arm's redundancy.

    Parameters
    ----------
    x, y : array_like, shape (...)
        Tip position, m.
    mode : {"vertical", "horizontal", "radial"} or float
        ``"vertical"``: phi = 0 (third link pointing up); ``"horizontal"``: phi = pi/2
        (third link pointing toward +x); ``"radial"``: phi = atan2(x - x0, y - y0), the
        third link along the line from the base (the largest reach); a number: that
        angle in rad.
    offset : array_like, shape (2,), optional
        Base position (x0, y0), m (only used by ``"radial"``).

    Returns
    -------
    phi : ndarray, shape (...)
        rad.

    Examples
    --------
    >>> float(orientation(0.3, 0.3, "radial"))
    0.7853981633974483
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    shape = np.broadcast_shapes(x.shape, y.shape)
    if isinstance(mode, str):
        if mode == "vertical":
            return np.zeros(shape)
        if mode == "horizontal":
            return np.full(shape, np.pi / 2)
        if mode == "radial":
            return np.arctan2(x - offset[0], y - offset[1]) * np.ones(shape)
        raise FrfidError(
            f"orientation: expected one of {', '.join(ORIENTATION_MODES)} or a number "
            f"(rad), got {mode!r}"
        )
    if isinstance(mode, bool) or not isinstance(mode, int | float) or not math.isfinite(mode):
        raise FrfidError(f"orientation: expected a mode name or a finite angle, got {mode!r}")
    return np.full(shape, float(mode))


def inverse(pose, lengths, offset=(0.0, 0.0), elbow: int = 1, q_near=None) -> np.ndarray:
    """Inverse kinematics for a wanted tip pose (SPEC section 2 formulas).

    Parameters
    ----------
    pose : array_like, shape (..., 3)
        ``[x m, y m, phi rad]``; phi (from the vertical) fixes the redundancy; use
        :func:`orientation` to choose it from a mode.
    lengths : array_like, shape (3,)
        Link lengths, m.
    offset : array_like, shape (2,), optional
        Base position (x0, y0), m.
    elbow : {1, -1}
        Branch: +1 gives t2 in [0, pi], -1 gives t2 in [-pi, 0].
    q_near : array_like, shape (..., 3), optional
        If given, t1 and t3 are shifted by whole turns to the values nearest these
        (continuity along a trajectory); otherwise t1, t3 are wrapped to (-pi, pi].

    Returns
    -------
    q : ndarray, shape (..., 3)
        Joint angles (t1, t2, t3), rad.

    Raises
    ------
    UnreachablePoseError
        The wrist point is outside the annulus |l1 - l2| <= r <= l1 + l2 (or the pose is
        not finite); the message names the (first) offending pose and its index, and the
        error carries ``.pose`` and ``.index``.

    Examples
    --------
    >>> q = inverse([0.3, 0.2, 0.0], [0.3, 0.25, 0.1])
    >>> np.round(forward(q, [0.3, 0.25, 0.1]), 12)
    array([0.3, 0.2, 0. ])
    """
    if elbow not in (1, -1):
        raise FrfidError(f"serial3r: elbow: expected 1 or -1, got {elbow!r}")
    l1, l2, l3 = _lengths(lengths)
    x0, y0 = _offset(offset)
    pose = as_pose_array(pose)
    phi = pose[..., 2]
    t1, t2, t3, ok = inverse_scalar(pose[..., 0], pose[..., 1], phi, l1, l2, l3, x0, y0, elbow)
    reach = f"wrist distance from the base must lie in [{abs(l1 - l2):.4g}, {l1 + l2:.4g}] m"
    check_reachable(ok, pose, "slave (serial3r)", reach)
    if q_near is None:
        t1 = wrap_to_pi(t1)
        t3 = wrap_to_pi(phi - t1 - t2)
    else:
        ref = np.asarray(q_near, dtype=float)
        t1 = shift_near(t1, ref[..., 0])
        t3 = shift_near(phi - t1 - t2, ref[..., 2])
    return np.stack(np.broadcast_arrays(t1, t2, t3), axis=-1)


# --- the scalar core ----------------------------------------------------------------------
# One implementation of the kinematics for both callers: written with numpy's ufuncs, so
# the vector functions above run it on arrays, and the numba kernels (frfid.simulate)
# compile it for scalars (numba's np.sin etc. are libm's, as numpy's: the same numbers).
# Every function takes (joint angles or pose, lengths, offset[, elbow]) in that order.


def forward_scalar(t1, t2, t3, l1, l2, l3, x0=0.0, y0=0.0):  # noqa: ANN001, ANN201
    """Forward kinematics of joint angles (rad): returns (x m, y m, phi rad).

    Examples
    --------
    >>> [float(round(v, 12)) for v in forward_scalar(0.0, 0.0, 0.0, 0.3, 0.25, 0.1, 0.0, 0.0)]
    [0.0, 0.65, 0.0]
    """
    a1 = t1
    a2 = a1 + t2
    a3 = a2 + t3
    x = l1 * np.sin(a1) + l2 * np.sin(a2) + l3 * np.sin(a3) + x0
    y = l1 * np.cos(a1) + l2 * np.cos(a2) + l3 * np.cos(a3) + y0
    return x, y, a3



def forward_trig(sn1, cs1, sn2, cs2, sn3, cs3, a3, l1, l2, l3, x0, y0):  # noqa: ANN001, ANN201
    """:func:`forward_scalar` from the sines and cosines of the angles of
    :func:`trig_angles` (a3 the last of them, rad): (x m, y m, phi rad). Its own copy of
    the two sums: numba compiles each scalar function of this module on its own."""
    x = l1 * sn1 + l2 * sn2 + l3 * sn3 + x0
    y = l1 * cs1 + l2 * cs2 + l3 * cs3 + y0
    return x, y, a3

def inverse_scalar(x, y, phi, l1, l2, l3, x0, y0, elbow):  # noqa: ANN001, ANN201
    """Inverse kinematics of a pose (m, m, rad): returns (t1, t2, t3, ok), rad.

    ``ok`` is False where the wrist is out of reach (the angles there are those of the
    nearest boundary point); the angles are not wrapped (t3 = phi - t1 - t2).

    Examples
    --------
    >>> t1, t2, t3, ok = inverse_scalar(0.35, 0.15, 0.0, 0.3, 0.25, 0.1, 0.0, 0.0, 1)
    >>> bool(ok), [float(round(v, 12)) for v in forward_scalar(t1, t2, t3, 0.3, 0.25, 0.1)]
    (True, [0.35, 0.15, 0.0])
    """
    xw = x - x0 - l3 * np.sin(phi)
    yw = y - y0 - l3 * np.cos(phi)
    c2 = (xw * xw + yw * yw - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    ok = np.abs(c2) <= 1.0 + ACOS_SLACK  # also False for NaN
    t2 = elbow * np.arccos(np.minimum(1.0, np.maximum(-1.0, c2)))
    t1 = np.arctan2(xw, yw) - np.arctan2(l2 * np.sin(t2), l1 + l2 * np.cos(t2))
    return t1, t2, phi - t1 - t2, ok


def inverse_trig(x, y, sphi, cphi, phi, l1, l2, l3, x0, y0, elbow):  # noqa: ANN001, ANN201
    """:func:`inverse_scalar` of one pose (floats: m, m, rad) with sin(phi), cos(phi)
    given, for the simulator's loop: sin t2 and cos t2 from the clamped cosine (t2 =
    elbow acos c: cos t2 = c, sin t2 = elbow sqrt((1 - c)(1 + c))) and t1 as one angle,
    atan2 of the wrist direction rotated by the elbow's (one atan2 and no sin/cos where
    inverse_scalar has two and two). The same angles to round-off, t1 (and t3) possibly
    2 pi apart: returns (t1, t2, t3, ok), rad, not wrapped.

    Examples
    --------
    >>> t1, t2, t3, ok = inverse_trig(0.35, 0.15, 0.0, 1.0, 0.0, 0.3, 0.25, 0.1, 0.0, 0.0, 1)
    >>> bool(ok), [float(round(v, 12)) for v in forward_scalar(t1, t2, t3, 0.3, 0.25, 0.1)]
    (True, [0.35, 0.15, 0.0])
    """
    xw = x - x0 - l3 * sphi
    yw = y - y0 - l3 * cphi
    c2 = (xw * xw + yw * yw - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    ok = abs(c2) <= 1.0 + ACOS_SLACK  # also False for NaN
    c = min(1.0, max(-1.0, c2))
    t2 = elbow * math.acos(c)
    a = l1 + l2 * c
    b = l2 * elbow * math.sqrt((1.0 - c) * (1.0 + c))
    # atan2(xw, yw) - atan2(b, a): the angle with (sin, cos) along (xw a - yw b, yw a + xw b)
    t1 = math.atan2(xw * a - yw * b, yw * a + xw * b)
    return t1, t2, phi - t1 - t2, ok


def jacobian_scalar(t1, t2, t3, l1, l2, l3):  # noqa: ANN001, ANN201
    """Pose Jacobian d(x, y, phi)/d(t1, t2, t3): its 9 entries, row by row (m/rad, rad/rad)."""
    a1 = t1
    a2 = a1 + t2
    a3 = a2 + t3
    c1, c2, c3 = l1 * np.cos(a1), l2 * np.cos(a2), l3 * np.cos(a3)
    s1, s2, s3 = l1 * np.sin(a1), l2 * np.sin(a2), l3 * np.sin(a3)
    one = 1.0 + 0.0 * a1
    return (c1 + c2 + c3, c2 + c3, c3, -(s1 + s2 + s3), -(s2 + s3), -s3, one, one, one)


# the angles whose sine and cosine height_scalar takes (absolute link angles a1, a2, a3)
TRIG_ANGLES = "a1 = t1, a2 = t1 + t2, a3 = t1 + t2 + t3"


def trig_angles(t1, t2, t3):  # noqa: ANN001, ANN201
    """The three angles of :data:`TRIG_ANGLES`, rad."""
    a2 = t1 + t2
    return t1, a2, a2 + t3


def height_scalar(sn1, cs1, sn2, cs2, sn3, cs3, qd1, qd2, qd3, l1, l2, l3, y0):  # noqa: ANN001, ANN201
    """Tip height and the horizontal surface's constraint kinematics.

    Parameters
    ----------
    sn1, cs1, sn2, cs2, sn3, cs3 : float
        sin and cos of the angles of :func:`trig_angles`.
    qd1, qd2, qd3 : float
        Joint rates, rad/s.
    l1, l2, l3, y0 : float
        Link lengths and base height, m.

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
    w1 = qd1
    w2 = w1 + qd2
    w3 = w2 + qd3
    s1, s2, s3 = l1 * sn1, l2 * sn2, l3 * sn3
    c1, c2, c3 = l1 * cs1, l2 * cs2, l3 * cs3
    y = c1 + c2 + c3 + y0
    jc1 = -(s1 + s2 + s3)
    jc2 = -(s2 + s3)
    jc3 = -s3
    djqd = -(c1 * w1 * w1 + c2 * w2 * w2 + c3 * w3 * w3)
    return y, jc1, jc2, jc3, jc1 * qd1 + jc2 * qd2 + jc3 * qd3, djqd
