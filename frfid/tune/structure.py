"""The controller structure of the report (eq. 3.14): gain x lead x integrator x low-pass.

.. math::

    C(s) = k \\frac{s/w_z + 1}{s/w_p + 1} \\frac{s + w_i}{s} \\frac{1}{s/w_{lp} + 1}

Input: joint-angle error in rad; output: torque in N m, so ``k`` is in N m/rad. The four
corner frequencies ``wz, wp, wi, wlp`` are in **rad/s**. ``wz < wp`` is a lead (phase
gain, maximum at sqrt(wz wp)); ``wz > wp`` is a lag. The PI factor (s + wi)/s has unit
high-frequency gain, so ``k`` is the controller gain well above wi and below the lead.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import control
import numpy as np

from frfid.errors import FrfidError

__all__ = ["ControllerParams", "controller_response", "controller_tf", "params_from_tf"]


@dataclass(frozen=True)
class ControllerParams:
    """Parameters of C(s) = k (s/wz+1)/(s/wp+1) (s+wi)/s 1/(s/wlp+1).

    Attributes
    ----------
    k : float
        Gain, N m/rad.
    wz, wp : float
        Lead zero and pole, rad/s (``wz < wp`` lead, ``wz > wp`` lag).
    wi : float
        Integrator zero, rad/s.
    wlp : float
        Low-pass pole, rad/s.

    Examples
    --------
    >>> p = ControllerParams(k=2.0, wz=10.0, wp=40.0, wi=4.0, wlp=100.0)
    >>> round(p.lead_ratio, 3)
    4.0
    """

    k: float
    wz: float
    wp: float
    wi: float
    wlp: float

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not (np.isfinite(value) and value > 0):
                raise FrfidError(
                    f"controller parameter {name}: expected a positive number, got {value}"
                )

    @property
    def lead_ratio(self) -> float:
        """wp / wz (> 1 for a lead, < 1 for a lag)."""
        return self.wp / self.wz

    def as_dict(self) -> dict[str, float]:
        """The parameters as a plain dict (values in N m/rad and rad/s)."""
        return {k: float(v) for k, v in asdict(self).items()}

    def num_den(self) -> tuple[np.ndarray, np.ndarray]:
        """Numerator and denominator, descending powers of s, denominator monic.

        Returns
        -------
        num : ndarray, shape (3,)
        den : ndarray, shape (4,)
        """
        num = self.k * np.polymul([1 / self.wz, 1.0], [1.0, self.wi])
        den = np.polymul(np.polymul([1 / self.wp, 1.0], [1.0, 0.0]), [1 / self.wlp, 1.0])
        return num / den[0], den / den[0]


def controller_tf(params: ControllerParams) -> control.TransferFunction:
    """C(s) as a continuous :class:`control.TransferFunction` (rad -> N m).

    Examples
    --------
    >>> C = controller_tf(ControllerParams(2.0, 10.0, 40.0, 4.0, 100.0))
    >>> C.poles().real.round(3).tolist()
    [-100.0, -40.0, 0.0]
    """
    num, den = params.num_den()
    return control.tf(num, den)


def controller_response(params: ControllerParams, omega: np.ndarray) -> np.ndarray:
    """C(j omega), evaluated factor by factor (no polynomial round-off).

    Parameters
    ----------
    params : ControllerParams
    omega : array_like, shape (F,)
        Frequencies in rad/s (positive).

    Returns
    -------
    ndarray, shape (F,), complex
        N m/rad.

    Examples
    --------
    >>> p = ControllerParams(1.0, 10.0, 10.0, 1e-9, 1e9)
    >>> np.round(abs(controller_response(p, [5.0])), 6)
    array([1.])
    """
    s = 1j * np.asarray(omega, dtype=float)
    return (
        params.k
        * (s / params.wz + 1)
        / (s / params.wp + 1)
        * (s + params.wi)
        / s
        / (s / params.wlp + 1)
    )


def params_from_tf(
    sys: control.TransferFunction, like: ControllerParams | None = None
) -> ControllerParams:
    """Recover the parameters from a transfer function of this structure.

    The two zeros are {wz, wi} and the two non-zero poles {wp, wlp}; which is which is
    ambiguous in general. With ``like`` the assignment closest (in log frequency) to it is
    taken; otherwise wi is the lower zero and wlp the higher pole (the usual layout).

    Parameters
    ----------
    sys : control.TransferFunction
        Continuous SISO, 2 real negative zeros, a pole at 0 and 2 real negative poles.
    like : ControllerParams, optional

    Returns
    -------
    ControllerParams

    Raises
    ------
    FrfidError
        If ``sys`` does not have this structure.

    Examples
    --------
    >>> p = ControllerParams(2.0, 10.0, 40.0, 4.0, 100.0)
    >>> q = params_from_tf(controller_tf(p))
    >>> np.allclose([q.k, q.wz, q.wp, q.wi, q.wlp], [2, 10, 40, 4, 100])
    True
    """
    num = np.trim_zeros(np.asarray(sys.num[0][0], dtype=float), "f")
    den = np.trim_zeros(np.asarray(sys.den[0][0], dtype=float), "f")
    if num.size != 3 or den.size != 4:
        raise FrfidError("controller: expected 2 zeros and 3 poles (lead x PI x low-pass)")
    zeros = np.roots(num)
    poles = np.roots(den)
    scale = np.max(np.abs(poles))
    origin = np.abs(poles) < 1e-9 * scale
    if origin.sum() != 1 or np.any(np.abs(np.imag(zeros)) > 0) or np.any(zeros.real >= 0):
        raise FrfidError("controller: expected one integrator and real negative zeros/poles")
    other = poles[~origin]
    if np.any(np.abs(np.imag(other)) > 0) or np.any(other.real >= 0):
        raise FrfidError("controller: expected real negative poles besides the integrator")
    z = np.sort(-zeros.real)
    p = np.sort(-other.real)
    wi, wz = z[0], z[1]
    wp, wlp = p[0], p[1]
    if like is not None:
        def dist(a: float, b: float) -> float:
            return abs(np.log(a / b))

        if dist(z[1], like.wi) + dist(z[0], like.wz) < dist(z[0], like.wi) + dist(z[1], like.wz):
            wi, wz = z[1], z[0]
        if dist(p[1], like.wp) + dist(p[0], like.wlp) < dist(p[0], like.wp) + dist(p[1], like.wlp):
            wp, wlp = p[1], p[0]
    # Leading coefficients: num k/wz s^2, den s^3/(wp wlp).
    k = num[0] / den[0] * wz / (wp * wlp)
    return ControllerParams(float(k), float(wz), float(wp), float(wi), float(wlp))
