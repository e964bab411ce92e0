"""Tests of frfid.frf: shapes, units and python-control conversion."""

from __future__ import annotations

import control
import numpy as np
import pytest

from frfid.errors import FrfidError
from frfid.frf import FRF


def test_to_frd_uses_rad_per_s_and_python_control_order() -> None:
    f = np.array([1.0, 2.0, 5.0])
    H = np.arange(2 * 3 * 3).reshape(2, 3, 3) + 1j
    frd = FRF(f, H).to_frd()
    assert isinstance(frd, control.FrequencyResponseData)
    np.testing.assert_allclose(frd.omega, 2 * np.pi * f)
    assert (frd.noutputs, frd.ninputs) == (2, 3)
    # python-control evaluates FRD data at its own omega points: compare element (1, 2).
    np.testing.assert_allclose(frd.frdata[1, 2, :], H[1, 2, :])


def test_element_keeps_statistics() -> None:
    f = np.array([1.0, 2.0])
    H = np.ones((2, 2, 2), complex)
    std = np.full((2, 2, 2), 0.1)
    sub = FRF(f, H, H_std=std).element(1, 0)
    assert sub.shape == (1, 1)
    assert sub.H_std.shape == (1, 1, 2)


def test_bad_shapes_raise() -> None:
    with pytest.raises(FrfidError, match="expected freq_hz"):
        FRF(np.array([1.0, 2.0]), np.ones((1, 1, 3)))


def test_missing_route_raises() -> None:
    with pytest.raises(FrfidError, match="route 'sens'"):
        FRF(np.array([1.0]), np.ones((1, 1, 1))).to_frd("sens")
