"""End-to-end tests of ``frfid fit`` on a synthetic /frf-only HDF5 file (typer CliRunner).

Every user mistake: exit status 2, one line ``frfid: error: ...`` on stderr, file unchanged.
"""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest
from cli_errors import assert_user_error
from typer.testing import CliRunner

from frfid_cli.app import app

runner = CliRunner()
TRUTH = [(1.25, 0.1), (2.5, 0.075), (10.0, 0.04)]  # K, tau of the three joints


def make_file(path: Path, nan_line: int | None = None) -> Path:
    """/frf/freq, /frf/H (3 x 3, 2 % noise), /frf/H_std only: like an analyser export."""
    rng = np.random.default_rng(7)
    f = np.arange(0.25, 100.0, 0.25)
    s = 2j * np.pi * f
    H = np.zeros((3, 3, f.size), complex)
    for i, (K, tau) in enumerate(TRUTH):
        for j in range(3):
            H[i, j] = (1.0 if i == j else 0.03) * K / (s * (tau * s + 1))
    std = 0.02 * np.abs(H)
    H = H + std * (rng.standard_normal(H.shape) + 1j * rng.standard_normal(H.shape)) / np.sqrt(2)
    if nan_line is not None:
        H[:, :, nan_line] = np.nan
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as h:
        h["frf/freq"] = f
        h["frf/H"] = H
        h["frf/H_std"] = std
    return path


def run(*args: object):
    return runner.invoke(app, ["fit", *[str(a) for a in args]])


