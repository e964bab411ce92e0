"""Local polynomial (LPM) and local rational (LRM) FRF estimation, closed loop, MIMO.

Both work on the DFT of the **whole** record, ``X(k) = sum_n x[n] exp(-j 2 pi k n / N) /
sqrt(N)``. For a linear system the DFT of any finite record obeys exactly

    Z(k) = G(k) D(k) + T(k) + V(k),

G the FRF from the excitation d to a recorded channel z (an input u or an output y),
T(k) the transient (leakage) term, a smooth function of frequency set by the initial and
final state of the record, and V the noise. Around each line k the method models G and T
on the ``2 n + 1`` lines ``k - n .. k + n`` (``r = -n .. n``, n the half-width) and
solves a small least-squares problem:

- **LPM** (Pintelon, Schoukens, Vandersteen, Barbe, IEEE TIM 59(5), 2010, parts I/II):
  ``G(k + r) = sum_{s=0..R} g_s r^s``, ``T(k + r) = sum_{s=0..R} t_s r^s``; 2(R + 1)
  unknowns, ``G(k) = g_0``. The leakage error falls as ``(B_LPM / B_3dB)^(R + 2)``.
  All channels of one experiment share the regressor (they share d).
- **LRM** (McKelvey and Guerin, SYSID 2012): ``G = B/A``, ``T = C/A`` with polynomials
  ``B`` (degree ``R``), ``C`` (degree ``R``) and ``A = 1 + sum_{s=1..Ra} a_s r^s``,
  solved linearly from ``A Z = B D + C + A V`` (one denominator per channel); ``G(k) =
  b_0``. Resonances sharper than the local band are modelled, not smoothed over.

**LPM half-width per line** (the default, ``half_width=None``). A local polynomial of
degree R is unbiased only as long as G is locally polynomial over the window, and its
variance falls as 1/(2n + 1): a smooth, noise-limited FRF wants a wide window, a lightly
damped mode a narrow one. LPM fits the nested windows ``ADAPTIVE_HALF_WIDTHS`` (4 .. 64
lines each side) and keeps, per experiment and line, the widest whose estimate agrees on
every channel with every narrower one within ``ADAPTIVE_KAPPA`` (2.5) of that one's
standard deviation (Lepski's method for choosing a local bandwidth, O. V. Lepski, Theory
Probab. Appl. 36(4), 1991; Goldenshluger and Nemirovski, Math. Methods Statist. 6, 1997).
A given ``half_width`` fixes the window.

The closed-loop FRF uses d as the reference, as the Welch estimator does: per experiment
the local fit gives column j of ``S = u/d`` and ``PS = y/d``, then ``H = PS S^-1`` and
``H_sens = C^-1 (S^-1 - I)``.

**H_std.** The LS residuals give the noise covariance across channels,
``Sigma = E^H E / q`` with ``q = 2 n + 1 - p`` degrees of freedom (p unknowns per
channel; for LRM the equation error is divided by A, the noise's own weighting). The
error of the line estimate is ``delta G_c = sum_r g_c(r) V_c(k + r)``, g_c the first row
of the LS solution operator (times A for LRM), so ``E[delta G_c delta G_c'^*] = Sigma_cc'
sum_r g_c(r) g_c'(r)^*``. H_std then follows as for Welch: with ``w_i = [-H_i:, e_i]``
over (u, y), ``var(H_ij) = sum_k w_i^T Q_k w_i^* |S^-1[k, j]|^2``. It includes the noise
fed back through the loop and the stochastic part of nonlinear distortion.

**Coherence** (local): ``|G|^2 P_D / (|G|^2 P_D + Sigma_cc)``, ``P_D`` the mean of
``|D|^2`` over the window: the fraction of the channel's transient-free power that the
excitation explains, as Welch's ``|G_yd|^2 / (G_dd G_yy)``.

**Implementation.** The windows of all lines are gathered at once (``k + r`` index
arrays), the regressors built for a block of lines and solved on the stacked normal
equations (p x p per line and channel); blocks of at most ``BLOCK_LINES`` lines bound the
memory. LPM with numba: compiled kernels (:mod:`frfid.measure.local_kernel`: sliding
window moments per candidate window, then Lepski's choice and the closed-loop assembly
per line), on pieces of ``KERNEL_LINES`` lines in ``FRFID_FFT_WORKERS`` threads; LRM
with numba: a per-line kernel (the same QR, the D and transient columns orthogonalised
once for all channels of an experiment), 7-8x the numpy path's speed. No Python loop
per line. The offsets are scaled
to ``r / n`` and the D columns by the window's RMS of D, so the normal equations stay
well conditioned whatever the excitation level. No maintained Python library implements
LPM/LRM for closed-loop MIMO data (GraFIT, MIT, has a single-function LRM), hence this
module.
"""

from __future__ import annotations

import contextlib
import dataclasses
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from frfid.errors import FrfidError, named_in
from frfid.measure.welch import fft_workers

__all__ = [
    "ADAPTIVE_HALF_WIDTHS",
    "ADAPTIVE_KAPPA",
    "BLOCK_LINES",
    "LocalResult",
    "LocalSettings",
    "check_local_length",
    "local_fit",
    "local_frf",
]

