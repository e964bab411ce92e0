"""The whole chain as library calls: measure -> fit -> tune -> simulate, one report.

:func:`run_simulate` is what ``frfid simulate`` does: gather the models
(:func:`frfid.simulate.inputs.gather_inputs`, making missing files first), simulate the
scenario in the chosen environments, compute the transparency metrics, write
``results/<scenario>.h5`` and the figures, and return one report dict.

:func:`run_pipeline` is ``frfid pipeline``: measure both built-in robots (or reuse their
files when they answer the same request, :func:`plan_measurement`), fit both, tune the
slave at ``bandwidth_hz``, then :func:`run_simulate` in both environments. Its report
holds each stage's summary and the simulation's metrics beside the report's published
figures.

Everything here is orchestration; the numerics live in the stage subpackages.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from frfid.errors import FrfidError
from frfid.progress import compile_notice
from frfid.simulate.inputs import (
    DEFAULT_MASTER_FILE,
    DEFAULT_SLAVE_FILE,
    SimInputs,
    fit_file,
    gather_inputs,
    measure_robot,
    stage_summaries,
    tune_file,
)
from frfid.simulate.metrics import (
    DEFAULT_WINDOW_S,
    comparison_rows,
    compute_metrics,
    load_report_results,
)
from frfid.simulate.store import ENVIRONMENTS, write_results

__all__ = [
    "default_results_path", "parse_environments", "plan_measurement", "run_pipeline",
    "run_simulate",
]

Message = Callable[[str], None]
Progress = Callable[[float], None]


def parse_environments(choice: str | Sequence[str]) -> tuple[str, ...]:
    """``"impedance"``, ``"holonomic"`` or ``"both"`` (or a sequence) as a tuple of names.

    Examples
    --------
    >>> parse_environments("both")
    ('impedance', 'holonomic')
    """
    if isinstance(choice, str):
        names = ENVIRONMENTS if choice == "both" else (choice,)
    else:
        names = tuple(choice)
    for name in names:
        if name not in ENVIRONMENTS:
            raise FrfidError(
                f"--environment {name}: expected impedance, holonomic or both"
            )
    return tuple(names)


def default_results_path(scenario_name: str) -> Path:
    """``results/<scenario>.h5``.

    Examples
    --------
    >>> str(default_results_path("report"))
    'results/report.h5'
    """
    return Path("results") / f"{scenario_name}.h5"


def _stage(progress: Progress | None, lo: float, hi: float) -> Progress:
    tick = progress or (lambda fraction: None)
    return lambda fraction: tick(lo + (hi - lo) * min(max(fraction, 0.0), 1.0))


def simulate_environments(
    inputs: SimInputs,
    scenario: Any,
    environments: Sequence[str],
    *,
    plant: str = "true",
    rate_hz: float = 1000.0,
    seed: int = 0,
    window_s: float = DEFAULT_WINDOW_S,
    use_numba: bool = True,
    progress: Progress | None = None,
) -> tuple[dict[str, Any], dict[str, dict[str, Any]], dict[str, float]]:
    """Run the scenario in each environment and compute its metrics.

    Parameters
    ----------
    inputs : SimInputs
    scenario : frfid.simulate.Scenario
    environments : sequence of {"impedance", "holonomic"}
    plant : {"true", "fitted"}
    rate_hz : float
        Control rate, Hz.
    seed : int
    window_s : float
        Half-width of the touch/release windows of the metrics, s.
    use_numba : bool
        Compiled kernel (default) or the pure-numpy path of the engine.
    progress : callable, optional

    Returns
    -------
    runs : dict
        ``{environment: SimResult}``.
    metrics : dict
        ``{environment: compute_metrics(...)}``.
    wall_s : dict
        Wall time of each simulation, s.

    Examples
    --------
    >>> from frfid.simulate import load_scenario
    >>> from frfid.simulate.inputs import read_stored_inputs
    >>> inputs = read_stored_inputs("data/master.h5", "data/slave.h5")  # doctest: +SKIP
    >>> runs, metrics, wall = simulate_environments(
    ...     inputs, load_scenario("report"), ["holonomic"])  # doctest: +SKIP
    """
    from frfid.simulate import run_scenario

    done = [0.0] * len(environments)

    def simulate(i: int, env: str) -> tuple[Any, float]:
        def sub(fraction: float) -> None:
            done[i] = fraction
            if progress is not None:
                progress(sum(done) / len(done))

        t0 = time.perf_counter()
        run = run_scenario(
            scenario, inputs.master, inputs.slave, inputs.models, env, plant=plant,
            rate_hz=rate_hz, seed=seed, progress=sub, use_numba=use_numba,
        )
        sub(1.0)
        # a fresh install compiles the numba kernel once (~15 s): not simulation time
        return run, time.perf_counter() - t0 - run.diagnostics.get("jit_load_s", 0.0)

    # The environments are independent runs: with the compiled kernel (which releases the
    # GIL) they share the cores; each run's numbers do not depend on how they are run.
    workers = min(len(environments), os.cpu_count() or 1) if use_numba else 1
    with ThreadPoolExecutor(max_workers=max(workers, 1)) as pool:
        done_runs = list(pool.map(simulate, range(len(environments)), environments))
    runs: dict[str, Any] = {}
    metrics: dict[str, dict[str, Any]] = {}
    wall: dict[str, float] = {}
    for env, (run, seconds) in zip(environments, done_runs, strict=True):
        runs[env], wall[env] = run, seconds
        metrics[env] = compute_metrics(
            run, surface_y_m=scenario.surface_y_m, window_s=window_s,
            boundary_layer_m=scenario.holonomic.boundary_layer_m if env == "holonomic" else None,
        )
    return runs, metrics, wall


def check_simulate_request(
    scenario: str | Path,
    envs: Sequence[str],
    *,
    rate_hz: float,
    seed: int,
    out: str | Path | None,
    plot_dir: str | Path | None,
    plots: bool,
    master_path: str | Path,
    slave_path: str | Path,
) -> tuple[Any, Path, Path]:
    """Check everything of a simulation request before any long work.

    Returns
    -------
    (Scenario, Path, Path)
        The scenario, the results file and the figures' folder.

    Raises
    ------
    FrfidError
        A value out of its documented range (docs/RELIABILITY.md), a simulation above
        the step limit, an output that is an input, a folder, a file of another kind, or
        a folder that cannot be written.
    """
    from frfid.fileformat import check_output
    from frfid.limits import MAX_RATE_HZ, check_finite_range, check_seed, check_sim_steps
    from frfid.simulate import load_scenario

    check_finite_range(rate_hz, "--rate", 0.0, MAX_RATE_HZ, "Hz", lo_open=True)
    check_seed(seed)
    scen = load_scenario(scenario)
    check_sim_steps(float(scen.duration_s), rate_hz, scen.substeps, len(envs),
                    where=f"--scenario {scenario}")
    out_path = Path(out) if out is not None else default_results_path(scen.name)
    if out_path.suffix != ".h5":
        raise FrfidError(f"--out {out_path}: expected a .h5 file")
    check_output(out_path, "results", inputs=(master_path, slave_path))
    pdir = Path(plot_dir) if plot_dir is not None else out_path.with_name(
        f"{out_path.stem}_plots"
    )
    if plots and pdir.exists() and not pdir.is_dir():
        raise FrfidError(f"--plot {pdir}: is a file; expected a folder for the PNG files")
    return scen, out_path, pdir


def run_simulate(
    scenario: str | Path = "report",
    environments: str | Sequence[str] = "both",
    *,
    plant: str = "true",
    rate_hz: float = 1000.0,
    seed: int = 0,
    out: str | Path | None = None,
    plot_dir: str | Path | None = None,
    plots: bool = True,
    master_path: str | Path = DEFAULT_MASTER_FILE,
    slave_path: str | Path = DEFAULT_SLAVE_FILE,
    bandwidth_hz: float = 4.0,
    duration_s: float = 100.0,
    window_s: float = DEFAULT_WINDOW_S,
    use_numba: bool = True,
    message: Message | None = None,
    progress: Progress | None = None,
    stage: str = "simulate",
) -> dict[str, Any]:
    """``frfid simulate``: models -> simulation(s) -> metrics, results file and figures.

    Parameters
    ----------
    scenario : str or Path
        Built-in scenario name or a scenario TOML file.
    environments : {"impedance", "holonomic", "both"} or sequence
    plant : {"true", "fitted"}
        The built-in "true" robots (default) or the fitted models as plants.
    rate_hz : float
        Control rate, Hz.
    seed : int
        Seed of the simulation's noise (and of any measurement made first).
    out : str or Path, optional
        Results file; default ``results/<scenario>.h5``. Replaced if it exists.
    plot_dir : str or Path, optional
        Folder of the PNG figures; default ``<out without .h5>_plots`` next to the results.
    plots : bool
        Write the figures.
    master_path, slave_path : str or Path
        The models' files (made first when missing, see :func:`gather_inputs`).
    bandwidth_hz, duration_s : float
        Tuning crossover (Hz) and measurement length (s) used only when files are missing.
    window_s : float
        Half-width of the touch/release windows, s.
    use_numba : bool
    message : callable, optional
        ``message(text)``: a line per step (what is simulated, a numba compile notice,
        files made or replaced).
    progress : callable, optional
        ``progress(fraction)``.
    stage : str
        How the lines name this stage (``frfid pipeline`` says ``"[4/4] simulate"``).

    Returns
    -------
    dict
        ``scenario``, ``duration_s``, ``environments``, ``settings``, ``inputs``
        (sources), ``made``, ``metrics`` (per environment), ``comparison`` (rows beside
        the report's figures), ``timing`` (wall s and ratio to real time per environment),
        ``timing_all`` (the same for all environments together, run in parallel threads;
        wall times leave out the one-off load or compilation of the numba kernel,
        ``jit_load_s``),
        ``files`` (results, plots), ``replaced``.

    Examples
    --------
    >>> sim = run_simulate("report", "impedance", plots=False)  # doctest: +SKIP
    >>> sim["metrics"]["impedance"]["max_position_error_m"]  # doctest: +SKIP
    """

    say = message or (lambda text: None)
    envs = parse_environments(environments)
    if plant not in ("true", "fitted"):
        raise FrfidError(f"--plant {plant}: expected true or fitted")
    scen, out_path, pdir = check_simulate_request(
        scenario, envs, rate_hz=rate_hz, seed=seed, out=out, plot_dir=plot_dir, plots=plots,
        master_path=master_path, slave_path=slave_path,
    )
    inputs = gather_inputs(
        master_path, slave_path, bandwidth_hz=bandwidth_hz, duration_s=duration_s, seed=seed,
        message=say, progress=_stage(progress, 0.0, 0.3),
    )
    say(
        f"{stage}: the {scen.name} scenario ({float(scen.duration_s):g} s) with the "
        f"{' and the '.join(envs)} environment{'s' if len(envs) > 1 else ''}"
        + (", in parallel" if len(envs) > 1 and use_numba else "")
    )
    if use_numba:
        notice = compile_notice("simulate")
        if notice:
            say(notice)
    t_sim = time.perf_counter()
    runs, metrics, wall = simulate_environments(
        inputs, scen, envs, plant=plant, rate_hz=rate_hz, seed=seed, window_s=window_s,
        use_numba=use_numba, progress=_stage(progress, 0.3, 0.9),
    )
    jit_s = max((r.diagnostics.get("jit_load_s", 0.0) for r in runs.values()), default=0.0)
    wall_all = time.perf_counter() - t_sim - jit_s
    settings = {
        "scenario": scen.name, "scenario_source": scen.source, "environments": list(envs),
        "plant": plant, "rate_hz": rate_hz, "seed": seed, "window_s": window_s,
        "use_numba": use_numba, "inputs": inputs.sources,
    }
    robot = f"{inputs.master.name}+{inputs.slave.name}"
    replaced = write_results(out_path, runs, scen.name, metrics, settings, robot=robot)
    say(f"{stage}: wrote {out_path}" + (" (replaced the previous results)" if replaced else ""))
    files: dict[str, Any] = {"results": str(out_path), "plots": []}
    if plots:
        from frfid.simulate.plots import plot_results

        say(f"{stage}: drawing the figures -> {pdir}")
        files["plots"] = [str(p) for p in plot_results(runs, pdir, window_s)]
    _stage(progress, 0.0, 1.0)(1.0)
    duration = float(scen.duration_s)
    return {
        "scenario": scen.name,
        "duration_s": duration,
        "environments": list(envs),
        "settings": settings,
        "inputs": inputs.sources,
        "made": inputs.made,
        "metrics": metrics,
        "comparison": comparison_rows(metrics, load_report_results()),
        # the report's figures and the targets belong to the built-in scenario
        "report_scenario": scen.source == "report.toml",
        # the integrator's checks (engine diagnostics): energy-balance drift, J and as a
        # fraction of the energy moved; constraint drift max |c|, |cdot| while the
        # holonomic constraint holds (lambda > 0), m and m/s
        "integration": {
            env: {
                key: dict(zip(("master", "slave"), runs[env].diagnostics[key], strict=True))
                for key in ("energy_drift_j", "energy_throughput_j", "energy_drift_relative",
                            "max_constraint_violation_m", "max_constraint_rate_m_s")
            } | {"energy_drift_ok": runs[env].diagnostics["energy_drift_ok"],
                 "substeps": runs[env].diagnostics["substeps"],
                 "integrator": runs[env].diagnostics["integrator"]}
            for env in envs
        },
        "timing": {
            env: {"wall_s": w, "realtime_ratio": duration / w if w > 0 else float("inf")}
            for env, w in wall.items()
        },
        "timing_all": {
            "wall_s": wall_all,
            "jit_load_s": jit_s,
            "simulated_s": duration * len(envs),
            "realtime_ratio": duration * len(envs) / wall_all if wall_all > 0 else float("inf"),
        },
        "files": files,
        "replaced": replaced,
    }


RIG_FS_HZ = 4000.0  # the measure stage's default rate, which measure_robot uses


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
        return False, "--force: replacing it"
    request = measurement_request(load_robot(name), ExcitationSpec(), fs_hz=RIG_FS_HZ,
                                  duration_s=duration_s, seed=seed, spectral=SpectralSettings())
    match = compare_request(path, request)
    if match.matches:
        return True, match.describe()
    raise FrfidError(
        f"{path}: exists and does not match this request: {match.describe()}; use --force "
        "to measure again and replace it, or --data DIR to measure into another folder"
    )


def run_pipeline(
    *,
    data_dir: str | Path = "data",
    bandwidth_hz: float = 4.0,
    duration_s: float = 100.0,
    seed: int = 0,
    scenario: str | Path = "report",
    out: str | Path | None = None,
    plot_dir: str | Path | None = None,
    plots: bool = True,
    rate_hz: float = 1000.0,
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
        As :func:`run_simulate`.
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
        ``simulate`` (the :func:`run_simulate` report), ``timing_s`` per stage and
        ``reused`` (per robot: the measurement file was reused).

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
        raise FrfidError(f"--bandwidth {bandwidth_hz}: expected a positive crossover in Hz")
    if not duration_s > 0:
        raise FrfidError(f"--duration {duration_s}: expected a positive duration in s")
    from frfid.limits import check_raw_record, check_seed

    check_seed(seed)
    check_seed(seed + 1, "--seed (+1 for the slave)")
    data = Path(data_dir)
    paths = {"master": data / "master.h5", "slave": data / "slave.h5"}
    check_raw_record(duration_s * RIG_FS_HZ, 9, 3, folder=data, option="--duration")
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
    t0 = time.perf_counter()
    reused: dict[str, bool] = {}
    for i, (name, path) in enumerate(paths.items()):
        reuse, why = plan[name]
        reused[name] = reuse
        if reuse:
            say(f"[1/4] measure: reusing {path}: {why} (--force measures again)")
            _stage(progress, 0.0, 1.0)(0.25 * (i + 1))
            continue
        notice = compile_notice("rig")
        if notice:
            say(notice)
        say(f"[1/4] measure: the {name} ({duration_s:g} s per joint at "
            f"{RIG_FS_HZ:g} Hz, seed {seed + i}) -> {path}" + (f" ({why})" if why else ""))
        measure_robot(name, path, duration_s=duration_s, seed=seed + i, force=True,
                      progress=_stage(progress, 0.25 * i, 0.25 * (i + 1)))
    timing["measure"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    for name, path in paths.items():
        say(f"[2/4] fit: the {name}'s joint models -> {path}:/fit")
        fit_file(path)
    timing["fit"] = time.perf_counter() - t0
    _stage(progress, 0.0, 1.0)(0.52)
    t0 = time.perf_counter()
    say(f"[3/4] tune: the slave's controllers at {bandwidth_hz:g} Hz -> {paths['slave']}:/tune")
    tune_file(paths["slave"], bandwidth_hz)
    timing["tune"] = time.perf_counter() - t0
    _stage(progress, 0.0, 1.0)(0.55)
    t0 = time.perf_counter()
    sim = run_simulate(
        scenario, "both", rate_hz=rate_hz, seed=seed, out=out, plot_dir=plot_dir, plots=plots,
        master_path=paths["master"], slave_path=paths["slave"], bandwidth_hz=bandwidth_hz,
        duration_s=duration_s, message=say, progress=_stage(progress, 0.55, 1.0),
        stage="[4/4] simulate",
    )
    timing["simulate"] = time.perf_counter() - t0
    if plots:
        from frfid.figures import save_file_figures

        t0 = time.perf_counter()
        pdir = Path(sim["files"]["plots"][0]).parent if sim["files"]["plots"] else Path(
            plot_dir or "plots")
        say(f"plots: the measure, fit and tune figures of both robots -> {pdir}")
        sim["files"]["plots"] += [str(p) for p in save_file_figures(list(paths.values()), pdir)]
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
