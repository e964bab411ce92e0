"""Typed read/write pairs of the HDF5 schema (issue 10 item 3): per group, what a writer
takes is what the reader returns (write -> read -> an equal record)."""

from __future__ import annotations

import dataclasses
import math

import h5py
import numpy as np
import pytest
from tune_synthetic import make_file

from frfid.errors import FrfidError
from frfid.tune.design import DesignSpec
from frfid.tune.evaluate import tune_joint
from frfid.tune.store import (
    TuneRecord,
    read_joint_plants,
    read_tune_records,
    write_record,
    write_tunes,
)


def assert_same_record(a: object, b: object) -> None:
    """Field for field: arrays equal, floats equal (NaN = NaN), the rest ==."""
    assert type(a) is type(b)
    for f in dataclasses.fields(a):  # type: ignore[arg-type]
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y), err_msg=f.name)
        elif isinstance(x, float) and math.isnan(x):
            assert isinstance(y, float) and math.isnan(y), f.name
        elif hasattr(x, "to_json"):
            assert x.to_json() == y.to_json(), f.name
        else:
            assert x == y, f.name


def test_tune_records_round_trip_what_frfid_tune_stores(tmp_path):
    path = make_file(tmp_path / "s.h5")
    results = [tune_joint(p, DesignSpec(4.0)) for p in read_joint_plants(path)]
    write_tunes(path, results)
    records = read_tune_records(path)
    assert sorted(records) == ["joint1", "joint2", "joint3"]
    for r in results:
        got = records[r.plant.name]
        want = TuneRecord.from_result(r, got.created, got.frfid_version)
        assert_same_record(got, want)
        # the record's units: Hz, deg, s, independent of the file
        assert got.bandwidth_hz == 4.0 and got.dt_s == r.controller_d.dt
        assert got.phase_margin_deg == pytest.approx(r.margins.phase_margin_deg)


def test_a_shaped_record_with_unknown_attrs_round_trips(tmp_path):
    rec = TuneRecord(
        name="joint2", num=np.array([2.0, 1.0]), den=np.array([1.0, 0.0]),
        num_d=np.array([2.0, -1.9]), den_d=np.array([1.0, -1.0]), dt_s=1e-3, chain=None,
        origin="shaped", designed_on="shaped by hand (frfid shape)", crossover_hz=3.5,
        phase_margin_deg=float("nan"), gain_margins={"upper_db": None},
        peak_sensitivity_db=4.2, modulus_margin=10 ** (-4.2 / 20),
        closed_loop_bandwidth_hz=6.0, margins={"model": None}, settings={"rate_hz": 1e3},
        warnings=("w",), created="2026-12-16T00:00:00+00:00", frfid_version="x",
        stable_model="undecided", stable_frf="true", confirmed_unstable=False,
        extra={"someone_elses_attr": "kept"},
    )
    with h5py.File(tmp_path / "t.h5", "w") as f:
        f.attrs["format"] = "frfid"
        f.attrs["format_version"] = 3
        write_record(f.create_group("tune").create_group("joint2"), rec)
        assert "bandwidth" not in f["tune/joint2"].attrs  # None fields are not written
    assert_same_record(read_tune_records(tmp_path / "t.h5")["joint2"], rec)


def test_a_tune_group_without_its_sample_period_is_a_one_line_error(tmp_path):
    path = make_file(tmp_path / "s.h5")
    write_tunes(path, [tune_joint(p, DesignSpec(4.0)) for p in read_joint_plants(path)])
    with h5py.File(path, "r+") as f:
        del f["tune/joint2"].attrs["dt_s"]
    with pytest.raises(FrfidError, match=r"s\.h5: /tune/joint2: dt_s: missing \(expected") as e:
        read_tune_records(path)
    assert "\n" not in str(e.value)


def _measurement(tmp_path, float32=False):
    from types import SimpleNamespace

    from frfid.frf import FRF
    from frfid.measure.store import write_measurement

    rng = np.random.default_rng(4)
    n_exp, N, n, F = 2, 64, 2, 5
    rec = SimpleNamespace(fs_hz=200.0, t=np.arange(N) / 200.0, d=rng.normal(size=(n_exp, N)),
                          u=rng.normal(size=(n_exp, N, n)), y=rng.normal(size=(n_exp, N, n)),
                          excited=(0, 1))
    shape = (n, n, F)
    H = rng.normal(size=shape) + 1j * rng.normal(size=shape)
    frf = FRF(np.linspace(1.0, 5.0, F), H, coherence=rng.uniform(size=shape),
              H_std=rng.uniform(size=shape), extras={"H_std_noise": rng.uniform(size=shape)})
    settings = {"window": "hann", "nperseg": 16, "overlap": 0.5}
    path = write_measurement(tmp_path / "m.h5", rec, frf, robot_name="imported",
                             excitation={"kind": "noise", "band_hz": [1.0, 50.0]},
                             settings=settings, units={"y": "m"},
                             experiment_attrs={"seed": 3, "request": {"seed": 3}},
                             float32=float32)
    return path, rec, frf, settings