BLOCK_LINES = 4096  # output lines solved per block (bounds the memory of the regressors)
KERNEL_LINES = 1024  # lines per call of the compiled LPM kernel (the threads' work items)
MIN_POWER = 1e-10  # lines whose local excitation power is below this fraction of the peak
METHODS = ("lpm", "lrm")
# Default half-width per method, measured on the built-in master (10 s, RMS error within
# +-20 % of the flexible modes, bench/bench_local.py): LPM R=2 with n=4 (q=3 dof) beats
# n=6 (its polynomial smooths the modes: 0.23 -> 0.43 %). LRM (R=2, Ra=2, 8 unknowns)
# models the modes, so a wider window only lowers its variance; on the default rig
# (friction on) against the rig's own best linear approximation, joint 1 (62 Hz), seeds
# 0-3: n=12 0.37-0.47 %, n=24 0.21-0.27 %, n=32 0.15-0.21 %; seeds 1-2: n=48 0.16-0.17 %,
# n=64 0.14-0.16 % (corrected for the reference's own variance); n=32 (65 lines, q=57, a
# 6.5 Hz local band at 10 s) takes most of the gain at 2.6x the cost of n=12. Its price:
# the first line is (n+1)/T (3.3 Hz at 10 s, 0.33 Hz at 100 s), and near the slave's slow
# closed-loop poles a 10 s record is 1.3e-3 off at 3-5 Hz noise-free (2e-5 with n=12).
DEFAULT_HALF_WIDTH = {"lpm": 4, "lrm": 32}
# LPM's default: the half-width chosen per line among these (Lepski's rule, see
# local_fit): on the slave's smooth FRF (33 s, noise) the widest passes on ~80 % of the
# lines and the median error is 0.63-0.79x Welch's on 100 s (fixed n=4: 3.0-3.6x,
# n=64: 0.67-0.84x); at the master's modes the narrow ones are kept. Threshold KAPPA:
# 2 (0.74-0.95x on the slave), 2.5 (0.63-0.79x), 3 (0.58-0.75x, but joint 2's mode RMS
# error 0.43 % against 0.36 % at 2.5 and 0.23 % with n=4); measured in one run each.
# With the noise variance of the test averaged over +-NOISE_SMOOTH_LINES lines: slave
# 0.55-0.72x (8 lines) and 0.55-0.72x (32, but the master's joint 3 mode error 0.39 %
# against 0.24 % with 8), seeds 1-2.
ADAPTIVE_HALF_WIDTHS = (4, 8, 16, 32, 64)
# A sparse excitation grid (a multisine exciting every P-th line, P >= 2, or a random
# subset of lines): most windows hold fewer excited lines than unknowns and the local
# fit's answer depends on the pivot order (F-16 multisine, every 9th line: ~10 % of the
# excited lines ~100 % off). Refused when, among the lines to estimate whose window has
# at least SPARSE_SIGNIFICANT of the largest window power, more than SPARSE_FRACTION
# carry less than SPARSE_LINE_POWER of their own window's mean |D|^2 (narrowest window).
# Noise excitation: |D|^2 / window mean is ~exponential, 0.1 % of the lines below 1e-3
# (measured: 0.09 % over 37k lines); every P-th line: (P - 1) / P of them (F-16 Voltage
# and Force: 88.9 %, their unexcited lines 1e-10 and 1e-8 of the excited ones).
SPARSE_LINE_POWER = 1e-3
SPARSE_FRACTION = 0.25
SPARSE_SIGNIFICANT = 1e-3
ADAPTIVE_KAPPA = 2.5
NOISE_SMOOTH_LINES = 8


@dataclass(frozen=True)
class LocalSettings:
    """Settings of the local estimators.

    Attributes
    ----------
    method : {"lpm", "lrm"}
    degree : int
        R: degree of the local polynomials of G and T (LPM), of the numerator B and the
        transient C (LRM). Default 2.
    half_width : int or None
        n: lines on each side of the estimated one (window of 2n + 1 lines, a local band
        of ``(2n + 1) fs / N`` Hz). None: LPM chooses n per line among
        ``ADAPTIVE_HALF_WIDTHS`` (4 .. 64; see :func:`local_fit`), LRM uses
        ``DEFAULT_HALF_WIDTH["lrm"]`` (32); raised if needed so that at least one degree
        of freedom is left.
    den_degree : int
        Ra: LRM denominator degree (default 2; ignored by LPM).

    Examples
    --------
    >>> LocalSettings("lpm").unknowns, LocalSettings("lpm").resolved_half_width()
    (6, 4)
    >>> LocalSettings("lpm").half_widths(), LocalSettings("lpm", half_width=6).half_widths()
    ((4, 8, 16, 32, 64), (6,))
    >>> LocalSettings("lrm").unknowns, LocalSettings("lrm").dof
    (8, 57)
    """

    method: str = "lpm"
    degree: int = 2
    half_width: int | None = None
    den_degree: int = 2

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise FrfidError(f"estimator: expected 'lpm' or 'lrm', got {self.method!r}",
                             parameter="estimator")
        for name, value, lo in (("degree", self.degree, 0), ("den_degree", self.den_degree, 1)):
            if int(value) != value or value < lo:
                raise FrfidError(f"{name}: expected an integer >= {lo}, got {value}",
                                 parameter=name)
        n = self.half_width
        if n is not None:
            if int(n) != n or n < 1:
                raise FrfidError(f"half_width: expected an integer >= 1, got {n}",
                                 parameter="half_width")
            if self.dof < 1:
                raise FrfidError(
                    f"degree: R = {self.degree} needs {self.unknowns} unknowns per line"
                    f" ({self.method.upper()}), more than the {2 * n + 1} lines of half-width"
                    f" {n}; expected `half_width` >= {(self.unknowns + 1) // 2} or a lower degree",
                    parameter="degree",
                )

    @property
    def unknowns(self) -> int:
        """Unknowns per line and channel, p."""
        r = int(self.degree)
        return 2 * (r + 1) + (int(self.den_degree) if self.method == "lrm" else 0)

    def resolved_half_width(self) -> int:
        """n used (the smallest when LPM chooses it per line): the given one, else the
        default raised to leave >= 1 degree of freedom."""
        return self.half_widths()[0]

    @property
    def adaptive(self) -> bool:
        """Whether the half-width is chosen per line (LPM without ``half_width``)."""
        return self.half_width is None and self.method == "lpm"

    def half_widths(self) -> tuple[int, ...]:
        """The candidate half-widths, ascending (one unless :attr:`adaptive`)."""
        if self.half_width is not None:
            return (int(self.half_width),)
        least = (self.unknowns + 1) // 2
        if not self.adaptive:
            return (max(DEFAULT_HALF_WIDTH[self.method], least),)
        return tuple(sorted({max(n, least) for n in ADAPTIVE_HALF_WIDTHS}))

    @property
    def dof(self) -> int:
        """Residual degrees of freedom per line, ``2 n + 1 - p``."""
        return 2 * self.resolved_half_width() + 1 - self.unknowns

    def to_json(self) -> dict[str, Any]:
        """JSON-serialisable settings (with the resolved half-width and dof)."""
        out: dict[str, Any] = {
            "method": self.method,
            "degree": int(self.degree),
            "half_width": self.resolved_half_width(),
            "half_width_requested": self.half_width,
            "dof": self.dof,
        }
        if self.adaptive:
            out["half_width_max"] = self.half_widths()[-1]
            out["adaptive_kappa"] = ADAPTIVE_KAPPA
        if self.method == "lrm":
            out["den_degree"] = int(self.den_degree)
        return out


@dataclass
class LocalResult:
    """Local fit of every channel of every experiment against its excitation.

    Attributes
    ----------
    lines : ndarray of int, shape (F,)
        DFT line indices k of the estimates (``freq = k fs / N``).
    G : ndarray, shape (n_exp, C, F), complex
        FRF from d to each channel z.
    T : ndarray, shape (n_exp, C, F), complex
        Transient term at the line (units of z, DFT scaled by 1/sqrt(N)).
    Q : ndarray, shape (C, C, n_exp, F), complex
        Covariance of the estimates G across channels, ``E[dG_c dG_c'^*]``.
    sigma2 : ndarray, shape (n_exp, C, F)
        Noise variance of each channel's DFT, ``E|V(k)|^2``.
    power_d : ndarray, shape (n_exp, F)
        Mean ``|D|^2`` over the window.
    dof : int
        Residual degrees of freedom per line (of the narrowest window when LPM chooses
        the half-width per line: ``2 n + 1 - p`` for the n used).
    half_width : ndarray of int, shape (n_exp, F), optional
        Half-width n used at each line of each experiment.
    """

    lines: np.ndarray
    G: np.ndarray
    T: np.ndarray
    Q: np.ndarray
    sigma2: np.ndarray
    power_d: np.ndarray
    dof: int
    half_width: np.ndarray | None = None


