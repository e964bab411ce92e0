"""Closed-loop FRF estimation from noise-injection experiments (both routes, MIMO).

Experiment k injects a scalar excitation d_k at input ``excited[k]`` and records all
inputs u (n_in channels) and outputs y (n_out channels). With the loop ``u = d - C y``,
``y = H u + v`` (v: noise and nonlinear distortion referred to the output):

- input sensitivity ``S = u/d`` (n_in x n_in), column j from the experiment exciting j;
- process sensitivity ``PS = y/d`` (n_out x n_in), column j likewise;
- route 2 (default, needs no controller): ``H = PS S^-1`` (``np.linalg.solve`` per line);
- route 1 (needs the controller): ``H_sens = C^-1 (S^-1 - I)``. For a diagonal C this is
  row i of ``S^-1 - I`` divided by C_i; it is the exact MIMO generalisation of the SISO
  ``(1/S - 1)/C`` because ``S^-1 = I + C H``. Route 1 needs n_out == n_in (the same
  joints measured and actuated).

Both are ratios of cross-spectra with d (the excitation is the instrument), so noise on u
and y does not bias them, unlike an estimate from u and y alone in a closed loop.

**Noise excitation** (Welch): :class:`frfid.measure.welch.WelchAccumulator` reads each
segment of every channel once (detrended: least-squares line removed by default, and
windowed by a compiled kernel), transforms the segments in batched ``rfft`` calls sized
from the cache, and accumulates the cross-spectral matrix of all channels per experiment
and line (the same accumulator streams long records chunk by chunk). The spectra use
scipy's conventions
(one-sided density, V^2/Hz), so ``G[e, a, b]`` equals ``scipy.signal.csd(x_b, x_a)`` for
the same window, segment length and overlap. Default segment length: see
:func:`default_nperseg`.

``H_std`` is the first-order standard deviation of the complex estimate,
``sqrt(E|H_hat - H|^2)``. With ``H_hat - H = G_vd G_ud^-1`` (G_ud the n_in x n_in matrix of
u-d cross-spectra, one column per experiment) and ``var(G_vd) = G_vv G_dd / n_eff`` for
the noise v independent of d,

    var(H_ij) = sum_k G_vv[k, i] |S^-1[k, j]|^2 / (G_dd[k] n_eff),

G_vv[k, i] the spectrum of the residual ``y_i - H_i: u`` in experiment k (computed from the
spectral matrix), n_eff Welch's effective number of independent averages for the window
and overlap. SISO: ``var = G_vv / (n_eff G_dd |S|^2)``. It covers noise and the stochastic
part of nonlinear distortion, not window leakage bias.

**Multisine excitation**: after dropping ``transient_periods`` periods, each period is
transformed (rectangular window, exact: no leakage on the excited lines), the spectra are
averaged over periods and H, S, PS are computed on the excited lines only. ``H_std``
propagates the period-to-period scatter of the residual ``V_p = Y_p - H U_p`` in the same
way: ``var(H_ij) = sum_k var(mean_p V)[k, i] |S^-1[k, j]|^2 / |D_k|^2``. Coherence is the
period-averaged ``|sum_p Y_p D_p^*|^2 / (sum_p |Y_p|^2 sum_p |D_p|^2)``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from frfid.errors import FrfidError
from frfid.frf import FRF
from frfid.measure.lti import get_window
from frfid.measure.welch import WelchAccumulator

__all__ = [
    "MultisineInfo",
    "SpectralSettings",
    "cross_spectra",
    "default_nperseg",
    "effective_averages",
    "estimate_frf",
    "estimator_pairs",
    "frf_from_accumulator",
    "sensitivity_route",
    "welch_accumulator",
    "welch_from_spectra",
    "welch_result",
]

DEFAULT_SEGMENT_S = 4.0  # target segment length for the default nperseg, s
MIN_SEGMENTS = 8  # the default nperseg leaves at least this many (50 %-overlapping) segments
MIN_NPERSEG = 16
MIN_DEFAULT_SEGMENT = 256  # the default nperseg's floor in samples (records long enough)


@dataclass(frozen=True)
class SpectralSettings:
    """Welch settings of the noise estimator.

    Attributes
    ----------
    window : str
        Any :func:`scipy.signal.get_window` name (periodic window), default ``"hann"``.
    nperseg : int or None
        Segment length in samples; ``None`` picks :func:`default_nperseg` from the record
        length and the sample rate.
    overlap : float
        Fraction of a segment shared with the next, in [0, 1); default 0.5.
    detrend : {"linear", "constant", "none"}
        Remove each segment's least-squares straight line (default), its mean (scipy's
        default) or nothing, before windowing. The joints integrate, so their angles
        drift; a linear detrend keeps that drift from leaking into the lowest lines.
    first_line : int
        Index of the first FFT line kept (>= 1; default 2): line 1 lies inside the
        window's main lobe around DC, where the remaining drift leaks in (with a Hann
        window and 100 s of rig data its error is tens of percent at high coherence).

    Examples
    --------
    >>> SpectralSettings(nperseg=1024).resolved_nperseg(40000, 4000.0)
    1024
    """

    window: str = "hann"
    nperseg: int | None = None
    overlap: float = 0.5
    detrend: str = "linear"
    first_line: int = 2

    def __post_init__(self) -> None:
        if self.nperseg is not None and (
            int(self.nperseg) != self.nperseg or self.nperseg < MIN_NPERSEG
        ):
            raise FrfidError(
                f"nperseg: expected an integer >= {MIN_NPERSEG}, got {self.nperseg}",
                parameter="nperseg",
            )
        if not (0 <= self.overlap < 1):
            raise FrfidError(f"overlap: expected a fraction in [0, 1), got {self.overlap}",
                             parameter="overlap")
        if self.detrend not in ("constant", "linear", "none"):
            raise FrfidError(
                f"detrend: expected 'linear', 'constant' or 'none', got {self.detrend!r}",
                parameter="detrend",
            )
        if int(self.first_line) != self.first_line or self.first_line < 1:
            raise FrfidError(
                f"first_line: expected an integer >= 1, got {self.first_line}",
                parameter="first_line",
            )
        try:
            get_window(self.window, MIN_NPERSEG)
        except (ValueError, TypeError):
            raise FrfidError(
                f"window: {self.window!r} is not a scipy.signal window name", parameter="window"
            ) from None

    def resolved_nperseg(self, n_samples: int, fs_hz: float) -> int:
        """The segment length used for a record of ``n_samples`` at ``fs_hz``."""
        nperseg = self.nperseg if self.nperseg is not None else default_nperseg(n_samples, fs_hz)
        if nperseg > n_samples:
            raise FrfidError(
                f"record too short: {n_samples} samples, expected at least nperseg = {nperseg}"
            )
        return int(nperseg)

    def step(self, nperseg: int) -> int:
        """Hop between segment starts, samples (at least 1)."""
        return max(1, nperseg - int(round(self.overlap * nperseg)))

    def to_json(self) -> dict[str, Any]:
        """The settings as a JSON-serialisable dict."""
        return {
            "window": self.window,
            "nperseg": self.nperseg,
            "overlap": self.overlap,
            "detrend": self.detrend,
            "first_line": self.first_line,
        }

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> SpectralSettings:
        """Rebuild settings from :meth:`to_json` output; unknown keys are an error."""
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise FrfidError(f"spectral settings: unknown field(s) {', '.join(sorted(unknown))}")
        return cls(**dict(d))


@dataclass(frozen=True)
class MultisineInfo:
    """What the estimator needs to know about a periodic excitation.

    Attributes
    ----------
    period_samples : int
        Period P in samples.
    bins : ndarray of int, shape (L,)
        Excited DFT bins of one period (lines at ``bins * fs / P`` Hz).
    transient_periods : int
        Leading periods dropped before averaging.

    Examples
    --------
    >>> info = MultisineInfo.from_lines([1.0, 2.0], 400, 100.0)
    >>> info.bins
    array([4, 8])
    """

    period_samples: int
    bins: np.ndarray
    transient_periods: int = 1

    def __post_init__(self) -> None:
        bins = np.asarray(self.bins, dtype=int).ravel()
        object.__setattr__(self, "bins", bins)
        p = int(self.period_samples)
        if p < 2:
            raise FrfidError(f"multisine period_samples: expected an integer >= 2, got {p}")
        if bins.size == 0 or bins.min() < 1 or bins.max() > p // 2:
            raise FrfidError(
                f"multisine bins: expected excited bins in 1..{p // 2} of a {p}-sample period"
            )
        if int(self.transient_periods) < 0:
            raise FrfidError("multisine transient_periods: expected an integer >= 0")

    @classmethod
    def from_lines(
        cls,
        lines_hz: Sequence[float] | np.ndarray,
        period_samples: int,
        fs_hz: float,
        transient_periods: int = 1,
    ) -> MultisineInfo:
        """Build from line frequencies in Hz; each must be on the ``fs / P`` grid."""
        lines = np.asarray(lines_hz, dtype=float)
        k = lines * period_samples / fs_hz
        bins = np.round(k).astype(int)
        if not np.allclose(k, bins, rtol=0, atol=1e-6):
            raise FrfidError(
                f"multisine lines_hz: expected multiples of fs/P = {fs_hz / period_samples:g} Hz"
            )
        return cls(int(period_samples), bins, int(transient_periods))

    @classmethod
    def coerce(cls, obj: Any, fs_hz: float) -> MultisineInfo:
        """Accept a MultisineInfo, an :class:`~frfid.measure.excitation.Excitation`-like
        object or a mapping with ``period_samples``, ``bins`` or ``lines_hz``, and
        optionally ``transient_periods`` (default 1)."""
        if isinstance(obj, cls):
            return obj
        get = obj.get if isinstance(obj, Mapping) else lambda k, default=None: getattr(
            obj, k, default
        )
        p = get("period_samples")
        if p is None:
            raise FrfidError("multisine: period_samples missing")
        transient = int(get("transient_periods", 1) or 0)
        bins = get("bins")
        if bins is not None:
            return cls(int(p), np.asarray(bins), transient)
        lines = get("lines_hz")
        if lines is None:
            raise FrfidError("multisine: expected bins or lines_hz")
        return cls.from_lines(lines, int(p), fs_hz, transient)

    def to_json(self) -> dict[str, Any]:
        """JSON-serialisable form (period_samples, bins, transient_periods)."""
        return {
            "period_samples": int(self.period_samples),
            "bins": self.bins.tolist(),
            "transient_periods": int(self.transient_periods),
        }


def default_nperseg(n_samples: int, fs_hz: float) -> int:
    """Default Welch segment length: about 4 s, a power of two, at least 8 segments.

    ``min(2**round(log2(max(4 s * fs, 256))), 2**floor(log2(2 N / (MIN_SEGMENTS + 1))))``:
    at 4 kHz the segments are 16384 samples (4.1 s, 0.24 Hz resolution), and a 100 s
    record gives 47 half-overlapping segments; shorter records get shorter segments so
    that the averaging still has at least 8 segments. The length is counted in samples
    as well as in seconds: a record at a low or unknown rate (``--fs 1`` for a
    database record given in samples) still gets segments of at least
    ``MIN_DEFAULT_SEGMENT`` (256) samples when it is long enough, not 4 samples.

    Raises
    ------
    FrfidError
        The record is too short for 8 half-overlapping segments of ``MIN_NPERSEG`` (16)
        samples (fewer than 72 samples): no estimate is possible.

    Examples
    --------
    >>> default_nperseg(400_000, 4000.0)
    16384
    >>> default_nperseg(40_000, 4000.0)
    8192
    >>> default_nperseg(1024, 1.0)  # DaISy's robot arm at --fs 1
    128
    """
    target = 2 ** int(round(np.log2(max(DEFAULT_SEGMENT_S * fs_hz, MIN_DEFAULT_SEGMENT))))
    cap = 2 ** int(np.floor(np.log2(max(2 * n_samples / (MIN_SEGMENTS + 1), 1.0))))
    if cap < MIN_NPERSEG:
        need = int(np.ceil(MIN_NPERSEG * (MIN_SEGMENTS + 1) / 2))
        raise FrfidError(
            f"record too short for a Welch estimate: {n_samples} samples, expected at least"
            f" {need} ({MIN_SEGMENTS} half-overlapping segments of {MIN_NPERSEG} samples)"
        )
    return min(target, cap)


def effective_averages(window: np.ndarray, step: int, n_segments: int) -> float:
    """Welch's effective number of independent averages for overlapping segments.

    ``K / (1 + 2 sum_{l>=1} (1 - l/K) rho(l)^2)``, ``rho(l) = sum w[n] w[n + l step] /
    sum w^2`` (Welch 1967): K for non-overlapping segments; about K / 1.06 for a Hann
    window at 50 % overlap.

    Examples
    --------
    >>> w = get_window("hann", 1024)
    >>> round(effective_averages(w, 512, 40), 2)
    37.94
    """
    w = np.asarray(window, dtype=float)
    m = w.size
    energy = float(np.sum(w**2))
    denom = 1.0
    for lag in range(1, n_segments):
        shift = lag * step
        if shift >= m:
            break
        rho = float(np.sum(w[: m - shift] * w[shift:])) / energy
        denom += 2 * (1 - lag / n_segments) * rho**2
    return n_segments / denom


def cross_spectra(
    x: np.ndarray, fs_hz: float, settings: SpectralSettings = SpectralSettings()
) -> tuple[np.ndarray, np.ndarray, int, float]:
    """Welch cross-spectral matrices of all channels of all experiments, batched.

    Parameters
    ----------
    x : ndarray, shape (n_exp, C, N)
        C channels of N samples per experiment.
    fs_hz : float
        Sample rate, Hz.
    settings : SpectralSettings

    Returns
    -------
    freq_hz : ndarray, shape (F,)
        ``rfftfreq(nperseg, 1/fs)``: 0 .. fs/2 in Hz.
    G : ndarray, shape (n_exp, C, C, F), complex
        One-sided density cross-spectra, ``G[e, a, b] = 2 mean_s X_a X_b^* / (fs sum w^2)``
        (not doubled at 0 and Nyquist); units channel_a * channel_b / Hz. Equal to
        ``scipy.signal.csd(x[e, b], x[e, a], fs, window, nperseg, noverlap)``.
    n_segments : int
        Number of averaged segments K.
    n_eff : float
        Effective number of independent averages (:func:`effective_averages`).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> f, G, k, _ = cross_spectra(rng.standard_normal((1, 2, 4096)), 1000.0,
    ...                            SpectralSettings(nperseg=256))
    >>> G.shape, k
    ((1, 2, 2, 129), 31)
    """
    x = np.asarray(x, dtype=float)
    acc = welch_accumulator(x.shape[0], x.shape[1], x.shape[-1], fs_hz, settings)
    acc.feed([x.transpose(0, 2, 1)])
    return welch_result(acc, fs_hz, settings)


def welch_accumulator(
    n_exp: int,
    n_channels: int,
    n_samples: int,
    fs_hz: float,
    settings: SpectralSettings,
    n_in: int | None = None,
) -> WelchAccumulator:
    """An empty :class:`~frfid.measure.welch.WelchAccumulator` for records of ``n_samples``
    (the segment length is resolved from the full record length, as in one call).

    ``n_in`` given: the channels are (d, n_in inputs, outputs) and only the pairs
    :func:`estimate_frf` uses are accumulated (:func:`estimator_pairs`); None: all pairs.
    """
    nperseg = settings.resolved_nperseg(n_samples, fs_hz)
    win = _welch_window(settings.window, nperseg) if isinstance(settings.window, str) else (
        get_window(settings.window, nperseg))
    pairs = None if n_in is None else estimator_pairs(n_in, n_channels - 1 - n_in)
    return WelchAccumulator(
        n_exp, n_channels, win, settings.step(nperseg), settings.detrend, pairs=pairs
    )


@lru_cache(maxsize=8)
def _welch_window(name: str, nperseg: int) -> np.ndarray:
    """``get_window(name, nperseg)``, computed once per name and length (read-only: the
    accumulators share it; ~1 ms for 16384 samples, paid by every estimate before)."""
    win = get_window(name, nperseg)
    win.flags.writeable = False
    return win


def estimator_pairs(n_in: int, n_out: int) -> np.ndarray:
    """The channel pairs the estimate needs, (C, C) bool for channels (d, u, y): d with
    every channel, u with u and with y (for H_std), and each y with itself."""
    c = 1 + n_in + n_out
    iu = slice(1, 1 + n_in)
    want = np.zeros((c, c), bool)
    want[0, :] = True
    want[iu, 1:] = True
    want[np.arange(c), np.arange(c)] = True
    return want


def welch_result(
    acc: WelchAccumulator, fs_hz: float, settings: SpectralSettings
) -> tuple[np.ndarray, np.ndarray, int, float]:
    """``(freq_hz, G, n_segments, n_eff)`` of a fed accumulator (see :func:`cross_spectra`)."""
    G = acc.density(fs_hz)
    freq = np.fft.rfftfreq(acc.nperseg, 1.0 / fs_hz)
    return freq, G, acc.n_segments, effective_averages(acc.window, acc.step, acc.n_segments)


def estimate_frf(
    d: np.ndarray,
    u: np.ndarray,
    y: np.ndarray,
    fs_hz: float,
    *,
    controller_frf: Callable[[np.ndarray], np.ndarray] | None = None,
    settings: SpectralSettings = SpectralSettings(),
    multisine: MultisineInfo | Mapping[str, Any] | Any | None = None,
    excited: Sequence[int] | None = None,
    band_hz: tuple[float, float] | None = None,
    label: str = "",
    method: str = "welch",
    local: Any = None,
) -> FRF:
    """Estimate the plant FRF matrix from closed-loop experiments (both routes).

    Parameters
    ----------
    d : ndarray, shape (n_exp, N)
        Excitation of each experiment (injected noise or reference), any unit.
    u : ndarray, shape (n_exp, N, n_in)
        Plant inputs recorded in each experiment (N m for the rig).
    y : ndarray, shape (n_exp, N, n_out)
        Plant outputs recorded in each experiment (rad for the rig).
    fs_hz : float
        Sample rate, Hz.
    controller_frf : callable, optional
        ``controller_frf(freq_hz) -> ndarray (n_in, F)``: the diagonal measurement
        controller C_i(f) (u per y). Given: route 1 ``H_sens`` is computed (needs
        n_out == n_in); None: ``H_sens`` is None. For the simulated rig use
        :func:`frfid.measure.rig.controller_frf` with ``fs_hz`` (the Tustin form that ran).
    settings : SpectralSettings
        Welch settings (ignored for a multisine).
    multisine : MultisineInfo or mapping, optional
        Periodic excitation: estimate on its excited lines only, averaging over whole
        periods after ``transient_periods`` (see :meth:`MultisineInfo.coerce`).
    excited : sequence of int, optional
        0-based input excited in each experiment; default ``range(n_exp)``. Must be a
        permutation of ``range(n_in)`` (one experiment per input: n_exp == n_in).
    band_hz : (float, float), optional
        Keep only lines with ``low <= f <= high`` Hz (default: noise: every line from
        ``settings.first_line`` up to fs/2 where every excitation has non-zero power;
        multisine: every excited line).
    label : str
        Prefix for error messages (e.g. the file name).
    method : {"welch", "lpm", "lrm"}
        ``"welch"`` (default): Welch averaging (noise) or period averaging (multisine);
        ``"lpm"`` / ``"lrm"``: local polynomial / rational method on the DFT of the whole
        record (:mod:`frfid.measure.local`; non-periodic records; ``multisine`` must be
        None), H_std from the local residuals, transients in ``FRF.extras``.
    local : LocalSettings, optional
        Settings of the local methods (degree, half-width, LRM denominator degree);
        default ``LocalSettings(method)``.

    Returns
    -------
    FRF
        ``freq_hz`` (F,) Hz; ``H`` route PS S^-1 and ``H_sens`` route C^-1 (S^-1 - I)
        (n_out, n_in, F); ``S`` (n_in, n_in, F); ``PS`` (n_out, n_in, F); ``coherence``
        (n_out, n_in, F): between d of the experiment exciting input j and output i;
        ``H_std`` (n_out, n_in, F): sqrt(E|H_hat - H|^2), see the module docstring.

    Raises
    ------
    FrfidError
        Shapes that do not match, NaN/Inf samples, an excitation with zero variance, a
        record shorter than a segment (or than transient + 2 multisine periods).

    Examples
    --------
    >>> from scipy import signal as sg
    >>> rng = np.random.default_rng(1)
    >>> d = rng.standard_normal((1, 20000))
    >>> u = d[:, :, None]                                   # open loop: S = 1
    >>> y = sg.lfilter([0.5], [1, -0.5], d)[:, :, None]     # H(z) = 0.5 / (1 - 0.5 z^-1)
    >>> frf = estimate_frf(d, u, y, 1000.0, settings=SpectralSettings(nperseg=256))
    >>> z = np.exp(2j * np.pi * frf.freq_hz[10] / 1000.0)
    >>> err = abs(frf.H[0, 0, 10] - 0.5 / (1 - 0.5 / z))   # window leakage only
    >>> bool(err < 5 * frf.H_std[0, 0, 10] and err < 1e-2)
    True
    """
    d, u, y, order = _check_inputs(d, u, y, fs_hz, excited, controller_frf, label)
    extras: dict[str, np.ndarray] = {}
    if method in ("lpm", "lrm"):
        from frfid.measure.local import local_frf  # LPM/LRM live in their own module

        freq, S, PS, coh, H, var_term, extras = local_frf(
            d, u, y, fs_hz, order, method, local, multisine, band_hz, label
        )
    elif method != "welch":
        raise FrfidError(f"method: expected 'welch', 'lpm' or 'lrm', got {method!r}")
    elif multisine is not None:
        _check_values(*_numpy_checks(d, u, y), u.shape[2], label)
        info = MultisineInfo.coerce(multisine, fs_hz)
        freq, S, PS, coh, H, var_term = _multisine_estimate(d, u, y, fs_hz, order, info, label)
    else:
        acc = welch_accumulator(d.shape[0], 1 + u.shape[2] + y.shape[2], d.shape[1], fs_hz,
                                settings, n_in=u.shape[2])
        acc.feed([d[:, :, None], u, y])
        _check_values(*acc.checks(), u.shape[2], label)
        return frf_from_accumulator(
            acc, fs_hz, u.shape[2], order, settings=settings, controller_frf=controller_frf,
            band_hz=band_hz,
        )
    return _assemble(freq, S, PS, coh, H, var_term, controller_frf, band_hz, extras=extras)


def frf_from_accumulator(
    acc: WelchAccumulator,
    fs_hz: float,
    n_in: int,
    order: np.ndarray | None = None,
    *,
    settings: SpectralSettings = SpectralSettings(),
    controller_frf: Callable[[np.ndarray], np.ndarray] | None = None,
    band_hz: tuple[float, float] | None = None,
) -> FRF:
    """The Welch estimate (every output of :func:`estimate_frf`) from an accumulator fed
    with the channels ``d, u (n_in), y`` of each experiment, e.g. chunk by chunk while a
    long record is measured.

    ``order[j]`` is the experiment exciting input j (default: experiment j); ``settings``
    must be the ones :func:`welch_accumulator` was built with.
    """
    order = np.arange(acc.n_exp) if order is None else np.asarray(order)
    n_out = acc.n_channels - 1 - n_in
    freq = np.fft.rfftfreq(acc.nperseg, 1.0 / fs_hz)
    n_eff = effective_averages(acc.window, acc.step, acc.n_segments)
    if acc.compiled:  # one compiled pass over the accumulated sums, line by line
        try:
            lines, S, PS, coh, H, var_term, S_inv = acc.estimate_lines(
                n_in, order, settings.first_line, n_eff)
        except np.linalg.LinAlgError:
            raise FrfidError(_SINGULAR) from None
        freq = freq[lines]
    else:  # the same formulas in numpy, on the unscaled sums (the density scale cancels)
        freq, S, PS, coh, H, var_term, S_inv = welch_from_spectra(
            freq, acc.upper_sums(), n_eff, n_in, n_out, order, settings
        )
    return _assemble(freq, S, PS, coh, H, var_term, controller_frf, band_hz, S_inv)


def _assemble(freq, S, PS, coh, H, var_term, controller_frf, band_hz, S_inv=None,
              extras=None) -> FRF:
    H_std = np.sqrt(var_term)
    H_sens = None
    if controller_frf is not None:
        C = _controller_values(controller_frf, freq, S.shape[0])
        H_sens = sensitivity_route(S, C, S_inv)
    frf = FRF(freq, H, H_sens=H_sens, S=S, PS=PS, coherence=coh, H_std=H_std,
              extras=extras or {})
    return _restrict(frf, band_hz) if band_hz is not None else frf


def sensitivity_route(
    S: np.ndarray, C: np.ndarray, S_inv: np.ndarray | None = None
) -> np.ndarray:
    """Route 1, ``H = C^-1 (S^-1 - I)`` for a diagonal controller.

    Parameters
    ----------
    S : ndarray, shape (n, n, F), complex
        Input sensitivity u/d.
    C : ndarray, shape (n, F), complex
        Diagonal controller values C_i(f).
    S_inv : ndarray, shape (n, n, F), optional
        ``S^-1`` when already computed.

    Returns
    -------
    ndarray, shape (n, n, F), complex

    Examples
    --------
    >>> H, C = np.array([[[2.0]]]), np.array([[3.0]])
    >>> sensitivity_route(1 / (1 + C[:, None] * H), C)
    array([[[2.]]])
    """
    n = S.shape[0]
    Sinv = _inverse(S) if S_inv is None else S_inv
    return (Sinv - np.eye(n)[:, :, None]) / C[:, None, :]


# --------------------------------------------------------------------------- internals


def _check_inputs(
    d: np.ndarray,
    u: np.ndarray,
    y: np.ndarray,
    fs_hz: float,
    excited: Sequence[int] | None,
    controller_frf: Callable | None,
    label: str,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    where = f"{label}: " if label else ""
    d = np.asarray(d, dtype=float)
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    if not (np.isfinite(fs_hz) and fs_hz > 0):
        raise FrfidError(f"{where}fs: expected a positive sample rate in Hz, got {fs_hz}")
    if d.ndim != 2 or u.ndim != 3 or y.ndim != 3:
        raise FrfidError(
            f"{where}expected d (n_exp, N), u (n_exp, N, n_in), y (n_exp, N, n_out); got "
            f"{d.shape}, {u.shape}, {y.shape}"
        )
    n_exp, n = d.shape
    if u.shape[:2] != (n_exp, n) or y.shape[:2] != (n_exp, n):
        raise FrfidError(
            f"{where}u {u.shape} and y {y.shape}: expected ({n_exp}, {n}, channels) like d"
        )
    n_in = u.shape[2]
    exc = np.arange(n_exp) if excited is None else np.asarray(excited, dtype=int)
    if exc.shape != (n_exp,) or sorted(exc.tolist()) != list(range(n_in)):
        raise FrfidError(
            f"{where}expected one experiment per input (n_exp = n_in = {n_in}, each input "
            f"excited once), got n_exp = {n_exp}, excited = {exc.tolist()}"
        )
    if controller_frf is not None and y.shape[2] != n_in:
        raise FrfidError(
            f"{where}route (S^-1 - I)/C needs as many outputs as inputs, got {y.shape[2]}/{n_in}"
        )
    return d, u, y, np.argsort(exc)


def _check_values(varies: np.ndarray, finite: np.ndarray, n_in: int, label: str) -> None:
    """Refuse NaN/Inf and constant channels.

    ``varies``, ``finite``: (n_exp, C) bool, whether a channel (0 the excitation, then n_in
    inputs, then the outputs) takes more than one value over the whole record and whether
    all its samples are finite: computed by the Welch accumulator while it reads the
    segments (:meth:`~frfid.measure.welch.WelchAccumulator.checks`), so the checks cost no
    pass of their own.
    """
    where = f"{label}: " if label else ""
    groups = (("excitation", slice(0, 1)), ("input", slice(1, 1 + n_in)),
              ("output", slice(1 + n_in, None)))
    for name, sel in groups:
        if not np.all(finite[:, sel]):
            raise FrfidError(f"{where}{name}: expected finite samples, found NaN or Inf")
    if not np.all(varies[:, 0]):
        raise FrfidError(f"{where}excitation: zero variance (expected a varying signal)")
    for name, sel in groups[1:]:
        flat = np.nonzero(np.all(~varies[:, sel], axis=0))[0]
        if flat.size:
            raise FrfidError(
                f"{where}{name} channel {int(flat[0])}: zero variance in every experiment "
                "(expected a signal that responds to the excitation)"
            )


def _numpy_checks(d: np.ndarray, u: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, ...]:
    """(varies, finite) of every channel, (n_exp, C), by numpy reductions."""
    x = _stack(d, u, y)
    lo, hi = x.min(axis=-1), x.max(axis=-1)
    return hi > lo, np.isfinite(lo) & np.isfinite(hi)


def _stack(d: np.ndarray, u: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(n_exp, 1 + n_in + n_out, N): channel 0 is d, then u, then y."""
    return np.concatenate([d[:, None, :], u.transpose(0, 2, 1), y.transpose(0, 2, 1)], axis=1)


