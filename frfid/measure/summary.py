"""Per-joint summary of a measured FRF: band, coherence, route agreement, slopes, warnings.

For input joint j the figures use the diagonal element H[j, j] over the *coherent band*:
the lines where ``coherence[j, j] >= coherence_min`` (and inside ``band_hz`` if given).

- ``band_hz``: [lowest, highest] coherent line, Hz;
- ``median_coherence``: median of ``coherence[j, j]`` over ``band_hz`` (the excitation band
  if given, else every line);
- ``route_agreement``: median over the coherent band of ``|H - H_sens| / |H|`` (None
  without H_sens);
- ``coupling``: ``max_{i != j}`` of the median of ``|H[i, j]| / |H[i, i]|`` over the lines
  of the coherent band where H[i, j] itself is well determined (``H_std[i, j] < 0.2
  |H[i, j]|``, or without H_std ``coherence[i, j] >= coherence_min``; elsewhere the small
  cross term is buried in noise and the ratio biased up): the relative size of the
  cross-coupling (the input coupling M[i, j] for the rig); None if no such line;
- ``slope_low``, ``slope_high``: least-squares slope of ``log10 |H[j, j]|`` against
  ``log10 f`` over the lowest and the highest ``slope_span`` (a factor, default 3: half a
  decade) of the coherent band, in decades of magnitude per decade (-1: integrator,
  -2: double integrator);
- ``warnings``: route disagreement above ``agreement_tol`` (default 3 %), low coherence,
  no coherent line.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from frfid.frf import FRF

__all__ = ["AGREEMENT_TOL", "summarize"]

AGREEMENT_TOL = 0.03  # "a few percent": median relative route difference that warns


def summarize(
    frf: FRF,
    coherence_min: float = 0.9,
    *,
    agreement_tol: float = AGREEMENT_TOL,
    band_hz: tuple[float, float] | None = None,
    slope_span: float = 3.0,
    names: Sequence[str] | None = None,
) -> list[dict[str, Any]]:
    """Summarise an FRF per input joint (JSON-serialisable: floats, None, lists).

    Parameters
    ----------
    frf : FRF
        Square (n x n) FRF with ``coherence``; ``H_sens`` optional.
    coherence_min : float
        Lines with coherence at least this are the coherent band.
    agreement_tol : float
        Warn when the median relative route difference exceeds this.
    band_hz : (float, float), optional
        The excitation band, Hz: restricts the coherent band and the median coherence.
    slope_span : float
        Frequency factor (> 1) at each end of the coherent band used for the slopes.
    names : sequence of str, optional
        Joint names, reported as ``name``.

    Returns
    -------
    list of dict
        One per joint j (``joint`` is 1-based) with keys ``joint``, ``name``, ``band_hz``,
        ``n_lines``, ``median_coherence``, ``route_agreement``, ``coupling``,
        ``slope_low``, ``slope_high``, ``warnings`` (see the module docstring).

    Examples
    --------
    >>> f = np.logspace(-1, 2, 200)
    >>> H = (1 / (2j * np.pi * f))[None, None, :]
    >>> row = summarize(FRF(f, H, H_sens=H, coherence=np.ones((1, 1, 200))))[0]
    >>> round(row["slope_low"], 6), row["route_agreement"], row["warnings"]
    (-1.0, 0.0, [])
    """
    n_out, n_in = frf.shape
    f = frf.freq_hz
    in_band = np.ones(f.size, bool) if band_hz is None else (f >= band_hz[0]) & (f <= band_hz[1])
    rows = []
    for j in range(n_in):
        warnings: list[str] = []
        label = names[j] if names is not None and j < len(names) else f"joint {j + 1}"
        coh = frf.coherence[j, j] if frf.coherence is not None and j < n_out else None
        if coh is None:
            good = in_band.copy()
            med_coh = None
        else:
            good = in_band & (coh >= coherence_min)
            med_coh = _median(coh[in_band])
        row: dict[str, Any] = {
            "joint": j + 1,
            "name": label,
            "band_hz": None,
            "n_lines": int(good.sum()),
            "median_coherence": med_coh,
            "route_agreement": None,
            "coupling": None,
            "slope_low": None,
            "slope_high": None,
            "warnings": warnings,
        }
        if med_coh is not None and med_coh < coherence_min:
            warnings.append(
                f"{label}: median coherence {med_coh:.3f} below {coherence_min:g}"
            )
        if not good.any() or j >= n_out:
            warnings.append(f"{label}: no line with coherence >= {coherence_min:g}")
            rows.append(row)
            continue
        fg = f[good]
        h = frf.H[j, j, good]
        row["band_hz"] = [float(fg[0]), float(fg[-1])]
        if frf.H_sens is not None:
            rel = np.abs(frf.H[j, j, good] - frf.H_sens[j, j, good]) / np.abs(h)
            row["route_agreement"] = _median(rel)
            if row["route_agreement"] > agreement_tol:
                pct = 100 * row["route_agreement"]
                warnings.append(
                    f"{label}: routes PS/S and (1/S-1)/C differ by {pct:.1f} % (median over "
                    f"the coherent band; more than {100 * agreement_tol:g} %)"
                )
        cross = [_coupling(frf, i, j, good, coherence_min) for i in range(min(n_out, n_in))]
        cross = [c for i, c in enumerate(cross) if i != j and c is not None]
        row["coupling"] = max(cross) if cross else None
        row["slope_low"] = _slope(fg, h, fg <= fg[0] * slope_span)
        row["slope_high"] = _slope(fg, h, fg >= fg[-1] / slope_span)
        rows.append(row)
    return rows


def _coupling(frf: FRF, i: int, j: int, good: np.ndarray, coherence_min: float) -> float | None:
    """Median |H_ij| / |H_ii| over lines where H_ij itself is well determined.

    Well determined: H_std[i, j] < 0.2 |H[i, j]| if H_std is known, else coherence[i, j]
    >= coherence_min. Elsewhere the small cross term is buried in noise and |H_ij| biased up.
    """
    sel = good.copy()
    if frf.H_std is not None:
        sel &= frf.H_std[i, j] < 0.2 * np.abs(frf.H[i, j])
    elif frf.coherence is not None:
        sel &= frf.coherence[i, j] >= coherence_min
    if not sel.any():
        return None
    return _median(np.abs(frf.H[i, j, sel]) / np.abs(frf.H[i, i, sel]))


def _median(x: np.ndarray) -> float | None:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return float(np.median(x)) if x.size else None


def _slope(f: np.ndarray, h: np.ndarray, sel: np.ndarray) -> float | None:
    if sel.sum() < 2 or f[sel][-1] <= f[sel][0]:
        return None
    p = np.polyfit(np.log10(f[sel]), np.log10(np.abs(h[sel])), 1)
    return float(p[0])
