"""Closed-loop step metrics (frfid.tune.step) against analytic second-order results."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from frfid.tune.step import closed_loop_step, step_line


@pytest.mark.parametrize("zeta", [0.2, 0.4, 0.7])
def test_second_order_overshoot_and_peak_time(zeta: float) -> None:
    # P C = wn^2 / (s (s + 2 zeta wn)): T = wn^2 / (s^2 + 2 zeta wn s + wn^2)
    wn = 2 * np.pi * 3.0
    P = control.tf([wn**2], [1.0, 2 * zeta * wn, 0.0])
    m = closed_loop_step(P, control.tf([1.0], [1.0]))
    wd = wn * math.sqrt(1 - zeta**2)
    assert m["overshoot_pct"] == pytest.approx(
        100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)), rel=2e-3)
    assert m["peak_time_s"] == pytest.approx(math.pi / wd, rel=5e-3)
    assert m["steady_state"] == pytest.approx(1.0, abs=1e-9)
    # 2 % settling lies within one damped half-period of the envelope estimate
    assert abs(m["settling_time_s"] - 4.0 / (zeta * wn)) < math.pi / wd


def test_first_order_rise_time_and_sampled_loop() -> None:
    # integrator plant, proportional C with crossover 2 Hz: T = 1/(tau s + 1)
    wc = 2 * np.pi * 2.0
    P, C = control.tf([1.0], [1.0, 0.0]), control.tf([wc], [1.0])
    m = closed_loop_step(P, C)
    assert m["overshoot_pct"] == pytest.approx(0.0, abs=1e-9)
    assert m["rise_time_s"] == pytest.approx(math.log(9) / wc, rel=2e-3)
    assert m["settling_time_s"] == pytest.approx(math.log(50) / wc, rel=2e-3)
    dt = 1e-3
    md = closed_loop_step(control.sample_system(P, dt, "zoh"), control.tf([wc], [1.0], dt))
    assert md["rise_time_s"] == pytest.approx(m["rise_time_s"], abs=2 * dt)
    assert "overshoot 0.0 %" in step_line({"continuous": m})


def test_tuned_joint_stores_step_metrics(slave_h5, tmp_path) -> None:
    import shutil

    from frfid.tune.store import read_joint_plants, read_tunes
    from frfid.workflow import FitOptions, TuneOptions, run_fit, run_tune

    path = shutil.copy(slave_h5, tmp_path / "slave.h5")
    run_fit(path, FitOptions(force=True))
    run_tune(path, TuneOptions(bandwidth_hz=3.0, force=True)).raise_problems()
    tunes = read_tunes(path)
    plants = read_joint_plants(path)
    for plant in plants:
        stored = tunes[plant.name]["step"]
        # a second route to the same number: python-control on the stored polynomials
        T = control.feedback(plant.model * tunes[plant.name]["controller"], 1)
        info = control.step_info(T, np.linspace(0, 5.0, 20000))
        assert stored["continuous"]["overshoot_pct"] == pytest.approx(info["Overshoot"], rel=1e-2)
        assert stored["continuous"]["rise_time_s"] == pytest.approx(info["RiseTime"], rel=2e-2)
        assert stored["sampled"]["overshoot_pct"] > 0



def test_sampled_loop_metrics_equal_python_controls_simulation() -> None:
    """The lfilter step of a discrete loop gives python-control's own (dlsim) metrics."""
    from frfid.tune import step

    s = control.tf("s")
    plant = 1 / (0.01 * s**2 + 0.1 * s)  # strictly proper: the numerator is a delay in z^-1
    ctrl = 10 * control.tf([0.05, 1.0], [0.001, 1.0])
    T = control.feedback(control.c2d(plant, 1e-3) * control.c2d(ctrl, 1e-3, "tustin"), 1)
    t = np.arange(0.0, step._horizon_s(T), T.dt)
    assert 200 < t.size < 20_000  # a horizon python-control simulates quickly
    _, y_ref = control.step_response(T, t)
    poles = np.asarray(control.poles(T))
    np.testing.assert_allclose(step._sampled_step(T, t, poles), y_ref, rtol=0, atol=1e-9)
    ref, got = control.step_info(T, t), step._info(T)
    assert got["rise_time_s"] == ref["RiseTime"]
    assert got["settling_time_s"] == ref["SettlingTime"]
    assert got["peak_time_s"] == ref["PeakTime"]
    assert got["overshoot_pct"] == pytest.approx(ref["Overshoot"], rel=1e-9)
    assert got["steady_state"] == pytest.approx(ref["SteadyStateValue"], rel=1e-12)


def test_unstable_sampled_loop_falls_back_to_python_control() -> None:
    from frfid.tune import step

    T = control.tf([1.0], [1.0, -1.5], 1e-3)  # pole at z = 1.5
    t = np.arange(0.0, 0.01, 1e-3)
    assert step._sampled_step(T, t, np.asarray(control.poles(T))) is None
