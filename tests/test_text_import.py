"""Issue 8 item 5: text tables with or without a header, and default segments in samples.

Small files are written by the tests; DaISy's robot_arm.dat (96-009, KU Leuven; see
../shared/data/README.md) is the real headerless whitespace record.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from frfid.errors import FrfidError
from frfid.fileformat import read_frf
from frfid.measure.estimate import default_nperseg
from frfid.measure.importer import import_record, read_signals
from frfid_cli.app import app


def _shared_data() -> Path:
    env = os.environ.get("FRFID_SHARED_DATA")
    return Path(env) if env else Path(__file__).resolve().parents[1].parent / "shared" / "data"


ARM = _shared_data() / "robot_arm.dat"
FIR = (0.5, 0.3, 0.1)


def _signals(n: int = 4000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    u = np.random.default_rng(seed).standard_normal(n)
    return u, np.convolve(u, FIR)[:n]


def _write_daisy_like(path: Path, u: np.ndarray, y: np.ndarray) -> Path:
    """DaISy's layout: no header, leading spaces, tab after each column."""
    with open(path, "w") as fh:
        for a, b in zip(u, y, strict=True):
            fh.write(f"   {a:.7e}\t  {b:.7e}\t\n")
    return path


def _fir_response(freq_hz: np.ndarray, fs_hz: float) -> np.ndarray:
    z = np.exp(-2j * np.pi * freq_hz / fs_hz)
    return FIR[0] + FIR[1] * z + FIR[2] * z**2


def _run(*args: object):
    return CliRunner().invoke(app, [str(a) for a in args])


def test_headerless_whitespace_file_by_column_index(tmp_path: Path) -> None:
    u, y = _signals()
    path = _write_daisy_like(tmp_path / "rec.dat", u, y)
    sig = read_signals(path)
    assert sig.kind == "text" and sig.fs_hz is None
    rec = import_record(path, "[0]", "[0]", "[1]", fs_hz=500.0)
    assert np.allclose(rec.u[0, :, 0], u, rtol=1e-6) and np.allclose(rec.y[0, :, 0], y, rtol=1e-6)
    out = tmp_path / "rec.h5"
    res = _run("measure", "--from", path, "--input", "[0]", "--output", "[1]", "--fs", 500,
               "--out", out)
    assert res.exit_code == 0, res.output
    frf = read_frf(out)
    # y = FIR(u) exactly: H is the FIR's response; the Welch segments cut its 2-sample
    # memory, a leakage bias of order 2 / nperseg (< 1 % at the default 256 samples).
    err = np.abs(frf.H[0, 0] / _fir_response(frf.freq_hz, 500.0) - 1)
    assert np.median(err) < 0.01


def test_comma_file_with_header_by_name_or_index(tmp_path: Path) -> None:
    u, y = _signals()
    path = tmp_path / "rec.csv"
    np.savetxt(path, np.column_stack([np.arange(u.size) / 500.0, u, y]), delimiter=",",
               header="# logger v1\ntime,force,accel", comments="", fmt="%.9g")
    sig = read_signals(path)
    assert sig.fs_hz == pytest.approx(500.0)
    by_name = import_record(path, "force", "force", "accel")
    by_index = import_record(path, "[1]", "[1]", "[2]")
    assert np.array_equal(by_name.y, by_index.y) and np.array_equal(by_name.u, by_index.u)


def test_text_errors_are_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "rag.dat"
    bad.write_text("1 2\n3 4\n5\n")
    with pytest.raises(FrfidError, match=r"rag.dat: ragged text file: line 3 has 1 fields"):
        read_signals(bad)
    bad.write_text("1 2\n3 x\n")
    with pytest.raises(FrfidError, match=r"column \[1\], line 2: expected a number, got 'x'"):
        read_signals(bad)
    path = _write_daisy_like(tmp_path / "ok.dat", *_signals(200))
    with pytest.raises(FrfidError, match=r"index \[2\] out of range, expected 0..1"):
        import_record(path, "[2]", "[0]", "[1]", fs_hz=1.0)
    res = _run("measure", "--from", path, "--input", "u", "--output", "[1]", "--fs", 1,
               "--out", tmp_path / "x.h5")
    assert res.exit_code == 2 and "no signal 'u'" in res.output and "[0..1]" in res.output


def test_default_segments_count_samples() -> None:
    # 4 s at 1 Hz would be 4 samples (main gave 16: coherence 0.01, no usable line).
    assert default_nperseg(1024, 1.0) == 128
    assert default_nperseg(100_000, 1.0) == 256
    assert default_nperseg(400_000, 4000.0) == 16384  # the rig's default is unchanged
    with pytest.raises(FrfidError, match="record too short for a Welch estimate: 50 samples"):
        default_nperseg(50, 1.0)


def test_too_short_record_is_a_clear_cli_error(tmp_path: Path) -> None:
    path = _write_daisy_like(tmp_path / "short.dat", *_signals(50))
    res = _run("measure", "--from", path, "--input", "[0]", "--output", "[1]", "--fs", 1,
               "--out", tmp_path / "s.h5")
    assert res.exit_code == 2, res.output
    assert "too short for a Welch estimate" in res.output and "Traceback" not in res.output
    assert not (tmp_path / "s.h5").exists()


@pytest.mark.skipif(not ARM.is_file(), reason=f"DaISy record not found at {ARM}")
def test_daisy_robot_arm_at_fs_1_gives_usable_lines(tmp_path: Path) -> None:
    out = tmp_path / "arm.h5"
    res = _run("measure", "--from", ARM, "--input", "[0]", "--output", "[1]", "--fs", 1,
               "--out", out)
    assert res.exit_code == 0, res.output
    frf = read_frf(out)
    coh = frf.coherence[0, 0]
    assert frf.freq_hz[1] - frf.freq_hz[0] == pytest.approx(1 / 128)
    # main: 16-sample segments, 7 lines in all (coherence 0.01 in the issue); now 15 of 63
    assert np.count_nonzero(coh >= 0.8) >= 12