@pytest.mark.parametrize("float32", [False, True])
def test_experiment_records_round_trip(tmp_path, float32):
    from frfid.measure.store import (
        StoredExperiments,
        read_experiments,
        write_experiment,
    )

    path, rec, _, _ = _measurement(tmp_path, float32)
    got = read_experiments(path)
    cast = (lambda x: x.astype(np.float32).astype(float)) if float32 else (lambda x: x)
    want = StoredExperiments(
        fs_hz=200.0, t=rec.t, d=cast(rec.d), u=cast(rec.u), y=cast(rec.y), excited=(0, 1),
        excitation={"kind": "noise", "band_hz": [1.0, 50.0]},
        units={"t": "s", "d": "N m", "u": "N m", "y": "m"},
        raw_dtype="float32" if float32 else "float64",
        attrs={"seed": 3, "request": {"seed": 3}},
    )
    assert_same_record(got, want)
    assert got.duration_s == pytest.approx(64 / 200.0)
    with h5py.File(tmp_path / "again.h5", "w") as f:  # the record written again reads equal
        write_experiment(f, got)
    assert_same_record(read_experiments(tmp_path / "again.h5"), got)


def test_frf_records_round_trip(tmp_path):
    from frfid.measure.store import FrfRecord, read_frf_record, write_frf

    path, _, frf, settings = _measurement(tmp_path)
    got = read_frf_record(path)
    assert got.settings == settings
    assert got.units["H"] == "rad/(N m)" and got.units["coherence"] == "1"
    for name in ("freq_hz", "H", "coherence", "H_std"):
        np.testing.assert_array_equal(getattr(got.frf, name), getattr(frf, name))
    assert got.frf.H_sens is None and set(got.frf.extras) == {"H_std_noise"}
    np.testing.assert_array_equal(got.frf.extras["H_std_noise"], frf.extras["H_std_noise"])
    with h5py.File(tmp_path / "again.h5", "w") as f:
        write_frf(f, FrfRecord(got.frf, got.settings, got.units))
    again = read_frf_record(tmp_path / "again.h5")
    assert again.settings == got.settings and again.units == got.units
    for name in ("freq_hz", "H", "coherence", "H_std"):
        np.testing.assert_array_equal(getattr(again.frf, name), getattr(got.frf, name))


def test_results_records_round_trip(tmp_path):
    from frfid.schema import RESULT_DATASETS
    from frfid.simulate.record import StoredRun
    from frfid.simulate.store import read_results, stored_run, write_results, write_runs

    rng = np.random.default_rng(7)
    n = 50
    shapes = {"t": (n,), "master_force": (n,), "slave_force": (n,), "force_desired": (n,),
              "contact": (n,)}
    arrays = {attr: rng.normal(size=shapes.get(attr, (n, 3)))
              for attr, _unit in RESULT_DATASETS.values()}
    arrays["contact"] = rng.integers(0, 4, n).astype(np.int8)
    arrays["t"] = np.arange(n) / 1e3
    rec = StoredRun(environment="holonomic", **arrays,
                    diagnostics={"steps": 12, "energy_drift_ok": True},
                    events={"touch": [0.01], "release": [0.04]},
                    metrics={"penetration_m": 1e-4, "errors": {"x": [1.0, None]}},
                    settings={"rate_hz": 1000.0, "seed": 3})
    write_runs(tmp_path / "r.h5", {"holonomic": rec}, "demo", rec.settings)
    assert_same_record(read_results(tmp_path / "r.h5")["holonomic"], rec)
    # the engine's side: write_results(SimResult, metrics, settings) stores that record
    write_results(tmp_path / "s.h5", {"holonomic": rec}, "demo",
                  metrics={"holonomic": rec.metrics}, settings=rec.settings)
    assert_same_record(read_results(tmp_path / "s.h5")["holonomic"],
                       stored_run("holonomic", rec, rec.metrics, rec.settings))
    # an old file without operator/torque reads with None there
    with h5py.File(tmp_path / "r.h5", "r+") as f:
        del f["holonomic/operator/torque"]
    assert read_results(tmp_path / "r.h5")["holonomic"].operator_torque is None
