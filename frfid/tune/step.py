"""Closed-loop step metrics of a tuned joint: overshoot, rise time, settling time.

The set-point step response of T = L/(1 + L), L = P C, on the fitted model P, both with
the continuous controller C(s) and as the sampled loop (P with a zero-order hold, C(z)).
The metrics are python-control's :func:`control.step_info` (10-90 % rise time, 2 %
settling band); this module only chooses the time grid and the loops.

Examples
--------
>>> import control
>>> P = control.tf([1.0], [1.0, 0.0])          # an integrator
>>> C = control.tf([2 * 3.141592653589793], [1.0])  # |L| = 1 at 1 Hz
>>> m = closed_loop_step(P, C)
>>> round(m["overshoot_pct"], 6), round(m["rise_time_s"], 2)  # first order: 2.2 tau
(0.0, 0.35)
"""

from __future__ import annotations

from typing import Any

import control
import numpy as np

__all__ = ["STEP_KEYS", "closed_loop_step", "step_curves", "step_line", "step_metrics"]

#: key -> unit of the metrics returned (and stored in ``/tune/joint<k>`` attr ``step``)
STEP_KEYS = {
    "overshoot_pct": "%",
    "rise_time_s": "s",
    "settling_time_s": "s",
    "peak": "1",
    "peak_time_s": "s",
    "steady_state": "1",
}


def _horizon_s(T: control.TransferFunction, poles: np.ndarray | None = None) -> float:
    """Long enough for the slowest closed-loop pole to settle (10 time constants);
    ``poles``: T's poles when the caller has them (computed otherwise)."""
    poles = np.asarray(control.poles(T)) if poles is None else poles
    if poles.size == 0:
        return 1.0
    if T.isdtime(strict=True):
        poles = np.log(poles.astype(complex)) / T.dt
    slowest = np.min(np.abs(poles.real[poles.real < 0])) if np.any(poles.real < 0) else None
    return float(min(max(10.0 / slowest, 0.05), 600.0)) if slowest else 10.0


def _sampled_step(T: control.TransferFunction, t: np.ndarray,
                  poles: np.ndarray) -> np.ndarray | None:
    """Step response of a stable SISO discrete T (``poles``: its poles, in z) on ``t``
    (k dt), or None otherwise.

    python-control simulates a discrete system with scipy's ``dlsim``, a Python loop per
    sample (5 s for a 200 s horizon at 1 kHz); ``scipy.signal.lfilter`` runs the same
    difference equation in C.
    """
    from scipy.signal import lfilter

    if T.ninputs != 1 or T.noutputs != 1:
        return None
    if np.any(np.abs(poles) >= 1.0):
        return None
    num = np.atleast_1d(np.squeeze(np.asarray(T.num[0][0], dtype=float)))
    den = np.atleast_1d(np.squeeze(np.asarray(T.den[0][0], dtype=float)))
    # T(z) in powers of z -> powers of z^-1: a lower-degree numerator is a delay
    num = np.concatenate([np.zeros(max(den.size - num.size, 0)), num])
    return lfilter(num, den, np.ones(t.size))


def _info(T: control.TransferFunction, n: int = 4000) -> dict[str, Any]:
    poles = np.asarray(control.poles(T))  # once: the horizon and the stability check
    t_end = _horizon_s(T, poles)
    t = np.arange(0.0, t_end, T.dt) if T.isdtime(strict=True) else np.linspace(0, t_end, n)
    y = _sampled_step(T, t, poles) if T.isdtime(strict=True) else None
    if y is None:
        info = control.step_info(T, t)
    else:  # the same metrics from the response (yfinal as step_info's own: the DC gain)
        info = control.step_info(y, t, yfinal=float(np.real(control.dcgain(T))))
    return {
        "overshoot_pct": float(info["Overshoot"]),
        "rise_time_s": float(info["RiseTime"]),
        "settling_time_s": float(info["SettlingTime"]),
        "peak": float(info["Peak"]),
        "peak_time_s": float(info["PeakTime"]),
        "steady_state": float(info["SteadyStateValue"]),
    }


