"""The pure update function of ``frfid shape`` (frfid.shape.core.update).

Truths: python-control (``stability_margins``, ``step_response``, closed-loop poles) on the
model loop, and the analytic band |C| (|H| +- 2 sigma).
"""

from __future__ import annotations

import control
import numpy as np
import pytest

from frfid.errors import FrfidError
from frfid.shape.core import ShapePlant, step_metrics, update
from frfid.tune.chain import Chain, Gain, Integrator, LeadLag, LowPass1, Notch
from frfid.tune.margins import tf_response

H = control.tf([10.0], [0.05, 1.0, 0.0])
F = np.logspace(-1, np.log10(200.0), 2000)
CHAIN = Chain((Gain(2.6), LeadLag(2.4, 6.6), Integrator(0.8), LowPass1(20.0)))


def _plant(**kw) -> ShapePlant:
    h = tf_response(H, 2 * np.pi * F)
    return ShapePlant("joint1", F, h, model=H, **kw)


def test_margins_agree_with_python_control():
    v = update(CHAIN, _plant())
    loop = H * CHAIN.tf()
    gm, pm, _, wpc, wgc, _ = control.stability_margins(loop)
    for m in (v.margins_model, v.margins_frf):
        assert m.phase_margin_deg == pytest.approx(pm, abs=0.02)
        assert m.gain_margin_upper_db == pytest.approx(20 * np.log10(gm), abs=0.02)
        assert m.crossover_hz == pytest.approx(wgc / (2 * np.pi), rel=1e-3)
    assert v.stable_model and v.stable_frf and v.stable
    row = {r["key"]: r for r in v.rows}
    assert float(row["pm"]["frf"]) == pytest.approx(pm, abs=0.01)
    assert row["stable"]["frf"].startswith("yes (nyquist")
    assert row["stable"]["model"].startswith("yes (poles")


def test_step_matches_python_control_and_metrics():
    v = update(CHAIN, _plant())
    T = control.feedback(H * CHAIN.tf(), 1)
    ref = control.step_response(T, v.step_t).outputs.ravel()
    assert np.max(np.abs(v.step_y - ref)) < 1e-9
    info = control.step_info(T, T=v.step_t, SettlingTimeThreshold=0.02)
    assert v.step["overshoot_pct"] == pytest.approx(info["Overshoot"], rel=0.02)
    assert v.step["settling_s"] == pytest.approx(info["SettlingTime"], abs=2 * v.step_t[1])


def test_step_metrics_first_order():
    t = np.linspace(0, 10, 10001)
    m = step_metrics(t, 1 - np.exp(-t))
    assert m["overshoot_pct"] == 0.0
    assert m["settling_s"] == pytest.approx(np.log(50), abs=5e-3)
    m = step_metrics(t, 1 - np.exp(-t), final=1.0)
    assert m["settling_s"] == pytest.approx(np.log(50), abs=2e-3)
    assert step_metrics(t, np.exp(t))["settling_s"] is None


def test_band_and_low_coherence_lines():
    h = tf_response(H, 2 * np.pi * F)
    std = 0.1 * np.abs(h)
    coh = np.where(F > 100, 0.3, 0.99)
    v = update(CHAIN, _plant(h_std=std, coherence=coh))
    C = np.abs(CHAIN.freqresp(F))
    assert np.allclose(v.L_hi_db, 20 * np.log10(C * 1.2 * np.abs(h)))
    assert np.allclose(v.L_lo_db, 20 * np.log10(C * 0.8 * np.abs(h)))
    assert np.array_equal(v.good, F <= 100)
    assert v.margins_frf.freq_range_hz[1] == pytest.approx(F[F <= 100][-1])


def test_changed_names_what_changed():
    p = _plant()
    v0 = update(CHAIN, p)
    same = update(CHAIN, p, v0)
    assert same.changed == [] and not any(r["changed"] for r in same.rows)
    v1 = update(CHAIN.replace(1, LeadLag(2.0, 6.6)), p, v0)
    assert any(c.startswith("phase margin on FRF") for c in v1.changed)
    assert {r["key"] for r in v1.rows if r["changed"]} >= {"pm", "fc"}


def test_unstable_loop_by_poles_and_by_nyquist():
    big = CHAIN.replace(0, Gain(2.6 * 30))
    v = update(big, _plant())
    poles = control.poles(control.feedback(H * big.tf(), 1))
    n_rhp = int(np.sum(poles.real > 0))
    assert n_rhp == 2
    assert v.stable_model is False and v.margins_model.unstable_closed_loop_poles == n_rhp
    assert v.stable_frf is False and v.margins_frf.unstable_closed_loop_poles == n_rhp
    assert not v.stable
    assert v.step["overshoot_pct"] is None


def test_notch_changes_the_loop_only_near_it():
    p = _plant()
    v0 = update(CHAIN, p)
    v1 = update(CHAIN.insert(4, Notch(60.0, 0.02, 0.4)), p)
    far = F < 10
    assert np.allclose(v0.L_db[far], v1.L_db[far], atol=0.2)
    k = np.argmin(np.abs(F - 60))
    assert v1.L_db[k] - v0.L_db[k] == pytest.approx(20 * np.log10(0.05), abs=0.1)


def test_empty_chain_and_too_few_lines_refused():
    with pytest.raises(FrfidError, match="empty"):
        update(Chain(()), _plant())
    with pytest.raises(FrfidError, match="fewer than 3"):
        update(CHAIN, _plant(coherence=np.zeros(F.size)))
