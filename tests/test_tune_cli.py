"""End-to-end tests of ``frfid tune`` on synthetic HDF5 files (typer CliRunner).

The files are built with h5py (tune_synthetic.make_file): the true slave/master FRF and
a /fit holding the robots' true second-order parts, so these tests do not depend on the
measure and fit stages.
"""

from __future__ import annotations

import hashlib
import json

import h5py
import numpy as np
import pytest
from tune_synthetic import make_file
from typer.testing import CliRunner

from frfid.robots import load_robot
from frfid_cli.app import app

runner = CliRunner()


def _run(*args):
    return runner.invoke(app, ["tune", *[str(a) for a in args]])


def _digest(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _assert_user_error(result, *fragments: str) -> None:
    assert result.exit_code == 2, (result.exit_code, result.stdout, result.stderr)
    last = result.stderr.strip().splitlines()[-1]
    assert last.startswith("frfid: error: "), result.stderr
    for frag in fragments:
        assert frag in last, (frag, last)
    assert "Traceback" not in result.stderr + result.stdout


@pytest.fixture
def slave_file(tmp_path):
    return make_file(tmp_path / "slave.h5")


def test_tune_writes_all_joints_with_the_requested_crossover(slave_file):
    res = _run(slave_file, "--json")
    assert res.exit_code == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["saved"] and out["problems"] == [] and len(out["joints"]) == 3
    for j in out["joints"]:
        assert j["designed_on"] == "model"
        assert j["crossover_hz"] == pytest.approx(4.0, rel=1e-6)
        # The FRF is the true slave, whose second-order part is the model: same figures.
        assert j["crossover_frf_hz"] == pytest.approx(4.0, rel=0.01)
        assert j["phase_margin_deg"] == pytest.approx(45.0, abs=1e-6)
        assert j["margins_frf"]["phase_margin_deg"] == pytest.approx(45.0, abs=1.0)
        assert j["stable"] and j["margins_frf"]["stable"]
    slave = load_robot("slave")
    with h5py.File(slave_file, "r") as f:
        assert "experiment" in f and "frf" in f and "fit" in f
        for k in (1, 2, 3):
            g = f[f"tune/joint{k}"]
            for key in ("num", "den", "num_d", "den_d"):
                assert key in g
            assert g.attrs["dt_s"] == pytest.approx(1e-3)
            params = json.loads(g.attrs["params"])
            assert set(params) == {"k", "wz", "wp", "wi", "wlp"}
            for key in ("bandwidth_hz", "phase_margin_deg", "gain_margins", "modulus_margin",
                        "peak_sensitivity_db",
                        "designed_on"):
                assert key in g.attrs
            # |L(j wc)| = 1 with the stored continuous controller and the true plant.
            wc = 2 * np.pi * 4.0
            C = np.polyval(g["num"][()], 1j * wc) / np.polyval(g["den"][()], 1j * wc)
            H = slave.joints[k - 1].rigid_tf()(1j * wc)
            assert abs(H * C) == pytest.approx(1.0, rel=1e-9)


def test_table_output_and_replace_rules(slave_file):
    res = _run(slave_file, "--joint", 2)
    assert res.exit_code == 0, res.stderr
    assert "joint2: designed on the model" in res.stdout
    assert "modulus margin" in res.stdout and "wrote" in res.stdout
    digest = _digest(slave_file)
    _assert_user_error(_run(slave_file, "--joint", 2), "/tune/joint2: exists", "--force")
    assert _digest(slave_file) == digest
    res = _run(slave_file, "--joint", 2, "--bandwidth", 3, "--force")
    assert res.exit_code == 0 and "replaced /tune/joint2" in res.stdout
    with h5py.File(slave_file, "r") as f:
        assert f["tune/joint2"].attrs["bandwidth_hz"] == 3.0 and "joint1" not in f["tune"]


def test_out_of_band_bandwidth_is_a_clear_error(slave_file):
    digest = _digest(slave_file)
    _assert_user_error(_run(slave_file, "--bandwidth", 200),
                       "--bandwidth 200 Hz is outside the model's fit band 0.25..20 Hz")
    _assert_user_error(_run(slave_file, "--bandwidth", 300, "--on", "frf"),
                       "outside the FRF's lines")
    assert _digest(slave_file) == digest


@pytest.mark.parametrize("bw", ["0", "-4"])
def test_zero_or_negative_bandwidth_is_an_error(slave_file, bw):
    _assert_user_error(_run(slave_file, "--bandwidth", bw), "--bandwidth", "positive")


def test_infeasible_phase_margin_is_not_saved_unless_best_effort(slave_file):
    digest = _digest(slave_file)
    res = _run(slave_file, "--joint", 1, "--phase-margin", 85)
    _assert_user_error(res, "not saved", "out of reach", "best achievable")
    assert _digest(slave_file) == digest
    res = _run(slave_file, "--joint", 1, "--phase-margin", 85, "--best-effort", "--json")
    assert res.exit_code == 0, res.stderr
    j = json.loads(res.stdout)["joints"][0]
    assert not j["feasible"] and j["phase_margin_deg"] == pytest.approx(
        j["best_phase_margin_deg"], abs=1e-6)
    with h5py.File(slave_file, "r") as f:
        assert not f["tune/joint1"].attrs["feasible"]


def test_design_on_frf_of_a_file_without_fit(tmp_path):
    path = make_file(tmp_path / "frf_only.h5", with_fit=False)
    _assert_user_error(_run(path), "no fitted model", "--on frf")
    res = _run(path, "--on", "frf", "--json", "--rate", 500)
    assert res.exit_code == 0, res.stderr
    for j in json.loads(res.stdout)["joints"]:
        assert j["designed_on"] == "frf" and j["margins_model"] is None
        assert j["crossover_hz"] == pytest.approx(4.0, rel=0.01)
        assert j["phase_margin_deg"] == pytest.approx(45.0, abs=1.0)
        assert j["stable"] is True
    with h5py.File(path, "r") as f:
        assert f["tune/joint3"].attrs["dt_s"] == pytest.approx(2e-3)
        assert f["tune/joint3"].attrs["designed_on"] == "frf"


def test_master_by_robot_name_shows_its_resonance(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "data").mkdir()
    make_file(tmp_path / "data" / "master.h5", robot="master")
    res = _run("--robot", "master", "--joint", 2, "--json", "--dry-run")
    assert res.exit_code == 0, res.stderr
    j = json.loads(res.stdout)["joints"][0]
    res_hz = load_robot("master").joints[1].flex.resonance_hz
    frf_pc = j["margins_frf"]["phase_crossovers_hz"]
    assert any(abs(f / res_hz - 1) < 0.1 for f in frf_pc)
    assert not any(abs(f / res_hz - 1) < 0.1 for f in j["margins_model"]["phase_crossovers_hz"])
    with h5py.File(tmp_path / "data" / "master.h5", "r") as f:
        assert "tune" not in f  # --dry-run


def test_plots_are_written(slave_file, tmp_path):
    res = _run(slave_file, "--joint", 3, "--plot", tmp_path / "png")
    assert res.exit_code == 0, res.stderr
    png = tmp_path / "png" / "tune_joint3.png"
    assert png.is_file() and png.read_bytes()[:4] == b"\x89PNG"


def test_bad_files_and_options(tmp_path, slave_file):
    _assert_user_error(_run(tmp_path / "missing.h5"), "missing.h5: file not found")
    (tmp_path / "text.h5").write_text("not hdf5")
    _assert_user_error(_run(tmp_path / "text.h5"), "not an HDF5 file")
    _assert_user_error(_run(slave_file, "--joint", 7), "--joint 7")
    _assert_user_error(_run(slave_file, "--robot", "slave"), "give one of them")
    _assert_user_error(_run(slave_file, "--rate", 0), "--rate")
    _assert_user_error(_run(slave_file, "--phase-margin", 100), "--phase-margin")
