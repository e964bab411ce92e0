"""frfid.tune.margins against python-control (model) and closed-loop poles (Nyquist)."""

from __future__ import annotations

import control
import numpy as np
import pytest

from frfid.errors import FrfidError
from frfid.robots import load_robot
from frfid.tune.design import DesignSpec, design_on_model
from frfid.tune.margins import (
    closed_loop_poles,
    count_integrators,
    count_unstable_poles,
    margins_from_frf,
    margins_from_model,
    nyquist_unstable_poles,
    tf_response,
)

s = control.tf("s")


def _loops() -> dict[str, control.TransferFunction]:
    """Loops with one or several crossings: designs on the slave, the master's full plant."""
    loops = {}
    for robot in ("slave", "master"):
        for k, j in enumerate(load_robot(robot).joints, start=1):
            d = design_on_model(j.rigid_tf(), DesignSpec(4.0))
            loops[f"{robot}{k}"] = j.linear_tf() * d.controller
    loops["pi_lead"] = 30 * (s + 2) * (s / 5 + 1) / (s**2 * (s / 40 + 1) * (s / 200 + 1))
    return loops


LOOPS = _loops()


def _reference(loop):
    """python-control's margins (all crossings), Hz and deg/dB, sorted by frequency."""
    gm, pm, sm, wpc, wgc, wms = control.stability_margins(loop, returnall=True)
    gm, pm = np.atleast_1d(gm), np.atleast_1d(pm)
    wpc, wgc = np.atleast_1d(wpc), np.atleast_1d(wgc)
    keep_p = (wpc > 0) & np.isfinite(gm)
    keep_g = wgc > 0
    op, og = np.argsort(wpc[keep_p]), np.argsort(wgc[keep_g])
    return {
        "fpc": wpc[keep_p][op] / (2 * np.pi),
        "gm_db": 20 * np.log10(gm[keep_p][op]),
        "fgc": wgc[keep_g][og] / (2 * np.pi),
        "pm": pm[keep_g][og],
        "peak_s_db": -20 * np.log10(np.min(np.atleast_1d(sm))),
    }


@pytest.mark.parametrize("name", sorted(LOOPS))
def test_model_margins_agree_with_python_control(name):
    loop = LOOPS[name]
    ref = _reference(loop)
    m = margins_from_model(loop)
    # Both polish roots of the exact response: agreement to 1e-6 relative is round-off.
    assert np.allclose(m.crossovers_hz, ref["fgc"], rtol=1e-6)
    assert np.allclose(m.phase_margins_deg, ref["pm"], atol=1e-4)
    assert np.allclose(m.phase_crossovers_hz, ref["fpc"], rtol=1e-6)
    assert np.allclose(m.gain_margins_db, ref["gm_db"], atol=1e-4)
    assert m.peak_sensitivity_db == pytest.approx(ref["peak_s_db"], abs=1e-3)
    assert m.stable


@pytest.mark.parametrize("name", sorted(LOOPS))
def test_frf_margins_on_a_dense_grid_agree_with_python_control_on_the_model(name):
    loop = LOOPS[name]
    ref = _reference(loop)
    f = np.logspace(-2, 3, 20000)
    m = margins_from_frf(f, tf_response(loop, 2 * np.pi * f), count_integrators(loop))
    # Linear interpolation in log f on 4000 lines/decade: the error is second order in
    # the line spacing (ln step 5.8e-4), well below 0.01 deg / 0.01 dB / 0.01 %.
    assert np.allclose(m.crossovers_hz, ref["fgc"], rtol=1e-4)
    assert np.allclose(m.phase_margins_deg, ref["pm"], atol=0.01)
    assert np.allclose(m.phase_crossovers_hz, ref["fpc"], rtol=1e-4)
    assert np.allclose(m.gain_margins_db, ref["gm_db"], atol=0.01)
    assert m.peak_sensitivity_db == pytest.approx(ref["peak_s_db"], abs=0.01)
    assert m.stable is True and m.stability_method == "nyquist"


def test_master_resonance_shows_in_the_frf_margins():
    # Designed on the rigid part, evaluated on the master's true FRF: the phase crossings
    # of the flexible mode (33 Hz resonance of joint 2) appear only on the FRF, and the
    # upper gain margin is the resonance's when it is the smallest.
    j = load_robot("master").joints[1]
    d = design_on_model(j.rigid_tf(), DesignSpec(4.0))
    f = np.logspace(-1, np.log10(300), 6000)
    L = tf_response(j.linear_tf() * d.controller, 2 * np.pi * f)
    mf = margins_from_frf(f, L, 2)
    mm = margins_from_model(j.rigid_tf() * d.controller)
    assert len(mm.phase_crossovers_hz) == 1
    near_res = [fp for fp in mf.phase_crossovers_hz if 20 < fp < 40]
    assert len(near_res) == 2
    ref = _reference(j.linear_tf() * d.controller)
    assert mf.gain_margin_upper_db == pytest.approx(min(g for g in ref["gm_db"] if g > 0),
                                                    abs=0.01)


