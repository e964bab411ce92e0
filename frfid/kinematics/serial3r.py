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
    "orientation",
]

ORIENTATION_MODES = ("vertical", "horizontal", "radial")


def _lengths(lengths) -> tuple[float, float, float]:
    ls = tuple(float(v) for v in np.asarray(lengths, dtype=float).reshape(-1))
    if len(ls) != 3 or not all(v > 0 for v in ls):
        raise FrfidError(f"serial3r: link lengths: expected 3 positive numbers (m), got {ls}")
    return ls  # type: ignore[return-value]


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
    a1 = q[..., 0]
    a2 = a1 + q[..., 1]
    a3 = a2 + q[..., 2]
    x = offset[0] + l1 * np.sin(a1) + l2 * np.sin(a2) + l3 * np.sin(a3)
    y = offset[1] + l1 * np.cos(a1) + l2 * np.cos(a2) + l3 * np.cos(a3)
    return np.stack([x, y, a3], axis=-1)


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
    a1 = q[..., 0]
    a2 = a1 + q[..., 1]
    a3 = a2 + q[..., 2]
    c1, c2, c3 = l1 * np.cos(a1), l2 * np.cos(a2), l3 * np.cos(a3)
    s1, s2, s3 = l1 * np.sin(a1), l2 * np.sin(a2), l3 * np.sin(a3)
    one = np.ones_like(a1)
    rows = [
        [c1 + c2 + c3, c2 + c3, c3],
        [-(s1 + s2 + s3), -(s2 + s3), -s3],
        [one, one, one],
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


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


def inverse(pose, lengths, elbow: int = 1, offset=(0.0, 0.0), q_near=None) -> np.ndarray:
    """Inverse kinematics for a wanted tip pose (SPEC section 2 formulas).

    Parameters
    ----------
    pose : array_like, shape (..., 3)
        ``[x m, y m, phi rad]``; phi (from the vertical) fixes the redundancy; use
        :func:`orientation` to choose it from a mode.
    lengths : array_like, shape (3,)
        Link lengths, m.
    elbow : {1, -1}
        Branch: +1 gives t2 in [0, pi], -1 gives t2 in [-pi, 0].
    offset : array_like, shape (2,), optional
        Base position (x0, y0), m.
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
    pose = as_pose_array(pose)
    x, y, phi = pose[..., 0], pose[..., 1], pose[..., 2]
    xw = x - offset[0] - l3 * np.sin(phi)
    yw = y - offset[1] - l3 * np.cos(phi)
    c2 = (xw * xw + yw * yw - l1 * l1 - l2 * l2) / (2 * l1 * l2)
    reach = f"wrist distance from the base must lie in [{abs(l1 - l2):.4g}, {l1 + l2:.4g}] m"
    t2 = elbow * acos_checked(c2, pose, "slave (serial3r)", reach)
    t1 = np.arctan2(xw, yw) - np.arctan2(l2 * np.sin(t2), l1 + l2 * np.cos(t2))
    if q_near is None:
        t1 = wrap_to_pi(t1)
        t3 = wrap_to_pi(phi - t1 - t2)
    else:
        ref = np.asarray(q_near, dtype=float)
        t1 = shift_near(t1, ref[..., 0])
        t3 = shift_near(phi - t1 - t2, ref[..., 2])
    return np.stack([t1, t2, t3], axis=-1)


# --- scalar versions (plain math; wrap with numba.njit if wanted) -------------------------


def forward_scalar(
    t1: float, t2: float, t3: float, l1: float, l2: float, l3: float
) -> tuple[float, float, float]:
    """Scalar :func:`forward` (base at the origin): returns (x m, y m, phi rad)."""
    a1 = t1
    a2 = a1 + t2
    a3 = a2 + t3
    x = l1 * math.sin(a1) + l2 * math.sin(a2) + l3 * math.sin(a3)
    y = l1 * math.cos(a1) + l2 * math.cos(a2) + l3 * math.cos(a3)
    return x, y, a3


def inverse_scalar(
    x: float, y: float, phi: float, l1: float, l2: float, l3: float, elbow: int
) -> tuple[float, float, float, bool]:
    """Scalar :func:`inverse` (base at the origin): returns (t1, t2, t3, ok).

    ``ok`` is False for an unreachable pose (then the angles are 0); the caller raises.
    Angles are not wrapped (t1 in (-2 pi, 2 pi), t3 = phi - t1 - t2).
    """
    xw = x - l3 * math.sin(phi)
    yw = y - l3 * math.cos(phi)
    c2 = (xw * xw + yw * yw - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    if not (abs(c2) <= 1.0 + ACOS_SLACK):  # also False for NaN
        return 0.0, 0.0, 0.0, False
    t2 = elbow * math.acos(min(1.0, max(-1.0, c2)))
    t1 = math.atan2(xw, yw) - math.atan2(l2 * math.sin(t2), l1 + l2 * math.cos(t2))
    return t1, t2, phi - t1 - t2, True


def jacobian_fill(
    t1: float, t2: float, t3: float, l1: float, l2: float, l3: float, out: np.ndarray
) -> None:
    """Scalar :func:`jacobian`: writes the (3, 3) Jacobian into ``out`` (numba-friendly)."""
    a1 = t1
    a2 = a1 + t2
    a3 = a2 + t3
    c1, c2, c3 = l1 * math.cos(a1), l2 * math.cos(a2), l3 * math.cos(a3)
    s1, s2, s3 = l1 * math.sin(a1), l2 * math.sin(a2), l3 * math.sin(a3)
    out[0, 0] = c1 + c2 + c3
    out[0, 1] = c2 + c3
    out[0, 2] = c3
    out[1, 0] = -(s1 + s2 + s3)
    out[1, 1] = -(s2 + s3)
    out[1, 2] = -s3
    out[2, 0] = 1.0
    out[2, 1] = 1.0
    out[2, 2] = 1.0
