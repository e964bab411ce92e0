"""Tests of frfid.pipeline and ``frfid pipeline``: the whole chain on short records."""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from frfid.errors import FrfidError
from frfid.pipeline import run_pipeline
from frfid.simulate.inputs import read_joint_models
from frfid.simulate.store import read_results
from frfid.workflow.simulate import parse_environments
from frfid_cli.app import app

DURATION_S = 10.0  # per joint experiment: enough for the fit on the built-in robots

SHORT_TRAJECTORY = """
[trajectory]
cycles = 1
settle_s = 0.2
shape = [0.0, 0.0, 0.0, 1.0, 1.0, 1.0]
[trajectory.start]
dx_m = 0.0
dy_m = 0.004
phi_rad = 0.0
force_n = 0.0
[[trajectory.segments]]
name = "approach"
duration_s = 1.0
dy_m = 0.0
event = "touch"
[[trajectory.segments]]
name = "push"
duration_s = 0.5
force_n = 4.0
[[trajectory.segments]]
name = "release"
duration_s = 0.5
force_n = 0.0
event = "release"
[[trajectory.segments]]
name = "lift off"
duration_s = 0.8
dy_m = 0.004
"""


@pytest.fixture
def scenario(tmp_path: Path) -> Path:
    text = resources.files("frfid_data").joinpath("scenarios", "report.toml").read_text()
    head = text[: text.index("[trajectory]")].replace('name = "report"', 'name = "brief"')
    path = tmp_path / "brief.toml"
    path.write_text(head + SHORT_TRAJECTORY)
    return path


def _loop_gain_at(path: Path, k: int, f_hz: float) -> float:
    """|L(j 2 pi f)| = |H_fit C| of slave joint k from the stored polynomials."""
    s = 2j * np.pi * f_hz
    hn, hd = read_joint_models(path, "fit")[k]
    cn, cd = read_joint_models(path, "tune")[k]
    return float(abs(np.polyval(hn, s) / np.polyval(hd, s) * np.polyval(cn, s) / np.polyval(cd, s)))


def test_pipeline_runs_the_chain(tmp_path, scenario) -> None:
    said: list[str] = []
    fractions: list[float] = []
    report = run_pipeline(
        data_dir=tmp_path / "data", bandwidth_hz=3.0, duration_s=DURATION_S, seed=2,
        scenario=scenario, out=tmp_path / "res.h5", plots=False,
        message=said.append, progress=fractions.append,
    )
    slave = tmp_path / "data" / "slave.h5"
    assert (tmp_path / "data" / "master.h5").exists() and slave.exists()
    # a line for every stage, simulate included
    stages = [m.split(":")[0] for m in said if m.startswith("[")]
    assert stages[:6] == ["[1/4] measure", "[1/4] measure", "[2/4] fit", "[2/4] fit",
                          "[3/4] tune", "[4/4] simulate"]
    assert any(m.startswith("[4/4] simulate: wrote") for m in said)
    assert fractions[-1] == pytest.approx(1.0)
    # the tuned loops cross over at the requested 3 Hz, read back from the file (the tune
    # stage designs |L| = 1 exactly on the fit: 1e-6 is rounding)
    for k in range(3):
        assert _loop_gain_at(slave, k, 3.0) == pytest.approx(1.0, rel=1e-6)
    assert {row["joint"] for row in report["fit"]["slave"]} == {"joint1", "joint2", "joint3"}
    assert all(row["K"] > 0 and row["tau"] > 0 for row in report["fit"]["master"])
    assert report["tune"]["joint1"]["crossover_hz"] == pytest.approx(3.0, rel=1e-6)
    sim = report["simulate"]
    assert sim["environments"] == ["impedance", "holonomic"]
    assert sim["inputs"]["slave_controllers"].startswith(str(slave))
    runs = read_results(tmp_path / "res.h5")
    assert set(runs) == {"impedance", "holonomic"}
    assert runs["holonomic"].metrics == sim["metrics"]["holonomic"]
    # the slave ran the discrete controllers frfid tune stored (num_d, den_d), not a copy
    assert runs["holonomic"].diagnostics["slave_controllers"].startswith("stored discrete")
    assert set(report["timing_s"]) == {"measure", "fit", "tune", "simulate"}


def _raw(path: Path) -> tuple[bytes, str]:
    import h5py

    with h5py.File(path, "r") as f:
        return f["experiment/joint1/y"][()].tobytes(), str(f.attrs["created"])


