"""Streamed measurement: simulate, write and estimate a long record chunk by chunk.

:func:`write_streamed_measurement` runs the simulated rig with
:func:`frfid.measure.rig.simulate_rig_streamed`; each chunk of samples is written into
the (temporary) measurement file's ``/experiment`` datasets and fed to one
:class:`frfid.measure.welch.WelchAccumulator` per experiment; the FRF is formed from the
accumulated spectra at the end and written to ``/frf``, then the file replaces its target
atomically (:func:`frfid.fileformat.write_new_file`). Peak memory is, per experiment
running (:func:`frfid.measure.rig.rig_threads`), its excitation plus a few chunk buffers,
so a 3000 s measurement fits in well under 1 GB; the
numbers and the file's content equal the in-memory path's
(:func:`frfid.measure.measure_robot` + :func:`frfid.measure.store.write_measurement`).

Noise (Welch) excitation only: the multisine estimator needs every period's spectrum and
keeps the in-memory path.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from frfid.errors import FrfidError
from frfid.fileformat import write_new_file, write_root_attrs
from frfid.frf import FRF
from frfid.measure.estimate import (
    SpectralSettings,
    _check_values,
    frf_from_accumulator,
    welch_accumulator,
)
from frfid.measure.excitation import ExcitationSpec
from frfid.measure.rig import (
    STREAM_CHUNK_SAMPLES,
    Experiments,
    controller_frf,
    simulate_rig_streamed,
)
from frfid.measure.store import (
    _RIG_UNITS,
    T_FILTERS,
    ControllerRecord,
    FrfRecord,
    _write_controllers,
    write_experiment_header,
    write_frf,
    write_further_attrs,
)
from frfid.measure.welch import WelchAccumulator
from frfid.robots import Robot
from frfid.schema import joint_group

__all__ = ["write_streamed_measurement"]


def write_streamed_measurement(
    path: str | Path,
    robot: Robot,
    spec: ExcitationSpec,
    *,
    fs_hz: float,
    duration_s: float,
    seed: int | None,
    spectral: SpectralSettings,
    settings_attrs: Callable[[Experiments], dict[str, Any]],
    experiment_attrs: Callable[[Experiments], dict[str, Any]],
    force: bool = False,
    progress: Callable[[float], None] | None = None,
    chunk_samples: int = STREAM_CHUNK_SAMPLES,
    float32: bool = False,
) -> tuple[Path, Experiments, FRF]:
    """Simulate the rig and write the measurement file, streaming the samples.

    Parameters
    ----------
    path : str or Path
        Target ``.h5`` file.
    robot, spec, fs_hz, duration_s, seed
        As :func:`frfid.measure.rig.simulate_rig` (``spec.kind == "noise"``).
    spectral : SpectralSettings
        Welch settings.
    settings_attrs, experiment_attrs : callable
        ``f(experiments) -> dict``: the ``/frf`` settings and the further ``/experiment``
        attrs (as :func:`frfid.measure.store.write_measurement` takes them).
    force : bool
        Replace an existing file.
    progress : callable, optional
        ``progress(fraction)``: 0..0.95 while simulating, 1.0 when written.
    chunk_samples : int
        Samples per chunk.
    float32 : bool
        Store d, u, y as float32 (the estimate uses the float64 samples), as
        :func:`frfid.measure.store.write_measurement` does.

    Returns
    -------
    (Path, Experiments, FRF)
        The file, the run's description (no samples kept) and the estimate.
    """
    if spec.kind != "noise":
        raise FrfidError("streamed measurement: expected noise excitation")
    n_samples = int(round(duration_s * fs_hz))
    n = robot.n_joints
    excited = tuple(range(n))  # one experiment per joint, in order
    raw_dtype = np.float32 if float32 else np.float64
    result: dict[str, Any] = {}

    def fill(f: h5py.File) -> None:
        sets: dict[int, dict[str, h5py.Dataset]] = {}
        accs: dict[int, WelchAccumulator] = {}

        def prepare() -> None:
            """The file's header, datasets and accumulators: made by the calling thread
            while the rig's workers draw the first excitations (before the first chunk)."""
            write_root_attrs(f, robot.name)
            f.create_dataset("robot", data=robot.source_text, dtype=h5py.string_dtype())
            write_experiment_header(f.create_group("experiment"), fs_hz, n_samples,
                                    raw_dtype, spec.to_json())
            for k in range(len(excited)):
                sets[k] = _joint_datasets(f["experiment"], excited[k] + 1, n_samples, n,
                                          raw_dtype)
                accs[k] = welch_accumulator(1, 1 + 2 * n, n_samples, fs_hz, spectral, n_in=n)

        def sink(k: int, start: int, d: np.ndarray, u: np.ndarray, y: np.ndarray) -> None:
            stop = start + d.shape[0]
            ds = sets[k]
            ds["t"][start:stop] = np.arange(start, stop) / fs_hz
            ds["d"][start:stop] = d
            ds["u"][start:stop] = u
            ds["y"][start:stop] = y
            accs[k].feed([d[None, :, None], u[None], y[None]])

        def sim_progress(x: float) -> None:
            if progress is not None:
                progress(0.95 * x)

        exp = simulate_rig_streamed(
            robot, spec, fs_hz, duration_s, seed, sink=sink, chunk_samples=chunk_samples,
            progress=sim_progress, excited=excited, prepare=(prepare,),
        )
        write_further_attrs(f["experiment"], experiment_attrs(exp))
        _write_controllers(f, [
            ControllerRecord(np.asarray(j.controller_num), np.asarray(j.controller_den), nd, dd,
                             fs_hz)
            for j, (nd, dd) in zip(robot.joints, exp.controllers, strict=True)
        ])
        acc = WelchAccumulator.stacked([accs[e] for e in range(len(exp.excited))])
        _check_values(*acc.checks(), n, str(path))
        order = np.argsort(np.asarray(exp.excited))
        frf = frf_from_accumulator(
            acc, fs_hz, n, order, settings=spectral,
            controller_frf=controller_frf(robot, fs_hz),
        )
        write_frf(f, FrfRecord(frf, settings_attrs(exp)))
        result["exp"], result["frf"] = exp, frf

    try:
        out = write_new_file(path, fill, force=force, kind="measurement")
    except OSError as exc:  # unwritable folder, disk full, a file where a folder should be
        raise FrfidError(f"{path}: cannot write ({exc.strerror or exc})") from None
    if progress is not None:
        progress(1.0)
    return out, result["exp"], result["frf"]


def _joint_datasets(
    g: h5py.Group, joint: int, n_samples: int, n: int, raw_dtype: type = np.float64
) -> dict[str, h5py.Dataset]:
    """Empty full-length datasets ``joint<joint>/{t, d, u, y}``, filled chunk by chunk (the
    layout :func:`frfid.measure.store.write_measurement` writes)."""
    j = g.create_group(joint_group(joint))
    t = j.create_dataset("t", shape=(n_samples,), dtype=float, **T_FILTERS)
    t.attrs["units"] = _RIG_UNITS["t"]
    out = {"t": t}
    for name, shape in (("d", (n_samples,)), ("u", (n_samples, n)), ("y", (n_samples, n))):
        ds = j.create_dataset(name, shape=shape, dtype=raw_dtype)
        ds.attrs["units"] = _RIG_UNITS[name]
        out[name] = ds
    return out
