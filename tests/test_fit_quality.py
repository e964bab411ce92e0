"""Fit quality figures and covariance (frfid.fit.quality)."""

from __future__ import annotations

import numpy as np
import pytest

from frfid.errors import FrfidError
from frfid.fit.quality import covariance, delta_method, fit_quality


def test_are_mre_definitions() -> None:
    H = np.array([1.0, 2.0j, -4.0])
    model = H + np.array([0.1, 0.0, 0.2])
    q = fit_quality(H, model, None, 0)
    assert q.are == pytest.approx(np.sqrt(0.05) / np.sqrt(21))
    assert q.mre == pytest.approx(0.1)
    assert q.chi2 is None and q.verdict is None


def test_chi2_is_one_for_noise_and_large_for_model_error() -> None:
    # Complex Gaussian errors of standard deviation sigma (E|e|^2 = sigma^2): chi2 ~ 1.
    rng = np.random.default_rng(0)
    n = 4000
    sigma = np.full(n, 0.01)
    e = sigma * (rng.standard_normal(n) + 1j * rng.standard_normal(n)) / np.sqrt(2)
    H = np.ones(n, complex)
    q = fit_quality(H + e, H, sigma, 2)
    assert q.chi2 == pytest.approx(1.0, abs=3 * np.sqrt(2 / q.dof))
    assert q.verdict == "noise"
    q_bad = fit_quality(H + e, H * 1.02, sigma, 2)  # a 2 % model error, twice the noise
    assert q_bad.chi2 > 4 and q_bad.verdict == "model error"


def test_no_lines() -> None:
    q = fit_quality(np.empty(0, complex), np.empty(0, complex), None, 0)
    assert q.are is None and q.n_lines == 0


def test_covariance_of_a_linear_model_matches_ols() -> None:
    # For r = y - A x the formula is the textbook OLS covariance s^2 (A^T A)^-1.
    rng = np.random.default_rng(1)
    A = rng.standard_normal((50, 3))
    r = rng.standard_normal(50)
    cov = covariance(-A, r)
    s2 = r @ r / 47
    np.testing.assert_allclose(cov, s2 * np.linalg.inv(A.T @ A), rtol=1e-10)


def test_covariance_rejects_a_singular_jacobian() -> None:
    A = np.ones((10, 2))
    with pytest.raises(FrfidError, match="cannot determine all parameters"):
        covariance(A, np.ones(10))


def test_delta_method_of_a_ratio() -> None:
    # J = tau / K: var = (1/K)^2 var_tau + (tau/K^2)^2 var_K for independent K, tau
    x = np.array([2.0, 0.1])
    cov = np.diag([0.01**2, 0.001**2])
    v, s = delta_method(lambda p: np.array([p[1] / p[0]]), x, cov)
    expect = np.sqrt((0.001 / 2) ** 2 + (0.1 / 4 * 0.01) ** 2)
    assert v[0] == pytest.approx(0.05)
    assert s[0] == pytest.approx(expect, rel=1e-6)
