"""Tests of frfid.measure.summary on FRFs with known slopes, coherence and route errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from frfid.frf import FRF
from frfid.measure.estimate import estimate_frf
from frfid.measure.excitation import ExcitationSpec
from frfid.measure.rig import controller_frf, simulate_rig
from frfid.measure.summary import summarize
from frfid.robots import load_robot

F = np.logspace(-2, 3, 500)


def second_order(f, pole_hz=10.0):
    s = 2j * np.pi * f
    return 1.0 / (s * (s / (2 * np.pi * pole_hz) + 1))


def diag_frf(h_diag, coupling=0.0, h_sens_factor=1.0, coherence=None):
    n = len(h_diag)
    H = np.zeros((n, n, F.size), complex)
    for i in range(n):
        for j in range(n):
            H[i, j] = h_diag[i] * (1.0 if i == j else coupling)
    coh = np.ones((n, n, F.size)) if coherence is None else coherence
    return FRF(F, H, H_sens=H * h_sens_factor, coherence=coh)


def test_slopes_of_a_second_order_joint():
    rows = summarize(diag_frf([second_order(F)]))
    # K/(s (s/wp + 1)), pole 10 Hz: over 0.01-0.03 Hz the local slope is -1 - (f/fp)^2 /
    # (1 + (f/fp)^2) > -1.00001; over 333-1000 Hz it is within 1e-3 of -2.
    assert rows[0]["slope_low"] == pytest.approx(-1.0, abs=1e-4)
    assert rows[0]["slope_high"] == pytest.approx(-2.0, abs=2e-3)
    assert rows[0]["band_hz"] == [pytest.approx(0.01), pytest.approx(1000.0)]
    assert rows[0]["route_agreement"] == 0.0 and rows[0]["warnings"] == []


def test_route_agreement_and_warning():
    ok = summarize(diag_frf([second_order(F)], h_sens_factor=1.01))[0]
    bad = summarize(diag_frf([second_order(F)], h_sens_factor=1.10))[0]
    assert ok["route_agreement"] == pytest.approx(0.01) and ok["warnings"] == []
    assert bad["route_agreement"] == pytest.approx(0.10)
    assert any("differ by 10.0 %" in w for w in bad["warnings"])


def test_coherent_band_coupling_and_low_coherence():
    coh = np.ones((2, 2, F.size))
    coh[0, 0, (F < 0.1) | (F > 100.0)] = 0.5
    coh[1, 1] = 0.3
    rows = summarize(diag_frf([second_order(F), second_order(F, 3.0)], 0.04, coherence=coh))
    lo, hi = rows[0]["band_hz"]
    assert 0.1 <= lo < 0.11 and 99.0 < hi <= 100.0
    assert rows[0]["coupling"] == pytest.approx(0.04)  # |H_ij| / |H_ii| = 0.04
    assert rows[1]["band_hz"] is None and rows[1]["warnings"]
    assert rows[1]["median_coherence"] == pytest.approx(0.3)
    json.dumps(rows)  # JSON-serialisable as it is


def test_summary_of_the_simulated_slave():
    robot = load_robot("slave")
    exp = simulate_rig(robot, ExcitationSpec(), 4000.0, 16.0, seed=0)
    frf = estimate_frf(
        exp.d, exp.u, exp.y, exp.fs_hz, controller_frf=controller_frf(robot, exp.fs_hz)
    )
    rows = summarize(frf, band_hz=(0.1, 200.0), names=[j.name for j in robot.joints])
    for j, row in enumerate(rows):
        assert row["name"] == robot.joints[j].name
        assert row["warnings"] == []
        assert row["median_coherence"] > 0.95
        assert row["route_agreement"] < 0.01
        # above the mechanical poles (1.6-4 Hz) the joints are inertias: slope -2
        assert row["slope_high"] == pytest.approx(-2.0, abs=0.15)
        # cross-coupling: |H_ij| / |H_ii| = M_ij for the linear rig, the largest in column
        # j, on the lines where H_ij is determined to 20 % (None if 16 s resolve none). The
        # coupling torque of a weakly excited joint (wrist: 0.25 N m RMS x 0.02) is of the
        # order of the other joints' Coulomb friction, which hides part of it: the measured
        # coupling lies between a third of M_ij and M_ij (+30 % estimation scatter).
        m = max(robot.coupling[i, j] for i in range(3) if i != j)
        if row["coupling"] is not None:
            assert m / 3 < row["coupling"] < 1.3 * m
    assert sum(row["coupling"] is not None for row in rows) >= 2


def test_summary_of_an_analyser_frf_without_statistics():
    """An FRF holding only freq and H (exported from an analyser) still summarises."""
    frf = FRF(F, second_order(F)[None, None, :])
    row = summarize(frf)[0]
    assert row["median_coherence"] is None and row["route_agreement"] is None
    assert row["slope_high"] == pytest.approx(-2.0, abs=2e-3)
    assert row["warnings"] == [] and row["coupling"] is None