def closed_loop_step(
    plant: control.TransferFunction, controller: control.TransferFunction
) -> dict[str, float]:
    """Step metrics of T = P C / (1 + P C) (continuous or both discrete).

    Parameters
    ----------
    plant, controller : control.TransferFunction
        SISO, rad/(N m) and N m/rad; s in rad/s (or z with the same ``dt``).

    Returns
    -------
    dict
        ``overshoot_pct`` (%), ``rise_time_s`` (10-90 %), ``settling_time_s`` (2 %),
        ``peak``, ``peak_time_s`` (s), ``steady_state`` (1 for a loop with an integrator).
    """
    return _info(control.feedback(plant * controller, 1))


def step_metrics(result: Any) -> dict[str, dict[str, float]] | None:
    """A tuned joint's step metrics, continuous and sampled; ``None`` without a model.

    Parameters
    ----------
    result : frfid.tune.evaluate.TuneResult

    Returns
    -------
    dict or None
        ``{"continuous": {...}, "sampled": {...}}`` (keys as :data:`STEP_KEYS`); the
        sampled loop is the model with a zero-order hold at ``1/controller_d.dt`` and
        C(z).
    """
    model = result.plant.model
    if model is None:
        return None
    out = {"continuous": closed_loop_step(model, result.controller)}
    dt = result.controller_d.dt
    if dt:
        try:
            Pd = control.sample_system(model, dt, method="zoh")
            out["sampled"] = closed_loop_step(Pd, result.controller_d)
        except (ValueError, np.linalg.LinAlgError):  # e.g. a delay model that will not sample
            pass
    return out


def step_line(step: dict[str, dict[str, float]]) -> str:
    """One line of text: ``step (model): overshoot 31 %, rise 0.05 s, settling 0.4 s; ...``.

    Examples
    --------
    >>> step_line({"continuous": {"overshoot_pct": 31.2, "rise_time_s": 0.052,
    ...                           "settling_time_s": 0.41}})
    'step on the model, continuous C: overshoot 31.2 %, rise 0.052 s, settling 0.41 s (2 %)'
    """
    names = {"continuous": "continuous C", "sampled": "sampled C(z) with ZOH"}
    parts = [
        f"{names.get(key, key)}: overshoot {m['overshoot_pct']:.1f} %, rise "
        f"{m['rise_time_s']:.3g} s, settling {m['settling_time_s']:.3g} s"
        for key, m in step.items()
    ]
    return "step on the model, " + "; ".join(parts) + " (2 %)"


def step_curves(
    model: control.TransferFunction,
    controller: control.TransferFunction,
    controller_d: control.TransferFunction | None = None,
    t_end_s: float | None = None,
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The closed-loop set-point step responses to draw (time s, output 1).

    Parameters
    ----------
    model, controller : control.TransferFunction
        Continuous plant (rad/(N m)) and C(s) (N m/rad).
    controller_d : control.TransferFunction, optional
        C(z); adds the sampled loop (model with a zero-order hold at its ``dt``).
    t_end_s : float, optional
        Length, s (default: 10 time constants of the slowest closed-loop pole, capped).

    Returns
    -------
    dict
        ``{"continuous": (t, y)}`` and, with ``controller_d``, ``"sampled": (t, y)``.
    """
    T = control.feedback(model * controller, 1)
    t_end = t_end_s if t_end_s is not None else min(_horizon_s(T), 5.0)
    out = {}
    resp = control.step_response(T, np.linspace(0.0, t_end, 1500))
    out["continuous"] = (np.asarray(resp.time), np.squeeze(resp.outputs))
    if controller_d is not None and controller_d.dt:
        try:
            Pd = control.sample_system(model, controller_d.dt, method="zoh")
            Td = control.feedback(Pd * controller_d, 1)
            resp = control.step_response(Td, np.arange(0.0, t_end, controller_d.dt))
            out["sampled"] = (np.asarray(resp.time), np.squeeze(resp.outputs))
        except (ValueError, np.linalg.LinAlgError):
            pass
    return out