def test_default_file_table_and_store(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    path = make_file(tmp_path / "data" / "slave.h5")
    result = run()
    assert result.exit_code == 0, result.stderr
    for word in ("joint1", "joint3", "tau", "ARE / MRE", "chi2", "band (Hz)", "wrote"):
        assert word in result.stdout
    with h5py.File(path, "r") as h:
        assert sorted(h["fit"]) == ["joint1", "joint2", "joint3"]
        g = h["fit/joint2"]
        assert list(g["den"][()].shape) == [3] and g.attrs["form"] == "K/(s*(tau*s+1))"
        params = json.loads(g.attrs["params"])
        assert params["tau"]["value"] == pytest.approx(0.075, rel=0.01)
        assert json.loads(g.attrs["band_hz"]) == [0.25, 20.0]
        for key in ("are", "mre", "chi2", "weighting"):
            assert key in g.attrs


def test_json_and_all_elements(tmp_path: Path) -> None:
    path = make_file(tmp_path / "x.h5")
    result = run(path, "--all", "--json")
    assert result.exit_code == 0, result.stderr
    out = json.loads(result.stdout)
    names = [f["element"] for f in out["fits"]]
    assert names[:3] == ["joint1", "joint2", "joint3"] and "element12" in names
    for fit, (K, tau) in zip(out["fits"][:3], TRUTH, strict=True):
        assert fit["params"]["K"]["value"] == pytest.approx(K, rel=0.01)
        assert fit["params"]["tau"]["value"] == pytest.approx(tau, rel=0.01)
        assert fit["verdict"] == "noise"
    e12 = next(f for f in out["fits"] if f["element"] == "element12")
    assert e12["params"]["K"]["value"] == pytest.approx(0.03 * 1.25, rel=0.02)
    assert out["plots"] == []


def test_plots_one_png_per_joint(tmp_path: Path) -> None:
    path = make_file(tmp_path / "x.h5")
    result = run(path, "--plot", tmp_path / "png")
    assert result.exit_code == 0, result.stderr
    pngs = sorted((tmp_path / "png").glob("*.png"))
    assert [p.name for p in pngs] == ["joint1.png", "joint2.png", "joint3.png"]
    assert all(p.read_bytes()[:4] == b"\x89PNG" for p in pngs)


def test_second_fit_needs_force(tmp_path: Path) -> None:
    path = make_file(tmp_path / "x.h5")
    assert run(path).exit_code == 0
    raw = path.read_bytes()
    assert_user_error(run(path, "--order", "2/4"), "/fit: exists", "--force")
    assert path.read_bytes() == raw
    result = run(path, "--force", "--fmax", "10", "--json")
    assert result.exit_code == 0, result.stderr
    assert json.loads(result.stdout)["replaced"] is True


def test_robot_shortcut(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    make_file(tmp_path / "data" / "master.h5")
    assert run("--robot", "master", "--json").exit_code == 0
    assert_user_error(run("--robot", "nobody"), "--robot nobody")
    assert_user_error(run("x.h5", "--robot", "master"), "not both")


@pytest.mark.parametrize(
    ("args", "fragments"),
    [
        (["--order", "two/four"], ["--order", "NUM/DEN"]),
        (["--order", "5/2"], ["proper"]),
        (["--integrators", "3"], ["--integrators"]),
        (["--fmin", "1", "--fmax", "1.2"], ["fewer than the 2 parameters"]),
        (["--order", "6/8", "--fmax", "3"], ["fewer than the 14 parameters"]),
        (["--order", "2/4"], ["a pole and a zero cancel", "lower --order"]),
        (["--fmin", "5", "--fmax", "2"], ["fmin < fmax"]),
        (["--exclude", "abc"], ["--exclude"]),
        (["--weighting", "coherence"], ["no /frf/coherence"]),
        (["--weights", "missing.txt"], ["--weights file not found"]),
    ],
)
def test_user_mistakes_leave_the_file_unchanged(
    tmp_path: Path, args: list[str], fragments: list[str]
) -> None:
    path = make_file(tmp_path / "x.h5")
    raw = path.read_bytes()
    assert_user_error(run(path, *args), *fragments)
    assert path.read_bytes() == raw


def test_plot_into_a_file_is_refused_before_any_work(tmp_path: Path) -> None:
    path = make_file(tmp_path / "x.h5")
    raw = path.read_bytes()
    (tmp_path / "notes.txt").write_text("keep")
    assert_user_error(run(path, "--plot", tmp_path / "notes.txt"), "--plot", "expected a folder")
    assert path.read_bytes() == raw and (tmp_path / "notes.txt").read_text() == "keep"
    result = run(path, "--plot", tmp_path / "notes.txt" / "sub")  # cannot be created
    assert_user_error(result, "--plot", "cannot create the folder")
    assert path.read_bytes() == raw


def test_nan_line_is_reported(tmp_path: Path) -> None:
    path = make_file(tmp_path / "x.h5", nan_line=10)
    raw = path.read_bytes()
    assert_user_error(run(path), "non-finite line(s) in the band", "2.75 Hz")
    assert path.read_bytes() == raw
    assert run(path, "--exclude", "2.7-2.8").exit_code == 0


def test_file_without_frf_and_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "empty.h5"
    with h5py.File(path, "w") as h:
        h["experiment/x"] = np.zeros(3)
    assert_user_error(run(path), "/frf: missing")
    assert_user_error(run(tmp_path / "nope.h5"), "file not found")
    (tmp_path / "text.h5").write_text("not hdf5")
    assert_user_error(run(tmp_path / "text.h5"), "not an HDF5 file")


def test_user_weight_file(tmp_path: Path) -> None:
    path = make_file(tmp_path / "x.h5")
    w = tmp_path / "w.txt"
    np.savetxt(w, np.ones(399))
    result = run(path, "--weights", w, "--json")
    assert result.exit_code == 0, result.stderr
    assert json.loads(result.stdout)["fits"][0]["weighting"] == "user"
    np.savetxt(w, np.ones(5))
    assert_user_error(run(path, "--weights", w, "--force"), "expected 399 values")


def test_help_explains_units() -> None:
    result = runner.invoke(app, ["fit", "--help"])
    assert result.exit_code == 0
    for word in ("--fmin", "Hz", "--order", "--integrators", "--delay", "--all", "--plot"):
        assert word in result.stdout


def test_master_fit_says_the_flexible_mode_is_left_out(master_h5: Path, tmp_path: Path) -> None:
    # The built-in master's first anti-resonances lie at 24-45 Hz (robot file): the default
    # joint-model band must stop below them and the table must say so, with the misfit above.
    import shutil

    path = Path(shutil.copy(master_h5, tmp_path / "master.h5"))
    result = run(path)
    assert result.exit_code == 0, result.stderr
    out = " ".join(result.stdout.split())
    for k in (1, 2, 3):
        assert f"note: joint{k}: the FRF shows a flexible mode" in out
    assert "above the band the model misses by ARE" in out


def test_show_summarises_the_fit_per_joint(tmp_path: Path) -> None:
    path = make_file(tmp_path / "x.h5")
    fitted = json.loads(run(path, "--json").stdout)["fits"]
    result = runner.invoke(app, ["show", str(path)])
    assert result.exit_code == 0, result.stderr
    lines = [ln for ln in result.stdout.splitlines() if ln.strip().startswith("joint")]
    assert len(lines) == 3
    for line, fit in zip(lines, fitted, strict=True):
        K = fit["params"]["K"]
        # the stored values, printed to 4 significant digits
        assert f"K={K['value']:.4g}±{K['std']:.2g}" in line and "chi2" in line
