"""End-to-end tests of ``frfid measure`` and ``frfid show`` (typer CliRunner on the app).

Every user mistake must give exit status 2, one line ``frfid: error: ...`` on stderr
naming the file/field, and leave no output file behind.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.io
from cli_errors import assert_user_error as _assert_user_error
from typer.testing import CliRunner

from frfid.fileformat import read_frf
from frfid.measure.rig import sampled_true_frf
from frfid.measure.store import read_experiments
from frfid.robots import load_robot
from frfid_cli.app import app

runner = CliRunner()


def _shared_data() -> Path:
    env = os.environ.get("FRFID_SHARED_DATA")
    return Path(env) if env else Path(__file__).resolve().parents[1].parent / "shared" / "data"


# F-16 GVT benchmark record: Noel & Schoukens 2017 (see ../shared/data/README.md).
F16 = _shared_data() / "F16Data_FullMSine_Level1.mat"

# A short, cheap rig run for CLI behaviour (accuracy is checked on the 20 s fixture).
QUICK = ["--fs", "1000", "--duration", "4"]


def _run(*args: str):
    return runner.invoke(app, [str(a) for a in args])


def _record_csv(path: Path, n: int = 2000, **overrides) -> Path:
    rng = np.random.default_rng(0)
    cols = {"t": np.arange(n) / 500.0, "r": rng.standard_normal(n)}
    cols["u"] = cols["r"] + 0.1 * rng.standard_normal(n)
    cols["y"] = np.convolve(cols["u"], [0.5, 0.3, 0.1])[:n]
    cols.update(overrides)
    names = list(cols)
    np.savetxt(path, np.column_stack([cols[k] for k in names]), delimiter=",",
               header=",".join(names), comments="", fmt="%.9g")
    return path


# --- the rig ------------------------------------------------------------------------------


def test_measure_slave_json_and_file(tmp_path):
    out = tmp_path / "s.h5"
    res = _run("measure", "--robot", "slave", *QUICK, "--out", out, "--json")
    assert res.exit_code == 0, res.stderr
    info = json.loads(res.stdout)
    assert info["file"] == str(out) and info["shape"] == [3, 3]
    assert [j["joint"] for j in info["joints"]] == [1, 2, 3]
    for j in info["joints"]:
        assert j["excited_band_hz"] == [0.1, 200.0]
        assert 0.5 < j["median_coherence"] <= 1.0
        assert j["route_agreement"] < 0.03  # both routes on the same data: a few percent
    exps = read_experiments(out)
    assert exps.u.shape == (3, 4000, 3) and exps.fs_hz == 1000.0
    with h5py.File(out, "r") as f:
        assert f.attrs["robot"] == "slave"
        assert "controller/joint3/num_d" in f
        assert f["experiment"].attrs["seed"] == 0


def test_measure_table_output(tmp_path):
    res = _run("measure", "--robot", "slave", *QUICK, "--out", tmp_path / "s.h5")
    assert res.exit_code == 0, res.stderr
    for text in ("slave: Welch, hann window", "1 shoulder", "3 wrist", "coherent Hz",
                 f"wrote {tmp_path / 's.h5'}"):
        assert text in res.stdout


def test_same_seed_same_numbers_other_seed_differs(tmp_path):
    paths = []
    for name, seed in (("a", 3), ("b", 3), ("c", 4)):
        paths.append(tmp_path / f"{name}.h5")
        res = _run("measure", "--robot", "master", *QUICK, "--seed", seed, "--out", paths[-1],
                   "--json")
        assert res.exit_code == 0, res.stderr
    a, b, c = (read_frf(p).H for p in paths)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_fixture_estimate_matches_true_plant(slave_h5, master_h5):
    """The 20 s fixtures against the exact sampled FRF of the robot file's linear part.

    Tolerance: on lines where the diagonal coherence exceeds 0.95, with ~18 Welch
    averages the random error of |H| is below sqrt((1 - 0.95) / (2 * 0.95 * 18)) = 4 %
    (Bendat & Piersol); friction and quantisation add a little bias, so the median
    relative error must stay under 5 %.
    """
    for path, name in ((slave_h5, "slave"), (master_h5, "master")):
        frf = read_frf(path)
        truth = sampled_true_frf(load_robot(name), frf.freq_hz, 4000.0)
        for j in range(3):
            good = (frf.coherence[j, j] > 0.95) & (frf.freq_hz <= 200.0)
            assert good.sum() > 50, (name, j)
            rel = np.abs(frf.H[j, j, good] / truth[j, j, good] - 1)
            assert np.median(rel) < 0.05, (name, j, np.median(rel))


def test_multisine_lines_only(tmp_path):
    out = tmp_path / "ms.h5"
    res = _run("measure", "--robot", "slave", "--fs", "1000", "--duration", "4",
               "--excitation-kind", "multisine", "--period", "0.5", "--band", "2", "100",
               "--phases", "schroeder", "--out", out, "--json")
    assert res.exit_code == 0, res.stderr
    frf = read_frf(out)
    # Period 0.5 s: lines every 2 Hz from 2 to 100 Hz, nothing else.
    np.testing.assert_allclose(frf.freq_hz, np.arange(2.0, 100.1, 2.0))
    settings = json.loads(res.stdout)["settings"]
    assert settings["method"] == "multisine" and settings["periods_averaged"] == 7


def test_multisine_line_step_and_pink_shaping(tmp_path):
    out = tmp_path / "ms.h5"
    res = _run("measure", "--robot", "slave", "--fs", "1000", "--duration", "4",
               "--excitation-kind", "multisine", "--period", "0.5", "--band", "2", "100",
               "--line-step", "3", "--shaping", "pink", "--out", out, "--json")
    assert res.exit_code == 0, res.stderr
    # Every third line of the 2 Hz grid from 2 Hz: 2, 8, 14, ... <= 100 Hz.
    np.testing.assert_allclose(read_frf(out).freq_hz, np.arange(2.0, 100.1, 6.0))
    with h5py.File(out, "r") as f:
        d = f["experiment/joint1/d"][:500]  # one period (500 samples at 1 kHz)
    spec = np.abs(np.fft.rfft(d))
    bins = np.arange(1, 51, 3)  # the excited bins (2 Hz per bin)
    # Pink: amplitude proportional to 1/sqrt(f), so |D| sqrt(f) is the same on every line
    # (a periodic record, exact up to rounding); nothing between the lines.
    np.testing.assert_allclose(spec[bins] * np.sqrt(bins), spec[1], rtol=1e-9)
    others = np.setdiff1d(np.arange(1, spec.size), bins)
    assert spec[others].max() < 1e-9 * spec[bins].max()
    bad = _run("measure", "--robot", "slave", *QUICK, "--excitation-kind", "multisine",
               "--line-step", "0", "--out", tmp_path / "bad.h5")
    _assert_user_error(bad, "--line-step: expected an integer >= 1")
    assert not (tmp_path / "bad.h5").exists()


def test_plot_writes_pngs(tmp_path):
    res = _run("measure", "--robot", "master", "--fs", "1000", "--duration", "2",
               "--nperseg", "256", "--out", tmp_path / "m.h5", "--plot", tmp_path / "plots")
    assert res.exit_code == 0, res.stderr
    pngs = sorted(p.name for p in (tmp_path / "plots").iterdir())
    assert pngs == ["m_bode.png"]  # Bode with a coherence panel under each element
    for p in (tmp_path / "plots").iterdir():
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_show_text_and_json(slave_h5):
    res = _run("show", slave_h5)
    assert res.exit_code == 0, res.stderr
    for text in ("frfid format 3", "robot slave", "/experiment", "/controller", "/frf",
                 "3x3 FRF", "method=welch", "seed=0"):
        assert text in res.stdout, text
    info = json.loads(_run("show", slave_h5, "--json").stdout)
    assert info["contents"]["experiment"]["samples"] == 80000


# --- import -------------------------------------------------------------------------------


def test_import_csv(tmp_path):
    src = _record_csv(tmp_path / "rec.csv")
    out = tmp_path / "imp.h5"
    res = _run("measure", "--from", src, "--excitation", "r", "--input", "u", "--output", "y",
               "--nperseg", "256", "--out", out, "--json")
    assert res.exit_code == 0, res.stderr
    frf = read_frf(out)
    # y = (0.5 + 0.3 z^-1 + 0.1 z^-2) u exactly, u measured: H is that FIR filter. The
    # only error is the windowed segments cutting the filter's 2-sample memory: a leakage
    # bias of order 2/256 = 0.8 %; the 10 % noise on u is not correlated with y's error.
    z = np.exp(-2j * np.pi * frf.freq_hz / 500.0)
    truth = 0.5 + 0.3 * z + 0.1 * z**2
    assert np.max(np.abs(frf.H[0, 0] - truth) / np.abs(truth)) < 0.02
    with h5py.File(out, "r") as f:
        assert f.attrs["robot"] == "imported" and "controller" not in f
        assert f["experiment/joint1/u"].shape == (2000, 1)


@pytest.mark.skipif(not F16.is_file(), reason=f"F-16 record not found at {F16}")
def test_import_f16_cli(tmp_path):
    """F-16 GVT benchmark (Noel & Schoukens 2017): wing bending near 5.2 Hz, torsion near
    7.3 Hz must be peaks of the imported FRF (see test_importer for the tolerance)."""
    out = tmp_path / "f16.h5"
    res = _run("measure", "--from", F16, "--excitation", "Voltage", "--input", "Force",
               "--output", "Acceleration[1]", "--excitation-kind", "multisine",
               "--period", str(8192 / 400), "--out", out, "--json")
    assert res.exit_code == 0, res.stderr
    info = json.loads(res.stdout)
    assert info["settings"]["periods_averaged"] == 8 and info["settings"]["lines"] == 267
    frf = read_frf(out)
    mag = np.abs(frf.H[0, 0])
    for published in (5.2, 7.3):
        near = np.abs(frf.freq_hz - published) < 0.2
        around = np.abs(frf.freq_hz - published) < 0.6
        assert mag[near].max() == mag[around].max()  # the local maximum lies within 0.2 Hz


# --- user mistakes: one line, exit 2, no file ---------------------------------------------


def test_unknown_robot(tmp_path):
    out = tmp_path / "x.h5"
    _assert_user_error(_run("measure", "--robot", "butler", "--out", out), "--robot butler")
    assert not out.exists()


def test_neither_or_both_sources(tmp_path):
    _assert_user_error(_run("measure", "--duration", "1"), "exactly one of --robot")
    src = _record_csv(tmp_path / "rec.csv")
    _assert_user_error(_run("measure", "--robot", "slave", "--from", src), "exactly one")
    _assert_user_error(_run("measure", "--robot", "slave", "--input", "u",
                            "--out", tmp_path / "a.h5"), "--input: only with --from")
    _assert_user_error(_run("measure", "--from", src, "--input", "u"),
                       "missing --output")  # --excitation defaults to --input (open loop)
    _assert_user_error(_run("measure", "--from", src, "--excitation", "r"),
                       "missing --input, --output")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec.csv"]


def test_existing_file_refused_and_unchanged(tmp_path, slave_h5, monkeypatch):
    import frfid.progress

    out = tmp_path / "s.h5"
    out.write_bytes(slave_h5.read_bytes())
    before = out.read_bytes()
    kernels_asked: list[str] = []
    monkeypatch.setattr(frfid.progress, "compile_notice", kernels_asked.append)
    _assert_user_error(_run("measure", "--robot", "slave", *QUICK, "--out", out),
                       f"{out}: exists; use --force")
    assert kernels_asked == []  # refused before the rig kernel is loaded (about 1 s)
    monkeypatch.undo()
    assert out.read_bytes() == before
    res = _run("measure", "--robot", "slave", *QUICK, "--out", out, "--force", "--json")
    assert res.exit_code == 0 and read_experiments(out).fs_hz == 1000.0


@pytest.mark.parametrize(
    ("options", "fragment"),
    [
        (["--window", "nosuch"], "--window: 'nosuch' is not a scipy.signal window"),
        (["--overlap", "1.0"], "--overlap: expected a fraction in [0, 1)"),
        (["--nperseg", "8192"], "too short for --nperseg 8192"),
        (["--duration", "-1"], "--duration -1"),
        (["--amplitude", "0"], "--amplitude: expected a positive number"),
        (["--band", "30", "10"], "--band: expected (low, high)"),
    ],
)
def test_bad_rig_options(tmp_path, options, fragment):
    out = tmp_path / "x.h5"
    _assert_user_error(_run("measure", "--robot", "slave", *QUICK, *options, "--out", out),
                       fragment)
    assert not out.exists()


def test_robot_file_and_default_out(tmp_path, monkeypatch):
    """A new robot is a new file; the default --out is data/<robot name>.h5 in the cwd."""
    text = (Path(__file__).resolve().parents[1] / "data" / "robots" / "slave.toml").read_text()
    (tmp_path / "arm.toml").write_text(text.replace('name = "slave"', 'name = "arm"'))
    monkeypatch.chdir(tmp_path)
    res = _run("measure", "--robot", "arm.toml", "--fs", "1000", "--duration", "2", "--json")
    assert res.exit_code == 0, res.stderr
    assert json.loads(res.stdout)["file"] == str(Path("data") / "arm.h5")
    with h5py.File(tmp_path / "data" / "arm.h5", "r") as f:
        assert f.attrs["robot"] == "arm" and 'name = "arm"' in f["robot"][()].decode()


def test_unwritable_out_and_plot_file(tmp_path):
    (tmp_path / "afile").write_text("x")
    _assert_user_error(_run("measure", "--robot", "slave", *QUICK,
                            "--out", tmp_path / "afile" / "s.h5"), "cannot write")
    _assert_user_error(_run("measure", "--robot", "slave", *QUICK, "--out", tmp_path / "s.h5",
                            "--plot", tmp_path / "afile"), "--plot", "is a file")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]
    # A folder that cannot be created fails before the measurement file is written.
    _assert_user_error(_run("measure", "--robot", "slave", *QUICK, "--out", tmp_path / "s.h5",
                            "--plot", tmp_path / "afile" / "sub"), "--plot", "cannot create")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_bad_out_name(tmp_path):
    _assert_user_error(_run("measure", "--robot", "slave", *QUICK, "--out", tmp_path / "x.txt"),
                       "expected an .h5 or .hdf5 file name")


def _import(tmp_path: Path, src: Path, *extra: str, exc="r", inp="u", outp="y"):
    out = tmp_path / "imp.h5"
    res = _run("measure", "--from", src, "--excitation", exc, "--input", inp, "--output", outp,
               *extra, "--out", out)
    return res, out


def test_import_missing_signal(tmp_path):
    res, out = _import(tmp_path, _record_csv(tmp_path / "rec.csv"), outp="angle")
    _assert_user_error(res, "rec.csv", "--output 'angle'", "available: t, r, u, y")
    assert not out.exists()


def test_import_nan_samples(tmp_path):
    y = np.ones(2000)
    y[5] = np.nan
    res, out = _import(tmp_path, _record_csv(tmp_path / "rec.csv", y=y))
    _assert_user_error(res, "--output 'y': 1 NaN/Inf samples")
    assert not out.exists()


def test_import_ragged_csv(tmp_path):
    src = tmp_path / "rec.csv"
    src.write_text("t,r,u,y\n0,1,2,3\n0.1,1,2,3,4\n")
    res, out = _import(tmp_path, src)
    _assert_user_error(res, "ragged CSV: line 3 has 5 fields")
    assert not out.exists()


def test_import_too_short_for_segment(tmp_path):
    res, out = _import(tmp_path, _record_csv(tmp_path / "rec.csv"), "--nperseg", "4096")
    _assert_user_error(res, "rec.csv: record of 2000 samples is too short for --nperseg 4096")
    assert not out.exists()


def test_import_zero_variance_excitation(tmp_path):
    res, out = _import(tmp_path, _record_csv(tmp_path / "rec.csv", r=np.zeros(2000)))
    _assert_user_error(res, "--excitation 'r': zero variance")
    assert not out.exists()


def test_import_not_hdf5(tmp_path):
    src = tmp_path / "rec.h5"
    src.write_text("this is not an HDF5 file")
    res, out = _import(tmp_path, src)
    _assert_user_error(res, "rec.h5: not a CSV")
    assert not out.exists()


def test_import_fs_disagrees(tmp_path):
    res, out = _import(tmp_path, _record_csv(tmp_path / "rec.csv"), "--fs", "1000")
    _assert_user_error(res, "--fs 1000 Hz disagrees with the file's time vector t = 500 Hz")
    assert not out.exists()


def test_import_length_mismatch(tmp_path):
    src = tmp_path / "rec.mat"
    scipy.io.savemat(src, {"r": np.arange(100.0), "u": np.arange(99.0), "y": np.arange(100.0),
                           "fs": 10.0})
    res, out = _import(tmp_path, src)
    _assert_user_error(res, "signals differ in length")
    assert not out.exists()


def test_show_not_hdf5_and_missing(tmp_path):
    bad = tmp_path / "x.h5"
    bad.write_text("nope")
    _assert_user_error(_run("show", bad), "x.h5: not an HDF5 file")
    _assert_user_error(_run("show", tmp_path / "none.h5"), "none.h5: file not found")


def test_help_mentions_units():
    res = _run("measure", "--help")
    assert res.exit_code == 0
    for text in ("Hz", "N m", "samples", "--from", "--excitation", "NAME[k]"):
        assert text in res.stdout, text