def check_local_length(
    n_samples: int,
    fs_hz: float,
    band_hz: tuple[float, float] | None,
    settings: LocalSettings,
    source: str = "record",
) -> None:
    """Refuse, before any work, a record too short for the local bandwidth.

    Parameters
    ----------
    n_samples : int
        Samples per experiment N (lines ``k fs / N``).
    fs_hz : float
        Sample rate, Hz.
    band_hz : (float, float) or None
        The band to estimate, Hz (None: every line).
    settings : LocalSettings
    source : str
        Named in the message (the option or file).

    Raises
    ------
    FrfidError
        No line of the band has a full window of 2n + 1 lines, or fewer unknowns than
        lines (``settings.dof < 1``).

    Examples
    --------
    >>> check_local_length(40, 4000.0, (0.1, 200.0), LocalSettings("lpm"))
    ... # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    frfid.errors.FrfidError: record: too short for the local bandwidth: 40 samples at ...
    """
    n = settings.resolved_half_width()
    top = (int(n_samples) - 1) // 2
    lo, hi = n + 1, top - n
    if band_hz is not None:
        lo = max(lo, int(np.ceil(band_hz[0] * n_samples / fs_hz)))
        hi = min(hi, int(np.floor(band_hz[1] * n_samples / fs_hz)))
    if hi < lo:
        raise FrfidError(
            f"{source}: too short for the local bandwidth: {n_samples} samples at"
            f" {fs_hz:g} Hz leave no line of the band with a full window of {2 * n + 1} lines"
            f" ({settings.method.upper()}, half-width {n}); use a longer record or a smaller"
            " `half_width`", **named_in(str(source))
        )


def local_fit(
    d: np.ndarray,
    z: np.ndarray,
    settings: LocalSettings,
    *,
    line_range: tuple[int, int] | None = None,
    label: str = "",
) -> LocalResult:
    """Local LPM/LRM fit of ``z`` against the excitation ``d`` on every line of a range.

    Parameters
    ----------
    d : ndarray, shape (n_exp, N)
        Excitation of each experiment.
    z : ndarray, shape (n_exp, C, N)
        Recorded channels of each experiment.
    settings : LocalSettings
    line_range : (int, int), optional
        First and last DFT line to estimate (inclusive); clipped to the lines that have a
        full window (``n + 1 .. (N - 1) // 2 - n``: DC and Nyquist never enter a window).
        Default: that whole range, minus the lines where some excitation has less than
        ``MIN_POWER`` of its peak local power.
    label : str
        Prefix for error messages.

    Returns
    -------
    LocalResult

    Raises
    ------
    FrfidError
        A record too short for the window, or no line left in ``line_range``.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> d = rng.standard_normal((1, 4000))
    >>> z = np.stack([np.convolve(d[0], [1.0, 0.5])[:4000]])[:, None, :]  # G = 1 + 0.5/z
    >>> res = local_fit(d, z, LocalSettings("lpm", half_width=4))
    >>> k = res.lines[100]
    >>> bool(abs(res.G[0, 0, 100] - (1 + 0.5 * np.exp(-2j * np.pi * k / 4000))) < 1e-8)
    True
    """
    blocks = list(_fit_blocks(d, z, settings, line_range, label))
    return LocalResult(
        np.concatenate([b[0] for b in blocks]),
        np.concatenate([b[1] for b in blocks], axis=-1),
        np.concatenate([b[2] for b in blocks], axis=-1),
        np.concatenate([b[3] for b in blocks], axis=-1),
        np.concatenate([b[4] for b in blocks], axis=-1),
        np.concatenate([b[5] for b in blocks], axis=-1),
        settings.dof,
        np.concatenate([b[6] for b in blocks], axis=-1),
    )


def _fit_blocks(d, z, settings: LocalSettings, line_range, label: str):
    """Yield (lines, G, T, Q, sigma2, power_d) for blocks of at most BLOCK_LINES lines."""
    D, Z, top, lines, p_d = _spectra(d, z, settings, line_range, label)
    n = settings.resolved_half_width()
    for k0, k1, keep in _blocks(lines):
        G, T, Q, sigma2, pd, nsel = _solve_block(D, Z, k0, k1, top, settings)
        sel = keep - k0
        pd = p_d[:, keep] if pd is None else pd[:, sel]
        nsel = np.full((D.shape[0], keep.size), n) if nsel is None else nsel[:, sel]
        yield keep, G[..., sel], T[..., sel], Q[..., sel], sigma2[..., sel], pd, nsel


def _spectra(d, z, settings: LocalSettings, line_range, label: str):
    """D (n_exp, K), Z (n_exp, C, K) (DFT / sqrt(N), K = N // 2 + 1 lines; ``top`` the
    last line below Nyquist), the lines to estimate and the window mean of |D|^2 (n_exp,
    K; valid up to ``top - n``)."""
    d = np.asarray(d, dtype=float)
    z = np.asarray(z, dtype=float)
    top = _check_lines(d.shape[1], settings, label)
    from scipy import fft as sp_fft  # here: `import frfid.measure` (the rig's path) needs none

    # X(k) / sqrt(N) (norm="ortho"), every line up to Nyquist (contiguous; the windows
    # never pass line ``top``)
    D = sp_fft.rfft(d, axis=-1, workers=fft_workers(), norm="ortho")  # (n_exp, K)
    Z = sp_fft.rfft(z, axis=-1, workers=fft_workers(), norm="ortho")  # (n_exp, C, K)
    lines, p_d = _lines(D, top, settings, line_range, label)
    return D, Z, top, lines, p_d


def _kernel_spectra(d, u, y, settings: LocalSettings, line_range, label: str,
                    order: np.ndarray):
    """The compiled path's spectra: D (E, K') and Z (E, K', C) = the DFTs of (u, y) along
    their time axis, experiments in ``order``, only the K' lines up to the last one a
    window of the lines to estimate reaches (the record is neither concatenated nor
    transposed; the channels are joined on those lines only). Returns D, Z, top, lines
    as :func:`_spectra`."""
    d = np.asarray(d, dtype=float)
    top = _check_lines(d.shape[1], settings, label)
    from scipy import fft as sp_fft  # as in _spectra

    D = sp_fft.rfft(d, axis=-1, workers=fft_workers(), norm="ortho")
    lines, _ = _lines(D, top, settings, line_range, label)
    keep = min(int(lines[-1]) + settings.half_widths()[-1], top) + 1
    parts = [sp_fft.rfft(np.asarray(x, dtype=float), axis=1, workers=fft_workers(),
                         norm="ortho")[order, :keep] for x in (u, y)]
    return np.ascontiguousarray(D[order, :keep]), np.concatenate(parts, axis=2), top, lines


