"""The discrete-time controllers of the teleoperation loop and the models they are built from.

Every controller of Fig. 3.1 is a SISO transfer function discretised with Tustin at the
control rate and run as a direct-form-II-transposed filter (:func:`filter_step`):

- operator: PID on each master joint angle (report eq. 3.20) and PID on the force;
- master: PI(D) force controller (eq. 3.10) and the internal model controller (Fig. 3.4)
  per joint, ``comp * L(s) / H_fit(s)`` fed with the master encoder angle;
- slave: the tuned position controllers ``C_i(s)`` of ``frfid tune`` (eq. 3.14) and the
  PI(D) force controller (eq. 3.17).

A PID is ``kp + ki/s + kd s/(tf s + 1)`` (filtered derivative, tf in s).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from frfid.errors import FrfidError
from frfid.jitcache import maybe_jit
from frfid.robots import Robot
from frfid.simulate.scenario import PID, InternalModelParams

__all__ = [
    "FilterBank",
    "Models",
    "filter_step",
    "imc_tf",
    "models_from_robots",
    "pid_tf",
    "tustin",
]


@dataclass
class Models:
    """What the identification chain produced (continuous time, descending powers of s).

    Attributes
    ----------
    master_fit, slave_fit : list of (num, den)
        Per joint fitted model from torque (N m) to angle (rad), e.g. K/(s(tau s+1)).
    slave_controllers : list of (num, den)
        Per slave joint tuned position controller C(s), N m/rad.
    source : str
        Where the models came from (for reports).
    slave_controllers_d : list of (num_d, den_d), optional
        The discrete controllers ``frfid tune`` stored (``/tune/joint<k>/num_d, den_d``,
        descending powers of z): the simulator runs them as they are when it runs at
        ``controller_rate_hz``.
    controller_rate_hz : float, optional
        Sample rate of ``slave_controllers_d``, Hz.
    prewarp_hz : float, optional
        Tustin prewarp frequency of the discrete controllers, Hz (``frfid tune``: the
        crossover); used to discretise ``slave_controllers`` at any other rate.

    Examples
    --------
    >>> from frfid.robots import load_robot
    >>> m = models_from_robots(load_robot("master"), load_robot("slave"))
    >>> len(m.slave_controllers)
    3
    """

    master_fit: list[tuple[np.ndarray, np.ndarray]]
    slave_fit: list[tuple[np.ndarray, np.ndarray]]
    slave_controllers: list[tuple[np.ndarray, np.ndarray]]
    source: str = ""
    extra: dict = field(default_factory=dict)
    slave_controllers_d: list[tuple[np.ndarray, np.ndarray]] | None = None
    controller_rate_hz: float | None = None
    prewarp_hz: float | None = None


def _rigid_fit(robot: Robot) -> list[tuple[np.ndarray, np.ndarray]]:
    return [(np.array([j.gain]), np.array([j.tau_s, 1.0, 0.0])) for j in robot.joints]


def _tuned_controller(gain: float, tau_s: float,
                      bandwidth_hz: float) -> tuple[np.ndarray, np.ndarray]:
    import control

    from frfid.tune.design import design_controller

    design = design_controller(control.tf([gain], [tau_s, 1.0, 0.0]), bandwidth_hz)
    c = design.controller
    return np.asarray(c.num[0][0], float), np.asarray(c.den[0][0], float)


def models_from_robots(master: Robot, slave: Robot, bandwidth_hz: float = 4.0) -> Models:
    """Models built directly from the robot files (no identification).

    The fits are the files' second-order parts K/(s(tau s+1)); the slave controllers are
    designed on them at ``bandwidth_hz`` (Hz) with ``frfid.tune``'s design (its default
    45 deg phase margin, wi = wc/5, wlp = 5 wc).

    Examples
    --------
    >>> from frfid.robots import load_robot
    >>> m = models_from_robots(load_robot("master"), load_robot("slave"), 4.0)
    >>> m.master_fit[0][1].tolist()
    [0.05, 1.0, 0.0]
    """
    ctrl = [_tuned_controller(j.gain, j.tau_s, bandwidth_hz) for j in slave.joints]
    return Models(
        master_fit=_rigid_fit(master),
        slave_fit=_rigid_fit(slave),
        slave_controllers=ctrl,
        source=f"robot files (second-order parts; controllers designed at {bandwidth_hz:g} Hz)",
        prewarp_hz=float(bandwidth_hz),
    )


def pid_tf(kp: float, ki: float, kd: float, tf: float) -> tuple[np.ndarray, np.ndarray]:
    """kp + ki/s + kd s/(tf s + 1) as (num, den), without pole-zero pairs for zero gains.

    Examples
    --------
    >>> pid_tf(2.0, 0.0, 0.0, 0.01)
    (array([2.]), array([1.]))
    """
    if ki == 0.0 and kd == 0.0:
        return np.array([kp]), np.array([1.0])
    if kd == 0.0:
        return np.array([kp, ki]), np.array([1.0, 0.0])
    if ki == 0.0:
        return np.array([kp * tf + kd, kp]), np.array([tf, 1.0])
    return np.array([kp * tf + kd, kp + ki * tf, ki]), np.array([tf, 1.0, 0.0])


def imc_tf(fit_num, fit_den, params: InternalModelParams) -> tuple[np.ndarray, np.ndarray]:
    """Internal model controller comp * L(s) * den(s)/num(s) (N m per rad of encoder angle).

    L(s) = 1/(s/w_lp + 1)^m with m = max(lowpass_order, relative degree of the fit), so
    the filter is proper. The fit must be minimum phase (its zeros become poles here).

    Examples
    --------
    >>> from frfid.simulate.scenario import InternalModelParams
    >>> num, den = imc_tf([10.0], [0.05, 1.0, 0.0], InternalModelParams(1.0, 10.0, 2))
    >>> num.round(4).tolist()  # (0.05 s^2 + s) / 10
    [0.005, 0.1, 0.0]
    """
    num = np.trim_zeros(np.asarray(fit_num, float), "f")
    den = np.trim_zeros(np.asarray(fit_den, float), "f")
    zeros = np.roots(num) if num.size > 1 else np.array([])
    if np.any(zeros.real >= 0):
        raise FrfidError("internal model control: the fitted master model has a zero in the "
                         "right half plane; its inverse would be unstable")
    m = max(params.lowpass_order, den.size - num.size)
    wlp = 2 * np.pi * params.lowpass_hz
    lp = np.array([1.0])
    for _ in range(m):
        lp = np.polymul(lp, [1 / wlp, 1.0])
    return params.compensation * den / num[0], np.polymul(num / num[0], lp)


def tustin(num, den, dt: float, prewarp_hz: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Tustin (bilinear) discretisation s = c (1 - z^-1)/(1 + z^-1), c = 2/dt.

    Parameters
    ----------
    num, den : array_like
        Continuous C(s), descending powers of s (proper).
    dt : float
        Sample time, s.
    prewarp_hz : float, optional
        Prewarp frequency f_w, Hz (below 1/(2 dt)): c = w / tan(w dt / 2) with
        w = 2 pi f_w, so that C(e^{j w dt}) = C(j w) exactly (as
        ``control.sample_system(..., "tustin", prewarp_frequency=w)`` and ``frfid tune``).

    Returns
    -------
    b, a : ndarray, shape (n + 1,)
        Coefficients of z^0 .. z^-n, a[0] = 1 (as ``scipy.signal.cont2discrete(...,
        method="bilinear")``, written out because that call is ~5 ms each).

    Examples
    --------
    >>> b, a = tustin([1.0], [1.0, 0.0], 0.002)  # integrator: T/2 (1 + z^-1)/(1 - z^-1)
    >>> b.tolist(), a.tolist()
    ([0.001, 0.001], [1.0, -1.0])
    """
    num = np.trim_zeros(np.atleast_1d(np.asarray(num, float)), "f")
    den = np.trim_zeros(np.atleast_1d(np.asarray(den, float)), "f")
    if num.size == 0:
        num = np.zeros(1)
    if den.size == 0 or num.size > den.size:
        raise FrfidError(
            "controller: expected a proper transfer function with a nonzero denominator"
        )
    n = den.size - 1
    c = 2.0 / dt
    if prewarp_hz is not None:
        w = 2.0 * np.pi * prewarp_hz
        if not 0.0 < w * dt < np.pi:
            raise FrfidError(f"prewarp_hz: expected a frequency in (0, {0.5 / dt:g}) Hz, "
                             f"got {prewarp_hz!r}")
        c = w / np.tan(0.5 * w * dt)
    minus = np.array([1.0, -1.0])  # (1 - z^-1), coefficients of z^0, z^-1
    plus = np.array([1.0, 1.0])

    def substitute(poly: np.ndarray) -> np.ndarray:
        out = np.zeros(n + 1)
        deg = poly.size - 1
        for i, coef in enumerate(poly):  # coef multiplies s^(deg - i)
            p = deg - i
            term = np.array([coef * c**p])
            for _ in range(p):
                term = np.convolve(term, minus)
            for _ in range(n - p):
                term = np.convolve(term, plus)
            out += term
        return out

    b = substitute(num)
    a = substitute(den)
    return b / a[0], a / a[0]


