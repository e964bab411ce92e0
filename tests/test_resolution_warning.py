"""Issue 8 item 4: measure and fit warn when a resonance is narrower than 4 Welch lines.

The record: 69 Hz, damping 0.02 (half-power width 2 zeta f = 2.76 Hz), sampled at
610 Hz, both channels measured (tests/test_input_kind.py). With 256-sample segments the
lines are 2.38 Hz apart (1.2 lines across the peak): scipy's Welch estimate is biased
there (checked below against the true FRF, independently of frfid's estimator; the
leakage also lowers the coherence at the peak, to 0.64), and both stages must say so
and name a segment length that resolves it (4 fs / width = 884 -> 1024). With the
default segments (2048, 0.3 Hz lines, 9 lines across) neither warns.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy import signal
from test_input_kind import F0_HZ, FS_HZ, ZETA, resonance, write_measured_record
from typer.testing import CliRunner

from frfid.resolution import half_power_peaks, nperseg_to_resolve
from frfid_cli.app import app


def _run(*args: object):
    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def record(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_measured_record(tmp_path_factory.mktemp("res") / "res.csv")


def _measure(record: Path, out: Path, *extra: object):
    return _run("measure", "--from", record, "--input", "force", "--output", "accel",
                "--out", out, *extra)


def test_scipy_shows_the_bias_the_warning_is_about(record: Path) -> None:
    data = np.loadtxt(record, delimiter=",", skiprows=1)
    u, y = data[:, 1], data[:, 2]
    f, Puy = signal.csd(u, y, fs=FS_HZ, nperseg=256)
    _, Puu = signal.welch(u, fs=FS_HZ, nperseg=256)
    H = Puy / Puu
    peak = np.argmax(np.abs(H))
    true = np.abs(resonance(2j * np.pi * f[peak]))
    assert np.abs(H[peak]) / true < 0.9  # > 10 % low at the peak line


def test_measure_and_fit_warn_with_short_segments(record: Path, tmp_path: Path) -> None:
    out = tmp_path / "short.h5"
    res = _measure(record, out, "--nperseg", 256)
    assert res.exit_code == 0, res.output
    assert "resonance at" in res.output and "--nperseg 1024" in res.output
    res = _run("fit", out, "--order", "0/2", "--integrators", "0", "--json")
    assert res.exit_code == 0, res.output
    fit = json.loads(res.stdout)["fits"][0]
    assert any("--nperseg 1024" in w for w in fit["warnings"])


def test_no_warning_when_the_lines_resolve_the_peak(record: Path, tmp_path: Path) -> None:
    out = tmp_path / "default.h5"
    res = _measure(record, out)
    assert res.exit_code == 0, res.output
    assert "resonance at" not in res.output
    res = _run("fit", out, "--order", "0/2", "--integrators", "0", "--json")
    assert json.loads(res.stdout)["fits"][0]["warnings"] == []


def test_half_power_width_of_a_known_resonance() -> None:
    f = np.linspace(40, 100, 6001)
    peaks = half_power_peaks(f, resonance(2j * np.pi * f))
    assert len(peaks) == 1
    f0, width = peaks[0]
    # |H| peaks at f0 sqrt(1 - 2 zeta^2); the -3 dB width is 2 zeta f0 to O(zeta^2).
    assert f0 == pytest.approx(F0_HZ, rel=1e-3)
    assert width == pytest.approx(2 * ZETA * F0_HZ, rel=0.01)
    assert nperseg_to_resolve(width, FS_HZ) == 1024