def welch_from_spectra(
    freq: np.ndarray,
    G: np.ndarray,
    n_eff: float,
    n_in: int,
    n_out: int,
    order: np.ndarray,
    settings: SpectralSettings,
) -> tuple[np.ndarray, ...]:
    """H, S, PS, coherence and var(H) from the spectral matrices of (d, u, y).

    ``G`` (n_exp, 1 + n_in + n_out, same, F) from :func:`cross_spectra` (channel 0 the
    excitation), ``order`` the experiment exciting each input; returns
    ``(freq, S, PS, coh, H, var, S_inv)`` on the lines from ``settings.first_line`` with
    excitation power. Only the upper triangle ``G[:, a, b]``, ``a <= b``, is read (the
    lower one is its conjugate), and every output is a ratio of spectra of the same line,
    so ``G`` may carry any positive scale per line: the accumulator's unscaled sums
    (:meth:`~frfid.measure.welch.WelchAccumulator.upper_sums`) give the same outputs.
    """
    k0 = settings.first_line  # DC and the lines in its main lobe are left out
    powered = np.all(G[:, 0, 0, k0:].real > 0, axis=0)  # lines with excitation power at all
    lines = slice(k0, None) if np.all(powered) else k0 + np.nonzero(powered)[0]
    freq = freq[lines]
    if not np.array_equal(order, np.arange(G.shape[0])):
        G = G[order]  # experiment j now excites input j (one copy)
    G = G[..., lines]
    iu = slice(1, 1 + n_in)
    iy = slice(1 + n_in, 1 + n_in + n_out)
    Gdd = G[:, 0, 0].real  # (n_in, F)
    Gud = np.conj(G[:, 0, iu])  # (exp, n_in, F): G[:, iu, 0]
    Gyd = np.conj(G[:, 0, iy])  # (exp, n_out, F): G[:, iy, 0]
    S = (Gud / Gdd[:, None]).transpose(1, 0, 2)
    PS = (Gyd / Gdd[:, None]).transpose(1, 0, 2)
    Sinv = _inverse(S)  # (n_in, n_in, F)
    H = np.einsum("iaf,ajf->ijf", PS, Sinv)  # PS S^-1
    Gyy = np.einsum("eiif->eif", G[:, iy, iy]).real  # (exp, n_out, F)
    with np.errstate(divide="ignore", invalid="ignore"):
        coh = np.abs(Gyd) ** 2 / (Gdd[:, None] * Gyy)
    coh = np.nan_to_num(np.clip(coh, 0.0, 1.0)).transpose(1, 0, 2)
    # Residual v = y - H u per experiment: G_vv = G_yy - 2 Re(H G_uy) + H G_uu H^*.
    Guy = G[:, iu, iy]  # (exp, n_in, n_out, F): E[u_a y_i^*]
    cross = np.einsum("iaf,eaif->eif", H, Guy).real
    quad = _hermitian_form(H, G[:, iu, iu])
    Gvv = np.maximum(Gyy - 2 * cross + quad, 0.0)  # (exp, n_out, F)
    var = np.einsum("kif,kjf->ijf", Gvv / (Gdd[:, None] * n_eff), np.abs(Sinv) ** 2)
    return freq, S, PS, coh, H, var, Sinv


