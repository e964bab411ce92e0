"""Transparency (frfid.analyze.transparency): H(jw) of the linearised two-port against a
time-domain simulation of the same loop.

The loop is assembled a second, independent way here: python-control's ``interconnect``
of the blocks (plants, internal model, controllers, force PIs, the master's wall) as
state-space systems, simulated with sinusoidal hand and environment forces
(scipy ``lsim``, inputs linearly interpolated); H is read from the steady-state phasors of
two experiments, without the library's admittance or hybrid-conversion formulas.
"""

from __future__ import annotations

import json

import control as ct
import numpy as np
import pytest
import scipy.signal
from typer.testing import CliRunner

from frfid.analyze.transparency import (
    IDEAL_H,
    hybrid_from_admittance,
    linear_two_port,
    llewellyn_eta,
    transmitted_impedance,
    transparency,
)
from frfid.robots import load_robot
from frfid.simulate import load_scenario, models_from_robots
from frfid_cli.app import app

FREQS_HZ = (0.5, 3.0, 12.0)
WALL_FILTER_S = 1e-5  # makes the wall's B s + M s^2 proper for the state-space model


def _tf_block(tfs, name, inp, out):
    sys = ct.append(*[ct.tf2ss(ct.tf(n, d)) for n, d in tfs])
    return ct.ss(sys, inputs=[f"{inp}{i}" for i in range(3)],
                 outputs=[f"{out}{i}" for i in range(3)], name=name)


def _gain(D, inputs, outputs, name):
    D = np.atleast_2d(np.asarray(D, float))
    return ct.ss(np.zeros((0, 0)), np.zeros((0, D.shape[1])), np.zeros((D.shape[0], 0)), D,
                 inputs=inputs, outputs=outputs, name=name)


def _loop(tp):
    q = lambda p: [f"{p}{i}" for i in range(3)]  # noqa: E731
    jm, js = tp.jm, tp.js
    gm = _tf_block(tp.master_plant, "Hm", "wm", "qm")
    mm = _gain(tp.master_coupling, q("um"), q("wm"), "Mm")
    gs = _tf_block(tp.slave_plant, "Hs", "ws", "qs")
    ms = _gain(tp.slave_coupling, q("us"), q("ws"), "Ms")
    imc = _tf_block(tp.imc, "imc", "qm", "timc")
    cs = _tf_block(tp.slave_controllers, "cs", "es", "tps")
    tau = WALL_FILTER_S
    wall = ct.tf2ss(ct.tf([-tp.mass, -tp.damping, -tp.stiffness], [tau * tau, 2 * tau, 1]))
    wall = ct.ss(wall, inputs=["ym"], outputs=["Fm"], name="wall")
    pm = ct.ss(ct.tf2ss(ct.tf(*tp.master_force)), inputs=["em"], outputs=["fpm"], name="Pm")
    ps = ct.ss(ct.tf2ss(ct.tf(*tp.slave_force)), inputs=["esf"], outputs=["fps"], name="Ps")
    # um = -jm Fh + jm Fm + timc - jm (ffm Fs + fpm)
    D = np.column_stack([-jm, jm, np.eye(3), -tp.master_ff * jm, -jm])
    sum_m = _gain(D, ["Fh", "Fm", *q("timc"), "Fs", "fpm"], q("um"), "sum_m")
    # us = tps - js (ffs Fm + fps) + js Fs
    D = np.column_stack([np.eye(3), -tp.slave_ff * js, -js, js])
    sum_s = _gain(D, [*q("tps"), "Fm", "fps", "Fs"], q("us"), "sum_s")
    err_m = _gain([[1.0, -1.0]], ["Fs", "Fm"], ["em"], "err_m")
    err_s = _gain([[1.0, -1.0]], ["Fm", "Fs"], ["esf"], "err_s")
    es = _gain(np.hstack([tp.R, -np.eye(3)]), [*q("qm"), *q("qs")], q("es"), "es")
    ym = _gain(jm[None, :], q("qm"), ["ym"], "ym")
    outs = _gain(np.block([[-jm, np.zeros(3)], [np.zeros(3), -js]]), [*q("qm"), *q("qs")],
                 ["xh", "xe"], "outs")
    return ct.interconnect([gm, mm, gs, ms, imc, cs, wall, pm, ps, sum_m, sum_s, err_m, err_s,
                            es, ym, outs], inplist=["Fh", "Fs"], outlist=["xh", "xe"])


def _phasor(t, y, w):
    X = np.column_stack([np.cos(w * t), np.sin(w * t), np.ones_like(t), t - t.mean()])
    c = np.linalg.lstsq(X, y, rcond=None)[0]
    return c[0] - 1j * c[1]  # y = Re(P e^{jwt})


