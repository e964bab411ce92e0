"""The numeric core of ``frfid shape``: chain + measured FRF -> every view and the margins.

:func:`update` is a pure function (no widgets, no file access): given a controller
:class:`~frfid.tune.chain.Chain` and a joint's :class:`ShapePlant`, it returns a
:class:`ShapeView` with the data of every plot of the page (open-loop Bode of the
measured FRF with its +-2 sigma band and the model, controller Bode, Nyquist with the
Ms circle, Nichols, S and T, the closed-loop step on the model) and the margins table,
which names what changed against the previous view. The web page only draws what it
returns, so the numbers on the page are frfid.tune's: margins on the FRF lines from
:func:`~frfid.tune.margins.margins_from_frf` (stability by Nyquist count), on the model
from :func:`~frfid.tune.margins.margins_from_model` (stability from the closed-loop
poles).

Units: frequencies in Hz, phases in deg, magnitudes in dB, time in s.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import control
import numpy as np
from scipy.linalg import expm
from scipy.signal import tf2ss

from frfid.errors import FrfidError
from frfid.tune.chain import Chain
from frfid.tune.margins import (
    LoopMargins,
    count_integrators,
    margins_from_frf,
    margins_from_model,
    model_grid,
    tf_response,
)

__all__ = [
    "MS_REFERENCE_DB",
    "ShapePlant",
    "ShapeView",
    "margin_rows",
    "step_metrics",
    "update",
]

MS_REFERENCE_DB = 6.0
_MODEL_POINTS = 600
_STEP_POINTS = 600


@dataclass(frozen=True)
class ShapePlant:
    """One joint's measured plant as the page shows it.

    Attributes
    ----------
    name : str
        ``"joint<k>"``.
    freq_hz : ndarray, shape (F,)
        Every line with a finite, non-zero H, Hz (low-coherence ones included, greyed).
    h : ndarray, shape (F,), complex
        Measured H(j 2 pi f), rad/(N m).
    h_std : ndarray, shape (F,), or None
        Standard deviation of the complex estimate per line (same units as h).
    coherence : ndarray, shape (F,), or None
    model : control.TransferFunction or None
        The fitted model H(s).
    n_integrators : int
        Plant poles at s = 0 (the controller's are counted from the chain).
    n_unstable : int
        Open-loop RHP poles of the plant.
    min_coherence : float
        Lines below it are greyed and left out of the FRF margins.
    fit_band_hz : (float, float) or None
        Band where the model was fitted, Hz (the automatic design's crossover check).
    """

    name: str
    freq_hz: np.ndarray
    h: np.ndarray
    h_std: np.ndarray | None = None
    coherence: np.ndarray | None = None
    model: control.TransferFunction | None = None
    n_integrators: int = 1
    n_unstable: int = 0
    min_coherence: float = 0.8
    fit_band_hz: tuple[float, float] | None = None

    @property
    def good(self) -> np.ndarray:
        """Mask of the lines used for the FRF margins (coherence >= min_coherence)."""
        if self.coherence is None:
            return np.ones(self.freq_hz.size, dtype=bool)
        return np.nan_to_num(self.coherence, nan=0.0) >= self.min_coherence


@dataclass
class ShapeView:
    """Everything the page draws for one chain (arrays in Hz, deg, dB, s).

    Attributes
    ----------
    freq_hz : ndarray (F,)
        FRF lines.
    good : ndarray (F,) of bool
        Coherent lines (the others are greyed).
    L_db, L_phase_deg : ndarray (F,)
        Open loop H C on the lines (phase unwrapped from the lowest coherent line).
    L_lo_db, L_hi_db : ndarray (F,)
        |C| (|H| -+ 2 sigma): the +-2 sigma band (NaN without H_std).
    model_freq_hz : ndarray (M,)
        Log grid over the FRF's range, for the model curves and the controller.
    Lm_db, Lm_phase_deg : ndarray (M,) or None
        Open loop on the model.
    C_db, C_phase_deg : ndarray (M,)
        The controller.
    nyquist_re, nyquist_im : ndarray (F,)
        L on the lines; ``nyquist_model_re/_im`` the model (M,) or None.
    ms_circle_re, ms_circle_im : ndarray (K,)
        The circle |1 + L| = 1/Ms of the FRF's peak |S| (L outside it).
    ms_ref_re, ms_ref_im : ndarray (K,)
        The reference circle Ms = 6 dB.
    S_db, T_db : ndarray (F,)
        Sensitivity and complementary sensitivity on the lines; ``Sm_db, Tm_db`` on the
        model (M,) or None.
    step_t, step_y : ndarray or None
        Closed-loop step on the model (T = L/(1+L)); None without a model.
    step : dict
        ``overshoot_pct``, ``settling_s`` (2 %), ``final`` (None when unstable).
    margins_frf, margins_model : LoopMargins or None
    rows : list of dict
        The margins table: ``label``, ``key``, ``frf``, ``model`` (strings), ``changed``.
    changed : list of str
        What changed against the previous view, e.g. ``"PM on FRF 45.0 -> 41.2 deg"``.
    stable_model, stable_frf : bool or None
    """

    freq_hz: np.ndarray
    good: np.ndarray
    L_db: np.ndarray
    L_phase_deg: np.ndarray
    L_lo_db: np.ndarray
    L_hi_db: np.ndarray
    model_freq_hz: np.ndarray
    Lm_db: np.ndarray | None
    Lm_phase_deg: np.ndarray | None
    C_db: np.ndarray
    C_phase_deg: np.ndarray
    nyquist_re: np.ndarray
    nyquist_im: np.ndarray
    nyquist_model_re: np.ndarray | None
    nyquist_model_im: np.ndarray | None
    ms_circle_re: np.ndarray
    ms_circle_im: np.ndarray
    ms_ref_re: np.ndarray
    ms_ref_im: np.ndarray
    S_db: np.ndarray
    T_db: np.ndarray
    Sm_db: np.ndarray | None
    Tm_db: np.ndarray | None
    step_t: np.ndarray | None
    step_y: np.ndarray | None
    step: dict
    margins_frf: LoopMargins | None
    margins_model: LoopMargins | None
    rows: list[dict] = field(default_factory=list)
    changed: list[str] = field(default_factory=list)
    stable_model: bool | None = None
    stable_frf: bool | None = None

    @property
    def stable(self) -> bool:
        """True when neither the model nor the FRF says unstable or undecided."""
        return self.stable_model is not False and self.stable_frf is True


def _db(x: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return 20 * np.log10(np.abs(x))


def _unwrap_deg(x: np.ndarray, anchor: int) -> np.ndarray:
    """Unwrapped phase in deg, shifted by whole turns so the value at ``anchor`` lies in
    (-360, 0]."""
    ph = np.degrees(np.unwrap(np.angle(x)))
    return ph - 360.0 * np.ceil(ph[anchor] / 360.0)


def _circle(center: complex, radius: float, n: int = 181) -> tuple[np.ndarray, np.ndarray]:
    t = np.linspace(0, 2 * np.pi, n)
    return center.real + radius * np.cos(t), center.imag + radius * np.sin(t)


def step_metrics(
    t: np.ndarray, y: np.ndarray, band: float = 0.02, final: float | None = None
) -> dict:
    """Overshoot (%) and settling time (s, within ``band`` of the final value) of a step.

    ``final`` is the steady-state value (the closed loop's DC gain); default the last
    sample's. A response that has not settled near it (or grows) gives None for both.

    Examples
    --------
    >>> t = np.linspace(0, 10, 1001)
    >>> m = step_metrics(t, 1 - np.exp(-t))
    >>> round(m["overshoot_pct"], 6), round(m["settling_s"], 1)
    (0.0, 3.9)
    """
    y = np.asarray(y, dtype=float)
    final = float(y[-1]) if final is None else float(final)
    tail = y[int(0.9 * y.size):]
    if (not np.all(np.isfinite(y)) or final == 0 or not np.isfinite(final)
            or np.max(np.abs(tail - final)) > 2 * band * abs(final)):
        return {"overshoot_pct": None, "settling_s": None, "final": None}
    over = max(0.0, (float(np.max(y)) - final) / abs(final) * 100)
    outside = np.nonzero(np.abs(y - final) > band * abs(final))[0]
    settle = float(t[outside[-1] + 1]) if outside.size else 0.0
    return {"overshoot_pct": over, "settling_s": settle, "final": final}


def _fmt(v: float | None, fmt: str, none: str = "-") -> str:
    return none if v is None else format(v, fmt)


def _stable_text(m: LoopMargins | None) -> str:
    if m is None:
        return "-"
    if m.stable is None:
        return "undecided"
    if m.stable:
        return f"yes ({m.stability_method})"
    return f"NO: {m.unstable_closed_loop_poles} RHP ({m.stability_method})"


_ROWS = (
    ("crossover fc (Hz)", "fc", lambda m, fc: m.crossover_near(fc), ".3f", "Hz"),
    ("phase margin (deg)", "pm", lambda m, fc: m.phase_margin_deg, ".2f", "deg"),
    ("upper gain margin (dB)", "gm_up", lambda m, fc: m.gain_margin_upper_db, ".2f", "dB"),
    ("lower gain margin (dB)", "gm_lo", lambda m, fc: m.gain_margin_lower_db, ".2f", "dB"),
    ("peak |S| (dB)", "ms", lambda m, fc: m.peak_sensitivity_db, ".2f", "dB"),
    ("closed-loop bandwidth (Hz)", "bw", lambda m, fc: m.closed_loop_bandwidth_hz, ".3f", "Hz"),
)


def margin_rows(
    frf: LoopMargins | None,
    model: LoopMargins | None,
    previous: ShapeView | None = None,
    fc_hz: float = 4.0,
) -> tuple[list[dict], list[str]]:
    """The margins table and the list of what changed against ``previous``.

    Returns
    -------
    rows : list of dict
        ``{"label", "key", "frf", "model", "frf_value", "model_value", "changed"}``;
        values as float or None, strings formatted for the page ("inf" for a gain
        margin without a crossing).
    changed : list of str
    """
    rows, changed = [], []
    for label, key, get, fmt, unit in _ROWS:
        row = {"label": label, "key": key, "changed": False}
        for src, m in (("frf", frf), ("model", model)):
            v = None if m is None else get(m, fc_hz)
            v = None if v is None else float(v)
            row[f"{src}_value"] = v
            none = "inf" if key == "gm_up" and m is not None else "-"
            row[src] = _fmt(v, fmt, none)
            if previous is not None:
                old = next((r for r in previous.rows if r["key"] == key), None)
                ov = None if old is None else old[f"{src}_value"]
                if (ov is None) != (v is None) or (
                        v is not None and ov is not None and abs(v - ov) > 5e-3):
                    row["changed"] = True
                    where = "FRF" if src == "frf" else "model"
                    changed.append(f"{label.split(' (')[0]} on {where} "
                                   f"{_fmt(ov, fmt, none)} -> {_fmt(v, fmt, none)} {unit}")
        rows.append(row)
    row = {"label": "stable", "key": "stable", "changed": False,
           "frf": _stable_text(frf), "model": _stable_text(model),
           "frf_value": None if frf is None else frf.stable,
           "model_value": None if model is None else model.stable}
    if previous is not None:
        for src in ("frf", "model"):
            old = previous.rows[-1][f"{src}_value"] if previous.rows else None
            if old != row[f"{src}_value"]:
                row["changed"] = True
                changed.append(f"stability on {'FRF' if src == 'frf' else 'model'}: "
                               f"{previous.rows[-1][src]} -> {row[src]}")
    rows.append(row)
    return rows, changed


def _model_views(plant: ShapePlant, ctf: control.TransferFunction, fm: np.ndarray,
                 C_m: np.ndarray, rate_hz: float | None):
    if plant.model is None:
        return None, None, None
    loop = plant.model * ctf
    Lm = tf_response(plant.model, 2 * np.pi * fm) * C_m
    w = model_grid(loop, per_decade=200)
    if rate_hz is not None:
        w = w[w <= np.pi * rate_hz]
    mm = margins_from_model(loop, w)
    return loop, Lm, mm


def _zoh_step_states(Ad: np.ndarray, Bd: np.ndarray, n_steps: int) -> np.ndarray:
    """States x_k of x_{k+1} = Ad x_k + Bd, x_0 = 0, for k < n_steps, shape (n_steps, n).

    Blocked (about sqrt(n_steps) Python steps instead of n_steps): with P_i = Ad^i and
    Q_i = sum_{l<i} Ad^l Bd, x_{jm+i} = P_i x_{jm} + Q_i.
    """
    n = Ad.shape[0]
    m = max(1, int(np.ceil(np.sqrt(n_steps))))
    P = np.empty((m, n, n))
    Q = np.empty((m, n))
    P[0], Q[0] = np.eye(n), 0.0
    for i in range(1, m):
        P[i] = Ad @ P[i - 1]
        Q[i] = Ad @ Q[i - 1] + Bd
    Pm, Qm = Ad @ P[-1], Ad @ Q[-1] + Bd
    out = np.empty((m * int(np.ceil(n_steps / m)), n))
    x = np.zeros(n)
    for j in range(0, out.shape[0], m):
        out[j:j + m] = P @ x + Q
        x = Pm @ x + Qm
    return out[:n_steps]


def _step(loop: control.TransferFunction | None, fc_hz: float):
    """Step of T = L/(1+L) on the model, exact at the samples (zero-order hold of a step).

    Hand-written instead of :func:`control.step_response` (5x the CPU time: it rebuilds the
    state space and simulates generally); the state space is scipy's ``tf2ss`` and the
    exact discretisation one :func:`scipy.linalg.expm` of the augmented matrix.
    """
    empty = {"overshoot_pct": None, "settling_s": None, "final": None}
    if loop is None:
        return None, None, empty
    num = np.asarray(loop.num[0][0], dtype=float)
    den = np.asarray(loop.den[0][0], dtype=float)
    cl_den = np.polyadd(den, num)
    t = np.linspace(0, 4.0 / max(fc_hz, 1e-3), _STEP_POINTS)
    try:
        A, B, Cm, D = tf2ss(num, cl_den)
    except ValueError:
        return None, None, empty
    n = A.shape[0]
    dt = t[1] - t[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n:] = A * dt, B * dt
    E = expm(M)
    Ad, Bd = E[:n, :n], E[:n, n]
    with np.errstate(over="ignore", invalid="ignore"):
        xs = _zoh_step_states(Ad, Bd, t.size)
        y = xs @ Cm.ravel() + float(np.ravel(D)[0])
    y = np.where(np.abs(y) > 1e6, np.nan, y)
    dc = num[-1] / cl_den[-1] if cl_den[-1] != 0 else None
    return t, y, step_metrics(t, y, final=dc)


def update(
    chain: Chain,
    plant: ShapePlant,
    previous: ShapeView | None = None,
    rate_hz: float | None = 1000.0,
) -> ShapeView:
    """Every view and the margins of the loop ``plant x chain`` (pure function).

    Parameters
    ----------
    chain : Chain
        The controller (frequencies in Hz).
    plant : ShapePlant
    previous : ShapeView, optional
        The view before the edit: the table marks and lists what changed.
    rate_hz : float or None
        Controller sample rate: the model's crossings are searched below its Nyquist
        frequency (as ``frfid tune`` does); None searches the whole model grid.

    Returns
    -------
    ShapeView

    Raises
    ------
    FrfidError
        An empty chain, or fewer than 3 coherent lines.

    Examples
    --------
    >>> from frfid.tune.chain import Gain, Integrator, LeadLag, LowPass1
    >>> f = np.logspace(-1, 2.3, 2000)
    >>> s = 2j * np.pi * f
    >>> H = control.tf([10.0], [0.05, 1.0, 0.0])
    >>> p = ShapePlant("joint1", f, tf_response(H, 2 * np.pi * f), model=H)
    >>> c = Chain((Gain(2.6), LeadLag(2.4, 6.6), Integrator(0.8), LowPass1(20.0)))
    >>> v = update(c, p)
    >>> abs(v.margins_frf.phase_margin_deg - v.margins_model.phase_margin_deg) < 0.05
    True
    """
    if len(chain) == 0:
        raise FrfidError("controller: the chain is empty (add a gain at least)")
    f = plant.freq_hz
    good = plant.good
    if good.sum() < 3:
        raise FrfidError(f"{plant.name}: fewer than 3 lines with coherence >= "
                         f"{plant.min_coherence:g}")
    C_f = chain.freqresp(f)
    L = plant.h * C_f
    ctf = chain.tf()
    n_int = plant.n_integrators + count_integrators(ctf)
    fg, Lg = f[good], L[good]
    mf = margins_from_frf(fg, Lg, n_int, plant.n_unstable)
    fc = _nominal_fc(mf)

    first = int(np.argmax(good))
    L_db = _db(L)
    L_ph = _unwrap_deg(L, first)
    if plant.h_std is not None:
        absC = np.abs(C_f)
        sd = 2 * np.abs(plant.h_std)
        L_hi = _db(absC * (np.abs(plant.h) + sd))
        L_lo = _db(absC * np.maximum(np.abs(plant.h) - sd, 1e-300))
    else:
        L_hi = L_lo = np.full(f.size, np.nan)

    fm = np.logspace(np.log10(f[0]), np.log10(f[-1]), _MODEL_POINTS)
    C_m = chain.freqresp(fm)
    loop, Lm, mm = _model_views(plant, ctf, fm, C_m, rate_hz)

    with np.errstate(divide="ignore", invalid="ignore"):
        S = 1 / (1 + L)
        T = L / (1 + L)
        Sm = None if Lm is None else 1 / (1 + Lm)
        Tm = None if Lm is None else Lm / (1 + Lm)
    ms_lin = 10 ** (mf.peak_sensitivity_db / 20)
    cre, cim = _circle(-1 + 0j, 1 / ms_lin)
    rre, rim = _circle(-1 + 0j, 10 ** (-MS_REFERENCE_DB / 20))
    t, y, step = _step(loop, fc)
    rows, changed = margin_rows(mf, mm, previous, fc)
    return ShapeView(
        freq_hz=f, good=good, L_db=L_db, L_phase_deg=L_ph, L_lo_db=L_lo, L_hi_db=L_hi,
        model_freq_hz=fm,
        Lm_db=None if Lm is None else _db(Lm),
        Lm_phase_deg=None if Lm is None else _unwrap_deg(Lm, 0),
        C_db=_db(C_m), C_phase_deg=_unwrap_deg(C_m, 0),
        nyquist_re=L.real, nyquist_im=L.imag,
        nyquist_model_re=None if Lm is None else Lm.real,
        nyquist_model_im=None if Lm is None else Lm.imag,
        ms_circle_re=cre, ms_circle_im=cim, ms_ref_re=rre, ms_ref_im=rim,
        S_db=_db(S), T_db=_db(T),
        Sm_db=None if Sm is None else _db(Sm), Tm_db=None if Tm is None else _db(Tm),
        step_t=t, step_y=y, step=step,
        margins_frf=mf, margins_model=mm, rows=rows, changed=changed,
        stable_model=None if mm is None else mm.stable, stable_frf=mf.stable,
    )


def _nominal_fc(mf: LoopMargins) -> float:
    """The crossover the table reports: the lowest gain crossover on the FRF (Hz)."""
    if mf.crossovers_hz:
        return float(mf.crossovers_hz[0])
    return 1.0