def _hermitian_form(H: np.ndarray, Guu: np.ndarray) -> np.ndarray:
    """``Re sum_ab H[i, a] Guu[e, a, b] conj(H[i, b])``, (exp, n_out, F), for the Hermitian
    ``Guu`` (exp, n_in, n_in, F) given by its upper triangle ``a <= b`` (the lower one is
    not read): the diagonal terms plus twice the real part of each pair ``a < b``, with no
    full Hermitian copy of ``Guu`` and no (exp, n_out, n_in, F) intermediate."""
    Hr, Hi = H.real, H.imag
    diag = np.einsum("eaaf->eaf", Guu).real
    out = np.einsum("iaf,eaf->eif", Hr * Hr + Hi * Hi, diag)
    for a in range(H.shape[1]):
        for b in range(a + 1, H.shape[1]):
            pr = Hr[:, a] * Hr[:, b] + Hi[:, a] * Hi[:, b]  # H_ia conj(H_ib), (n_out, F)
            pi = Hi[:, a] * Hr[:, b] - Hr[:, a] * Hi[:, b]
            g = Guu[:, a, b]
            out += 2.0 * (pr * g.real[:, None] - pi * g.imag[:, None])
    return out


def _inverse(S: np.ndarray) -> np.ndarray:
    """S^-1 per line, (n, n, F); a singular S is a one-line error."""
    try:
        return np.linalg.inv(S.transpose(2, 0, 1)).transpose(1, 2, 0)
    except np.linalg.LinAlgError:
        raise FrfidError(_SINGULAR) from None


