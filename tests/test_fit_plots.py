"""Fit plots (frfid.fit.plots)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from frfid.fit import fit_frf
from frfid.fit.plots import plot_fit


def test_plot_writes_a_png(tmp_path: Path) -> None:
    f = np.arange(0.25, 100, 0.25)
    s = 2j * np.pi * f
    H = 1.25 / (s * (0.1 * s + 1))
    r = fit_frf(f, H, 0.01 * np.abs(H))
    out = plot_fit(r, f, H, 0.01 * np.abs(H), tmp_path / "sub" / "joint1.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert out.stat().st_size > 20_000