def _conditionally_stable_loop():
    # Plant pole at 2 rad/s below the integrator zero (5 rad/s at fc 4 Hz): the phase dips
    # under -180 deg below crossover.
    H = control.tf([1.0], [0.5, 1.0, 0.0])
    d = design_on_model(H, DesignSpec(4.0))
    assert d.feasible
    return H * d.controller


def _stable_with_gain(loop, g):
    return bool(np.all(closed_loop_poles(g * loop).real < 0))


@pytest.mark.parametrize("source", ["model", "frf"])
def test_conditionally_stable_loop_reports_its_lower_gain_margin(source):
    loop = _conditionally_stable_loop()
    if source == "model":
        m = margins_from_model(loop)
    else:
        f = np.logspace(-3, 3, 20000)
        m = margins_from_frf(f, tf_response(loop, 2 * np.pi * f), 2)
    assert m.stable
    assert m.gain_margin_lower_db is not None and m.gain_margin_lower_db < 0
    assert m.gain_margin_upper_db is not None and m.gain_margin_upper_db > 0
    # Independent truth: the closed-loop poles change stability at exactly these gains.
    lo = 10 ** (m.gain_margin_lower_db / 20)
    up = 10 ** (m.gain_margin_upper_db / 20)
    assert _stable_with_gain(loop, lo * 1.01) and not _stable_with_gain(loop, lo * 0.99)
    assert _stable_with_gain(loop, up * 0.99) and not _stable_with_gain(loop, up * 1.01)


NYQ_CASES = [
    # (open loop, P = open-loop RHP poles)
    *[(K * (s + 1) / (s**2 * (s / 10 + 1) * (s / 50 + 1)), 0) for K in (0.3, 3, 30, 300, 3000)],
    *[(K / (s * (s + 1) * (s / 10 + 1)), 0) for K in (1, 5, 10.5, 50)],
    *[(K / (s**2 * (s + 1)), 0) for K in (0.1, 10)],
    *[(K * (s + 1) / (s * (s - 1)), 1) for K in (0.5, 2, 20)],
    *[(K / ((s - 1) * (s / 10 + 1)), 1) for K in (0.5, 3)],
    *[(K / ((s + 1) * (s / 3 + 1) * (s / 10 + 1)), 0) for K in (0.5, 5, 50)],
    (_conditionally_stable_loop(), 0),
    (0.05 * _conditionally_stable_loop(), 0),
]


@pytest.mark.parametrize("case", range(len(NYQ_CASES)))
def test_nyquist_count_equals_the_closed_loop_poles(case):
    loop, P = NYQ_CASES[case]
    assert count_unstable_poles(loop) == P
    f = np.logspace(-4, 4, 40000)
    z = nyquist_unstable_poles(f, tf_response(loop, 2 * np.pi * f), count_integrators(loop), P)
    truth = int(np.sum(closed_loop_poles(loop).real > 0))
    assert z == truth


def test_nyquist_refuses_data_that_stops_above_0_db():
    f = np.logspace(-1, 0, 100)
    L = tf_response(100 / (s * (s / 1000 + 1)), 2 * np.pi * f)
    with pytest.raises(FrfidError, match="highest line"):
        nyquist_unstable_poles(f, L, 1)
    m = margins_from_frf(f, L, 1)
    assert m.stable is None and "undecided" in m.stability_method


def test_closed_loop_bandwidth_agrees_with_python_control():
    for name in ("slave1", "slave3", "pi_lead"):
        loop = LOOPS[name]
        # frfid's -3 dB is |T| = 1/sqrt(2) (-3.0103 dB); python-control takes the drop asked.
        drop = -20 * np.log10(np.sqrt(2))
        ref = control.bandwidth(control.feedback(loop, 1), dbdrop=drop) / (2 * np.pi)
        assert margins_from_model(loop).closed_loop_bandwidth_hz == pytest.approx(ref, rel=1e-6)
        f = np.logspace(-2, 3, 20000)
        mf = margins_from_frf(f, tf_response(loop, 2 * np.pi * f), 2)
        assert mf.closed_loop_bandwidth_hz == pytest.approx(ref, rel=1e-4)


def test_margins_input_shapes_are_checked():
    with pytest.raises(FrfidError, match="F >= 3"):
        margins_from_frf(np.array([1.0, 2.0]), np.array([1.0, 2.0]), 1)
