"""Plots of a tuned joint: open-loop Bode with margins, |S| and |T|, Nyquist, step response."""

from __future__ import annotations

from pathlib import Path

import control
import numpy as np

from frfid.tune.evaluate import TuneResult
from frfid.tune.margins import LoopMargins, tf_response

__all__ = ["plot_tune"]


def _grid_hz(r: TuneResult) -> np.ndarray:
    fc = r.design.spec.bandwidth_hz
    lo, hi = fc / 100, fc * 100
    if r.plant.has_frf:
        lo, hi = min(lo, r.plant.freq_hz[0]), max(hi, r.plant.freq_hz[-1])
    return np.logspace(np.log10(lo), np.log10(hi), 2000)


def _mark_margins(ax_m, ax_p, m: LoopMargins, color: str, ha: str = "left") -> None:
    # ha: the model's labels go left of their arrows and the FRF's right, so that the two
    # (usually close) values do not print over each other
    pad = " " if ha == "left" else ""
    tail = "" if ha == "left" else " "
    for fc, pm in zip(m.crossovers_hz, m.phase_margins_deg, strict=True):
        ax_m.plot(fc, 0, "o", color=color, ms=5)
        ax_p.annotate("", xy=(fc, -180 + pm), xytext=(fc, -180),
                      arrowprops={"arrowstyle": "<->", "color": color})
        ax_p.text(fc, -180 + pm / 2, f"{pad}PM {pm:.1f}{tail}", color=color, fontsize=7,
                  va="center", ha=ha)
    for fp, gm in zip(m.phase_crossovers_hz, m.gain_margins_db, strict=True):
        ax_p.plot(fp, -180, "s", color=color, ms=4)
        ax_m.annotate("", xy=(fp, -gm), xytext=(fp, 0),
                      arrowprops={"arrowstyle": "<->", "color": color})
        ax_m.text(fp, -gm / 2, f"{pad}GM {gm:.1f}{tail}", color=color, fontsize=7,
                  va="center", ha=ha)


