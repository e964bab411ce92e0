"""Surface constraint Jacobian, the JSOM projector and singularity measures.

The environment of SPEC section 5 is a flat horizontal surface y = y_e. Its holonomic
constraint c(q) = y(q) - y_e = 0 has the constraint Jacobian J_c = d y / d q, the row of
the pose Jacobian that belongs to y (the surface normal is +y). The joint-space
orthogonalisation method (JSOM) removes from a joint torque the part that would push along
that normal:

    P = I - J_c^T (J_c J_c^T)^-1 J_c,    tau_ps = P tau_pos.

P is symmetric and idempotent with P J_c^T = 0 and J_c P = 0: a projected torque has no
component along the constraint normal's joint-space image J_c^T. This is the unweighted
projector the report (and SPEC) use, not an inertia-weighted one.
"""

from __future__ import annotations

import numpy as np

from frfid.errors import FrfidError

__all__ = [
    "is_singular",
    "jsom_projector",
    "jsom_projector_multi",
    "manipulability",
    "surface_constraint_jacobian",
]

# Row of the pose Jacobian for each task coordinate (x, y, phi).
Y_ROW = 1


def surface_constraint_jacobian(jac) -> np.ndarray:
    """The constraint Jacobian J_c = d y / d q of a horizontal surface.

    Parameters
    ----------
    jac : array_like, shape (..., 3, n)
        Pose Jacobian d(x, y, phi)/dq (rows x m/rad, y m/rad, phi rad/rad).

    Returns
    -------
    jc : ndarray, shape (..., n)
        Row 1 of ``jac``, m/rad. A force f_y along +y at the tip (N) maps to joint
        torques ``jc * f_y`` (N m); a surface pushing back with normal force F >= 0 gives
        f_y = +F when the tip is pressed down onto it.

    Examples
    --------
    >>> J = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [1.0, 1.0, 1.0]])
    >>> surface_constraint_jacobian(J)
    array([4., 5., 6.])
    """
    jac = np.asarray(jac, dtype=float)
    if jac.ndim < 2 or jac.shape[-2] != 3:
        raise FrfidError(f"constraint: jac: expected shape (..., 3, n), got {jac.shape}")
    return jac[..., Y_ROW, :].copy()


def jsom_projector(jc, tol: float = 1e-12) -> np.ndarray:
    """JSOM projector of one constraint row: P = I - J_c^T (J_c J_c^T)^-1 J_c.

    For a single row this is P = I - jc jc^T / (jc . jc).

    Parameters
    ----------
    jc : array_like, shape (..., n)
        One constraint row per configuration (from :func:`surface_constraint_jacobian`),
        m/rad. The leading axes are a batch.
    tol : float
        Minimum |jc|^2 (m^2/rad^2) for a defined projector; below it the surface normal
        has no joint-space image (a singular configuration) and :class:`FrfidError` is
        raised.

    Returns
    -------
    P : ndarray, shape (..., n, n)
        Symmetric, idempotent, ``P @ jc == 0``.

    Examples
    --------
    >>> jsom_projector([0.0, 0.0, 2.0])
    array([[1., 0., 0.],
           [0., 1., 0.],
           [0., 0., 0.]])
    """
    jc = np.asarray(jc, dtype=float)
    if jc.ndim == 0:
        raise FrfidError("constraint: jc: expected shape (..., n), got a scalar")
    norm2 = np.sum(jc * jc, axis=-1)
    if np.any(~(norm2 >= tol)):
        raise FrfidError("constraint: J_c is zero; the JSOM projector is undefined")
    n = jc.shape[-1]
    outer = jc[..., :, None] * jc[..., None, :]
    return np.eye(n) - outer / norm2[..., None, None]


def jsom_projector_multi(jc, tol: float = 1e-12) -> np.ndarray:
    """JSOM projector of m stacked constraint rows, P = I - J_c^T (J_c J_c^T)^-1 J_c.

    Parameters
    ----------
    jc : array_like, shape (..., m, n), m < n
    tol : float
        Minimum |det(J_c J_c^T)|^(1/m) for a defined projector.

    Returns
    -------
    P : ndarray, shape (..., n, n)

    Examples
    --------
    >>> np.round(jsom_projector_multi(np.eye(3)[:2]), 12)
    array([[0., 0., 0.],
           [0., 0., 0.],
           [0., 0., 1.]])
    """
    jc = np.asarray(jc, dtype=float)
    if jc.ndim < 2 or jc.shape[-2] >= jc.shape[-1]:
        raise FrfidError(f"constraint: jc: expected m < n rows (..., m, n), got {jc.shape}")
    m, n = jc.shape[-2], jc.shape[-1]
    gram = jc @ np.swapaxes(jc, -1, -2)
    if np.any(~(np.abs(np.linalg.det(gram)) >= tol**m)):
        raise FrfidError("constraint: J_c J_c^T is singular; the JSOM projector is undefined")
    return np.eye(n) - np.swapaxes(jc, -1, -2) @ np.linalg.solve(gram, jc)


def manipulability(jac) -> np.ndarray:
    """Yoshikawa manipulability w = sqrt(det(J J^T)); for a square J, |det J|.

    Parameters
    ----------
    jac : array_like, shape (..., m, n), m <= n

    Returns
    -------
    w : ndarray, shape (...)
        Zero at a singular configuration (units: product of the rows' units).

    Examples
    --------
    >>> float(manipulability(np.diag([2.0, 3.0, 1.0])))
    6.0
    """
    jac = np.asarray(jac, dtype=float)
    gram = jac @ np.swapaxes(jac, -1, -2)
    return np.sqrt(np.abs(np.linalg.det(gram)))


def is_singular(jac, tol: float = 1e-6) -> np.ndarray:
    """Whether a Jacobian is (numerically) singular.

    Parameters
    ----------
    jac : array_like, shape (..., m, n)
    tol : float
        Threshold on the inverse condition number sigma_min / sigma_max.

    Returns
    -------
    singular : ndarray of bool, shape (...)

    Examples
    --------
    >>> bool(is_singular(np.array([[1.0, 1.0], [2.0, 2.0]])))
    True
    """
    sv = np.linalg.svd(np.asarray(jac, dtype=float), compute_uv=False)
    smax = sv[..., 0]
    return sv[..., -1] <= tol * np.where(smax > 0, smax, 1.0)
