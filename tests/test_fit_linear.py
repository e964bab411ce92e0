"""Levy and Sanathanan-Koerner linear fits (frfid.fit.linear)."""

from __future__ import annotations

import numpy as np

from frfid.fit.linear import levy, levy_fit, sanathanan_koerner
from frfid.fit.models import ModelStructure


def two_mass(s: np.ndarray) -> np.ndarray:
    """K (s^2/wa^2 + 2 za s/wa + 1) / (s (tau s + 1) (s^2/wr^2 + 2 zr s/wr + 1))."""
    wa, wr = 2 * np.pi * 24.0, 2 * np.pi * 33.0
    num = s**2 / wa**2 + 0.08 * s / wa + 1
    den = s * (0.06 * s + 1) * (s**2 / wr**2 + 0.06 * s / wr + 1)
    return 6.0 * num / den


def test_levy_is_exact_on_noise_free_data() -> None:
    # Noise-free data of the model's own structure: the equation error is zero at the truth.
    s = 1j * np.logspace(-1, 1, 60)
    H = (0.5 + 0.2 * s) / (s**2 * (1 + 0.3 * s + 0.05 * s**2))
    c = levy(s, H, np.ones(60), ModelStructure(1, 4, 2))
    np.testing.assert_allclose(c.num, [0.5, 0.2], rtol=1e-8)
    np.testing.assert_allclose(c.den, [1.0, 0.3, 0.05], rtol=1e-8)


def test_sk_two_mass_noise_free() -> None:
    f = np.logspace(-1, 2, 300)
    s_phys = 2j * np.pi * f
    w0 = np.exp(np.mean(np.log(2 * np.pi * f)))
    H = two_mass(s_phys)
    c, iters = sanathanan_koerner(s_phys / w0, H, 1 / np.abs(H), ModelStructure(2, 4, 1))
    roots = np.polynomial.polynomial.polyroots(c.num) * w0
    assert abs(np.abs(roots[0]) / (2 * np.pi * 24.0) - 1) < 1e-6
    assert iters >= 2


def test_levy_fit_baseline_returns_descending_physical_coefficients() -> None:
    f = np.logspace(-1, 1.3, 100)
    s = 2j * np.pi * f
    num, den = levy_fit(f, 1.25 / (s * (0.1 * s + 1)), ModelStructure())
    np.testing.assert_allclose(num, [1.25], rtol=1e-9)
    np.testing.assert_allclose(den, [0.1, 1.0, 0.0], rtol=1e-9, atol=1e-15)