def _check_lines(n_samples: int, settings: LocalSettings, label: str) -> int:
    """``top``, the last line below Nyquist; refuses a record without one full window."""
    n = settings.resolved_half_width()
    top = (n_samples - 1) // 2  # last line below Nyquist
    if top - n < n + 1:
        where = f"{label}: " if label else ""
        raise FrfidError(
            f"{where}record too short for the local bandwidth: {n_samples} samples give"
            f" {top} lines, {settings.method.upper()} with half-width {n} needs at least"
            f" {2 * n + 1} lines besides DC and Nyquist ({2 * (2 * n + 2) + 1} samples)"
        )
    return top


def _lines(D, top: int, settings: LocalSettings, line_range, label: str):
    """The lines to estimate (those of ``line_range`` with a full window, else every such
    line with enough excitation power) and the window mean of |D|^2 (n_exp, K)."""
    n = settings.resolved_half_width()
    lo_all, hi_all = n + 1, top - n
    p_d = _window_mean(np.abs(D) ** 2, n)  # (n_exp, K), valid for lo_all..hi_all
    if line_range is None:
        lines = np.arange(lo_all, hi_all + 1)
        peak = p_d[:, lines].max(axis=1, keepdims=True)
        lines = lines[np.all(p_d[:, lines] > MIN_POWER * peak, axis=0)]
    else:
        lines = np.arange(max(lo_all, int(line_range[0])), min(hi_all, int(line_range[1])) + 1)
    if lines.size == 0:
        where = f"{label}: " if label else ""
        raise FrfidError(
            f"{where}record too short for the local bandwidth: no line of the band has a full"
            f" window of {2 * n + 1} lines (half-width {n}); use a longer record, a wider"
            " band or a smaller `half_width`"
        )
    _refuse_sparse_grid(np.abs(D[:, lines]) ** 2, p_d[:, lines], settings, label)
    return lines, p_d


def _refuse_sparse_grid(power, window_power, settings: LocalSettings, label: str) -> None:
    """Refuse an excitation that leaves most lines of the band unexcited (a multisine on a
    sparse grid): ``power`` |D(k)|^2 and ``window_power`` its window mean (narrowest
    window), (n_exp, F) on the lines to estimate. See ``SPARSE_FRACTION``.

    Examples
    --------
    >>> flat = np.ones((1, 90))
    >>> _refuse_sparse_grid(flat, flat, LocalSettings("lpm"), "")  # every line excited
    >>> sparse = np.where(np.arange(90) % 3 == 0, 3.0, 1e-12)[None]
    >>> _refuse_sparse_grid(sparse, np.ones((1, 90)), LocalSettings("lpm"), "rec")
    ... # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    frfid.errors.FrfidError: rec: the excitation leaves 67% of the lines ... unexcited ...
    """
    for e in range(power.shape[0]):
        significant = window_power[e] >= SPARSE_SIGNIFICANT * window_power[e].max()
        if not significant.any():
            continue
        weak = power[e, significant] < SPARSE_LINE_POWER * window_power[e, significant]
        share = float(weak.mean())
        if share > SPARSE_FRACTION:
            where = f"{label}: " if label else ""
            raise FrfidError(
                f"{where}the excitation leaves {share:.0%} of the lines of the band unexcited"
                f" (below {SPARSE_LINE_POWER:g} of their window's mean power; experiment"
                f" {e + 1}): a multisine on a sparse grid, where {settings.method.upper()}'s"
                " local fit is rank-deficient; use `estimator` welch with"
                " `excitation_kind` multisine and `period_s` <s> (periods averaged on the"
                " excited lines)"
            )


def _blocks(lines: np.ndarray):
    """Yield (k0, k1, kept lines) for blocks of at most BLOCK_LINES lines from lines[0]."""
    for k0 in range(int(lines[0]), int(lines[-1]) + 1, BLOCK_LINES):
        k1 = min(k0 + BLOCK_LINES - 1, int(lines[-1]))
        keep = lines[(lines >= k0) & (lines <= k1)]
        if keep.size:
            yield k0, k1, keep


def _window_mean(x: np.ndarray, n: int) -> np.ndarray:
    """Mean of x over lines k - n .. k + n along the last axis (zeros where incomplete)."""
    c = np.cumsum(x, axis=-1)
    c = np.concatenate([np.zeros(x.shape[:-1] + (1,)), c], axis=-1)
    out = np.zeros_like(x)
    w = 2 * n + 1
    out[..., n : x.shape[-1] - n] = (c[..., w:] - c[..., :-w]) / w
    return out


def _powers(n: int, count: int) -> np.ndarray:
    """(W, count) matrix of (r/n)^s, r = -n..n, s = 0..count-1."""
    return (np.arange(-n, n + 1) / n)[:, None] ** np.arange(count)[None, :]


