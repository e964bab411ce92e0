"""Model structures and the stable parametrisation (frfid.fit.models)."""

from __future__ import annotations

import numpy as np
import pytest

from frfid.errors import FrfidError
from frfid.fit.models import (
    Coefficients,
    ModelStructure,
    coefficients_to_theta,
    denormalise,
    evaluate,
    parse_order,
    reflect_unstable,
    theta_to_coefficients,
)


def test_parse_order() -> None:
    assert parse_order("2/4") == (2, 4)
    assert parse_order(" 0 / 2 ") == (0, 2)


@pytest.mark.parametrize("text", ["2-4", "a/b", "2/", "/4", "2/4/6", "-1/2", "1.5/3"])
def test_parse_order_rejects_bad_syntax(text: str) -> None:
    with pytest.raises(FrfidError, match="expected NUM/DEN"):
        parse_order(text)


@pytest.mark.parametrize(
    ("m", "n", "k", "match"),
    [(3, 2, 1, "proper"), (0, 2, 3, "integrators"), (0, 0, 0, "DEN"), (0, 1, 2, "integrator"),
     (0, 40, 1, "DEN")],
)
def test_structure_rejects_bad_orders(m: int, n: int, k: int, match: str) -> None:
    with pytest.raises(FrfidError, match=match):
        ModelStructure(m, n, k)


def test_joint_model_counts() -> None:
    joint = ModelStructure()
    assert joint.is_joint_model and joint.n_params == 2 and joint.n_free_den == 1
    assert ModelStructure(0, 2, 1, delay=True).n_params == 3
    assert not ModelStructure(2, 4, 1).is_joint_model


def test_theta_round_trip_of_a_stable_model() -> None:
    # (1 + 0.3 s)(1 + 0.02 s + 0.01 s^2)(1 + 0.5 s): a degree-4 stable D, free numerator
    den = np.polynomial.polynomial.polymul(
        np.polynomial.polynomial.polymul([1, 0.3], [1, 0.02, 0.01]), [1, 0.5])
    st = ModelStructure(2, 5, 1)
    coef = Coefficients([2.0, -0.4, 0.05], den)
    back = theta_to_coefficients(coefficients_to_theta(coef, st), st)
    np.testing.assert_allclose(back.den, den, rtol=1e-10)
    np.testing.assert_allclose(back.num, coef.num, rtol=1e-12)


def test_theta_of_a_shortened_start_keeps_every_parameter() -> None:
    # A start whose top coefficient vanished (den [1] for a one-pole structure) is the
    # same polynomial as [1, 0]: it maps to a full theta, i.e. a very far stable pole.
    st = ModelStructure(0, 2, 1)
    theta = coefficients_to_theta(Coefficients([2.0], [1.0]), st)
    assert theta.size == st.n_params
    back = theta_to_coefficients(theta, st)
    assert back.den.size == 2 and 0 < back.den[1] < 1e-12
    np.testing.assert_allclose(back.num, [2.0])


def test_theta_reflects_unstable_roots_keeping_the_magnitude() -> None:
    den = np.array([1.0, -0.2, 1.0])  # poles with positive real part
    st = ModelStructure(0, 2, 0)
    stable = theta_to_coefficients(coefficients_to_theta(Coefficients([1.0], den), st), st)
    assert np.all(np.polynomial.polynomial.polyroots(stable.den).real < 0)
    s = 1j * np.linspace(0.1, 3, 50)
    np.testing.assert_allclose(
        np.abs(np.polynomial.polynomial.polyval(s, stable.den)),
        np.abs(np.polynomial.polynomial.polyval(s, den)), rtol=1e-10)


def test_minimum_phase_parametrisation_keeps_zeros_left() -> None:
    st = ModelStructure(2, 4, 1, minimum_phase=True)
    # den: a complex pair (damping 0.001 + exp(-1) = 0.37, theta maps back uniquely) and
    # a real pole
    theta = np.array([3.0, -1.0, -2.0, -1.0, -0.5, 0.3])
    coef = theta_to_coefficients(theta, st)
    assert np.all(np.polynomial.polynomial.polyroots(coef.num).real < 0)
    assert np.all(np.polynomial.polynomial.polyroots(coef.den).real < 0)
    np.testing.assert_allclose(coefficients_to_theta(coef, st), theta, rtol=1e-9)


def test_reflect_unstable_polynomial() -> None:
    out = reflect_unstable(np.array([1.0, -3.0, 2.0]))  # roots 0.5, 1 -> -0.5, -1
    np.testing.assert_allclose(out, [1.0, 3.0, 2.0])


def test_denormalise_is_the_same_model() -> None:
    # The model in s' = s / w0 and H' = H / h0, mapped back, gives the same H(s).
    coef_n = Coefficients([1.3, 0.2], [1.0, 0.7, 0.4], delay=0.05)
    w0, h0, k = 30.0, 0.02, 1
    phys = denormalise(coef_n, k, w0, h0)
    s = 1j * np.array([1.0, 10.0, 100.0])
    np.testing.assert_allclose(evaluate(phys, k, s), h0 * evaluate(coef_n, k, s / w0), rtol=1e-12)
