"""Tests of frfid.measure.excitation: noise and multisine signals against their definitions."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from frfid.errors import FrfidError
from frfid.measure.excitation import (
    ExcitationSpec,
    make_excitation,
    multisine_lines,
    period_samples,
)

FS = 4000.0


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2)))


def test_noise_rms_is_exact_and_power_stays_in_band():
    spec = ExcitationSpec(band_hz=(5.0, 100.0))
    x = make_excitation(spec, 80_000, FS, 1.5, np.random.default_rng(3)).signal
    assert rms(x) == pytest.approx(1.5, rel=1e-12)
    p = np.abs(np.fft.rfft(x)) ** 2
    f = np.fft.rfftfreq(x.size, 1 / FS)
    # Zero-phase Butterworth: the power spectrum is |H(f)|^4 of the order-4 band-pass. The
    # fraction of power outside 4-125 Hz must match that analytic figure; 40000 periodogram
    # lines average the chi-square scatter to a few percent.
    sos = signal.butter(4, [5.0, 100.0], btype="bandpass", fs=FS, output="sos")
    _, h = signal.sosfreqz(sos, worN=f, fs=FS)
    outside = (f > 125.0) | (f < 4.0)
    expected = np.sum(np.abs(h[outside]) ** 4) / np.sum(np.abs(h) ** 4)
    assert p[outside].sum() / p.sum() == pytest.approx(expected, rel=0.1)
    assert expected < 0.02
    assert x.mean() == pytest.approx(0.0, abs=1e-12)


def test_noise_low_pass_and_white_edges():
    rng = np.random.default_rng(0)
    low = make_excitation(ExcitationSpec(band_hz=(0.0, 50.0)), 40_000, FS, 1.0, rng).signal
    white = make_excitation(ExcitationSpec(band_hz=(0.0, 3000.0)), 40_000, FS, 1.0, rng)
    assert rms(low) == pytest.approx(1.0) and rms(white.signal) == pytest.approx(1.0)
    assert white.lines_hz is None and white.period_samples is None
    p = np.abs(np.fft.rfft(low)) ** 2
    f = np.fft.rfftfreq(low.size, 1 / FS)
    # low-pass order 4, run twice: |H|^4 = (1 + (f/50)^8)^-2 is 1/4 at 50 Hz, < 1e-4 at 160 Hz
    assert p[f > 160].sum() / p.sum() < 1e-4
    # full band: white, the power is spread evenly (half of it above fs/4)
    pw = np.abs(np.fft.rfft(white.signal)) ** 2
    assert pw[f > 1000].sum() / pw.sum() == pytest.approx(0.5, abs=0.02)


def test_noise_is_deterministic_for_a_seed():
    spec = ExcitationSpec()
    a = make_excitation(spec, 10_000, FS, 1.0, np.random.default_rng(7)).signal
    b = make_excitation(spec, 10_000, FS, 1.0, np.random.default_rng(7)).signal
    c = make_excitation(spec, 10_000, FS, 1.0, np.random.default_rng(8)).signal
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


def test_multisine_is_periodic_and_only_excites_its_lines():
    spec = ExcitationSpec(kind="multisine", band_hz=(2.0, 150.0), period_s=0.5)
    ex = make_excitation(spec, 5 * 2000, FS, 0.8, np.random.default_rng(1))
    p = ex.period_samples
    assert p == 2000
    assert np.allclose(ex.signal[p:], ex.signal[:-p], rtol=0, atol=1e-14)
    assert rms(ex.signal) == pytest.approx(0.8, rel=1e-12)
    spectrum = np.fft.rfft(ex.signal[:p])
    mask = np.zeros(spectrum.size, bool)
    mask[ex.bins] = True
    # Leakage-free by construction: outside the lines only rounding (~1e-16 of the lines).
    assert np.abs(spectrum[~mask]).max() < 1e-10 * np.abs(spectrum[mask]).min()
    # Flat shaping: every line has the same amplitude.
    assert np.allclose(np.abs(spectrum[mask]), np.abs(spectrum[mask]).mean(), rtol=1e-10)
    assert np.allclose(ex.lines_hz, ex.bins * FS / p)
    assert ex.lines_hz.min() >= 2.0 and ex.lines_hz.max() <= 150.0


def test_multisine_pink_shaping_and_line_step():
    spec = ExcitationSpec(
        kind="multisine", band_hz=(1.0, 100.0), period_s=1.0, shaping="pink", line_step=3
    )
    ex = make_excitation(spec, 4000, FS, 1.0, np.random.default_rng(2))
    assert np.array_equal(ex.bins, np.arange(1, 101)[::3])
    a = np.abs(np.fft.rfft(ex.signal)[ex.bins])
    # pink: amplitude proportional to 1/sqrt(f) (equal power per decade)
    assert np.allclose(a * np.sqrt(ex.lines_hz), (a * np.sqrt(ex.lines_hz))[0], rtol=1e-10)


def test_schroeder_phases_give_a_low_crest_factor():
    spec = ExcitationSpec(kind="multisine", band_hz=(1.0, 200.0), period_s=1.0, phases="schroeder")
    ex = make_excitation(spec, 4000, FS, 1.0, np.random.default_rng(0))
    crest = np.abs(ex.signal).max() / rms(ex.signal)
    # Schroeder's phases give a crest factor near 1.7 for a flat multisine with many lines
    # (random phases typically 3-4); no randomness is involved here.
    assert crest < 2.0
    spec_r = ExcitationSpec(kind="multisine", band_hz=(1.0, 200.0), period_s=1.0)
    crest_r = [
        np.abs(s).max() / rms(s)
        for s in (make_excitation(spec_r, 4000, FS, 1.0, np.random.default_rng(k)).signal
                  for k in range(5))
    ]
    assert crest < min(crest_r)


def test_multisine_lines_and_period_samples():
    spec = ExcitationSpec(kind="multisine", band_hz=(0.0, 10.0), period_s=0.25)
    assert period_samples(spec, 1000.0) == 250
    assert np.array_equal(multisine_lines(spec, 1000.0), [1, 2])  # 4 Hz, 8 Hz; never DC
    with pytest.raises(FrfidError, match="no multisine line"):
        multisine_lines(ExcitationSpec(kind="multisine", band_hz=(1.1, 1.9)), 1000.0)
    with pytest.raises(FrfidError, match="period_s"):
        period_samples(ExcitationSpec(kind="multisine", period_s=1e-4), 1000.0)


def test_spec_json_round_trip_and_validation():
    spec = ExcitationSpec(kind="multisine", rms_nm=0.5, band_hz=(1, 50), phases="schroeder")
    back = ExcitationSpec.from_json(spec.to_json())
    assert back == spec and back.band_hz == (1.0, 50.0)
    for bad in (
        {"kind": "chirp"},
        {"band_hz": (10.0, 5.0)},
        {"rms_nm": -1.0},
        {"phases": "zero"},
        {"shaping": "blue"},
        {"transient_periods": -1},
        {"period_s": 0.0},
    ):
        with pytest.raises(FrfidError):
            ExcitationSpec(**bad)
    with pytest.raises(FrfidError, match="unknown"):
        ExcitationSpec.from_json({"kind": "noise", "colour": "red"})
    with pytest.raises(FrfidError, match="rms"):
        make_excitation(ExcitationSpec(), 100, FS, 0.0, np.random.default_rng(0))
