"""Hostile cases of this stop's output paths: a bad ``FRFID_RIG_THREADS`` (the rig's
experiments in threads) and ``--plot`` into a folder or disk that cannot take the PNG
(the atomic writer ``frfid.figcache.save_png``).

Before: ``FRFID_RIG_THREADS=0``/``abc`` fell back silently to one thread per core and
``²`` raised a ValueError traceback; a PNG that could not be written was reported as
``?: cannot write ...; nothing was changed`` (or named the PNG's temporary file) after
``frfid measure`` had written its measurement, and a read-only folder failed only then.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path

import numpy as np
import pytest
import scipy.io as sio
from matplotlib.figure import Figure
from typer.testing import CliRunner

from frfid.errors import FrfidError
from frfid.figcache import save_png
from frfid.measure.rig import rig_threads
from frfid.workflow.common import check_plot_folder
from frfid_cli.app import app


@pytest.mark.parametrize(("value", "want"), [("", max(1, min(os.cpu_count() or 1, 3))),
                                              ("1", 1), (" 2 ", 2), ("1000000", 3),
                                              ("9" * 5000, 3)])
def test_rig_threads_values(monkeypatch: pytest.MonkeyPatch, value: str, want: int) -> None:
    monkeypatch.setenv("FRFID_RIG_THREADS", value)
    assert rig_threads(3) == want


@pytest.mark.parametrize("value", ["0", "-1", "abc", "²", "1.5"])
def test_a_bad_rig_threads_value_is_one_line_before_the_work(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, value: str) -> None:
    monkeypatch.setenv("FRFID_RIG_THREADS", value)
    out = tmp_path / "s.h5"
    res = CliRunner().invoke(app, ["measure", "--robot", "slave", "--duration", "2",
                                   "--out", str(out)])
    assert res.exit_code == 2 and len(res.output.strip().splitlines()) == 1, res.output
    assert "FRFID_RIG_THREADS" in res.output and "compiling" not in res.output
    assert not out.exists() and os.listdir(tmp_path) == []


def _full_disk(*args, **kwargs):
    raise OSError(errno.ENOSPC, "No space left on device")


def test_save_png_names_the_png_and_leaves_no_temp(tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(Figure, "savefig", _full_disk)
    with pytest.raises(OSError, match="No space") as info:
        save_png(Figure(), tmp_path / "a.png")
    assert info.value.filename == str(tmp_path / "a.png") and os.listdir(tmp_path) == []


def test_a_read_only_plot_folder_is_refused_before_the_work(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def read_only(*args, **kwargs):  # root ignores chmod: the OS's answer, simulated
        raise OSError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr("tempfile.mkstemp", read_only)
    with pytest.raises(FrfidError, match="cannot write into the folder"):
        check_plot_folder(tmp_path)


def test_a_figure_on_a_full_disk_after_the_measurement(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    fs, n = 1280.0, 4096
    x = np.zeros(n)
    x[1:4] = [0.3, 0.7, 0.3]
    t = np.arange(n) / fs
    y = np.convolve(x, np.exp(-2.0 * t) * np.sin(2 * np.pi * 34 * t))[:n]
    src, out, plots = tmp_path / "hit.mat", tmp_path / "hit.h5", tmp_path / "plots"
    sio.savemat(src, {"x": x[:, None], "y": y[:, None], "fs": fs})
    monkeypatch.setattr(Figure, "savefig", _full_disk)
    res = CliRunner().invoke(app, ["measure", "--from", str(src), "--input", "x", "--output",
                                   "y", "--excitation-kind", "impact", "--out", str(out),
                                   "--plot", str(plots)])
    assert res.exit_code == 2, res.output
    line = res.output.strip().splitlines()[-1]
    assert line.startswith(f"frfid: error: {plots / 'hit_bode.png'}: cannot write"), line
    assert f"the results were (in {out})" in line and "nothing was changed" not in line
    assert out.exists() and os.listdir(plots) == []


def test_a_measurement_landed_while_fitting_is_not_fitted_over(
        tmp_path: Path, slave_h5: Path, master_h5: Path,
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Two commands on one file: ``frfid fit`` reads /frf and fits; meanwhile ``frfid
    measure --force`` lands another measurement. The fit of the old /frf used to be
    written into the new measurement (read outside the update's lock)."""
    import shutil

    import frfid.fit.api as api
    from frfid.workflow.fit import FitOptions, run_fit

    path = shutil.copy(slave_h5, tmp_path / "s.h5")
    other = shutil.copy(master_h5, tmp_path / "other.h5")
    before = Path(other).read_bytes()
    fit_file = api.fit_file

    def fit_then_replaced(*args, **kwargs):
        fits = fit_file(*args, **kwargs)
        os.replace(other, path)  # the other command's measurement lands
        return fits

    monkeypatch.setattr(api, "fit_file", fit_then_replaced)
    with pytest.raises(FrfidError, match="/frf changed while fitting"):
        run_fit(path, FitOptions(force=True))
    assert Path(path).read_bytes() == before  # the new measurement untouched
    assert [p.name for p in tmp_path.iterdir()] == ["s.h5"]


def test_a_refit_landed_while_tuning_is_not_tuned_over(
        tmp_path: Path, slave_h5: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``frfid tune`` reads /fit; meanwhile ``frfid fit --force`` with other options
    replaces it: the controllers of the old fit used to be written beside the new one."""
    import shutil

    import h5py

    import frfid.tune.store as store
    from frfid.workflow.fit import FitOptions, run_fit
    from frfid.workflow.tune import TuneOptions, run_tune

    path = Path(shutil.copy(slave_h5, tmp_path / "s.h5"))
    run_fit(path, FitOptions(force=True))
    read = store.read_joint_plants

    def read_then_refitted(*args, **kwargs):
        plants = read(*args, **kwargs)
        run_fit(path, FitOptions(force=True, weighting="uniform"))  # the other command
        return plants

    monkeypatch.setattr(store, "read_joint_plants", read_then_refitted)
    with pytest.raises(FrfidError, match="/fit or /frf changed while tuning"):
        run_tune(path, TuneOptions(bandwidth_hz=6.0))
    with h5py.File(path, "r") as f:
        assert "tune" not in f and "fit" in f
