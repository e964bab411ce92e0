"""Automatic notches (frfid.tune.notch, ``frfid tune --notch auto``).

Truths: the robot file's resonance frequencies and dampings (the synthetic FRF is the
robot's true linear FRF, with 2 % noise), and margins read straight off the loop's lines
without phase unwrapping (:func:`_direct_margins`, a second computation independent of
frfid.tune.margins; python-control's FRD margins interpolate between the noisy lines and
report hundreds of spurious crossings).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from tune_synthetic import make_file
from typer.testing import CliRunner

from frfid.robots import load_robot
from frfid.tune import DesignSpec, tune_joint
from frfid.tune.chain import Notch
from frfid.tune.margins import tf_response
from frfid.tune.notch import (
    FlexibleMode,
    NotchSettings,
    design_with_notches,
    find_flexible_modes,
    notch_for_mode,
)
from frfid.tune.store import read_joint_plants, read_tunes
from frfid_cli.app import app


@pytest.fixture(scope="module")
def master_plants(tmp_path_factory):
    path = make_file(tmp_path_factory.mktemp("notch") / "master.h5", robot="master",
                     noise=0.02, seed=3)
    return read_joint_plants(path)


def _direct_margins(plant, chain):
    """Margins of L = H C read straight off the lines, without phase unwrapping.

    Independent of frfid.tune.margins: C is python-control's transfer function evaluated
    at j w; a gain crossover is a sign change of |L| - 1 (PM = 180 + arg L there, linear
    interpolation between lines); a phase crossover is a sign change of Im L with Re L < 0
    (L on the negative real axis; GM = -20 log10 |L| there).
    Returns (gain margins dB, phase margins deg, gain crossovers Hz).
    """
    f = plant.freq_hz
    C = chain.tf()
    L = plant.frf * np.array([complex(C(2j * np.pi * fk)) for fk in f])
    mag = np.abs(L)
    gms, pms, fcs = [], [], []
    for i in np.nonzero(np.diff(np.sign(L.imag)) != 0)[0]:
        t = L.imag[i] / (L.imag[i] - L.imag[i + 1])
        z = L[i] + t * (L[i + 1] - L[i])
        if z.real < 0:
            gms.append(-20 * np.log10(abs(z.real)))
    for i in np.nonzero(np.diff(np.sign(mag - 1)) != 0)[0]:
        t = (1 - mag[i]) / (mag[i + 1] - mag[i])
        z = L[i] + t * (L[i + 1] - L[i])
        pms.append(180 + np.degrees(np.angle(z)))
        fcs.append(f[i] + t * (f[i + 1] - f[i]))
    return np.array(gms), np.array(pms), np.array(fcs)


def test_modes_found_at_the_robot_resonances(master_plants):
    robot = load_robot("master")
    for p, joint in zip(master_plants, robot.joints, strict=True):
        ref = tf_response(p.model, 2 * np.pi * p.freq_hz)
        modes = find_flexible_modes(p.freq_hz, p.frf, 8.0, ref)
        assert len(modes) == 1, modes
        flex = joint.flex
        assert modes[0].f_hz == pytest.approx(flex.resonance_hz, abs=0.5)
        assert modes[0].zeta == pytest.approx(flex.resonance_damping, rel=0.35)
        # Without the model, the straight-line reference finds the same peak.
        alone = find_flexible_modes(p.freq_hz, p.frf, 8.0)
        assert alone and alone[0].f_hz == pytest.approx(flex.resonance_hz, abs=0.5)


def test_no_modes_on_a_rigid_plant():
    f = np.arange(1, 801) * 0.25
    s = 2j * np.pi * f
    h = 10 / (s * (0.05 * s + 1))
    assert find_flexible_modes(f, h, 8.0) == []


def test_notch_for_mode_depth_matches_prominence():
    n = notch_for_mode(FlexibleMode(30.0, 17.0, 0.03, 1.8))
    assert isinstance(n, Notch)
    assert n.zeta_z == pytest.approx(0.03)
    assert n.depth_db == pytest.approx(17.0)
    assert 20 * np.log10(abs(n.freqresp([30.0])[0])) == pytest.approx(-17.0)


@pytest.mark.parametrize("on", ["model", "frf"])
def test_auto_notch_master_at_4hz_meets_the_margins(master_plants, on):
    spec = DesignSpec(4.0, 45.0)
    for p in master_plants:
        nd = design_with_notches(p, spec, on, rate_hz=1000.0)
        assert nd.met, nd.message
        assert len(nd.notches) == 1
        # The design's controller is the whole chain (notches included).
        w = 2 * np.pi * np.array([4.0, 30.0, 60.0])
        assert np.allclose(tf_response(nd.design.controller, w), nd.chain.freqresp(w / 2 / np.pi))
        gm, pm, fcs = _direct_margins(p, nd.chain)
        assert fcs.size == 1 and fcs[0] == pytest.approx(4.0, rel=0.03)
        assert pm[0] == pytest.approx(45.0, abs=2.0)
        assert gm.size >= 1 and np.all(np.abs(gm) >= 6.0), gm
        assert nd.margins_frf.phase_margin_deg == pytest.approx(pm[0], abs=0.3)
        assert nd.margins_frf.stable is True
        if on == "model":  # designed on the notched model: the target exactly there
            assert nd.margins_model.phase_margin_deg == pytest.approx(45.0, abs=1e-6)


def test_repair_adds_notches_where_the_gain_margin_is_short(master_plants):
    spec = DesignSpec(8.0, 45.0)
    p = master_plants[1]
    # Without notches, the 33 Hz mode leaves less than 6 dB at 8 Hz (the check can fail).
    plain = tune_joint(p, spec, "frf")
    assert plain.margins_frf.gain_margin_upper_db < 6.0
    nd = design_with_notches(p, spec, "frf", NotchSettings(max_modes=0))
    assert nd.modes == [] and nd.log and nd.notches
    assert nd.met, nd.message
    gm, pm, _ = _direct_margins(p, nd.chain)
    assert np.all(np.abs(gm) >= 6.0), gm
    assert pm[0] == pytest.approx(45.0, abs=2.0)


def test_cli_notch_auto_stores_the_chain(tmp_path):
    path = make_file(tmp_path / "master.h5", robot="master", noise=0.02, seed=1)
    res = CliRunner().invoke(app, ["tune", str(path), "--notch", "auto", "--json"])
    assert res.exit_code == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["saved"]
    tunes = read_tunes(path)
    robot = load_robot("master")
    for j, joint, (name, t) in zip(out["joints"], robot.joints, sorted(tunes.items()),
                                   strict=True):
        assert j["notch"] == "auto" and len(j["notches"]) == 1
        kinds = t["chain"].kinds()
        assert kinds[-1] == "notch" and t["settings"]["notch"] == "auto"
        assert t["chain"][-1].f_hz == pytest.approx(joint.flex.resonance_hz, abs=0.5)
        num, den = t["chain"].num_den()
        assert np.allclose(num, t["num"]) and np.allclose(den, t["den"]), name
        assert j["margins_frf"]["gain_margin_upper_db"] >= 6.0


def test_cli_notch_auto_needs_an_frf(tmp_path):
    path = make_file(tmp_path / "nofrf.h5", robot="master", with_frf=False)
    res = CliRunner().invoke(app, ["tune", str(path), "--notch", "auto"])
    assert res.exit_code == 2
    assert res.stderr.strip().splitlines()[-1].startswith("frfid: error: ")
    assert "needs the measured FRF" in res.stderr and "Traceback" not in res.stderr