def test_pipeline_reuses_matching_measurements(tmp_path, scenario) -> None:
    import h5py

    kw = dict(data_dir=tmp_path, duration_s=DURATION_S, scenario=scenario,
              out=tmp_path / "r.h5", plots=False)
    first = run_pipeline(**kw)
    assert first["reused"] == {"master": False, "slave": False}
    raw = {name: _raw(tmp_path / f"{name}.h5") for name in ("master", "slave")}
    said: list[str] = []
    second = run_pipeline(**kw, message=said.append)
    # the same request: both files reused (raw data and creation time untouched), and
    # fit, tune and simulate ran again on them
    assert second["reused"] == {"master": True, "slave": True}
    assert {name: _raw(tmp_path / f"{name}.h5") for name in raw} == raw
    assert sum("reusing" in m for m in said) == 2
    assert any(m.startswith("[2/4] fit") for m in said)
    assert any(m.startswith("[4/4] simulate") for m in said)
    assert [r["K"] for r in second["fit"]["slave"]] == [r["K"] for r in first["fit"]["slave"]]
    assert second["simulate"]["metrics"] == first["simulate"]["metrics"]

    # another seed: a clear error naming the field, nothing replaced
    before = (tmp_path / "master.h5").read_bytes()
    with pytest.raises(FrfidError, match=r"master.h5: .*`seed`: 0 in the file, 5 requested"):
        run_pipeline(**kw, seed=5)
    assert (tmp_path / "master.h5").read_bytes() == before
    with pytest.raises(FrfidError, match=r"`duration_s` \(s\): 10\.0 in the file, 12\.0"):
        run_pipeline(**{**kw, "duration_s": 12.0})

    # --force measures again with the new request and records it
    third = run_pipeline(**kw, seed=5, force=True)
    assert third["reused"] == {"master": False, "slave": False}
    assert _raw(tmp_path / "master.h5") != raw["master"]
    from frfid.measure.request import read_request

    assert read_request(tmp_path / "master.h5")["seed"] == 5
    assert read_request(tmp_path / "slave.h5")["seed"] == 6

    # a file that records no request (older frfid, imported): never replaced silently
    with h5py.File(tmp_path / "slave.h5", "r+") as f:
        del f["experiment"].attrs["request"]
    with pytest.raises(FrfidError, match=r"slave.h5: .*records no measurement request"):
        run_pipeline(**kw, seed=5)


def test_cli_pipeline_json_and_bad_input(tmp_path, scenario) -> None:
    runner = CliRunner()
    args = ["pipeline", "--data", tmp_path / "d", "--duration", DURATION_S, "--scenario",
            scenario, "--out", tmp_path / "r.h5", "--no-plot"]
    plot_args = [a for a in args if a != "--no-plot"]
    res = runner.invoke(app, [str(a) for a in [*plot_args, "--plot", tmp_path / "figs", "--json"]])
    assert res.exit_code == 0, res.stderr
    report = json.loads(res.stdout)
    assert report["files"]["results"] == str(tmp_path / "r.h5")
    # --plot DIR draws every stage: measure, fit and tune of both robots, and simulate
    names = {Path(p).name for p in report["files"]["plots"]}
    assert {"master_bode.png", "slave_bode.png", "master_fit_joint1.png",
            "slave_fit_joint3.png", "slave_tune_joint1.png", "impedance_trajectory.png",
            "holonomic_errors.png"} <= names
    assert "master_tune_joint1.png" not in names  # only the slave is tuned
    assert all((tmp_path / "figs" / n).stat().st_size > 10_000 for n in names)
    assert report["simulate"]["metrics"]["impedance"]["n_touches_commanded"] == 1
    res = runner.invoke(app, [str(a) for a in args])  # same request: reused
    assert res.exit_code == 0, res.stderr
    assert res.stderr.count("reusing") == 2
    res = runner.invoke(app, [str(a) for a in [*args, "--seed", "4"]])  # another request
    assert res.exit_code == 2
    assert "--seed: 0 in the file, 4 requested" in res.stderr and "use --force" in res.stderr
    assert "Traceback" not in res.stderr + res.stdout
    res = runner.invoke(app, ["pipeline", "--bandwidth", "0", "--data", str(tmp_path / "e")])
    assert res.exit_code == 2
    assert res.stderr.strip().splitlines() == [
        "frfid: error: --bandwidth 0.0: expected a positive crossover in Hz"
    ]
    assert not (tmp_path / "e").exists()


def test_parse_environments() -> None:
    assert parse_environments("holonomic") == ("holonomic",)
    with pytest.raises(FrfidError, match="environments air"):
        parse_environments("air")
