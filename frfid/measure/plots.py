"""Bode plots of a measured FRF matrix (PNG files, matplotlib Agg backend).

:func:`plot_frf` writes two figures into a folder:

- ``<prefix>bode.png``: an n_out x n_in grid, each cell magnitude over phase, with the
  PS/S route, the (S^-1 - 1)/C route where present, a +-1 standard deviation band around
  the PS/S magnitude and, optionally, a reference (e.g. the rig's true FRF);
- ``<prefix>coherence.png``: the coherence of every element on the same grid.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from frfid.errors import FrfidError
from frfid.frf import FRF

__all__ = ["plot_frf"]

_ROUTE_PS = "PS/S"
_ROUTE_SENS = "(1/S-1)/C"


def plot_frf(
    frf: FRF,
    out_dir: str | Path,
    *,
    title: str = "",
    prefix: str = "",
    reference: np.ndarray | None = None,
    labels: list[str] | None = None,
    input_labels: list[str] | None = None,
    band_hz: tuple[float, float] | None = None,
    units: str | None = None,
) -> list[Path]:
    """Write Bode and coherence plots of an FRF matrix as PNG.

    Parameters
    ----------
    frf : FRF
        ``freq_hz`` (F,) in Hz, ``H`` (n_out, n_in, F); ``H_sens``, ``H_std`` and
        ``coherence`` are drawn when present.
    out_dir : str or Path
        Folder for the PNG files (created if needed).
    title : str
        Figure title (e.g. the robot's name).
    prefix : str
        File-name prefix, e.g. ``"slave_"`` gives ``slave_bode.png``.
    reference : ndarray, shape (n_out, n_in, F), optional
        A reference FRF on the same lines (the true plant), drawn dashed.
    labels : list of str, optional
        Output channel names (default ``joint1`` ...); also the input names unless
        ``input_labels`` is given.
    input_labels : list of str, optional
        Input channel names.
    band_hz : (float, float), optional
        Plot only the lines in this band, Hz (e.g. the excited band: outside it the
        estimate is noise).
    units : str, optional
        Units of H for the magnitude axis label, e.g. ``"rad/(N m)"``.

    Returns
    -------
    list of Path
        The files written.

    Examples
    --------
    >>> import tempfile
    >>> f = np.linspace(1, 100, 50)
    >>> frf = FRF(f, (1 / (2j * np.pi * f))[None, None, :])
    >>> [p.name for p in plot_frf(frf, tempfile.mkdtemp())]
    ['bode.png', 'coherence.png']
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FrfidError(f"--plot {out}: cannot create the folder ({exc.strerror})") from None
    if band_hz is not None:
        keep = (frf.freq_hz >= band_hz[0]) & (frf.freq_hz <= band_hz[1])
        if keep.sum() < 2:
            raise FrfidError(f"plot: fewer than 2 FRF lines in the band {band_hz} Hz")
        frf = _restrict(frf, keep)
        reference = None if reference is None else reference[..., keep]
    n_out, n_in = frf.shape
    outs = labels or [f"joint{k + 1}" for k in range(n_out)]
    ins = input_labels or labels or [f"joint{k + 1}" for k in range(n_in)]
    files = [out / f"{prefix}bode.png", out / f"{prefix}coherence.png"]
    panels = [[f"{outs[i]} / {ins[j]}" for j in range(n_in)] for i in range(n_out)]

    fig = _bode_figure(plt, frf, reference, panels, title, units)
    fig.savefig(files[0], dpi=110)
    plt.close(fig)

    fig = _coherence_figure(plt, frf, panels, title)
    fig.savefig(files[1], dpi=110)
    plt.close(fig)
    return files


def _log_x(f: np.ndarray) -> bool:
    """Log frequency axis for wide bands; a band under 20:1 reads better linear."""
    return f[-1] / max(f[0], 1e-300) >= 20


def _bode_figure(plt, frf: FRF, reference, panels, title, units=None):  # noqa: ANN001, ANN202
    from matplotlib.ticker import NullLocator

    n_out, n_in = frf.shape
    f = frf.freq_hz
    xscale = "log" if _log_x(f) else "linear"
    # No constrained layout and no minor y ticks on the log magnitude: both multiply the
    # drawing time of a 3x3 grid (about 10x) for no visible gain.
    w, h = max(4.2 * n_in, 7.0), max(4.2 * n_out, 5.5)
    fig = plt.figure(figsize=(w, h))
    outer = fig.add_gridspec(n_out, n_in, left=0.6 / w + 0.03, right=0.98, bottom=0.45 / h,
                             top=1 - 0.6 / h, wspace=0.25, hspace=0.3)
    for i in range(n_out):
        for j in range(n_in):
            inner = outer[i, j].subgridspec(2, 1, height_ratios=(2, 1), hspace=0.05)
            ax_m = fig.add_subplot(inner[0])
            ax_p = fig.add_subplot(inner[1], sharex=ax_m)
            H = frf.H[i, j]
            mag = np.abs(H)
            if frf.H_std is not None:
                std = np.real(frf.H_std[i, j])
                lo = np.maximum(mag - std, mag * 1e-3)
                ax_m.fill_between(f, lo, mag + std, color="C0", alpha=0.25, lw=0, label="±1 std")
            ax_m.plot(f, mag, color="C0", lw=1.0, label=_ROUTE_PS)
            ax_p.plot(f, _phase_deg(H), color="C0", lw=1.0)
            if frf.H_sens is not None and np.any(frf.H_sens[i, j] != 0):
                ax_m.plot(f, np.abs(frf.H_sens[i, j]), color="C1", lw=0.8, label=_ROUTE_SENS)
                ax_p.plot(f, _phase_deg(frf.H_sens[i, j]), color="C1", lw=0.8)
            for key, color, name in (("H_std_noise", "C2", "noise std"),
                                     ("H_std_nonlinear", "C3", "nonlinear std")):
                if key in frf.extras:  # the multisine BLA's variance split
                    ax_m.plot(f, np.real(frf.extras[key][i, j]), color=color, lw=0.7,
                              label=name)
            if reference is not None:
                ax_m.plot(f, np.abs(reference[i, j]), "k--", lw=0.8, label="reference")
                ax_p.plot(f, _phase_deg(reference[i, j]), "k--", lw=0.8)
            ax_m.set_xscale(xscale)
            ax_m.set_yscale("log")
            ax_m.set_title(panels[i][j], fontsize=9)
            ax_m.yaxis.set_minor_locator(NullLocator())
            if xscale == "log":
                ax_m.xaxis.set_minor_locator(NullLocator())
            ax_m.grid(True, which="major", alpha=0.3)
            ax_p.grid(True, which="major", alpha=0.3)
            ax_m.tick_params(labelbottom=False, labelsize=7)
            ax_p.tick_params(labelsize=7)
            if j == 0:
                ax_m.set_ylabel(f"|H| ({units})" if units else "|H|", fontsize=8)
                ax_p.set_ylabel("phase (deg)", fontsize=8)
            if i == n_out - 1:
                ax_p.set_xlabel("frequency (Hz)", fontsize=8)
            if i == 0 and j == 0:
                ax_m.legend(fontsize=7, loc="best")
    if title:
        fig.suptitle(f"{title}: FRF (output / input)", fontsize=11)
    return fig


def _coherence_figure(plt, frf: FRF, panels, title):  # noqa: ANN001, ANN202
    n_out, n_in = frf.shape
    w, h = max(3.6 * n_in, 6.0), max(2.4 * n_out, 3.2)
    fig, axes = plt.subplots(n_out, n_in, figsize=(w, h), squeeze=False, sharex=True,
                             sharey=True)
    fig.subplots_adjust(left=0.6 / w + 0.03, right=0.98, bottom=0.45 / h + 0.03,
                        top=1 - 0.65 / h, wspace=0.15, hspace=0.35)
    xscale = "log" if _log_x(frf.freq_hz) else "linear"
    for i in range(n_out):
        for j in range(n_in):
            ax = axes[i, j]
            if frf.coherence is not None:
                ax.plot(frf.freq_hz, np.real(frf.coherence[i, j]), color="C2", lw=0.8)
            else:
                ax.text(0.5, 0.5, "no coherence", ha="center", transform=ax.transAxes)
            ax.set_xscale(xscale)
            ax.set_ylim(-0.02, 1.02)
            ax.grid(True, which="major", alpha=0.3)
            ax.set_title(panels[i][j], fontsize=9)
            ax.tick_params(labelsize=7)
            if i == n_out - 1:
                ax.set_xlabel("frequency (Hz)", fontsize=8)
            if j == 0:
                ax.set_ylabel("coherence", fontsize=8)
    if title:
        fig.suptitle(f"{title}: coherence", fontsize=11)
    return fig


def _restrict(frf: FRF, keep: np.ndarray) -> FRF:
    def pick(a: np.ndarray | None) -> np.ndarray | None:
        return None if a is None else a[..., keep]

    return FRF(frf.freq_hz[keep], frf.H[..., keep], H_sens=pick(frf.H_sens), S=pick(frf.S),
               PS=pick(frf.PS), coherence=pick(frf.coherence), H_std=pick(frf.H_std),
               extras={k: v[..., keep] for k, v in frf.extras.items()})


def _phase_deg(H: np.ndarray) -> np.ndarray:
    return np.degrees(np.unwrap(np.angle(H)))