def _measured_H(sys, f, settle_s):
    w = 2 * np.pi * f
    periods = max(6, int(np.ceil(2.0 * f)))
    t_end = settle_s + periods / f
    t = np.arange(0.0, t_end, 1 / (f * 400) if f > 2 else 2e-3)
    keep = t >= settle_s
    A, B, C, D = (np.asarray(m) for m in (sys.A, sys.B, sys.C, sys.D))
    lti = scipy.signal.StateSpace(A, B, C, D)
    ph = []
    for col in range(2):
        u = np.zeros((t.size, 2))
        u[:, col] = np.cos(w * t)
        _, y, _ = scipy.signal.lsim(lti, u, t)
        ph.append([_phasor(t[keep], y[keep, k], w) for k in range(2)])
    (xh1, xe1), (xh2, xe2) = ph
    vh1, ve1, vh2, ve2 = (1j * w * x for x in (xh1, xe1, xh2, xe2))
    # [F_h; -v_e] = H [v_h; F_e], experiment 1: F_h = 1, F_e = 0; 2: F_h = 0, F_e = 1
    left = np.array([[1.0, 0.0], [-ve1, -ve2]])
    right = np.array([[vh1, vh2], [0.0, 1.0]])
    return left @ np.linalg.inv(right)


@pytest.fixture(scope="module")
def two_port():
    m, s = load_robot("master"), load_robot("slave")
    return linear_two_port(load_scenario(), m, s, models_from_robots(m, s))


def test_hybrid_matrix_matches_time_domain_simulation_within_2_percent(two_port):
    sys = _loop(two_port)
    poles = sys.poles()
    assert np.all(poles.real < 1e-9)  # the force-driven two-port is stable
    # near-zero poles are integrators the free directions (x, phi) and the internal model
    # leave: they drift, the phasor fit takes out a bias and a trend; the transients of
    # the others must have died out
    decay = -poles.real[-poles.real > 1e-3]
    settle = 8.0 / decay.min()
    res = transparency(two_port, np.array(FREQS_HZ))
    for k, f in enumerate(FREQS_HZ):
        Ht = _measured_H(sys, f, settle)
        for i in range(2):
            for j in range(2):
                h = res.H[k, i, j]
                assert abs(Ht[i, j] - h) <= 0.02 * abs(h), (f, i, j, Ht[i, j], h)


def test_hybrid_algebra_against_known_cases():
    # an ideal two-port transmits the environment exactly and is marginal for Llewellyn
    Ze = np.array([3.0 + 4.0j, 1e4 / 2j])
    np.testing.assert_allclose(transmitted_impedance(IDEAL_H.astype(complex), Ze), Ze)
    # a rigid massless link (v_e = v_h, F_h = F_e + m s v_h): h = [[m s, 1], [-1, 0]]
    s = 2j * np.pi * 5.0
    H = np.array([[0.2 * s, 1.0], [-1.0, 0.0]])
    np.testing.assert_allclose(transmitted_impedance(H, Ze), Ze + 0.2 * s)
    # round trip Y -> H -> Y
    Y = np.array([[1.0 + 2j, 0.3], [-0.2j, 0.5 + 0.1j]])
    Hm = hybrid_from_admittance(Y)
    assert abs(Hm[0, 0] * Y[0, 0] - 1) < 1e-12
    # Llewellyn on a passive series resistor two-port: h = [[r, 1], [-1, 0]] -> eta = 1
    assert llewellyn_eta(np.array([[2.0, 1.0], [-1.0, 0.0]], complex)) == pytest.approx(1.0)


def test_cli_transparency_json_and_figure(tmp_path, two_port):
    """The CLI's numbers are the library's: ``--json`` and the file's H equal
    :func:`transparency` of the same two-port (the module's fixture, built from the
    same robots, models and scenario) on the default grid, exactly."""
    from frfid.analyze.params import load_params, transparency_params
    from frfid.describe import strict_json

    out = tmp_path / "a.h5"
    r = CliRunner().invoke(app, ["analyze", "transparency", "--models", "robots",
                                 "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    rep = json.loads(r.stdout)
    assert rep["summary"]["at"][0]["zt_over_ze_db"] == pytest.approx(0.0, abs=0.1)
    assert (tmp_path / "analyze_plots" / "transparency.png").is_file()
    lib = transparency(two_port, transparency_params(*load_params()).freq_hz)
    assert rep["summary"] == strict_json(lib.summary())
    import h5py

    with h5py.File(out) as f:
        assert f["transparency/H"].shape[1:] == (2, 2)
        np.testing.assert_array_equal(f["transparency/H"][()], lib.H)


def test_cli_transparency_on_model_files_is_the_robots_two_port(tmp_path):
    """``--models files`` (the default: /fit and /tune read from --master and --slave)
    on files that hold the robot files' models and controllers
    (tests/test_cli_simulate.py's ``model_files``) gives the numbers of ``--models
    robots``, which builds the same models in memory."""
    from test_cli_simulate import model_files

    master, slave = model_files(tmp_path)
    reps = {}
    for models in ("files", "robots"):
        r = CliRunner().invoke(app, ["analyze", "transparency", "--models", models,
                                     "--master", str(master), "--slave", str(slave),
                                     "--out", str(tmp_path / f"{models}.h5"), "--no-plot",
                                     "--json"])
        assert r.exit_code == 0, r.output
        reps[models] = json.loads(r.stdout)
    assert reps["files"]["sources"]["slave_controllers"] != reps["robots"]["sources"][
        "slave_controllers"]
    files, robots = reps["files"]["summary"], reps["robots"]["summary"]
    assert files["transparent_band_hz"] == pytest.approx(robots["transparent_band_hz"],
                                                         rel=1e-9)
    for a, b in zip(files["at"], robots["at"], strict=True):
        assert a == pytest.approx(b, rel=1e-9, abs=1e-9)
