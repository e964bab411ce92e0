"""FitResult and named parameters (frfid.fit.result)."""

from __future__ import annotations

import numpy as np
import pytest

from frfid.fit import fit_frf
from frfid.fit.models import Coefficients, ModelStructure
from frfid.fit.result import element_name, named_parameters


def test_element_names() -> None:
    assert element_name(2, 2) == "joint3"
    assert element_name(0, 1) == "element12"


def test_joint_parameters_and_propagated_errors() -> None:
    cov = np.array([[0.02**2, 0.0], [0.0, 0.001**2]])
    p = named_parameters(Coefficients([2.0], [1.0, 0.1]), cov, ModelStructure())
    assert p["K"] == {"value": 2.0, "std": pytest.approx(0.02)}
    assert p["b"]["value"] == pytest.approx(0.5)
    assert p["b"]["std"] == pytest.approx(0.02 / 4)  # d(1/K) = dK / K^2
    assert p["J"]["value"] == pytest.approx(0.05)


def test_mode_parameters_of_a_two_mass_model() -> None:
    wa, wr = 2 * np.pi * 10, 2 * np.pi * 20
    num = np.array([1.0, 2 * 0.05 / wa, 1 / wa**2]) * 3.0
    den = np.polynomial.polynomial.polymul([1, 0.1], [1, 2 * 0.02 / wr, 1 / wr**2])
    p = named_parameters(Coefficients(num, den), np.eye(6) * 1e-12, ModelStructure(2, 4, 1))
    assert p["K"]["value"] == pytest.approx(3.0)
    assert p["resonance1_hz"]["value"] == pytest.approx(20.0)
    assert p["resonance1_damping"]["value"] == pytest.approx(0.02)
    assert p["antiresonance1_hz"]["value"] == pytest.approx(10.0)
    assert p["antiresonance1_damping"]["value"] == pytest.approx(0.05)


def test_summary_and_frequency_response() -> None:
    f = np.logspace(-1, 1.3, 100)
    s = 2j * np.pi * f
    r = fit_frf(f, 2.0 / (s * (0.1 * s + 1)), element=(1, 1))
    summary = r.summary()
    assert summary["element"] == "joint2" and summary["output"] == 2
    assert summary["form"] == "K/(s*(tau*s+1))"
    np.testing.assert_allclose(r.frequency_response(f), 2.0 / (s * (0.1 * s + 1)), rtol=1e-9)
