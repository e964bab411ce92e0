"""Tests of frfid.simulate.store: the results file round trip and its atomicity."""

from __future__ import annotations

from types import SimpleNamespace

import h5py
import numpy as np
import pytest

from frfid.errors import FrfidError
from frfid.fileformat import write_new_file
from frfid.simulate.store import RESULT_DATASETS, read_results, write_results


def _run(env: str, n: int = 50, seed: int = 0) -> SimpleNamespace:
    rng = np.random.default_rng(seed)
    arrays = {}
    for attr in [a for a, _ in RESULT_DATASETS.values()]:
        shape = (n,) if attr in ("t", "master_force", "slave_force", "force_desired") else (n, 3)
        arrays[attr] = rng.standard_normal(shape)
    arrays["t"] = np.arange(n) * 1e-3
    arrays["contact"] = rng.integers(0, 4, n).astype(np.int8)
    return SimpleNamespace(
        environment=env, events={"touch": [0.01], "release": [0.03]},
        diagnostics={"energy_drift": np.float64(1e-9), "steps": 50}, **arrays,
    )


def test_round_trip(tmp_path) -> None:
    runs = {"impedance": _run("impedance"), "holonomic": _run("holonomic", seed=1)}
    metrics = {"impedance": {"max_position_error_m": 1e-3, "contacts_per_touch": [1, 1],
                             "rms_outside": float("nan")}}
    settings = {"rate_hz": 1000.0, "seed": 3, "plant": "true"}
    path = tmp_path / "results" / "demo.h5"
    assert write_results(path, runs, "demo", metrics, settings) is False
    back = read_results(path)
    assert set(back) == {"impedance", "holonomic"}
    for env, run in runs.items():
        for attr, _ in RESULT_DATASETS.values():
            np.testing.assert_array_equal(getattr(back[env], attr), getattr(run, attr))
        assert back[env].events == {"touch": [0.01], "release": [0.03]}
        assert back[env].settings == settings
        assert back[env].diagnostics["steps"] == 50
    # NaN is stored as JSON null (strict JSON for MATLAB's jsondecode and others)
    assert back["impedance"].metrics == {**metrics["impedance"], "rms_outside": None}
    with h5py.File(path) as f:
        assert f.attrs["format"] == "frfid" and f.attrs["format_version"] == 3
        assert f.attrs["kind"] == "results" and f.attrs["scenario"] == "demo"
        assert f["impedance/master/pose"].attrs["units"] == "m, m, rad"
        assert f["impedance/contact"].dtype == np.int8
    assert sorted(p.name for p in path.parent.iterdir()) == ["demo.h5"]  # no temp file


def test_replace_is_reported_and_atomic(tmp_path) -> None:
    path = tmp_path / "demo.h5"
    write_results(path, {"impedance": _run("impedance")}, "demo")
    before = path.read_bytes()
    assert write_results(path, {"holonomic": _run("holonomic")}, "demo") is True
    assert set(read_results(path)) == {"holonomic"}  # replaced, not merged
    # a bad run is refused before anything is written: the old file stays as it was
    after = path.read_bytes()
    assert after != before
    broken = _run("impedance")
    broken.slave_pose[3, 1] = np.nan
    with pytest.raises(FrfidError, match="slave/pose: non-finite"):
        write_results(path, {"impedance": broken}, "demo")
    short = _run("impedance")
    short.master_force = short.master_force[:-1]
    with pytest.raises(FrfidError, match="master/force: expected 50 samples"):
        write_results(path, {"impedance": short}, "demo")
    with pytest.raises(FrfidError, match="environment 'vacuum'"):
        write_results(path, {"vacuum": _run("impedance")}, "demo")
    assert path.read_bytes() == after
    assert [p.name for p in tmp_path.iterdir()] == ["demo.h5"]


def test_read_rejects_other_files(tmp_path) -> None:
    other = write_new_file(tmp_path / "slave.h5", lambda f: f.create_group("frf"))
    with pytest.raises(FrfidError, match="not a results file"):
        read_results(other)
    with pytest.raises(FrfidError, match="file not found"):
        read_results(tmp_path / "missing.h5")
    junk = tmp_path / "junk.h5"
    junk.write_text("hello")
    with pytest.raises(FrfidError, match="not an HDF5 file"):
        read_results(junk)
