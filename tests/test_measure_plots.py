"""Tests of frfid.measure.plots: Bode/coherence PNGs of an FRF matrix."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from frfid.errors import FrfidError  # noqa: E402
from frfid.frf import FRF  # noqa: E402
from frfid.measure.plots import _bode_figure, plot_frf  # noqa: E402


def _frf(n: int = 2) -> FRF:
    f = np.logspace(0, 2, 60)
    h = 1 / (2j * np.pi * f * (0.05 * 2j * np.pi * f + 1))
    H = np.stack([np.stack([h * (1 if i == j else 0.03) for j in range(n)]) for i in range(n)])
    return FRF(f, H, H_sens=1.01 * H, H_std=0.1 * np.abs(H), coherence=np.full(H.shape, 0.95))


def test_writes_two_pngs(tmp_path):
    files = plot_frf(_frf(), tmp_path / "plots", title="t", prefix="x_")
    assert [p.name for p in files] == ["x_bode.png", "x_coherence.png"]
    for p in files:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000


def test_bode_panels_hold_the_data_of_both_routes():
    frf = _frf()
    fig = _bode_figure(plt, frf, None, [["a", "b"], ["c", "d"]], "t")
    mags = fig.axes[::2]  # magnitude, phase, magnitude, phase, ... in row-major order
    assert [ax.get_title() for ax in mags] == ["a", "b", "c", "d"]
    lines = mags[1].get_lines()  # element (0, 1): PS/S then (1/S-1)/C
    np.testing.assert_allclose(lines[0].get_ydata(), np.abs(frf.H[0, 1]))
    np.testing.assert_allclose(lines[1].get_ydata(), np.abs(frf.H_sens[0, 1]))
    phase = fig.axes[1].get_lines()[0].get_ydata()
    np.testing.assert_allclose(phase, np.degrees(np.unwrap(np.angle(frf.H[0, 0]))))
    plt.close(fig)


def test_band_and_folder_errors(tmp_path):
    with pytest.raises(FrfidError, match="fewer than 2 FRF lines"):
        plot_frf(_frf(1), tmp_path, band_hz=(500.0, 600.0))
    (tmp_path / "file").write_text("x")
    with pytest.raises(FrfidError, match="cannot create the folder"):
        plot_frf(_frf(1), tmp_path / "file")
