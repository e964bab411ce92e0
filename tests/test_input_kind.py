"""Issue 8 item 1: the hold delay 1/(2 fs) is removed only for a held command input.

The record is a lightly damped resonance (69 Hz, damping 0.02) sampled at 610 Hz with
both channels *measured*: u is a sampled force, y = H u computed exactly in the
frequency domain (a periodic record: y is the continuous plant's response, sampled, no
hold anywhere). Fitting it as if u were a held command removes 0.82 ms that are not in
the data (20 deg of phase at 69 Hz): the resonance came out too high and much too
damped. With the input kind stored as measured (the import default) the defaults plus
the model structure give the resonance within 1 % and the damping within 10 %.
"""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from frfid.fileformat import read_frf
from frfid.fit.api import fit_file
from frfid_cli.app import app

F0_HZ, ZETA, FS_HZ = 69.0, 0.02, 610.0


def resonance(s: np.ndarray) -> np.ndarray:
    w0 = 2 * np.pi * F0_HZ
    return w0**2 / (s**2 + 2 * ZETA * w0 * s + w0**2)


def write_measured_record(path: Path, n: int = 2**16, seed: int = 0) -> Path:
    """A CSV record (header t,force,accel) of a resonance driven by a measured force."""
    rng = np.random.default_rng(seed)
    U = np.zeros(n // 2 + 1, complex)
    U[1:-1] = np.exp(2j * np.pi * rng.random(n // 2 - 1))  # flat, random phase, periodic
    u = np.fft.irfft(U, n)
    f = np.fft.rfftfreq(n, 1 / FS_HZ)
    y = np.fft.irfft(U * resonance(2j * np.pi * f), n)
    y = y + 1e-3 * np.std(y) * rng.standard_normal(n)
    t = np.arange(n) / FS_HZ
    np.savetxt(path, np.column_stack([t, u, y]), delimiter=",", header="t,force,accel",
               comments="")
    return path


def _run(*args: object):
    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def record(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_measured_record(tmp_path_factory.mktemp("rec") / "res.csv")


def _import(record: Path, out: Path, *extra: str) -> Path:
    res = _run("measure", "--from", record, "--excitation", "force", "--input", "force",
               "--output", "accel", "--out", out, *extra)
    assert res.exit_code == 0, res.output
    return out


def test_measured_input_is_fitted_without_a_hold_delay(record: Path, tmp_path: Path) -> None:
    out = _import(record, tmp_path / "m.h5")
    with h5py.File(out) as f:
        assert f["experiment"].attrs["input_kind"] == "measured"
    assert read_frf(out).hold_delay_s == 0.0
    res = _run("fit", out, "--order", "0/2", "--integrators", "0", "--json")
    assert res.exit_code == 0, res.output
    fit = json.loads(res.stdout)["fits"][0]
    assert fit["known_delay_s"] == 0.0
    p = fit["params"]
    assert abs(p["resonance1_hz"]["value"] / F0_HZ - 1) < 0.01
    assert abs(p["resonance1_damping"]["value"] / ZETA - 1) < 0.10
    table = _run("fit", out, "--order", "0/2", "--integrators", "0", "--force")
    assert "measured: none (no hold)" in table.stdout


def test_held_command_input_has_the_hold_delay_removed(record: Path, tmp_path: Path) -> None:
    out = _import(record, tmp_path / "c.h5", "--input-kind", "command")
    fits = fit_file(out, order="0/2", integrators=0)
    assert fits.settings["input_kind"] == "command"
    assert fits.results[0].known_delay_s == pytest.approx(0.5 / FS_HZ)
    # The data hold no such delay: removing one spoils the resonance (what main did).
    wrong = fits.results[0].params
    assert abs(wrong["resonance1_damping"]["value"] / ZETA - 1) > 0.10


def test_rig_records_are_held_commands(slave_h5: Path) -> None:
    frf = read_frf(slave_h5)
    assert frf.input_kind == "command" and frf.hold_delay_s == pytest.approx(0.5 / frf.fs_hz)


def test_bad_input_kind_is_a_one_line_error(record: Path, tmp_path: Path) -> None:
    res = _run("measure", "--from", record, "--excitation", "force", "--input", "force",
               "--output", "accel", "--out", tmp_path / "x.h5", "--input-kind", "held")
    assert res.exit_code == 2 and "Traceback" not in res.output
    res = _run("measure", "--robot", "slave", "--input-kind", "measured",
               "--out", tmp_path / "y.h5")
    assert res.exit_code == 2 and "--input-kind" in res.output
