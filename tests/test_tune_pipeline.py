"""Integration: frfid tune on a real measured and fitted file (measure + fit libraries).

Uses the session fixture ``slave_h5`` (conftest.py: 3 x 20 s at 4 kHz, seed 0), copied,
fitted with the fit stage's library, then tuned through the CLI.
"""

from __future__ import annotations

import json
import shutil

import pytest
from typer.testing import CliRunner

from frfid_cli.app import app

runner = CliRunner()


@pytest.fixture
def fitted_slave(slave_h5, tmp_path):
    fit_api = pytest.importorskip("frfid.fit.api")
    fit_store = pytest.importorskip("frfid.fit.store")
    path = tmp_path / "slave.h5"
    shutil.copy(slave_h5, path)
    fit_store.write_fits(fit_api.fit_file(path))
    return path


@pytest.mark.parametrize("on", ["model", "frf"])
def test_measured_and_fitted_slave_is_tuned(fitted_slave, on):
    res = runner.invoke(app, ["tune", str(fitted_slave), "--on", on, "--json"])
    assert res.exit_code == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["saved"]
    for j in out["joints"]:
        mm, mf = j["margins_model"], j["margins_frf"]
        basis = mm if on == "model" else mf
        other = mf if on == "model" else mm
        # On the data it was designed on: the crossover is the request (exact on the
        # model; within the +-15 % local fit of noisy lines on the FRF) and so is the PM.
        assert j["crossover_hz"] == pytest.approx(4.0, rel=0.01)
        assert basis["phase_margin_deg"] == pytest.approx(45.0, abs=1.0)
        # The other route sees the same plant through measurement noise and fit error
        # (the fit's ARE is a few %): a few % in crossover, a couple of degrees in PM.
        assert other["crossovers_hz"][0] == pytest.approx(4.0, rel=0.05)
        assert other["phase_margin_deg"] == pytest.approx(45.0, abs=3.0)
        assert mm["stable"] and mf["stable"] and j["sampled_stable"]
