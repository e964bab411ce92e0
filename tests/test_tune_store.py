"""frfid.tune.store: reading plants from a file and the /tune group."""

from __future__ import annotations

import hashlib

import control
import h5py
import numpy as np
import pytest
from tune_synthetic import FIT_BAND_HZ, FREQ_HZ, make_file

from frfid.errors import FrfidError
from frfid.robots import load_robot
from frfid.tune.design import DesignSpec
from frfid.tune.evaluate import JointPlant, tune_joint
from frfid.tune.margins import tf_response
from frfid.tune.store import existing_tunes, read_joint_plants, read_tunes, write_tunes


def _digest(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _raw(path) -> dict:
    with h5py.File(path, "r") as f:
        out = {}
        f["experiment"].visititems(
            lambda n, o: out.__setitem__(n, o[()]) if isinstance(o, h5py.Dataset) else None
        )
        out["frf/H"] = f["frf/H"][()]
        out["fit/joint1/den"] = f["fit/joint1/den"][()]
    return out


def test_read_joint_plants(tmp_path):
    path = make_file(tmp_path / "s.h5")
    plants = read_joint_plants(path)
    slave = load_robot("slave")
    assert [p.name for p in plants] == ["joint1", "joint2", "joint3"]
    for p, j in zip(plants, slave.joints, strict=True):
        assert p.fit_band_hz == tuple(FIT_BAND_HZ)
        w = 2 * np.pi * FREQ_HZ
        assert np.allclose(tf_response(p.model, w), tf_response(j.rigid_tf(), w))
        assert np.allclose(p.frf, slave.true_frf(FREQ_HZ)[int(p.name[-1]) - 1,
                                                           int(p.name[-1]) - 1])
    assert [p.name for p in read_joint_plants(path, [2])] == ["joint2"]


def test_low_coherence_lines_are_dropped(tmp_path):
    path = make_file(tmp_path / "s.h5")
    with h5py.File(path, "r+") as f:
        coh = f["frf/coherence"][()]
        coh[:, :, FREQ_HZ > 100] = 0.1
        f["frf/coherence"][...] = coh
    p = read_joint_plants(path, [1])[0]
    assert p.freq_hz[-1] == pytest.approx(100.0)
    assert read_joint_plants(path, [1], min_coherence=0.0)[0].freq_hz[-1] == FREQ_HZ[-1]


@pytest.mark.parametrize(
    ("joints", "match"), [([4], "joint 4: .* has joints 1..3"), ([0], "joint 0")]
)
def test_bad_joint_is_an_error(tmp_path, joints, match):
    path = make_file(tmp_path / "s.h5")
    with pytest.raises(FrfidError, match=match):
        read_joint_plants(path, joints)


def test_file_with_nothing_to_tune_is_an_error(tmp_path):
    path = make_file(tmp_path / "s.h5", with_fit=False, with_frf=False)
    with pytest.raises(FrfidError, match="nothing to tune"):
        read_joint_plants(path)


def test_bad_fit_is_an_error(tmp_path):
    path = make_file(tmp_path / "s.h5")
    with h5py.File(path, "r+") as f:
        del f["fit/joint2/den"]
    with pytest.raises(FrfidError, match="/fit/joint2/den: missing"):
        read_joint_plants(path)


def test_write_read_round_trip_keeps_raw_data(tmp_path):
    path = make_file(tmp_path / "s.h5")
    before = _raw(path)
    results = [tune_joint(p, DesignSpec(4.0)) for p in read_joint_plants(path)]
    assert write_tunes(path, results) == []
    after = _raw(path)
    assert before.keys() == after.keys()
    for key in before:
        assert np.array_equal(before[key], after[key]), key
    tunes = read_tunes(path)
    assert sorted(tunes) == ["joint1", "joint2", "joint3"]
    for r in results:
        t = tunes[r.plant.name]
        assert t["designed_on"] == "model" and t["dt_s"] == pytest.approx(1e-3)
        assert t["params"] == pytest.approx(r.design.params.as_dict())
        assert t["bandwidth_hz"] == 4.0 and t["phase_margin_deg"] == pytest.approx(45.0)
        assert t["peak_sensitivity_db"] == pytest.approx(r.margins.peak_sensitivity_db)
        assert t["modulus_margin"] == pytest.approx(10 ** (-r.margins.peak_sensitivity_db / 20))
        assert t["gain_margins"]["upper_db"] == pytest.approx(r.margins.gain_margin_upper_db)
        w = np.logspace(-1, 2, 50)
        assert np.allclose(t["controller"](1j * w), r.controller(1j * w), rtol=1e-10)
        assert t["controller_d"].dt == pytest.approx(1e-3)
        assert isinstance(t["controller"], control.TransferFunction)


def test_existing_tune_needs_force_and_other_joints_are_kept(tmp_path):
    path = make_file(tmp_path / "s.h5")
    plants = read_joint_plants(path)
    write_tunes(path, [tune_joint(p, DesignSpec(4.0)) for p in plants])
    digest = _digest(path)
    again = [tune_joint(plants[1], DesignSpec(3.0))]
    with pytest.raises(FrfidError, match="/tune/joint2: exists .* `force=True`"):
        write_tunes(path, again)
    assert _digest(path) == digest
    assert write_tunes(path, again, force=True) == ["joint2"]
    tunes = read_tunes(path)
    assert tunes["joint2"]["bandwidth_hz"] == 3.0 and tunes["joint1"]["bandwidth_hz"] == 4.0
    assert existing_tunes(path, ["joint1", "joint4"]) == ["joint1"]


def test_a_controller_with_a_problem_is_never_saved(tmp_path):
    path = make_file(tmp_path / "s.h5")
    digest = _digest(path)
    bad = tune_joint(JointPlant("joint1", control.tf([1.0], [1.0, 0.0, 0.0])),
                     DesignSpec(4.0, 85.0))
    with pytest.raises(FrfidError, match="not saved: joint1: phase margin 85 deg is out of reach"):
        write_tunes(path, [bad])
    assert _digest(path) == digest


def test_read_tunes_without_tune_is_an_error(tmp_path):
    path = make_file(tmp_path / "s.h5")
    with pytest.raises(FrfidError, match="/tune: missing"):
        read_tunes(path)