_SINGULAR = (
    "input sensitivity S = u/d is singular on some line: the inputs do not respond "
    "independently to the excitations (one experiment per input is needed)"
)


def _multisine_estimate(d, u, y, fs_hz, order, info: MultisineInfo, label: str):
    where = f"{label}: " if label else ""
    n_in, n_out = u.shape[2], y.shape[2]
    p, t0 = info.period_samples, info.transient_periods
    n_per = d.shape[1] // p - t0
    if n_per < 2:
        raise FrfidError(
            f"{where}record too short: {d.shape[1]} samples hold {d.shape[1] // p} multisine "
            f"periods of {p}; expected transient_periods ({t0}) + at least 2"
        )
    x = _stack(d, u, y)[order][:, :, t0 * p : (t0 + n_per) * p]
    X = np.fft.rfft(x.reshape(x.shape[0], x.shape[1], n_per, p), axis=-1)[..., info.bins]
    Xm = X.mean(axis=2)  # (exp, C, L)
    iu = slice(1, 1 + n_in)
    iy = slice(1 + n_in, 1 + n_in + n_out)
    Dm = Xm[:, 0]  # (exp, L)
    if np.any(np.abs(Dm) == 0):
        raise FrfidError(f"{where}excitation: no power on some multisine line")
    S = (Xm[:, iu] / Dm[:, None]).transpose(1, 0, 2)
    PS = (Xm[:, iy] / Dm[:, None]).transpose(1, 0, 2)
    H = _solve_right(PS, S)
    Dp, Yp, Up = X[:, 0], X[:, iy], X[:, iu]  # (exp, [ch,] P, L)
    num = np.abs(np.sum(Yp * np.conj(Dp)[:, None], axis=2)) ** 2
    den = np.sum(np.abs(Yp) ** 2, axis=2) * np.sum(np.abs(Dp) ** 2, axis=1)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        coh = np.nan_to_num(np.clip(num / den, 0.0, 1.0)).transpose(1, 0, 2)
    V = Yp - np.einsum("iaf,eapf->eipf", H, Up)  # residual per period (exp, n_out, P, L)
    Vm = V.mean(axis=2, keepdims=True)
    var_mean = np.sum(np.abs(V - Vm) ** 2, axis=2) / ((n_per - 1) * n_per)  # (exp, n_out, L)
    Sinv = np.linalg.inv(S.transpose(2, 0, 1)).transpose(1, 2, 0)
    var = np.einsum("kif,kjf->ijf", var_mean / np.abs(Dm[:, None]) ** 2, np.abs(Sinv) ** 2)
    freq = info.bins * fs_hz / p
    return freq, S, PS, coh, H, var


