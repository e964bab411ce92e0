"""Tests of frfid.measure.plots: the Bode + coherence figure of an FRF matrix."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure

from frfid.errors import FrfidError
from frfid.frf import FRF
from frfid.measure.plots import bode_figure, plot_frf, readable_phase_deg


def _frf(n: int = 2) -> FRF:
    f = np.logspace(0, 2, 60)
    h = 1 / (2j * np.pi * f * (0.05 * 2j * np.pi * f + 1))
    H = np.stack([np.stack([h * (1 if i == j else 0.03) for j in range(n)]) for i in range(n)])
    return FRF(f, H, H_sens=1.01 * H, H_std=0.1 * np.abs(H), coherence=np.full(H.shape, 0.95))


def test_writes_one_png(tmp_path):
    files = plot_frf(_frf(), tmp_path / "plots", title="t", prefix="x_")
    assert [p.name for p in files] == ["x_bode.png"]
    assert files[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and files[0].stat().st_size > 10_000


def test_bode_panels_hold_both_routes_phase_and_coherence_threshold():
    frf = _frf()
    fig = bode_figure(frf, title="t")
    assert isinstance(fig, Figure)
    mags = fig.axes[::3]  # magnitude, phase, coherence per cell, row-major
    assert [ax.get_title() for ax in mags] == ["joint1 / joint1", "joint1 / joint2",
                                               "joint2 / joint1", "joint2 / joint2"]
    lines = mags[1].get_lines()  # element (0, 1): PS/S solid, then (1/S-1)/C dashed
    np.testing.assert_allclose(lines[0].get_ydata(), np.abs(frf.H[0, 1]))
    np.testing.assert_allclose(lines[1].get_ydata(), np.abs(frf.H_sens[0, 1]))
    assert lines[0].get_linestyle() == "-" and lines[1].get_linestyle() == "--"
    # phase of 1/(s (0.05 s + 1)): -90 deg at low frequency, unwrapped from there
    phase = fig.axes[1].get_lines()[0].get_ydata()
    truth = -90 - np.degrees(np.arctan(0.05 * 2 * np.pi * frf.freq_hz))
    np.testing.assert_allclose(phase, truth, atol=1e-9)
    coh = fig.axes[2]
    assert [line.get_ydata()[0] for line in coh.get_lines()] == [0.95, 0.8]  # data, threshold
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "H = PS/S" in labels and "H = (1/S-1)/C" in labels
    assert "coherence threshold 0.8" in labels


def test_noisy_phase_is_wrapped_and_clean_phase_is_not():
    rng = np.random.default_rng(0)
    f = np.linspace(1, 100, 400)
    noisy = rng.standard_normal(400) + 1j * rng.standard_normal(400)
    ph, wrapped = readable_phase_deg(noisy)
    assert wrapped and np.nanmax(np.abs(ph)) <= 180
    # the wrapped values are the angles themselves (NaN only at the wraps)
    ok = np.isfinite(ph)
    np.testing.assert_allclose(np.exp(1j * np.radians(ph[ok])), np.exp(1j * np.angle(noisy[ok])))
    delay = np.exp(-2j * np.pi * f * 0.002)  # 72 deg at 100 Hz: unwrapped
    ph, wrapped = readable_phase_deg(-delay)
    assert not wrapped and ph[0] == pytest.approx(180 - 0.72, abs=1e-9)


def test_band_and_folder_errors(tmp_path):
    with pytest.raises(FrfidError, match="fewer than 2 FRF lines"):
        plot_frf(_frf(1), tmp_path, band_hz=(500.0, 600.0))
    (tmp_path / "file").write_text("x")
    with pytest.raises(FrfidError, match="cannot create the folder"):
        plot_frf(_frf(1), tmp_path / "file")