class FilterBank:
    """SISO discrete filters packed into arrays for the kernel.

    ``b``, ``a`` shape (F, L) (zero padded), state ``z`` shape (F, L - 1).
    """

    def __init__(self) -> None:
        self._filters: list[tuple[np.ndarray, np.ndarray]] = []
        self.names: list[str] = []

    def add(self, name: str, num, den, dt: float, prewarp_hz: float | None = None) -> int:
        """Add C(s) = num/den discretised at dt (s) (:func:`tustin`); returns its index."""
        return self.add_discrete(name, *tustin(num, den, dt, prewarp_hz))

    def add_discrete(self, name: str, num_d, den_d) -> int:
        """Add a discrete C(z) as it is: ``num_d``, ``den_d`` in descending powers of z
        (proper); returns its index."""
        num_d = np.trim_zeros(np.atleast_1d(np.asarray(num_d, float)), "f")
        den_d = np.trim_zeros(np.atleast_1d(np.asarray(den_d, float)), "f")
        if den_d.size == 0 or num_d.size > den_d.size or not (
            np.all(np.isfinite(num_d)) and np.all(np.isfinite(den_d))
        ):
            raise FrfidError(f"{name}: expected a proper, finite discrete transfer function")
        # descending powers of z -> coefficients of z^0 .. z^-n (a strictly proper C(z)
        # starts with zeros)
        b = np.concatenate((np.zeros(den_d.size - max(num_d.size, 1)), num_d)) if num_d.size \
            else np.zeros(den_d.size)
        self._filters.append((b / den_d[0], den_d / den_d[0]))
        self.names.append(name)
        return len(self._filters) - 1

    def add_pid(self, name: str, pid: PID, channel: int, dt: float) -> int:
        """Add channel ``channel`` of a :class:`PID`."""
        num, den = pid_tf(
            pid.kp[channel], pid.ki[channel], pid.kd[channel], pid.derivative_filter_s
        )
        return self.add(name, num, den, dt)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(b, a, z0): coefficient arrays and a zero initial state."""
        L = max(max(b.size, a.size) for b, a in self._filters)
        L = max(L, 2)
        B = np.zeros((len(self._filters), L))
        A = np.zeros((len(self._filters), L))
        for i, (b, a) in enumerate(self._filters):
            B[i, : b.size] = b
            A[i, : a.size] = a
        return B, A, np.zeros((len(self._filters), L - 1))


@maybe_jit(inline=True)
def filter_step(b: np.ndarray, a: np.ndarray, z: np.ndarray, i: int, x: float) -> float:
    """One sample of filter i (direct form II transposed); updates z[i] in place.

    Examples
    --------
    >>> b = np.array([[0.5, 0.5]]); a = np.array([[1.0, 0.0]]); z = np.zeros((1, 1))
    >>> filter_step(b, a, z, 0, 2.0), filter_step(b, a, z, 0, 0.0)
    (1.0, 1.0)
    """
    L = b.shape[1]
    y = b[i, 0] * x + z[i, 0]
    for k in range(L - 2):
        z[i, k] = b[i, k + 1] * x - a[i, k + 1] * y + z[i, k + 1]
    z[i, L - 2] = b[i, L - 1] * x - a[i, L - 1] * y
    return y
