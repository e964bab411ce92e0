"""Tests of frfid.measure.store: the measurement file layout, round trip, atomic writes."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import h5py
import numpy as np
import pytest

from frfid.errors import FrfidError
from frfid.fileformat import read_frf, update_file
from frfid.frf import FRF
from frfid.measure.store import (
    ControllerRecord,
    describe_file,
    read_controllers,
    read_experiments,
    read_frf_settings,
    write_measurement,
)

N, n, F = 64, 3, 10


def _record(seed: int = 0) -> SimpleNamespace:
    rng = np.random.default_rng(seed)
    return SimpleNamespace(
        fs_hz=100.0,
        t=np.arange(N) / 100.0,
        d=rng.standard_normal((n, N)),
        u=rng.standard_normal((n, N, n)),
        y=rng.standard_normal((n, N, n)),
        excited=(0, 1, 2),
    )


def _frf(seed: int = 0) -> FRF:
    rng = np.random.default_rng(seed)

    def cplx() -> np.ndarray:
        return rng.standard_normal((n, n, F)) + 1j * rng.standard_normal((n, n, F))

    return FRF(
        np.linspace(1.0, 10.0, F),
        cplx(),
        H_sens=cplx(),
        S=cplx(),
        PS=cplx(),
        coherence=rng.uniform(0, 1, (n, n, F)),
        H_std=rng.uniform(0, 1, (n, n, F)),
    )


def _controllers() -> list[ControllerRecord]:
    return [
        ControllerRecord(np.array([1.0, 2.0 + k]), np.array([0.1, 1.0]),
                         np.array([3.0, -2.0]), np.array([1.0, -0.5]), 100.0)
        for k in range(n)
    ]


SETTINGS = {"method": "welch", "window": "hann", "nperseg": 32, "overlap": 0.5}
EXCITATION = {"kind": "noise", "rms_nm": None, "band_hz": [0.1, 200.0]}


def _write(path: Path, force: bool = False, record=None, frf=None, **kw) -> Path:
    args = dict(
        robot_name="slave",
        excitation=EXCITATION,
        settings=SETTINGS,
        robot_text='name = "slave"\ndescription = "test arm"\n',
        controllers=_controllers(),
    )
    args.update(kw)
    return write_measurement(path, record or _record(), frf or _frf(), force=force, **args)


def test_layout_matches_format_version_3(tmp_path):
    path = _write(tmp_path / "m.h5")
    rec, frf = _record(), _frf()
    with h5py.File(path, "r") as f:
        assert f.attrs["format"] == "frfid"
        assert f.attrs["format_version"] == 3
        assert f.attrs["robot"] == "slave"
        assert "T" in f.attrs["created"]  # ISO 8601
        assert "frfid_version" in f.attrs
        assert f["robot"][()].decode().startswith('name = "slave"')
        g = f["experiment"]
        assert g.attrs["fs_hz"] == 100.0
        assert g.attrs["duration_s"] == pytest.approx(N / 100.0)
        assert json.loads(g.attrs["excitation"]) == EXCITATION
        for k in range(1, n + 1):
            j = g[f"joint{k}"]
            assert j["t"].shape == (N,) and j["d"].shape == (N,)
            assert j["u"].shape == (N, n) and j["y"].shape == (N, n)
            np.testing.assert_array_equal(j["u"][()], rec.u[k - 1])
            assert j["y"].attrs["units"] == "rad"
            c = f[f"controller/joint{k}"]
            np.testing.assert_array_equal(c["num"][()], [1.0, 2.0 + k - 1])
            np.testing.assert_array_equal(c["den_d"][()], [1.0, -0.5])
            assert c.attrs["fs_hz"] == 100.0
        fr = f["frf"]
        assert fr["freq"].shape == (F,)
        for key in ("H", "H_sens", "S", "PS"):
            assert fr[key].shape == (n, n, F) and fr[key].dtype == np.complex128
        np.testing.assert_array_equal(fr["H"][()], frf.H)
        assert fr["coherence"].dtype == np.float64
        assert fr.attrs["window"] == "hann" and fr.attrs["nperseg"] == 32
        assert json.loads(fr.attrs["settings"]) == SETTINGS


def test_round_trip(tmp_path):
    path = _write(tmp_path / "m.h5")
    rec, frf = _record(), _frf()
    exps = read_experiments(path)
    assert exps.fs_hz == rec.fs_hz and exps.excited == (0, 1, 2)
    for key in ("t", "d", "u", "y"):
        np.testing.assert_array_equal(getattr(exps, key), getattr(rec, key))
    assert exps.excitation == EXCITATION
    back = read_frf(path)
    for key in ("H", "H_sens", "S", "PS", "coherence", "H_std"):
        np.testing.assert_array_equal(getattr(back, key), getattr(frf, key))
    ctrl = read_controllers(path)
    assert len(ctrl) == n and ctrl[2].fs_hz == 100.0
    np.testing.assert_array_equal(ctrl[2].num, [1.0, 4.0])
    assert read_frf_settings(path) == SETTINGS


def test_excitation_object_with_to_json(tmp_path):
    class Spec:
        def to_json(self):
            return {"kind": "multisine", "period_s": 1.0}

    path = _write(tmp_path / "m.h5", excitation=Spec())
    assert read_experiments(path).excitation == {"kind": "multisine", "period_s": 1.0}


def test_imported_layout_has_no_controller(tmp_path):
    rng = np.random.default_rng(1)
    rec = SimpleNamespace(fs_hz=50.0, t=np.arange(N) / 50.0, d=rng.standard_normal((1, N)),
                          u=rng.standard_normal((1, N, 1)), y=rng.standard_normal((1, N, 1)),
                          excited=(0,))
    frf = FRF(np.array([1.0, 2.0]), np.ones((1, 1, 2), complex))
    path = write_measurement(tmp_path / "imp.h5", rec, frf, robot_name="imported",
                             excitation={"kind": "imported"}, settings=SETTINGS,
                             units={"d": "V", "u": "N", "y": "m/s^2"})
    with h5py.File(path, "r") as f:
        assert set(f.keys()) == {"experiment", "frf"}
        assert f["experiment/joint1/u"].shape == (N, 1)
        assert f["experiment/joint1/d"].attrs["units"] == "V"
    assert read_controllers(path) is None
    assert read_experiments(path).u.shape == (1, N, 1)


def test_refuses_overwrite_and_leaves_file_unchanged(tmp_path):
    path = _write(tmp_path / "m.h5")
    before = path.read_bytes()
    with pytest.raises(FrfidError, match="exists; use `force=True`"):
        _write(path, frf=_frf(seed=5))
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.h5"]  # no temp file left


def test_failed_forced_write_leaves_file_unchanged(tmp_path):
    path = _write(tmp_path / "m.h5")
    before = path.read_bytes()
    # An object that is not JSON serialisable fails inside the write, after the
    # experiment data went into the temporary file.
    with pytest.raises(TypeError):
        _write(path, force=True, settings={"window": object()})
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.h5"]


def test_forced_write_replaces(tmp_path):
    path = _write(tmp_path / "m.h5")
    _write(path, force=True, frf=_frf(seed=7))
    np.testing.assert_array_equal(read_frf(path).H, _frf(seed=7).H)


def test_inconsistent_record_rejected_before_writing(tmp_path):
    rec = _record()
    rec.t = rec.t[:-1]
    with pytest.raises(FrfidError, match="record: expected t"):
        write_measurement(tmp_path / "bad.h5", rec, _frf(), robot_name="x", excitation={},
                          settings={})
    assert not (tmp_path / "bad.h5").exists()


def test_describe_measurement_and_later_groups(tmp_path):
    path = _write(tmp_path / "m.h5")

    def add_fit(f: h5py.File) -> None:
        g = f.create_group("fit")
        g.attrs["settings"] = json.dumps({"order": 2, "band_hz": [0.5, 50]})
        g.create_group("joint1").create_dataset("num", data=[1.0, 2.0])

    update_file(path, add_fit)
    info = describe_file(path)
    assert info["format"] == "frfid" and info["robot"] == "slave"
    assert info["groups"] == ["controller", "experiment", "fit", "frf", "robot"]
    c = info["contents"]
    assert c["experiment"]["joints"] == [1, 2, 3]
    assert c["experiment"]["samples"] == N and c["experiment"]["channels"] == n
    assert c["frf"]["shape"] == [n, n] and c["frf"]["lines"] == F
    assert c["frf"]["settings"] == SETTINGS
    assert c["robot"]["name"] == "slave"
    assert c["fit"]["attrs"]["settings"] == {"order": 2, "band_hz": [0.5, 50]}
    assert c["fit"]["members"]["joint1"]["members"]["num"]["shape"] == [2]
    json.dumps(info)  # machine output must serialise


def test_describe_analyser_export(tmp_path):
    path = tmp_path / "analyser.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("frf/freq", data=[1.0, 2.0])
        f.create_dataset("frf/H", data=np.ones((1, 1, 2), complex))
    info = describe_file(path)
    assert "format" not in info and info["groups"] == ["frf"]
    assert info["contents"]["frf"]["shape"] == [1, 1] and info["contents"]["frf"]["lines"] == 2


def test_readers_reject_non_hdf5_and_missing_groups(tmp_path):
    bad = tmp_path / "x.h5"
    bad.write_text("not hdf5")
    with pytest.raises(FrfidError, match="not an HDF5 file"):
        describe_file(bad)
    only_frf = tmp_path / "f.h5"
    with h5py.File(only_frf, "w") as f:
        f.create_dataset("frf/freq", data=[1.0])
    with pytest.raises(FrfidError, match="/experiment: missing"):
        read_experiments(only_frf)
    with pytest.raises(FrfidError, match="file not found"):
        read_experiments(tmp_path / "nope.h5")
