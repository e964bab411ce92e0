"""frfid.tune.structure: the controller C(s) = k (s/wz+1)/(s/wp+1) (s+wi)/s 1/(s/wlp+1)."""

from __future__ import annotations

import control
import numpy as np
import pytest

from frfid.errors import FrfidError
from frfid.tune.structure import (
    ControllerParams,
    controller_response,
    controller_tf,
    params_from_tf,
)

P = ControllerParams(k=3.0, wz=12.0, wp=50.0, wi=5.0, wlp=125.0)


def test_transfer_function_matches_the_factored_response():
    # Two independent evaluations (polynomial product in python-control vs factor by
    # factor); agreement to 1e-12 relative is round-off only.
    w = np.logspace(-2, 4, 300)
    c_tf = controller_tf(P)(1j * w)
    assert np.allclose(c_tf, controller_response(P, w), rtol=1e-12)


def test_poles_and_zeros_are_the_parameters():
    C = controller_tf(P)
    assert np.allclose(np.sort(C.poles().real), [-125.0, -50.0, 0.0])
    assert np.allclose(np.sort(C.zeros().real), [-12.0, -5.0])


def test_gain_is_k_between_integrator_and_lead():
    # With wi << w << wz, C ~ k: the PI factor and lead are ~1 there.
    p = ControllerParams(k=2.0, wz=1e4, wp=1e5, wi=1e-3, wlp=1e6)
    assert abs(controller_response(p, [1.0])[0]) == pytest.approx(2.0, rel=1e-3)


def test_round_trip_params_tf():
    q = params_from_tf(controller_tf(P))
    assert np.allclose([q.k, q.wz, q.wp, q.wi, q.wlp], [3.0, 12.0, 50.0, 5.0, 125.0])


def test_round_trip_with_a_lag_uses_the_hint():
    lag = ControllerParams(k=1.0, wz=30.0, wp=10.0, wi=40.0, wlp=5.0)
    q = params_from_tf(controller_tf(lag), like=lag)
    assert np.allclose([q.k, q.wz, q.wp, q.wi, q.wlp], [1.0, 30.0, 10.0, 40.0, 5.0])


def test_wrong_structure_is_rejected():
    with pytest.raises(FrfidError, match="2 zeros and 3 poles"):
        params_from_tf(control.tf([1.0], [1.0, 1.0]))


@pytest.mark.parametrize("field", ["k", "wz", "wp", "wi", "wlp"])
def test_non_positive_parameter_is_rejected(field):
    values = {"k": 1.0, "wz": 1.0, "wp": 2.0, "wi": 0.5, "wlp": 10.0, field: 0.0}
    with pytest.raises(FrfidError, match=field):
        ControllerParams(**values)