def _moments(x: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Window moments ``sum_r (r/n)^s x[..., k + r]`` for every complete window.

    x (..., L + 2n) -> (..., s, L). A loop over the 2n + 1 shifts of contiguous slices
    (a matrix product of the strided sliding-window view falls off BLAS and is ~10x
    slower)."""
    w, count = P.shape
    length = x.shape[-1] - w + 1
    out = np.zeros(x.shape[:-1] + (count, length), np.result_type(x, P))
    for k in range(w):
        xs = x[..., k : k + length]
        for s in range(count):
            if P[k, s] != 0:
                out[..., s, :] += P[k, s] * xs
    return out


def _solve_block(D, Z, k0: int, k1: int, top: int, settings: LocalSettings):
    """Fit lines k0..k1 (inclusive); returns G, T (n_exp, C, L), Q (C, C, n_exp, L),
    sigma2 (n_exp, C, L), and for LPM power_d (n_exp, L) and the half-width used per
    line (n_exp, L) (None for LRM: its fixed window's)."""
    n = settings.resolved_half_width()
    if settings.method == "lpm":
        fits = _lpm_candidates(D, Z, k0, k1, top, settings)
        return _select(*fits, np.array(settings.half_widths()))
    from frfid.jitcache import numba_enabled

    if numba_enabled():
        return (*_lrm_compiled(D, Z, k0, k1, n, settings), None, None)
    idx = np.arange(k0, k1 + 1)[None, :] + np.arange(-n, n + 1)[:, None]  # (W, L)
    return (*_lrm_block(D[:, idx], Z[:, :, idx], n, settings), None, None)


def _lrm_compiled(D, Z, k0: int, k1: int, n: int, settings: LocalSettings):
    """:func:`_lrm_block`'s outputs for lines k0..k1 from the compiled per-line kernel
    (:func:`frfid.measure.local_kernel.lrm_kernel`), the lines split among
    ``fft_workers()`` threads (each line is independent: the split changes no number)."""
    from frfid.measure.local_kernel import lrm_kernel

    n_exp, C = Z.shape[:2]
    L = k1 - k0 + 1
    G = np.zeros((n_exp, C, L), complex)
    T = np.zeros_like(G)
    Q = np.zeros((C, C, n_exp, L), complex)
    S2 = np.zeros((n_exp, C, L))
    D, Z = np.ascontiguousarray(D), np.ascontiguousarray(Z)
    kernel = lrm_kernel()  # compiled here, before any thread calls it

    def lines(a: int, b: int) -> None:
        kernel(D, Z, k0, n, int(settings.degree), int(settings.den_degree),
               float(settings.dof), G, T, Q, S2, a, b)

    threads = min(fft_workers(), max(1, L // 256))
    with ThreadPoolExecutor(threads) if threads > 1 else contextlib.nullcontext() as ex:
        _in_threads(lines, k0, k1 + 1, (ex, threads) if threads > 1 else None)
    return G, T, Q, S2


def _lpm_candidates(D, Z, k0: int, k1: int, top: int, settings: LocalSettings):
    """LPM fits of lines k0..k1 for every candidate half-width: G, T, sigma2 (J, E, C, L),
    Q (J, C, C, E, L), power_d (J, E, L), available (J, L) (the window is complete).

    The compiled kernel (:mod:`frfid.measure.local_kernel`) does all candidates in one
    pass per line (:func:`_kernel_candidates`, re-laid out here); without numba the
    vectorised :func:`_lpm_block` runs per candidate."""
    from frfid.jitcache import numba_enabled

    if numba_enabled():
        Zt = np.ascontiguousarray(Z.transpose(0, 2, 1))  # the kernel's (E, K, C)
        G, T, QP, S2, PD, AV = _kernel_candidates(D, Zt, k0, k1, top, settings)
        C = G.shape[-1]
        iu, ju = np.triu_indices(C)
        Q = np.empty(QP.shape[:3] + (C, C), complex)  # (J, E, L, C, C)
        Q[..., iu, ju] = QP
        Q[..., ju, iu] = np.conj(QP)
        return (np.moveaxis(G, 2, 3), np.moveaxis(T, 2, 3), np.moveaxis(Q, (1, 2), (3, 4)),
                np.moveaxis(S2, 2, 3), PD, AV.astype(bool))
    ns = settings.half_widths()
    n_exp, C = Z.shape[:2]
    L = k1 - k0 + 1
    J = len(ns)
    G = np.zeros((J, n_exp, C, L), complex)
    T = np.zeros_like(G)
    Q = np.zeros((J, C, C, n_exp, L), complex)
    S2 = np.zeros((J, n_exp, C, L))
    PD = np.zeros((J, n_exp, L))
    AV = np.zeros((J, L), np.uint8)
    for j, n in enumerate(ns):
        a, b = max(k0, n + 1), min(k1, top - n)
        if b < a:
            continue
        one = dataclasses.replace(settings, half_width=n)
        g, t, q, s2 = _lpm_block(D[:, a - n : b + n + 1], Z[..., a - n : b + n + 1], n, one)
        sl = slice(a - k0, b - k0 + 1)
        G[j, ..., sl], T[j, ..., sl], Q[j, ..., sl], S2[j, ..., sl] = g, t, q, s2
        PD[j, :, sl] = _window_mean(np.abs(D) ** 2, n)[:, a : b + 1]
        AV[j, sl] = 1
    return G, T, Q, S2, PD, AV.astype(bool)


def _kernel_candidates(D, Z, k0: int, k1: int, top: int, settings: LocalSettings, pool=None,
                       buffers: dict | None = None):
    """The compiled kernel's fits of lines k0..k1 from D (E, K) and Z (E, K, C), in its
    line-major layout: G, T, sigma2 (J, E, L, C), the packed covariance QP (J, E, L,
    C (C + 1) / 2), power_d (J, E, L), available (J, L) uint8; the lines split among the
    threads of ``pool`` (see :func:`_in_threads`) if given. ``buffers`` (a dict, empty
    at first): the outputs are views of arrays kept there from one block to the next
    (no fresh pages per block); the entries of unavailable windows are then left from
    the previous block, except sigma2 and available (zeroed), which is all that
    :func:`frfid.measure.local_kernel._select_closed_loop` reads of them."""
    from frfid.measure.local_kernel import lpm_kernel

    ns = settings.half_widths()
    n_exp, C = Z.shape[0], Z.shape[2]
    L = k1 - k0 + 1
    J = len(ns)
    shapes = {"G": ((J, n_exp, L, C), complex), "T": ((J, n_exp, L, C), complex),
              "QP": ((J, n_exp, L, C * (C + 1) // 2), complex),
              "S2": ((J, n_exp, L, C), float), "PD": ((J, n_exp, L), float),
              "AV": ((J, L), np.uint8)}
    if buffers is None:
        buffers = {}
    out = {}
    for name, (shape, dtype) in shapes.items():
        size = int(np.prod(shape))
        if name not in buffers or buffers[name].size < size:
            buffers[name] = np.zeros(size, dtype)
        out[name] = buffers[name][:size].reshape(shape)
    out["S2"].fill(0.0)
    out["AV"].fill(0)
    G, T, QP, S2, PD, AV = out.values()
    D, Z, ns = np.ascontiguousarray(D), np.ascontiguousarray(Z), np.asarray(ns, np.int64)

    kernel = lpm_kernel(int(settings.degree), C)  # compiled here, before any thread calls it

    def lines(a: int, b: int) -> None:
        kernel(D, Z, k0, k1, top, ns, int(settings.degree), G, T, QP, S2, PD, AV, a, b)

    _in_threads(lines, k0, k1 + 1, pool, piece=KERNEL_LINES)
    return G, T, QP, S2, PD, AV


def _in_threads(task, lo: int, hi: int, pool: tuple | None, piece: int = 0) -> None:
    """``task(a, b)`` on contiguous pieces ``a .. b`` (inclusive) of ``lo .. hi - 1`` in the
    threads of ``pool`` = (ThreadPoolExecutor, threads) (the kernels release the GIL), or
    here without a pool. ``piece`` > 0: pieces of that many lines whatever the pool (the
    LPM kernel's sums restart at a piece, so its rounding does not depend on the number
    of threads); else one piece per thread."""
    if piece > 0:
        cuts = np.append(np.arange(lo, hi, piece), hi)
    else:
        parts = 1 if pool is None else pool[1]
        cuts = np.linspace(lo, hi, parts + 1).round().astype(int)
    pieces = [(int(a), int(b) - 1) for a, b in zip(cuts[:-1], cuts[1:], strict=True) if b > a]
    if pool is None or len(pieces) < 2:
        for a, b in pieces:
            task(a, b)
        return
    for job in [pool[0].submit(task, a, b) for a, b in pieces]:
        job.result()


def _neighbour_mean(x: np.ndarray, available: np.ndarray, half: int) -> np.ndarray:
    """Mean of x (..., L) over the available lines within +-half lines (same block)."""
    av = np.broadcast_to(available[:, None, None, :], x.shape).astype(float)
    zero = np.zeros(x.shape[:-1] + (1,))
    c = np.cumsum(np.concatenate([zero, x * av], axis=-1), axis=-1)
    cn = np.cumsum(np.concatenate([zero, av], axis=-1), axis=-1)
    idx = np.arange(x.shape[-1])
    lo = np.clip(idx - half, 0, x.shape[-1])
    hi = np.clip(idx + half + 1, 0, x.shape[-1])
    return (c[..., hi] - c[..., lo]) / np.maximum(cn[..., hi] - cn[..., lo], 1.0)


def _select(G, T, Q, S2, PD, AV, ns: np.ndarray):
    """Lepski's rule per experiment and line: the widest candidate window whose estimate
    agrees, on every channel, with every narrower one within ``ADAPTIVE_KAPPA`` of the
    narrower one's std (``|G_i - G_j|^2 <= kappa^2 var(G_j)``, j < i, tested from the
    narrowest up; the first disagreement stops the widening). var(G_j) takes the noise
    variance averaged over +-``NOISE_SMOOTH_LINES`` lines: the narrowest window's own
    estimate has 3 dof, and a chance low one would stop the widening (on the slave, 33 s:
    the widest window taken on 92 % of the lines instead of 82 %). Where the local polynomial
    fits (smooth FRF) the widest window's lower variance is taken; where it is biased (a
    sharp mode), its estimate leaves the narrow ones' scatter and a narrow one is kept.
    Returns G, T, Q, sigma2, power_d of the chosen window and its half-width (E, L)."""
    J = G.shape[0]
    if J == 1:  # a fixed half-width
        return G[0], T[0], Q[0], S2[0], PD[0], np.full(PD.shape[1:], ns[0])
    var = np.einsum("jccel->jecl", Q).real  # (J, E, C, L)
    with np.errstate(divide="ignore", invalid="ignore"):
        factor = np.where(S2 > 0, var / S2, 0.0)
    var = factor * _neighbour_mean(S2, AV, NOISE_SMOOTH_LINES)
    chosen = np.zeros(G.shape[1:2] + G.shape[3:], int)  # (E, L)
    alive = np.ones_like(chosen, bool)
    k2 = ADAPTIVE_KAPPA**2
    for i in range(1, J):
        ok = alive & AV[i][None]
        for j in range(i):
            diff = np.abs(G[i] - G[j]) ** 2
            ok &= np.all(diff <= k2 * var[j] + 1e-24 * np.abs(G[j]) ** 2, axis=1)
        chosen[ok] = i
        alive = ok
    pick = chosen[None, :, None, :]
    out_g = np.take_along_axis(G, pick, axis=0)[0]
    out_t = np.take_along_axis(T, pick, axis=0)[0]
    out_s2 = np.take_along_axis(S2, pick, axis=0)[0]
    out_q = np.take_along_axis(Q, chosen[None, None, None], axis=0)[0]
    out_pd = np.take_along_axis(PD, chosen[None], axis=0)[0]
    return out_g, out_t, out_q, out_s2, out_pd, ns[chosen]


def _lpm_block(Dx, Zx, n: int, settings: LocalSettings):
    """LPM on contiguous lines: the normal equations from window moments.

    Every entry of K^H K and K^H Z is a sum over the window of a per-line product times
    a power of r, so all lines' normal equations come from a few sliding-window matrix
    products; the residual covariance is ``Z^H Z - b^H theta``. Solved in scaled
    coordinates (D columns divided by the window's RMS of D)."""
    R = int(settings.degree)
    m = R + 1
    P = _powers(n, 2 * R + 1)
    n_exp, C = Zx.shape[:2]
    m_dd = _moments(np.abs(Dx) ** 2, P)  # (n_exp, 2R+1, L)
    m_d = _moments(np.conj(Dx), P)
    m_1 = P.sum(axis=0)  # (2R+1,)
    m_dz = _moments(np.conj(Dx)[:, None] * Zx, P[:, :m])  # (n_exp, C, m, L)
    m_z = _moments(Zx, P[:, :m])
    L = m_dd.shape[-1]
    rms = np.sqrt(np.maximum(m_dd[:, 0] / (2 * n + 1), 0.0))  # (n_exp, L)
    rms = np.where(rms > 0, rms, 1.0)
    a_idx = np.arange(m)[:, None] + np.arange(m)[None, :]
    A = np.empty((2 * m, 2 * m, n_exp, L), complex)
    A[:m, :m] = np.moveaxis(m_dd[:, a_idx], 0, 2) / rms**2
    A[:m, m:] = np.moveaxis(m_d[:, a_idx], 0, 2) / rms
    A[m:, :m] = np.conj(np.swapaxes(A[:m, m:], 0, 1))
    A[m:, m:] = m_1[a_idx][:, :, None, None]
    rhs = np.zeros((2 * m, C + 1, n_exp, L), complex)
    rhs[:m, :C] = np.moveaxis(m_dz, (0, 1), (2, 1)) / rms
    rhs[m:, :C] = np.moveaxis(m_z, (0, 1), (2, 1))
    rhs[0, C] = 1.0  # e_0: the first column of A^-1 gives the variance factor
    X = _chol_solve(A, rhs)  # (p, C+1, n_exp, L)
    theta = X[:, :C]
    # Residual covariance: sum_w conj(E_c) E_d = Z^H Z - b^H theta.
    iu, ju = np.triu_indices(C)
    prod = np.conj(Zx[:, iu]) * Zx[:, ju]  # (n_exp, C(C+1)/2, L + 2n)
    csum = np.cumsum(prod, axis=-1)
    w = 2 * n + 1
    win = csum[..., w - 1 :].copy()
    win[..., 1:] -= csum[..., : -w]
    ehe = np.empty((C, C, n_exp, L), complex)  # window sums of conj(E_c) E_d
    ehe[iu, ju] = np.moveaxis(win, 1, 0)
    ehe[ju, iu] = np.conj(ehe[iu, ju])
    rhs_c = np.conj(rhs[:, :C])
    for s in range(2 * m):  # minus b^H theta
        ehe -= rhs_c[s][:, None] * theta[s][None, :]
    factor = X[0, C].real / rms**2  # [(K^H K)^-1]_00 in the original coordinates
    sigma = np.conj(ehe) / settings.dof  # E[V_c V_d^*], (C, C, n_exp, L)
    Q = sigma * factor
    G = np.moveaxis(theta[0], 0, 1) / rms[:, None]  # (n_exp, C, L)
    T = np.moveaxis(theta[m], 0, 1)
    sigma2 = np.maximum(np.einsum("cceL->ecL", sigma).real, 0.0)
    return G, T, Q, sigma2


def _chol_solve(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Solve A X = B for stacked Hermitian positive semi-definite A (p, p, ...), B (p, m, ...).

    Cholesky vectorised over the trailing stack axes (loops over p only): numpy's stacked
    ``solve`` costs 10-50 us per small matrix. A pivot below 1e-12 of its diagonal (a
    dependent column, e.g. no excitation in the window) gives that unknown 0."""
    p = A.shape[0]
    L = np.zeros_like(A)
    inv_diag = np.empty((p,) + A.shape[2:])
    for j in range(p):
        s = A[j, j].real.copy()
        for k in range(j):
            s -= L[j, k].real ** 2 + L[j, k].imag ** 2
        ok = s > 1e-12 * np.abs(A[j, j].real)
        inv_diag[j] = np.where(ok, 1.0 / np.sqrt(np.where(ok, s, 1.0)), 0.0)
        L[j, j] = np.where(ok, np.sqrt(np.where(ok, s, 1.0)), 0.0)
        for i in range(j + 1, p):
            acc = A[i, j].copy()
            for k in range(j):
                acc -= L[i, k] * np.conj(L[j, k])
            L[i, j] = acc * inv_diag[j]
    X = B.copy()
    for i in range(p):  # forward: L Y = B
        for k in range(i):
            X[i] -= L[i, k][None] * X[k]
        X[i] *= inv_diag[i][None]
    for i in range(p - 1, -1, -1):  # backward: L^H X = Y
        for k in range(i + 1, p):
            X[i] -= np.conj(L[k, i])[None] * X[k]
        X[i] *= inv_diag[i][None]
    return X


def _lrm_block(Dw, Zw, n: int, settings: LocalSettings):
    """LRM on gathered windows Dw (n_exp, W, L), Zw (n_exp, C, W, L), batch axes last."""
    R, Ra = int(settings.degree), int(settings.den_degree)
    m = R + 1
    n_exp, C, W, L = Zw.shape
    P = _powers(n, max(m, Ra + 1))
    rms = np.sqrt(np.mean(np.abs(Dw) ** 2, axis=1))  # (n_exp, L)
    rms = np.where(rms > 0, rms, 1.0)
    Dn = Dw / rms[:, None]
    p = 2 * m + Ra
    K = np.empty((p, W, n_exp, C, L), complex)
    for s in range(m):
        K[s] = (P[:, s, None, None] * Dn.transpose(1, 0, 2))[:, :, None, :]
        K[m + s] = P[:, s, None, None, None]
    Zt = Zw.transpose(2, 0, 1, 3)  # (W, n_exp, C, L)
    for s in range(Ra):
        K[2 * m + s] = -P[:, s + 1, None, None, None] * Zt
    K = K.reshape(p, W, -1)
    z = Zt.reshape(W, -1)
    M = _ls_operator(K)  # (p, W, B)
    theta = np.einsum("swb,wb->sb", M, z)  # (p, B)
    A = 1.0 + np.einsum("ws,sb->wb", P[:, 1 : Ra + 1], theta[2 * m :])  # (W, B)
    e = z - np.einsum("swb,sb->wb", K, theta)  # equation error A V
    # The equation error is A V (projected); the LS shrinks |A| towards the noise, so e/A
    # over-weights the window points where |A| is small. Normalise by the window's RMS
    # of A instead (checked against Monte-Carlo scatter in tests/test_local.py).
    eps = e / np.sqrt(np.mean(np.abs(A) ** 2, axis=0))
    g = M[0] * A  # delta G = sum_w g V
    eps = eps.reshape(W, n_exp, C, L)
    g = g.reshape(W, n_exp, C, L)
    sigma = np.einsum("wecl,wedl->cdel", eps, np.conj(eps)) / settings.dof
    gg = np.einsum("wecl,wedl->cdel", g, np.conj(g))
    Q = sigma * gg / rms**2
    G = theta[0].reshape(n_exp, C, L) / rms[:, None]
    T = theta[m].reshape(n_exp, C, L)
    sigma2 = np.einsum("ccel->ecl", sigma).real
    return G, T, Q, sigma2


def _ls_operator(K: np.ndarray) -> np.ndarray:
    """``(K^H K)^-1 K^H`` for stacked regressors K (p, W, B): the LS solution operator.

    Returned as (p, W, B). Computed through a QR factorisation by modified Gram-Schmidt
    with one re-orthogonalisation pass, vectorised over the stack axis B (the loops run
    over the p columns only; numpy's stacked ``qr``/``solve`` cost 10-50 us per tiny
    matrix, seconds for 10^5 lines). The condition number of K is not squared as with
    the normal equations (LRM regressors contain Z and are much worse conditioned than
    LPM's). A column whose part independent of the previous ones is below 1e-6 of its
    norm gets a zero coefficient: where G and T are locally polynomial, LRM's
    denominator is not identifiable and would otherwise amplify rounding (noise-free loop:
    3e-5 error with 1e-10, 1e-8 with 1e-6), and a window without excitation gives G = 0
    instead of an exception.
    """
    p = K.shape[0]
    Q = np.empty_like(K)
    R = np.zeros((p, p) + K.shape[2:], complex)
    for j in range(p):
        v = K[j].copy()
        norm0 = np.sqrt(np.sum(v.real**2 + v.imag**2, axis=0))
        for _ in range(2):  # Gram-Schmidt twice is enough (Giraud et al. 2005)
            for i in range(j):
                rij = np.sum(np.conj(Q[i]) * v, axis=0)
                v -= rij[None] * Q[i]
                R[i, j] += rij
        rjj = np.sqrt(np.sum(v.real**2 + v.imag**2, axis=0))
        rjj = np.where(rjj > 1e-6 * norm0, rjj, np.inf)  # dependent column: coefficient 0
        Q[j] = v / rjj[None]
        R[j, j] = rjj
    M = np.conj(Q)  # back substitution R M = Q^H, rows overwritten from the last
    for i in range(p - 1, -1, -1):
        for j in range(i + 1, p):
            M[i] -= R[i, j][None] * M[j]
        M[i] /= R[i, i][None]
    return M


def local_frf(
    d: np.ndarray,
    u: np.ndarray,
    y: np.ndarray,
    fs_hz: float,
    order: np.ndarray,
    method: str,
    settings: LocalSettings | None = None,
    multisine: Any = None,
    band_hz: tuple[float, float] | None = None,
    label: str = "",
) -> tuple[Any, ...]:
    """S, PS, H, coherence and var(H) from the local fits (called by ``estimate_frf``).

    Parameters
    ----------
    d : ndarray, shape (n_exp, N)
    u : ndarray, shape (n_exp, N, n_in)
    y : ndarray, shape (n_exp, N, n_out)
    fs_hz : float
        Sample rate, Hz.
    order : ndarray of int, shape (n_exp,)
        Experiment order that puts the experiment exciting input j in position j.
    method : {"lpm", "lrm"}
    settings : LocalSettings, optional
        Default ``LocalSettings(method)``; its method must be ``method``.
    multisine : None
        Must be None (the local methods take the whole, non-periodic record).
    band_hz : (float, float), optional
        Estimate only the lines in this band (Hz).
    label : str
        Prefix for error messages.

    Returns
    -------
    freq_hz (F,), S (n_in, n_in, F), PS (n_out, n_in, F), coherence (n_out, n_in, F),
    H (n_out, n_in, F), var_H (n_out, n_in, F), extras (dict of the transient terms
    ``transient_u`` (n_in, n_in, F) and ``transient_y`` (n_out, n_in, F), laid out like S
    and PS: channel x experiment; LPM with the half-width chosen per line also
    ``half_width_lines`` (n_in, F), the n used in the experiment exciting input j).
    """

    settings = LocalSettings(method) if settings is None else settings
    if settings.method != method:
        raise FrfidError(f"local settings are for {settings.method!r}, method is {method!r}")
    if multisine is not None:
        raise FrfidError(
            f"{method}: expects a non-periodic record (noise excitation); a multisine is"
            " estimated leakage-free on its excited lines by method 'welch' (periods averaged)"
        )
    n_in, n_out = u.shape[2], y.shape[2]
    n_samples = d.shape[1]
    line_range = None
    if band_hz is not None:
        lo, hi = band_hz
        line_range = (int(np.ceil(lo * n_samples / fs_hz)), int(np.floor(hi * n_samples / fs_hz)))
    from frfid.jitcache import numba_enabled

    if settings.method == "lpm" and numba_enabled():
        lines, S, PS, coh, H, var, t_u, t_y, nsel = _lpm_closed_loop(
            d, u, y, settings, line_range, label, np.asarray(order))
        extras = {"transient_u": t_u, "transient_y": t_y}
        if settings.adaptive:
            extras["half_width_lines"] = nsel.astype(np.int32)
        return lines * fs_hz / n_samples, S, PS, coh, H, var, extras
    z = np.concatenate([u, y], axis=2).transpose(0, 2, 1)[order]  # (exp, C, N)
    parts = [
        _closed_loop_block(block, n_in, n_out)
        for block in _fit_blocks(d[order], z, settings, line_range, label)
    ]
    lines = np.concatenate([p[0] for p in parts])
    S, PS, coh, H, var, t_u, t_y, nsel = (
        np.concatenate([p[i] for p in parts], axis=-1) for i in range(1, 9)
    )
    extras = {"transient_u": t_u, "transient_y": t_y}
    if settings.adaptive:
        extras["half_width_lines"] = nsel.astype(np.int32)  # (n_in, F), experiment j
    return lines * fs_hz / n_samples, S, PS, coh, H, var, extras


def _lpm_closed_loop(d, u, y, settings: LocalSettings, line_range, label: str,
                     order: np.ndarray):
    """LPM then the closed-loop assembly with the compiled kernels: the fits of every
    candidate window (:func:`frfid.measure.local_kernel.lpm_kernel`), then Lepski's
    choice and S, PS, H, coherence, var(H) per line
    (:func:`frfid.measure.local_kernel.select_kernel`): the numbers of
    :func:`_select` and :func:`_closed_loop_block` to rounding, without their stacked
    numpy temporaries. d (E, N), u (E, N, n_in), y (E, N, n_out) in recording order,
    ``order`` the experiment exciting input j at position j. Returns lines and the
    arrays of :func:`_closed_loop_block`."""
    from frfid.measure.local_kernel import select_kernel

    D, Z, top, lines = _kernel_spectra(d, u, y, settings, line_range, label, order)
    n_in = u.shape[2]
    n_exp, C = Z.shape[0], Z.shape[2]
    n_out = C - n_in
    F = lines.size
    S = np.zeros((n_in, n_in, F), complex)
    t_u = np.zeros_like(S)
    PS = np.zeros((n_out, n_in, F), complex)
    H, t_y = np.zeros_like(PS), np.zeros_like(PS)
    coh, var = np.zeros(PS.shape), np.zeros(PS.shape)
    nsel = np.zeros((n_exp, F), np.int64)
    ns = np.asarray(settings.half_widths(), np.int64)
    assemble_lines = select_kernel()
    out0 = 0
    threads = min(fft_workers(), max(1, lines.size // 1024))
    with ThreadPoolExecutor(threads) if threads > 1 else contextlib.nullcontext() as ex:
        pool = (ex, threads) if threads > 1 else None
        buffers: dict = {}
        for k0, k1, keep in _blocks(lines):
            fits = _kernel_candidates(D, Z, k0, k1, top, settings, pool, buffers)
            sel = (keep - k0).astype(np.int64)
            singular = []

            def assemble(a: int, b: int, fits=fits, sel=sel, out0=out0, flags=singular) -> None:
                flags.append(assemble_lines(
                    *fits, ns, sel, ADAPTIVE_KAPPA**2, NOISE_SMOOTH_LINES, n_in, out0, a,
                    b + 1, S, PS, coh, H, var, t_u, t_y, nsel))

            _in_threads(assemble, 0, sel.size, pool)
            if any(singular):  # the numpy assembly raises the estimator's one-line error
                fits = _lpm_candidates(D, Z.transpose(0, 2, 1), k0, k1, top, settings)
                _closed_loop_block((keep, *_select(*fits, ns)), n_in, n_out)
            out0 += keep.size
    return lines, S, PS, coh, H, var, t_u, t_y, nsel


def _closed_loop_block(block, n_in: int, n_out: int):
    """S, PS, coherence, H, var(H), transients on one block of lines (see local_frf)."""
    from frfid.measure.estimate import _solve_right  # shared H = PS S^-1 per line

    lines, G, T, Q, sigma2, power_d, nsel = block
    S = G[:, :n_in].transpose(1, 0, 2)
    PS = G[:, n_in:].transpose(1, 0, 2)
    H = _solve_right(PS, S)
    explained = np.abs(G[:, n_in:]) ** 2 * power_d[:, None]  # (exp, n_out, F)
    with np.errstate(divide="ignore", invalid="ignore"):
        coh = explained / (explained + sigma2[:, n_in:])
    coh = np.nan_to_num(np.clip(coh, 0.0, 1.0)).transpose(1, 0, 2)
    # w_i = [-H_i:, e_i] over the channels (u, y): the residual y_i - H_i: u.
    C = n_in + n_out
    W = np.zeros((n_out, C, lines.size), complex)
    W[:, :n_in] = -H
    W[np.arange(n_out), n_in + np.arange(n_out)] = 1.0
    quad = np.zeros((n_out,) + Q.shape[2:])  # (n_out, exp, F)
    for c in range(C):
        for e in range(C):
            quad += (W[:, c, None] * np.conj(W[:, e, None]) * Q[c, e][None]).real
    quad = quad.transpose(1, 0, 2)  # (exp, n_out, F)
    Sinv = np.linalg.inv(S.transpose(2, 0, 1)).transpose(1, 2, 0)
    var = np.einsum("kif,kjf->ijf", np.maximum(quad, 0.0), np.abs(Sinv) ** 2)
    t_u = T[:, :n_in].transpose(1, 0, 2)
    t_y = T[:, n_in:].transpose(1, 0, 2)
    return lines, S, PS, coh, H, var, t_u, t_y, nsel
