"""The whole chain: measure -> fit -> tune -> simulate, one report (``frfid pipeline``).

:func:`run_pipeline` measures both built-in robots (or reuses their files when they
answer the same request, :func:`plan_measurement`), fits both, tunes the slave at
``bandwidth_hz``, then simulates the scenario in both environments. Each step is a call
of the stage's workflow (:func:`frfid.workflow.run_measure`, :func:`~frfid.workflow.run_fit`,
:func:`~frfid.workflow.run_tune`, :func:`~frfid.workflow.run_simulate`), the same calls
the stage commands make. Its report holds each stage's summary
(:func:`stage_summaries`) and the simulation's metrics beside the report's published
figures.

Everything here is orchestration; the numerics live in the stage subpackages.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from frfid import defaults
from frfid.errors import FrfidError
from frfid.h5check import in_check_session
from frfid.progress import compile_notice
from frfid.schema import joint_number
from frfid.simulate.inputs import has_group
from frfid.simulate.store import ENVIRONMENTS
from frfid.util import plain
from frfid.workflow import (
    FitOptions,
    MeasureOptions,
    SimulateOptions,
    TuneOptions,
    check_simulate_request,
    run_fit,
    run_measure,
    run_simulate,
    run_tune,
)
from frfid.workflow.common import Message, Progress, sub_progress

__all__ = ["plan_measurement", "run_pipeline", "stage_summaries"]


RIG_FS_HZ = defaults.FS_HZ  # the rate run_measure uses for the built-in robots


def plan_measurement(
    name: str, path: str | Path, *, duration_s: float, seed: int, force: bool = False
) -> tuple[bool, str]:
    """Reuse the built-in robot's measurement file at ``path``, or measure it?

    Parameters
    ----------
    name : {"master", "slave"}
    path : str or Path
    duration_s : float
        Requested record length per joint, s.
    seed : int
    force : bool
        Measure again even when the file matches.

    Returns
    -------
    reuse : bool
    why : str
        What matched (reuse), or why it is measured ("" for a missing file).

    Raises
    ------
    FrfidError
        The file exists, ``force`` is false, and it does not answer the request (or
        records no request): nothing is replaced without ``--force``.
    """
    from frfid.measure.estimate import SpectralSettings
    from frfid.measure.excitation import ExcitationSpec
    from frfid.measure.request import compare_request, measurement_request
    from frfid.robots import load_robot

    path = Path(path)
    if not path.exists():
        return False, ""
    if force:
        return False, "`force=True`: replacing it"
    request = measurement_request(load_robot(name), ExcitationSpec(), fs_hz=RIG_FS_HZ,
                                  duration_s=duration_s, seed=seed, spectral=SpectralSettings())
    match = compare_request(path, request)
    if match.matches:
        return True, match.describe()
    raise FrfidError(
        f"{path}: exists and does not match this request: {match.describe()}; use `force=True` "
        "to measure again and replace it, or `data_dir` DIR to measure into another folder"
    )


@in_check_session
def run_pipeline(
    *,
    data_dir: str | Path = defaults.DATA_DIR,
    bandwidth_hz: float = defaults.BANDWIDTH_HZ,
    duration_s: float = defaults.DURATION_S,
    seed: int = defaults.SEED,
    scenario: str | Path = defaults.SCENARIO,
    out: str | Path | None = None,
    plot_dir: str | Path | None = None,
    plots: bool = True,
    rate_hz: float = defaults.RATE_HZ,
    force: bool = False,
    message: Message | None = None,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """``frfid pipeline``: measure both robots, fit, tune the slave, simulate both worlds.

    Parameters
    ----------
    data_dir : str or Path
        Folder of ``master.h5`` and ``slave.h5`` (reused when they match the request,
        see ``force``).
    bandwidth_hz : float
        Crossover of the slave's position loops, Hz.
    duration_s : float
        Length of each measurement experiment, s.
    seed : int
        Master measured with ``seed``, slave with ``seed + 1``, simulation with ``seed``.
    scenario, out, plot_dir, plots, rate_hz
        As :class:`frfid.workflow.SimulateOptions` (``out`` is the results file).
    force : bool
        Measure again and replace existing measurement files. Without it, a file whose
        stored request (robot file, fs, duration, seed, excitation, spectral settings)
        matches is reused; fit, tune and simulate always run again.
    message, progress : callable, optional
        ``message(text)``: one line per stage and step; ``progress(fraction)``.

    Returns
    -------
    dict
        ``measure``, ``fit``, ``tune`` (per robot / joint summaries of the files written),
        ``simulate`` (the :meth:`frfid.workflow.SimulateStageResult.to_json` report),
        ``timing_s`` per stage and ``reused`` (per robot: the measurement file was reused).

    Raises
    ------
    FrfidError
        A measurement file exists that does not match the request (or records none)
        and ``force`` is false, or a stage failed.

    Examples
    --------
    >>> report = run_pipeline(bandwidth_hz=4.0, force=True)  # doctest: +SKIP
    >>> report["tune"]["joint1"]["crossover_hz"]  # doctest: +SKIP
    4.0
    """
    say = message or (lambda text: None)
    if not bandwidth_hz > 0:
        raise FrfidError(f"bandwidth_hz {bandwidth_hz}: expected a positive crossover in Hz",
                         parameter="bandwidth_hz")
    if not duration_s > 0:
        raise FrfidError(f"duration_s {duration_s}: expected a positive duration in s",
                         parameter="duration_s")
    from frfid.limits import check_raw_record, check_seed

    check_seed(seed)
    check_seed(seed + 1, "seed (+1 for the slave)")
    data = Path(data_dir)
    paths = {"master": data / "master.h5", "slave": data / "slave.h5"}
    check_raw_record(duration_s * RIG_FS_HZ, 9, 3, folder=data, option="duration_s")
    check_simulate_request(
        scenario, ENVIRONMENTS, rate_hz=rate_hz, seed=seed, out=out, plot_dir=plot_dir,
        plots=plots, master_path=paths["master"], slave_path=paths["slave"],
    )
    # Decide for both robots before measuring either: a request that an existing file
    # does not answer stops the run here, with nothing measured or replaced.
    plan = {name: plan_measurement(name, path, duration_s=duration_s, seed=seed + i,
                                   force=force)
            for i, (name, path) in enumerate(paths.items())}
    timing: dict[str, float] = {}
    # the simulator kernel compiles in a child process while measure, fit and tune run
    background = _start_background(say)
    t0 = time.perf_counter()
    reused: dict[str, bool] = {}
    for i, (name, path) in enumerate(paths.items()):
        reuse, why = plan[name]
        reused[name] = reuse
        if reuse:
            say(f"[1/4] measure: reusing {path}: {why} (`force=True` measures again)")
            sub_progress(progress, 0.0, 1.0)(0.25 * (i + 1))
            continue
        notice = compile_notice("rig")
        if notice:
            say(notice)
        say(f"[1/4] measure: the {name} ({duration_s:g} s per joint at "
            f"{RIG_FS_HZ:g} Hz, seed {seed + i}) -> {path}" + (f" ({why})" if why else ""))
        run_measure(path, MeasureOptions(robot=name, duration_s=duration_s, seed=seed + i,
                                         force=True),
                    progress=sub_progress(progress, 0.25 * i, 0.25 * (i + 1)))
    timing["measure"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    for name, path in paths.items():
        say(f"[2/4] fit: the {name}'s joint models -> {path}:/fit")
        run_fit(path, FitOptions(force=True))
    timing["fit"] = time.perf_counter() - t0
    sub_progress(progress, 0.0, 1.0)(0.52)
    t0 = time.perf_counter()
    say(f"[3/4] tune: the slave's controllers at {bandwidth_hz:g} Hz -> {paths['slave']}:/tune")
    run_tune(paths["slave"], TuneOptions(bandwidth_hz=bandwidth_hz, force=True)).raise_problems()
    timing["tune"] = time.perf_counter() - t0
    sub_progress(progress, 0.0, 1.0)(0.55)
    _wait_for_background(background, say, timing)
    t0 = time.perf_counter()
    sim = run_simulate(out, SimulateOptions(
        scenario=scenario, environments="both", rate_hz=rate_hz, seed=seed,
        plot_dir=None if plot_dir is None else Path(plot_dir), plots=plots,
        master_path=paths["master"], slave_path=paths["slave"], bandwidth_hz=bandwidth_hz,
        duration_s=duration_s, stage="[4/4] simulate",
    ), message=say, progress=sub_progress(progress, 0.55, 1.0)).to_json()
    timing["simulate"] = time.perf_counter() - t0
    if plots:
        from frfid.figures import save_file_figures

        t0 = time.perf_counter()
        pdir = Path(sim["files"]["plots"][0]).parent if sim["files"]["plots"] else Path(
            plot_dir or "plots")
        say(f"plots: the measure, fit and tune figures of both robots -> {pdir}")
        sim["files"]["plots"] += [str(p) for p in save_file_figures(list(paths.values()), pdir,
                                                                      message=say)]
        timing["plots"] = time.perf_counter() - t0
    summaries = stage_summaries(paths["master"], paths["slave"])
    return {
        "bandwidth_hz": bandwidth_hz,
        "duration_s": duration_s,
        "seed": seed,
        "files": {"master": str(paths["master"]), "slave": str(paths["slave"]), **sim["files"]},
        **summaries,
        "simulate": sim,
        "timing_s": timing,
        "reused": reused,
    }




def _start_background(say: Message) -> Any:
    """Start the simulator kernel's compile in a child process when numba's cache does
    not hold it (:func:`frfid.precompile.start`: the child compiles the kernel and starts a
    grandchild for its order-4 robot period; both exit if this process exits first); say
    so."""
    from frfid.precompile import start
    from frfid.progress import KERNELS

    background = start()
    if background is not None:
        info = KERNELS["simulate"]
        say(f"compiling {info.what} with numba in two background processes while "
            f"measuring, fitting and tuning: this happens once (the result is cached for "
            f"later runs) and takes about {info.compile_s:.0f} s on an idle 2-core machine")
    return background


def _wait_for_background(background: Any, say: Message, timing: dict[str, float]) -> None:
    """Wait for the background compile before simulating (its time: ``compile_wait``)."""
    if background is None:
        return
    t0 = time.perf_counter()
    if background.running():
        say(f"[4/4] simulate: waiting for the simulator kernel's background compile "
            f"({background.elapsed_s():.0f} s so far)")
    ok, why = background.wait()
    timing["compile_wait"] = time.perf_counter() - t0
    if not ok:
        say(f"the background compile of the simulator kernel did not finish ({why}): "
            "compiling it here")


def _param(params: Any, key: str) -> float | None:
    if not isinstance(params, dict) or key not in params:
        return None
    value = params[key]
    return float(value["value"] if isinstance(value, dict) else value)


def stage_summaries(master_path: str | Path, slave_path: str | Path) -> dict[str, Any]:
    """What the fit and tune stages stored, per robot and joint (for the pipeline report).

    Returns
    -------
    dict
        ``{"fit": {"master": [...], "slave": [...]}, "tune": {"joint1": {...}, ...}}``;
        fit rows: ``joint``, ``K``, ``tau``, ``are``, ``mre``, ``band_hz``; tune rows:
        ``crossover_hz`` (the design bandwidth), ``phase_margin_deg``, ``gain_margins``,
        ``peak_sensitivity_db``, ``params``, ``designed_on``.

    Examples
    --------
    >>> stage_summaries("data/master.h5", "data/slave.h5")["tune"]["joint1"]  # doctest: +SKIP
    """
    from frfid.fit.store import read_fit_records
    from frfid.tune.store import read_tune_records

    out: dict[str, Any] = {"fit": {}, "tune": {}}
    for robot, path in (("master", Path(master_path)), ("slave", Path(slave_path))):
        fits = read_fit_records(path) if has_group(path, "fit") else {}
        out["fit"][robot] = [
            {
                "joint": key, "K": _param(r.params, "K"), "tau": _param(r.params, "tau"),
                "are": r.are, "mre": r.mre, "band_hz": list(r.band_hz),
            }
            for key, r in sorted(fits.items()) if joint_number(key) is not None
        ]
        if robot == "slave" and has_group(path, "tune"):
            for key, r in sorted(read_tune_records(path).items()):
                if joint_number(key) is None:
                    continue
                out["tune"][key] = {
                    "crossover_hz": plain(r.crossover_hz or r.bandwidth_hz),
                    "phase_margin_deg": plain(r.phase_margin_deg),
                    "gain_margins": r.gain_margins,
                    "peak_sensitivity_db": plain(r.peak_sensitivity_db),
                    "params": r.params,
                    "designed_on": r.designed_on or None,
                }
    return out