def _solve_right(PS: np.ndarray, S: np.ndarray) -> np.ndarray:
    """H = PS S^-1 per line: solve S^T H^T = PS^T on stacked (F, n, n) matrices."""
    A = S.transpose(2, 1, 0)  # (F, n_in, n_in) = S^T
    B = PS.transpose(2, 1, 0)  # (F, n_in, n_out) = PS^T
    try:
        return np.linalg.solve(A, B).transpose(2, 1, 0)
    except np.linalg.LinAlgError:
        raise FrfidError(
            "input sensitivity S = u/d is singular on some line: the inputs do not respond "
            "independently to the excitations (one experiment per input is needed)"
        ) from None


def _controller_values(controller_frf: Callable, freq: np.ndarray, n_in: int) -> np.ndarray:
    C = np.asarray(controller_frf(freq), dtype=complex)
    if C.shape != (n_in, freq.size):
        raise FrfidError(
            f"controller_frf: expected values of shape ({n_in}, {freq.size}), got {C.shape}"
        )
    if np.any(C == 0):
        raise FrfidError("controller_frf: the controller is zero on some line")
    return C


def _restrict(frf: FRF, band_hz: tuple[float, float]) -> FRF:
    lo, hi = band_hz
    keep = (frf.freq_hz >= lo) & (frf.freq_hz <= hi)
    if not np.any(keep):
        raise FrfidError(f"band_hz: no frequency line in {band_hz} Hz")

    def pick(a: np.ndarray | None) -> np.ndarray | None:
        return None if a is None else a[..., keep]

    return FRF(
        frf.freq_hz[keep],
        frf.H[..., keep],
        H_sens=pick(frf.H_sens),
        S=pick(frf.S),
        PS=pick(frf.PS),
        coherence=pick(frf.coherence),
        H_std=pick(frf.H_std),
        extras={k: v[..., keep] for k, v in frf.extras.items()},
    )
