"""The /fit group (frfid.fit.store)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import h5py
import numpy as np
import pytest

from frfid.errors import FrfidError
from frfid.fit.api import fit_file
from frfid.fit.store import FitRecord, read_fit_records, read_fits, write_fits


def make_frf_file(path: Path, with_experiment: bool = False) -> Path:
    """An analyser-style file: /frf/freq, /frf/H (2 x 2), /frf/H_std, nothing else."""
    rng = np.random.default_rng(0)
    f = np.arange(0.25, 100.0, 0.25)
    s = 2j * np.pi * f
    H = np.zeros((2, 2, f.size), complex)
    H[0, 0] = 1.25 / (s * (0.1 * s + 1))
    H[1, 1] = 2.5 / (s * (0.075 * s + 1))
    H[0, 1] = 0.03 * H[0, 0]
    H[1, 0] = 0.04 * H[1, 1]
    std = 0.01 * np.abs(H)
    noise = (rng.standard_normal(H.shape) + 1j * rng.standard_normal(H.shape)) / np.sqrt(2)
    with h5py.File(path, "w") as h:
        h["frf/freq"] = f
        h["frf/H"] = H + std * noise
        h["frf/H_std"] = std
        if with_experiment:
            h.create_group("experiment").attrs["fs"] = 4000.0
            h["experiment/joint1/y"] = np.arange(10.0)
    return path


def digest(path: Path, group: str) -> str:
    h = hashlib.sha256()
    with h5py.File(path, "r") as f:
        def visit(name: str, obj: object) -> None:
            if isinstance(obj, h5py.Dataset):
                h.update(name.encode() + obj[()].tobytes())
        f[group].visititems(visit)
    return h.hexdigest()


def test_write_and_read_back(tmp_path: Path) -> None:
    path = make_frf_file(tmp_path / "a.h5")
    fits = fit_file(path, all_elements=True)
    assert write_fits(fits) is False
    stored = read_fits(path)
    assert set(stored) == {"joint1", "joint2", "element12", "element21"}
    j1 = stored["joint1"]
    assert j1["form"] == "K/(s*(tau*s+1))"
    assert j1["params"]["K"]["value"] == pytest.approx(1.25, rel=0.01)
    np.testing.assert_allclose(j1["den"], fits.results[0].den)
    assert j1["band_hz"] == [0.25, 20.0] and j1["weighting"] == "std"
    assert np.isfinite(j1["chi2"]) and j1["are"] < 0.02
    assert stored["element12"]["params"]["K"]["value"] == pytest.approx(0.03 * 1.25, rel=0.02)
    assert stored["element12"]["output"] == 1 and stored["element12"]["input"] == 2


def test_second_fit_needs_force_and_raw_data_stay(tmp_path: Path) -> None:
    path = make_frf_file(tmp_path / "b.h5", with_experiment=True)
    before = (digest(path, "frf"), digest(path, "experiment"))
    write_fits(fit_file(path))
    raw = path.read_bytes()
    with pytest.raises(FrfidError, match="/fit: exists .* use `force=True`"):
        write_fits(fit_file(path, fmax=50.0))
    assert path.read_bytes() == raw  # unchanged
    assert write_fits(fit_file(path, fmax=10.0), force=True) is True
    assert read_fits(path)["joint1"]["band_hz"] == [0.25, 10.0]
    assert (digest(path, "frf"), digest(path, "experiment")) == before


def test_zoh_delay_only_for_a_held_command_input(tmp_path: Path) -> None:
    path = make_frf_file(tmp_path / "c.h5", with_experiment=True)
    with h5py.File(path, "r+") as h:
        h["experiment"].attrs["input_kind"] = "command"
    fits = fit_file(path)
    assert fits.results[0].known_delay_s == pytest.approx(1 / 8000)
    assert fits.settings["input_kind"] == "command"
    assert fit_file(path, zoh=False).results[0].known_delay_s == 0.0
    assert fit_file(make_frf_file(tmp_path / "d.h5")).results[0].known_delay_s == 0.0
    # A record with fs but no input_kind and no /robot: an imported (version-1) record,
    # its input a measured signal: no hold delay.
    imported = make_frf_file(tmp_path / "e.h5", with_experiment=True)
    assert fit_file(imported).results[0].known_delay_s == 0.0
    with h5py.File(imported, "r+") as h:
        h["experiment"].attrs["input_kind"] = "measured"
    assert fit_file(imported).results[0].known_delay_s == 0.0


def test_read_fits_without_fit(tmp_path: Path) -> None:
    path = make_frf_file(tmp_path / "e.h5")
    with pytest.raises(FrfidError, match="/fit: missing"):
        read_fits(path)


def _same_record(a: FitRecord, b: FitRecord) -> None:
    for key, value in vars(a).items():
        other = getattr(b, key)
        if isinstance(value, np.ndarray):
            np.testing.assert_array_equal(value, other)
        elif isinstance(value, float) and np.isnan(value):
            assert np.isnan(other), key
        else:
            assert value == other, key


def test_fit_records_read_back_as_written(tmp_path: Path) -> None:
    """The typed pair: read_fit_records returns the records write_fits stored, field for
    field (the dict view read_fits is the same data under the file's attr names)."""
    path = make_frf_file(tmp_path / "r.h5")
    fits = fit_file(path, all_elements=True)
    write_fits(fits)
    records = read_fit_records(path)
    assert list(records) == ["element12", "element21", "joint1", "joint2"]
    for res in fits.results:
        _same_record(records[res.name], FitRecord.from_summary(res.summary()))
    j1 = records["joint1"]
    assert j1.band_hz == (0.25, 20.0) and j1.output == j1.input == 1
    assert j1.params["K"]["value"] == pytest.approx(1.25, rel=0.01)
    entry = read_fits(path)["joint1"]
    assert entry["band_hz"] == [0.25, 20.0] and entry["are"] == j1.are


def test_fit_records_of_a_v1_file_and_a_damaged_group(tmp_path: Path) -> None:
    v1 = Path(__file__).parent / "data" / "format_v1_slave.h5"
    records = read_fit_records(v1)
    assert sorted(records) == ["joint1", "joint2", "joint3"]
    assert records["joint1"].warnings == () and records["joint1"].band_hz[1] > 0
    path = make_frf_file(tmp_path / "d.h5")
    write_fits(fit_file(path))
    with h5py.File(path, "r+") as h:
        del h["fit/joint2"].attrs["are"]
        h["fit/joint1"].attrs["band_hz"] = "[1.0]"
    with pytest.raises(FrfidError, match=r"d\.h5: /fit/joint1: band_hz: expected \[fmin_hz"):
        read_fit_records(path)
    with h5py.File(path, "r+") as h:
        h["fit/joint1"].attrs["band_hz"] = "[0.25, 20.0]"
    with pytest.raises(FrfidError, match=r"d\.h5: /fit/joint2: are: missing"):
        read_fit_records(path)
