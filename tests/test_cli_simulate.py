"""End-to-end tests of ``frfid simulate`` on a short scenario (typer CliRunner on the app).

The scenario is the built-in report scenario's environment and gains with a 3.2 s
trajectory: approach, touch, push 5 N, release, lift off. The model files hold the robot
files' second-order parts as fits and the engine's analytic controllers as the tuned
ones, so no measurement runs here (tests/test_inputs.py covers making them).
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from frfid.fileformat import file_version, write_new_file, write_root_attrs
from frfid.robots import load_robot
from frfid.simulate import models_from_robots
from frfid.simulate.store import read_results
from frfid_cli.app import app

runner = CliRunner()

SHORT_TRAJECTORY = """
[trajectory]
cycles = 1
settle_s = 0.2
shape = [0.0, 0.0, 0.0, 1.0, 1.0, 1.0]

[trajectory.start]
dx_m = 0.0
dy_m = 0.005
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
force_n = 5.0
[[trajectory.segments]]
name = "release"
duration_s = 0.5
force_n = 0.0
event = "release"
[[trajectory.segments]]
name = "lift off"
duration_s = 1.0
dy_m = 0.005
"""


def short_scenario(folder: Path) -> Path:
    """The report scenario with a short trajectory, written as ``short.toml``."""
    text = resources.files("frfid_data").joinpath("scenarios", "report.toml").read_text()
    head = text[: text.index("[trajectory]")].replace('name = "report"', 'name = "short"')
    path = folder / "short.toml"
    path.write_text(head + SHORT_TRAJECTORY)
    return path


def model_files(folder: Path) -> tuple[Path, Path]:
    """master.h5 / slave.h5 with /fit (and the slave's /tune) from the robot files."""
    master, slave = load_robot("master"), load_robot("slave")
    models = models_from_robots(master, slave, 4.0)

    def writer(robot, fits, tunes):  # noqa: ANN001, ANN202
        def fill(f: h5py.File) -> None:
            write_root_attrs(f, robot.name)
            f.create_dataset("robot", data=robot.source_text, dtype=h5py.string_dtype())
            for group, tfs in (("fit", fits), ("tune", tunes)):
                for k, (num, den) in enumerate(tfs, start=1):
                    g = f.require_group(f"{group}/joint{k}")
                    g["num"], g["den"] = np.asarray(num, float), np.asarray(den, float)

        return fill

    m = write_new_file(folder / "master.h5", writer(master, models.master_fit, []))
    s = write_new_file(folder / "slave.h5",
                       writer(slave, models.slave_fit, models.slave_controllers))
    return m, s


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("simulate")
    m, s = model_files(folder)
    return {"folder": folder, "master": m, "slave": s, "scenario": short_scenario(folder)}


def _run(*args: object):
    return runner.invoke(app, [str(a) for a in args])


def _inputs(setup: dict[str, Path]) -> list[object]:
    return ["--scenario", setup["scenario"], "--master", setup["master"],
            "--slave", setup["slave"]]


def _assert_user_error(result, *fragments: str) -> None:
    assert result.exit_code == 2, (result.exit_code, result.stdout, result.stderr)
    # one error line, the last; stage lines ("frfid: simulate: ...") may precede it
    lines = result.stderr.strip().splitlines()
    errors = [line for line in lines if line.startswith("frfid: error: ")]
    assert len(errors) == 1 and lines[-1] == errors[0], result.stderr
    assert all(line.startswith("frfid: ") for line in lines), result.stderr
    for frag in fragments:
        assert frag in errors[0], (frag, errors[0])
    assert "Traceback" not in result.stderr + result.stdout


def test_simulate_json_results_and_plots(setup, tmp_path) -> None:
    out = tmp_path / "short.h5"
    res = _run("simulate", *_inputs(setup), "--out", out, "--plot", tmp_path / "png", "--json")
    assert res.exit_code == 0, res.stderr
    report = json.loads(res.stdout)  # strict JSON: NaN would not parse in other readers
    assert report["scenario"] == "short" and report["environments"] == ["impedance", "holonomic"]
    assert report["duration_s"] == pytest.approx(3.2)
    assert report["made"] == []
    runs = read_results(out)
    assert set(runs) == {"impedance", "holonomic"}
    for env, run in runs.items():
        assert run.t.shape == (3201,)  # 3.2 s at 1 kHz, both ends
        m = report["metrics"][env]
        # independent of frfid.simulate.metrics: the same figures straight from the arrays
        e = run.master_pose - run.slave_pose
        assert m["max_position_error_m"] == pytest.approx(np.hypot(e[:, 0], e[:, 1]).max())
        assert m["errors"]["e_F"]["rms"] == pytest.approx(
            np.sqrt(np.mean((run.master_force - run.slave_force) ** 2)))
        assert m["penetration_m"]["slave"] == pytest.approx(
            max(0.0, (0.25 - run.slave_pose[:, 1]).max()))
        assert run.metrics == m  # the file holds what was printed
        assert run.settings["rate_hz"] == 1000.0 and run.settings["plant"] == "true"
        assert report["timing"][env]["realtime_ratio"] > 0
        # the scenario touches once and pushes 5 N
        assert m["n_touches_commanded"] == 1
        assert run.force_desired.max() == pytest.approx(5.0)
        assert np.any(run.contact & 2)  # the slave did touch the surface
        # the integrator's checks are printed and stored: the same numbers in both
        integ = report["integration"][env]
        assert [integ["energy_drift_j"][r] for r in ("master", "slave")] == \
            run.diagnostics["energy_drift_j"]
        assert max(integ["energy_drift_relative"].values()) < 1e-3  # third order, h = 0.5 ms
    pngs = sorted(p.name for p in (tmp_path / "png").iterdir())
    assert len(pngs) == 8 and "holonomic_force_error.png" in pngs
    assert {r["environment"] for r in report["comparison"]} == {"impedance", "holonomic"}
    assert report["report_scenario"] is False


def test_simulate_table_default_paths_and_replace(setup, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    args = ["simulate", *_inputs(setup), "--environment", "impedance", "--no-plot"]
    res = _run(*args)
    assert res.exit_code == 0, res.stderr
    assert "beside the report" in res.stdout and "2.5 mm" in res.stdout  # the report's figure
    assert "is not the report's" in res.stdout  # short.toml: the figures are for orientation
    assert "results: results/short.h5" in res.stdout
    assert set(read_results(tmp_path / "results" / "short.h5")) == {"impedance"}
    again = _run(*args, "--seed", "1")
    assert again.exit_code == 0, again.stderr
    assert "replaced the previous results" in again.stderr
    assert not (tmp_path / "results" / "short_plots").exists()
    # the same command again computes the same results: the file is kept, not rewritten
    before = file_version(tmp_path / "results" / "short.h5")
    kept = _run(*args, "--seed", "1")
    assert kept.exit_code == 0, kept.stderr
    assert "kept results/short.h5" in kept.stderr and "wrote" not in kept.stderr
    assert file_version(tmp_path / "results" / "short.h5") == before


def test_same_seed_same_numbers(setup, tmp_path) -> None:
    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    for out in (a, b):
        res = _run("simulate", *_inputs(setup), "--environment", "holonomic", "--seed", "7",
                   "--no-plot", "--out", out, "--json")
        assert res.exit_code == 0, res.stderr
    ra, rb = read_results(a)["holonomic"], read_results(b)["holonomic"]
    np.testing.assert_array_equal(ra.slave_q, rb.slave_q)
    np.testing.assert_array_equal(ra.master_force, rb.master_force)


@pytest.mark.parametrize(
    ("extra", "fragments"),
    [
        (["--environment", "vacuum"], ["--environment vacuum", "impedance"]),
        (["--plant", "ideal"], ["--plant ideal", "true or fitted"]),
        (["--rate", "-5"], ["--rate -5"]),
        (["--out", "results.txt"], ["--out results.txt", ".h5"]),
    ],
)
def test_bad_options(setup, tmp_path, extra, fragments) -> None:
    res = _run("simulate", *_inputs(setup), "--no-plot", *extra)
    _assert_user_error(res, *fragments)


def test_bad_files(setup, tmp_path) -> None:
    out = tmp_path / "never.h5"
    res = _run("simulate", "--scenario", tmp_path / "missing.toml", "--out", out)
    _assert_user_error(res, "missing.toml")
    junk = tmp_path / "junk.h5"
    junk.write_text("not hdf5")
    res = _run("simulate", "--scenario", setup["scenario"], "--master", junk,
               "--slave", setup["slave"], "--out", out)
    _assert_user_error(res, "junk.h5", "not an HDF5 file")
    bad = tmp_path / "bad.toml"
    bad.write_text(setup["scenario"].read_text().replace("stiffness_n_per_m = 10000.0",
                                                         "stiffness_n_per_m = -1.0"))
    res = _run("simulate", "--scenario", bad, *_inputs(setup)[2:], "--out", out)
    _assert_user_error(res, "bad.toml", "stiffness_n_per_m")
    assert not out.exists()


def test_fitted_plant(setup, tmp_path) -> None:
    out = tmp_path / "fitted.h5"
    res = _run("simulate", *_inputs(setup), "--plant", "fitted", "--environment", "impedance",
               "--no-plot", "--out", out, "--json")
    assert res.exit_code == 0, res.stderr
    run = read_results(out)["impedance"]
    assert run.settings["plant"] == "fitted"
    assert run.diagnostics["plant"] == "fitted"  # what the engine says it simulated
    # this fixture's /tune holds continuous controllers only (no num_d, den_d): Tustin
    assert run.diagnostics["slave_controllers"].startswith("Tustin of the continuous")


def test_unreachable_surface_names_the_time(setup, tmp_path) -> None:
    far = tmp_path / "far.toml"
    far.write_text(setup["scenario"].read_text().replace("y_m = 0.25", "y_m = 2.5", 1))
    out = tmp_path / "far.h5"
    res = _run("simulate", "--scenario", far, *_inputs(setup)[2:], "--out", out)
    _assert_user_error(res, "out of reach", "at t = ")  # names the trajectory time
    assert not out.exists()
