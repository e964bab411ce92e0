"""Bode plots of a fit: data with its standard-deviation band, the model, the residual."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from frfid.fit.result import FitResult

__all__ = ["plot_fit", "plot_file_fits"]


def plot_fit(
    result: FitResult,
    freq_hz: np.ndarray,
    H: np.ndarray,
    H_std: np.ndarray | None,
    path: str | Path,
    units: str | None = None,
) -> Path:
    """Write one PNG: magnitude and phase of data and model, and the residual magnitude.

    Lines above the highest usable one (``result.valid_hz``) are not drawn.

    Parameters
    ----------
    result : FitResult
    freq_hz : ndarray, shape (F,)
        All lines of the element (Hz), not only the fitted ones.
    H : ndarray, shape (F,), complex
    H_std : ndarray, shape (F,), optional
        Drawn as a shaded band |H| +- H_std and, in the residual panel, as the noise level.
    path : str or Path
        The PNG to write (its folder is created).
    units : str, optional
        Units of H for the magnitude axis label (the ``units`` attr of ``/frf/H``).

    Returns
    -------
    Path
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # the usable lines only: beyond them (noise floor, no coherence) the data mean nothing
    ok = np.isfinite(H) & (freq_hz <= max(result.valid_hz[1], result.band_hz[1]))
    f, Hd = freq_hz[ok], H[ok]
    std = None if H_std is None else np.asarray(H_std, dtype=float)[ok]
    model = result.frequency_response(f, data_delay=True)
    fig, (ax_m, ax_p, ax_r) = plt.subplots(3, 1, sharex=True, figsize=(8, 9))
    ax_m.loglog(f, np.abs(Hd), ".", ms=2, color="0.35", label="data")
    if std is not None:
        lo = np.maximum(np.abs(Hd) - std, np.abs(Hd) * 1e-3)
        ax_m.fill_between(f, lo, np.abs(Hd) + std, color="0.7", alpha=0.5, lw=0,
                          label="data +- H_std")
    ax_m.loglog(f, np.abs(model), "C0", lw=1.5, label=f"fit {result.structure.order}")
    ax_p.semilogx(f, np.degrees(np.unwrap(np.angle(Hd))), ".", ms=2, color="0.35")
    ax_p.semilogx(f, np.degrees(np.unwrap(np.angle(model))), "C0", lw=1.5)
    ax_r.loglog(f, np.abs(Hd - model), "C3", lw=1, label="|H - fit|")
    if std is not None:
        ax_r.loglog(f, std, "0.5", lw=1, label="H_std")
    lo_hz, hi_hz = result.band_hz
    for ax in (ax_m, ax_p, ax_r):
        ax.axvspan(max(lo_hz, f[0]), hi_hz, color="C2", alpha=0.08)
        ax.grid(True, which="both", alpha=0.3)
    q = result.quality
    chi = "" if q.chi2 is None else f", chi2 {q.chi2:.2f} ({q.verdict})"
    ax_m.set_title(f"{result.name}: {result.structure.form}\nband {lo_hz:.3g}-{hi_hz:.3g} Hz"
                   f" (shaded), ARE {q.are:.2%}, MRE {q.mre:.2%}{chi}", fontsize=9)
    ax_m.set_ylabel(f"|H| ({units})" if units else "|H|")
    ax_p.set_ylabel("phase (deg)")
    ax_r.set_ylabel(f"residual magnitude ({units})" if units else "residual magnitude")
    ax_r.set_xlabel("frequency (Hz)")
    ax_m.legend(fontsize=8)
    ax_r.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_file_fits(fits, frf, folder: str | Path) -> list[Path]:
    """One PNG per fitted element, ``<folder>/<name>.png`` (``joint1.png``, ``element12.png``).

    Parameters
    ----------
    fits : FileFit
    frf : FRF
        The FRF the fits came from.
    folder : str or Path
    """
    from frfid.fileformat import read_frf_units

    folder = Path(folder)
    units = read_frf_units(fits.path)
    paths = []
    for res in fits.results:
        i, j = res.element
        std = None if frf.H_std is None else frf.H_std[i, j, :]
        paths.append(plot_fit(res, frf.freq_hz, frf.H[i, j, :], std, folder / f"{res.name}.png",
                              units))
    return paths