def plot_tune(result: TuneResult, path: str | Path) -> Path:
    """Write one PNG per joint: the loop on the model and on the FRF.

    Panels: open-loop Bode magnitude (dB) and phase (deg) of L = H C with the crossovers,
    phase margins and gain margins marked; |S| and |T| (dB) with the peak sensitivity;
    Nyquist of L with the -1 point and the circle of radius 1/peak|S| around it (L must
    stay outside); the closed-loop step response (model only: T = L/(1+L) with the
    continuous C, and the sampled loop with the zero-order hold and C(z)).

    Parameters
    ----------
    result : TuneResult
    path : str or Path
        The PNG to write (its folder is created).

    Returns
    -------
    Path
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    r = result
    fig = plt.figure(figsize=(15, 8.5), layout="constrained")
    gs = fig.add_gridspec(2, 3)
    ax_m = fig.add_subplot(gs[0, 0])
    ax_p = fig.add_subplot(gs[1, 0], sharex=ax_m)
    ax_s = fig.add_subplot(gs[0, 1])
    ax_t = fig.add_subplot(gs[1, 1])
    ax_n = fig.add_subplot(gs[:, 2])

    curves = []
    if r.plant.model is not None:
        f = _grid_hz(r)
        L = tf_response(r.plant.model, 2 * np.pi * f) * r.design.chain.freqresp(f)
        curves.append(("model", f, L, "C0", "-", r.margins_model))
    if r.plant.has_frf:
        f = r.plant.freq_hz
        L = r.plant.frf * r.design.chain.freqresp(f)
        curves.append(("FRF", f, L, "C1", ".", r.margins_frf))

    for label, f, L, color, style, m in curves:
        kw = {"ms": 2} if style == "." else {"lw": 1.4}
        ax_m.semilogx(f, 20 * np.log10(np.abs(L)), style, color=color, label=f"L on {label}", **kw)
        ph = np.degrees(np.unwrap(np.angle(L)))
        lo_ph = ph[0]
        m_int = r.plant.plant_integrators() + 1
        ph = ph - 360 * np.round((lo_ph + 90 * m_int) / 360)
        ax_p.semilogx(f, ph, style, color=color, **kw)
        S = 1 / (1 + L)
        T = L / (1 + L)
        ax_s.semilogx(f, 20 * np.log10(np.abs(S)), style, color=color, label=f"|S| {label}", **kw)
        t_style = "." if style == "." else "--"
        ax_s.semilogx(f, 20 * np.log10(np.abs(T)), t_style, color=color, alpha=0.5,
                      label=f"|T| {label}", **kw)
        if m is not None:
            _mark_margins(ax_m, ax_p, m, color, "right" if label == "model" else "left")
            ax_s.plot(m.peak_sensitivity_hz, m.peak_sensitivity_db, "v", color=color, ms=6)
            ax_s.text(m.peak_sensitivity_hz, m.peak_sensitivity_db,
                      f"  peak|S| {label} {m.peak_sensitivity_db:.2f} dB", color=color,
                      fontsize=7, va="bottom" if label == "model" else "top")
            ax_n.add_patch(plt.Circle((-1, 0), 10 ** (-m.peak_sensitivity_db / 20), fill=False,
                                      ls="--", color=color, lw=1))
        ax_n.plot(L.real, L.imag, style, color=color, label=f"L on {label}", **kw)
        ax_n.plot(L.real, -L.imag, style, color=color, alpha=0.3, **kw)

    fc = r.design.spec.bandwidth_hz
    ax_m.axhline(0, color="0.5", lw=0.8)
    ax_m.axvline(fc, color="0.6", lw=0.8, ls=":")
    ax_m.set_ylabel("|L| (dB)")
    ax_m.set_ylim(-80, 80)
    ax_m.legend(fontsize=8)
    ax_m.set_title(f"{r.plant.name}: open loop L = H C (designed on {r.design.designed_on})")
    ax_p.axhline(-180, color="0.5", lw=0.8)
    ax_p.set_ylabel("arg L (deg)")
    ax_p.set_xlabel("frequency (Hz)")
    ax_p.set_ylim(-360, 0)
    ax_s.axhline(0, color="0.5", lw=0.8)
    ax_s.axhline(-3.0103, color="0.7", lw=0.6, ls=":")
    ax_s.set_ylim(-60, 15)
    ax_s.set_xlabel("frequency (Hz)")
    ax_s.set_ylabel("dB")
    ax_s.set_title("sensitivity S = 1/(1+L), complementary T = L/(1+L)")
    ax_s.legend(fontsize=7)

    if r.plant.model is not None:
        T = control.feedback(r.plant.model * r.controller, 1)
        t_end = 3.0 / fc
        resp = control.step_response(T, np.linspace(0, t_end, 1500))
        ax_t.plot(resp.time, np.squeeze(resp.outputs), "C0", label="model, continuous C")
        dt = r.controller_d.dt
        Td = control.feedback(control.sample_system(r.plant.model, dt, method="zoh")
                              * r.controller_d, 1)
        resp_d = control.step_response(Td, np.arange(0, t_end, dt))
        ax_t.step(resp_d.time, np.squeeze(resp_d.outputs), "C2", where="post", lw=0.9,
                  label=f"model with ZOH, C(z) at {1 / dt:g} Hz")
        ax_t.axhline(1, color="0.5", lw=0.8)
        ax_t.legend(fontsize=8)
    else:
        ax_t.text(0.5, 0.5, "no fitted model: the step response needs one", ha="center",
                  transform=ax_t.transAxes)
    ax_t.set_xlabel("time (s)")
    ax_t.set_ylabel("joint angle / set point")
    ax_t.set_title("closed-loop step response")

    ax_n.plot(-1, 0, "r+", ms=12, mew=2)
    ax_n.set_xlim(-3, 1.5)
    ax_n.set_ylim(-2.5, 2.5)
    ax_n.set_aspect("equal")
    ax_n.axhline(0, color="0.7", lw=0.6)
    ax_n.axvline(0, color="0.7", lw=0.6)
    ax_n.set_xlabel("Re L")
    ax_n.set_ylabel("Im L")
    ax_n.set_title("Nyquist (dashed circle: radius 1/peak|S| around -1)")
    ax_n.legend(fontsize=8, loc="lower right")
    for ax in (ax_m, ax_p, ax_s, ax_t, ax_n):
        ax.grid(True, which="both", alpha=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
