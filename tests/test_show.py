"""``frfid show``: readable summaries of every group and --json (frfid.describe)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from typer.testing import CliRunner

from frfid.describe import describe, summary_lines
from frfid_cli.app import app

runner = CliRunner()


@pytest.fixture(scope="module")
def tuned(slave_h5, tmp_path_factory) -> Path:
    from frfid.workflow import FitOptions, TuneOptions, run_fit, run_tune

    path = Path(shutil.copy(slave_h5, tmp_path_factory.mktemp("show") / "slave.h5"))
    run_fit(path, FitOptions(force=True))
    run_tune(path, TuneOptions(bandwidth_hz=3.0, force=True)).raise_problems()
    return path


def test_show_measurement_fit_and_tune(tuned) -> None:
    from frfid.tune.store import read_tunes

    res = runner.invoke(app, ["show", str(tuned)])
    assert res.exit_code == 0, res.stderr
    out = res.stdout
    for head in ("/robot:", "/experiment:", "    request: robot slave", "/controller:",
                 "/frf:", "/fit: 3 fitted", "/tune: 3 tuned joint controller(s)"):
        assert head in out, head
    assert "{" not in out.split("/tune:")[1]  # no raw JSON dumped for /tune
    tunes = read_tunes(tuned)
    for k in (1, 2, 3):
        t = tunes[f"joint{k}"]
        block = out.split(f"    joint{k}: designed on")[1].split("    joint")[0]
        assert f"crossover {t['crossover_hz']:.4g} Hz" in block
        assert f"phase margin {t['phase_margin_deg']:.1f} deg" in block
        assert f"peak sensitivity Ms {t['peak_sensitivity_db']:.2f} dB" in block
        assert f"modulus margin 1/Ms {t['modulus_margin']:.3f}" in block
        assert "C(z), Tustin at 1000 Hz: num [" in block
        assert f"{t['num_d'][0]:.4g}" in block
        assert f"overshoot {t['step']['continuous']['overshoot_pct']:.1f} %" in block


def test_show_json_has_every_group(tuned) -> None:
    from frfid.tune.store import read_tunes

    res = runner.invoke(app, ["show", str(tuned), "--json"])
    assert res.exit_code == 0, res.stderr
    info = json.loads(res.stdout)
    assert {"robot", "experiment", "controller", "frf", "fit", "tune"} <= set(info["contents"])
    joints = info["contents"]["tune"]["joints"]
    tunes = read_tunes(tuned)
    j1 = joints["joint1"]
    assert j1["crossover_hz"] == pytest.approx(3.0, rel=1e-6)
    assert j1["phase_margin_deg"] == pytest.approx(float(tunes["joint1"]["phase_margin_deg"]))
    assert j1["discrete"]["num"] == pytest.approx(list(tunes["joint1"]["num_d"]))
    assert j1["discrete"]["rate_hz"] == pytest.approx(1000.0)
    p = tunes["joint1"]["params"]
    assert j1["controller"]["params"]["fz_hz"] == pytest.approx(p["wz"] / (2 * np.pi))
    assert info["contents"]["experiment"]["request_fingerprint"]


def _results_file(tmp_path: Path) -> Path:
    from frfid.simulate.store import write_results

    n = 101
    run = SimpleNamespace(
        t=np.arange(n) / 1e3, contact=np.zeros(n, np.int8), master_force=np.zeros(n),
        slave_force=np.zeros(n), force_desired=np.zeros(n), diagnostics={"energy_drift_ok": True},
        **{a: np.zeros((n, 3)) for a in ("master_q", "slave_q", "master_pose", "slave_pose",
                                         "pose_desired", "master_torque", "slave_torque")})
    metrics = {
        "max_position_error_m": 1.5e-4, "max_force_error_n": 0.25, "position_error_pct": 0.3,
        "penetration_m": {"master": 1.2e-3, "slave": 1.4e-3}, "one_contact_per_touch": True,
        "errors": {"e_pos": {"unit": "m", "max": 1.5e-4, "rms": 7e-5}},
    }
    out = tmp_path / "res.h5"
    write_results(out, {"impedance": run, "holonomic": run}, "demo",
                  {"impedance": metrics, "holonomic": {**metrics, "max_force_error_n": 0.5}},
                  {"plant": "true", "rate_hz": 1000.0, "seed": 7}, robot="master+slave")
    return out


def test_show_results_metrics_table(tmp_path) -> None:
    path = _results_file(tmp_path)
    res = runner.invoke(app, ["show", str(path)])
    assert res.exit_code == 0, res.stderr
    lines = res.stdout.splitlines()
    assert "results of scenario demo: plant true, control rate 1000 Hz, seed 7" in lines[1]
    header = next(line for line in lines if line.strip().startswith("metric"))
    assert header.split()[1:] == ["impedance", "holonomic"]
    row = next(line for line in lines if "max |e_F|" in line)
    assert row.split()[-4:] == ["0.25", "N", "0.5", "N"]
    assert any("0.15 mm" in line and "max |e_pos|" in line for line in lines)
    assert any(line.split()[-2:] == ["yes", "yes"] for line in lines
               if "one contact per touch" in line)
    assert not any(line.strip().startswith("/impedance") for line in lines)  # no raw dump
    info = json.loads(runner.invoke(app, ["show", str(path), "--json"]).stdout)
    envs = info["results"]["environments"]
    assert set(envs) == {"impedance", "holonomic"} and envs["holonomic"]["samples"] == 101
    values = {m["key"]: m["value"] for m in envs["holonomic"]["metrics"]}
    assert values["max_force_error_n"] == 0.5
    assert summary_lines(describe(path)) == res.stdout.splitlines()
