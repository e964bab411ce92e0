"""Output-error refinement (frfid.fit.refine)."""

from __future__ import annotations

import numpy as np

from frfid.fit.linear import sanathanan_koerner
from frfid.fit.models import Coefficients, ModelStructure
from frfid.fit.refine import refine


def test_refine_from_a_poor_start_reaches_the_truth() -> None:
    s = 1j * np.logspace(-1, 1, 80)
    H = 2.0 / (s * (0.5 * s + 1))
    r = refine(s, H, 1 / np.abs(H), ModelStructure(), Coefficients([1.0], [1.0, 2.0]))
    np.testing.assert_allclose([r.coef.num[0], r.coef.den[1]], [2.0, 0.5], rtol=1e-8)
    assert r.cost < 1e-20 < r.start_cost


def test_refine_lowers_the_output_error_of_the_sk_solution() -> None:
    # SK minimises a reweighted equation error, not the output error: with noise the
    # output-error cost after refinement is never above SK's (refine keeps the better).
    rng = np.random.default_rng(0)
    s = 1j * np.logspace(-1, 1, 120)
    H0 = (1 + 0.05 * s) / (s * (1 + 0.3 * s) * (1 + 0.02 * s + 0.04 * s**2))
    H = H0 * (1 + 0.05 * (rng.standard_normal(120) + 1j * rng.standard_normal(120)))
    w = 1 / np.abs(H0)
    st = ModelStructure(1, 4, 1)
    sk, _ = sanathanan_koerner(s, H, w, st)
    r = refine(s, H, w, st, sk)
    assert r.cost <= r.start_cost
    assert np.all(np.polynomial.polynomial.polyroots(r.coef.den).real < 0)
