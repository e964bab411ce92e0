"""Streamed measurement (issue 14 item 12): chunked rig + chunked writes + accumulated
spectra give the in-memory path's samples and estimate."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from frfid.measure import ExcitationSpec, SpectralSettings, measure_robot
from frfid.measure.rig import simulate_rig, simulate_rig_streamed
from frfid.measure.stream import write_streamed_measurement
from frfid.robots import load_robot

FS = 1000.0


def test_rig_chunks_carry_the_state():
    """The rig run in chunks of any length equals the one-shot run sample for sample."""
    robot = load_robot("slave")
    whole = simulate_rig(robot, ExcitationSpec(), FS, 3.0, seed=4)
    got = {name: np.zeros_like(getattr(whole, name)) for name in ("d", "u", "y")}

    def sink(k, start, d, u, y):
        stop = start + d.shape[0]
        got["d"][k, start:stop], got["u"][k, start:stop], got["y"][k, start:stop] = d, u, y

    info = simulate_rig_streamed(robot, ExcitationSpec(), FS, 3.0, seed=4, sink=sink,
                                 chunk_samples=777)
    assert info.n_samples == whole.n_samples and info.rms_nm == whole.rms_nm
    for name in ("d", "u", "y"):
        np.testing.assert_array_equal(got[name], getattr(whole, name))


@pytest.mark.parametrize("chunk", [1500, 2**19])
def test_streamed_file_equals_the_in_memory_measurement(tmp_path, chunk):
    robot = load_robot("master")
    spec, spectral = ExcitationSpec(), SpectralSettings(nperseg=1024)
    exp, frf = measure_robot(robot, spec, FS, 12.0, seed=2, settings=spectral)
    path, info, frf_s = write_streamed_measurement(
        tmp_path / "m.h5", robot, spec, fs_hz=FS, duration_s=12.0, seed=2, spectral=spectral,
        settings_attrs=lambda e: {"method": "welch"}, experiment_attrs=lambda e: {"seed": 2},
        chunk_samples=chunk,
    )
    with h5py.File(path, "r") as f:
        for e, k in enumerate(exp.excited):
            g = f[f"experiment/joint{k + 1}"]
            np.testing.assert_array_equal(g["d"][()], exp.d[e])
            np.testing.assert_array_equal(g["u"][()], exp.u[e])
            np.testing.assert_array_equal(g["y"][()], exp.y[e])
            np.testing.assert_array_equal(g["t"][()], exp.t)
        assert f["frf/H"].shape == frf.H.shape
    for name in ("H", "H_sens", "S", "PS", "coherence", "H_std"):
        a, b = getattr(frf_s, name), getattr(frf, name)
        assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max(), name


def test_streamed_float32_storage(tmp_path):
    """--float32 in the streamed path: raw signals stored as float32, FRF from float64."""
    robot = load_robot("slave")
    spec, spectral = ExcitationSpec(), SpectralSettings(nperseg=512)
    exp, frf = measure_robot(robot, spec, FS, 6.0, seed=1, settings=spectral)
    path, _, frf_s = write_streamed_measurement(
        tmp_path / "m.h5", robot, spec, fs_hz=FS, duration_s=6.0, seed=1, spectral=spectral,
        settings_attrs=lambda e: {}, experiment_attrs=lambda e: {}, chunk_samples=1000,
        float32=True,
    )
    with h5py.File(path, "r") as f:
        assert f["experiment"].attrs["raw_dtype"] == "float32"
        u = f["experiment/joint2/u"]
        assert u.dtype == np.float32
        np.testing.assert_array_equal(u[()], exp.u[1].astype(np.float32))
    assert np.abs(frf_s.H - frf.H).max() <= 1e-12 * np.abs(frf.H).max()


@pytest.mark.parametrize("threads", ["1", "2", "3"])
def test_rig_samples_do_not_depend_on_the_threads(monkeypatch, threads):
    """Each experiment has its own random stream: any number of experiment threads gives
    the same samples, bit for bit."""
    robot = load_robot("slave")
    monkeypatch.setenv("FRFID_RIG_THREADS", "1")
    ref = simulate_rig(robot, ExcitationSpec(), FS, 2.0, seed=5)
    monkeypatch.setenv("FRFID_RIG_THREADS", threads)
    got = simulate_rig(robot, ExcitationSpec(), FS, 2.0, seed=5)
    for name in ("d", "u", "y"):
        np.testing.assert_array_equal(getattr(got, name), getattr(ref, name))
    assert got.rms_nm == ref.rms_nm


@pytest.mark.parametrize("threads", ["3", "1"])  # 1: the pipelined run (rig._pipelined)
def test_a_failing_experiment_stops_the_run(monkeypatch, threads):
    """An error in one experiment's thread (or, pipelined, in the sink of the calling
    thread) reaches the caller (the others stop after their current chunk); progress
    stays monotonic."""
    monkeypatch.setenv("FRFID_RIG_THREADS", threads)
    seen: list[float] = []

    def sink(k, start, d, u, y):
        if k == 1 and start >= 400:
            raise RuntimeError("disk full in experiment 1")

    with pytest.raises(RuntimeError, match="experiment 1"):
        simulate_rig_streamed(load_robot("slave"), ExcitationSpec(), FS, 3.0, seed=4,
                              sink=sink, chunk_samples=200, progress=seen.append)
    assert seen == sorted(seen) and all(0 < x < 1 for x in seen)


@pytest.mark.parametrize("threads", ["1", "2"])
def test_the_pipelined_stream_delivers_the_sequential_chunks(monkeypatch, threads):
    """The streamed run is pipelined (the rig a chunk ahead in one or more worker threads,
    the sink in the caller's): the same chunks, bit for bit and in the same order per
    experiment, as the plain sequential loop (FRFID_RIG_PIPELINE=0); an error in a rig
    worker reaches the caller."""
    import threading

    def run(pipeline: str) -> dict:
        monkeypatch.setenv("FRFID_RIG_PIPELINE", pipeline)
        got: dict = {}

        def sink(k, start, d, u, y):
            assert threading.current_thread() is threading.main_thread()
            got.setdefault(k, []).append((start, d.copy(), u.copy(), y.copy()))

        simulate_rig_streamed(load_robot("slave"), ExcitationSpec(), FS, 3.0, seed=7,
                              sink=sink, chunk_samples=1000)
        return got

    monkeypatch.setenv("FRFID_RIG_THREADS", "1")
    ref = run("0")
    monkeypatch.setenv("FRFID_RIG_THREADS", threads)
    got = run("1")
    assert sorted(got) == sorted(ref) == [0, 1, 2]
    for k in ref:
        assert [c[0] for c in got[k]] == [c[0] for c in ref[k]]
        for a, b in zip(got[k], ref[k], strict=True):
            for x, y in zip(a[1:], b[1:], strict=True):
                np.testing.assert_array_equal(x, y)

    from frfid.measure import rig

    def broken(*args):
        raise ValueError("kernel broke")

    monkeypatch.setattr(rig, "_kernel", lambda use_numba: broken)
    with pytest.raises(ValueError, match="kernel broke"):
        run("1")


@pytest.mark.parametrize(("threads", "pipeline"), [("1", "1"), ("2", "1"), ("1", "0")])
def test_prepare_runs_once_in_the_calling_thread_before_the_first_chunk(
        monkeypatch, threads, pipeline):
    """simulate_rig_streamed's ``prepare`` (what the sink needs loaded, issue 15 item 4)
    runs once, in the calling thread, before any chunk reaches the sink; an error in it,
    or in the rig's model (built by the calling thread while the workers draw the
    excitations), reaches the caller."""
    import threading

    from frfid.errors import FrfidError
    from frfid.measure import rig

    monkeypatch.setenv("FRFID_RIG_THREADS", threads)
    monkeypatch.setenv("FRFID_RIG_PIPELINE", pipeline)
    events: list = []

    def prep():
        events.append(("prepare", threading.current_thread() is threading.main_thread()))

    def sink(k, start, d, u, y):
        events.append(("chunk", k))

    simulate_rig_streamed(load_robot("slave"), ExcitationSpec(), FS, 2.0, seed=3, sink=sink,
                          chunk_samples=500, prepare=(prep,))
    assert events[0] == ("prepare", True)
    assert [e[0] for e in events].count("prepare") == 1
    assert sorted({e[1] for e in events[1:]}) == [0, 1, 2]

    def broken():
        raise RuntimeError("prepare broke")

    with pytest.raises(RuntimeError, match="prepare broke"):
        simulate_rig_streamed(load_robot("slave"), ExcitationSpec(), FS, 2.0, seed=3,
                              sink=sink, chunk_samples=500, prepare=(broken,))

    def no_model(*args):
        raise FrfidError("slave.toml: joint 1: expected relative degree >= 2")

    monkeypatch.setattr(rig, "_build_model", no_model)
    with pytest.raises(FrfidError, match="relative degree"):
        simulate_rig_streamed(load_robot("slave"), ExcitationSpec(), FS, 2.0, seed=3,
                              sink=sink, chunk_samples=500)
