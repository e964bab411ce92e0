"""The simulate stage's workflow: stored models -> simulations -> metrics, results, figures.

:func:`run_simulate` (``path, SimulateOptions -> SimulateStageResult``) is what ``frfid
simulate`` and the pipeline call. :func:`gather_inputs` reads the models the earlier
stages stored (:func:`frfid.simulate.inputs.read_stored_inputs`) and makes a missing file
or group first through the other stages' workflows (:func:`frfid.workflow.run_measure`,
:func:`~frfid.workflow.run_fit`, :func:`~frfid.workflow.run_tune`), so
:mod:`frfid.simulate` stays a numeric core that never calls another stage.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from frfid import defaults
from frfid.errors import FrfidError
from frfid.fileformat import file_version
from frfid.h5check import in_check_session
from frfid.progress import compile_notice
from frfid.simulate.inputs import SimInputs, check_input_roles, has_group, read_stored_inputs
from frfid.simulate.metrics import comparison_rows, compute_metrics, load_report_results
from frfid.simulate.store import ENVIRONMENTS, write_results
from frfid.workflow.common import Message, Progress, sub_progress
from frfid.workflow.fit import FitOptions, run_fit
from frfid.workflow.measure import MeasureOptions, run_measure
from frfid.workflow.tune import TuneOptions, run_tune

__all__ = [
    "SimulateOptions",
    "SimulateStageResult",
    "check_simulate_request",
    "default_results_path",
    "gather_inputs",
    "parse_environments",
    "run_simulate",
    "simulate_environments",
]


@dataclass(frozen=True)
class SimulateOptions:
    """The settings of one simulate run (``frfid simulate``'s options, Python names).

    Attributes
    ----------
    scenario : str or Path
        Built-in scenario name or a scenario TOML file.
    environments : {"impedance", "holonomic", "both"} or sequence of str
    plant : {"true", "fitted"}
        The robots' "true" rigs (default) or the fitted models as plants.
    rate_hz : float
        Control rate, Hz.
    seed : int
        Seed of the simulation's noise (and of any measurement made first).
    plot_dir : Path or None
        Folder of the figures; default ``<results without .h5>_plots``.
    plots : bool
        Write the figures.
    master_path, slave_path : Path
        The models' files (made first when missing, see :func:`gather_inputs`).
    bandwidth_hz, duration_s : float
        Tuning crossover (Hz) and measurement length (s), used only when files are missing.
    window_s : float
        Half-width of the touch/release windows, s.
    use_numba : bool
        Compiled kernel (default) or the engine's pure-numpy path.
    stage : str
        How the lines name this stage (``frfid pipeline`` says ``"[4/4] simulate"``).
    """

    scenario: str | Path = defaults.SCENARIO
    environments: str | Sequence[str] = "both"
    plant: str = "true"
    rate_hz: float = defaults.RATE_HZ
    seed: int = defaults.SEED
    plot_dir: Path | None = None
    plots: bool = True
    master_path: Path = defaults.MASTER_FILE
    slave_path: Path = defaults.SLAVE_FILE
    bandwidth_hz: float = defaults.BANDWIDTH_HZ
    duration_s: float = defaults.DURATION_S
    window_s: float = defaults.WINDOW_S
    use_numba: bool = True
    stage: str = "simulate"


@dataclass
class SimulateStageResult:
    """What one simulate run produced; :meth:`to_json` is the report ``--json`` prints.

    Attributes
    ----------
    scenario : str
    duration_s : float
        Simulated time, s.
    environments : list of str
    settings : dict
        How the run was made (stored with the results).
    inputs : dict
        Where each model came from (file and group).
    made : list of str
        What had to be made first.
    metrics : dict
        Per environment, :func:`frfid.simulate.metrics.compute_metrics`.
    comparison : list of dict
        Rows beside the report's published figures.
    report_scenario : bool
        The built-in scenario (the report's figures and targets refer to it).
    integration : dict
        Per environment, the engine's energy and constraint drift checks.
    timing : dict
        Per environment, wall time (s) and ratio to real time.
    timing_all : dict
        All environments together (run in parallel threads), without the kernel's
        one-off load/compile ``jit_load_s``.
    files : dict
        ``results`` and ``plots``.
    replaced : bool
        An earlier results file was replaced (or kept, see ``rewritten``).
    rewritten : bool
        The results file was written. False when the earlier file already held the same
        results (a re-run that computes the same numbers): the file and its modification
        time are kept (:func:`frfid.simulate.store.write_runs`, ``keep_unchanged``).
    runs : dict
        ``{environment: frfid.simulate.SimResult}`` (not in the JSON).
    """

    scenario: str
    duration_s: float
    environments: list[str]
    settings: dict[str, Any]
    inputs: dict[str, str]
    made: list[str]
    metrics: dict[str, Any]
    comparison: list[dict[str, Any]]
    report_scenario: bool
    integration: dict[str, Any]
    timing: dict[str, Any]
    timing_all: dict[str, Any]
    files: dict[str, Any]
    replaced: bool
    rewritten: bool = True
    runs: dict[str, Any] = field(default_factory=dict, repr=False)

    def to_json(self) -> dict[str, Any]:
        """The report as a dict (``frfid simulate --json``; pass it through
        :func:`frfid.describe.strict_json` for strict JSON)."""
        return {
            "scenario": self.scenario,
            "duration_s": self.duration_s,
            "environments": self.environments,
            "settings": self.settings,
            "inputs": self.inputs,
            "made": self.made,
            "metrics": self.metrics,
            "comparison": self.comparison,
            "report_scenario": self.report_scenario,
            "integration": self.integration,
            "timing": self.timing,
            "timing_all": self.timing_all,
            "files": self.files,
            "replaced": self.replaced,
            "rewritten": self.rewritten,
        }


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
                f"environments {name}: expected impedance, holonomic or both",
                parameter="environments"
            )
    return tuple(names)


def default_results_path(scenario_name: str) -> Path:
    """``results/<scenario>.h5``.

    Examples
    --------
    >>> str(default_results_path("report"))
    'results/report.h5'
    """
    return defaults.RESULTS_DIR / f"{scenario_name}.h5"


def simulate_environments(
    inputs: SimInputs,
    scenario: Any,
    environments: Sequence[str],
    *,
    plant: str = "true",
    rate_hz: float = defaults.RATE_HZ,
    seed: int = defaults.SEED,
    window_s: float = defaults.WINDOW_S,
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
        the step limit, an output that is an input, a folder, a file of another kind, a
        folder that cannot be written, or results that cannot fit its free space or
        ``ulimit -f`` (:func:`frfid.limits.check_results_space`).
    """
    from frfid.fileformat import check_output
    from frfid.limits import (
        MAX_RATE_HZ,
        check_finite_range,
        check_results_space,
        check_seed,
        check_sim_steps,
    )
    from frfid.simulate import load_scenario

    check_finite_range(rate_hz, "rate_hz", 0.0, MAX_RATE_HZ, "Hz", lo_open=True)
    check_seed(seed)
    scen = load_scenario(scenario)
    check_sim_steps(float(scen.duration_s), rate_hz, scen.substeps, len(envs),
                    where=f"scenario {scenario}")
    out_path = Path(out) if out is not None else default_results_path(scen.name)
    if out_path.suffix != ".h5":
        raise FrfidError(f"out {out_path}: expected a .h5 file", parameter="out")
    check_output(out_path, "results", inputs=(master_path, slave_path))
    check_results_space(float(scen.duration_s) * rate_hz + 1, len(envs), out_path)
    pdir = Path(plot_dir) if plot_dir is not None else out_path.with_name(
        f"{out_path.stem}_plots"
    )
    if plots and pdir.exists() and not pdir.is_dir():
        raise FrfidError(f"plot_dir {pdir}: is a file; expected a folder for the PNG files",
                         parameter="plot_dir")
    return scen, out_path, pdir


def gather_inputs(
    master_path: str | Path = defaults.MASTER_FILE,
    slave_path: str | Path = defaults.SLAVE_FILE,
    *,
    bandwidth_hz: float = defaults.BANDWIDTH_HZ,
    duration_s: float = defaults.DURATION_S,
    seed: int = defaults.SEED,
    message: Message | None = None,
    progress: Progress | None = None,
) -> SimInputs:
    """Use the stored models, making whatever is missing first (measure, fit, tune).

    Parameters
    ----------
    master_path, slave_path : str or Path
        Files of the master and the slave (default ``data/master.h5``, ``data/slave.h5``).
    bandwidth_hz : float
        Crossover for tuning the slave when ``/tune`` is missing, Hz.
    duration_s : float
        Length of each measurement experiment when a file is missing, s.
    seed : int
        Seed of the measurement noise (the master uses ``seed``, the slave ``seed + 1``).
    message : callable, optional
        ``message(text)`` announces every file made or changed.
    progress : callable, optional
        ``progress(fraction)`` in [0, 1] over the work done here.

    Returns
    -------
    SimInputs

    Raises
    ------
    FrfidError
        A stage failed (e.g. an infeasible bandwidth) or a file is unreadable.

    Examples
    --------
    >>> inputs = gather_inputs(message=print)  # doctest: +SKIP
    data/master.h5 not found: measuring the built-in master (100 s per joint)
    ...
    """
    say = message or (lambda text: None)
    tick = progress or (lambda fraction: None)
    master_path, slave_path = Path(master_path), Path(slave_path)
    check_input_roles(master_path, slave_path)  # before anything is written into them
    made: list[str] = []
    steps = [
        ("master", master_path, seed, False),
        ("slave", slave_path, seed + 1, True),
    ]
    for i, (name, path, robot_seed, needs_tune) in enumerate(steps):
        lo, hi = i / 2, (i + 1) / 2

        def sub(fraction: float, lo: float = lo, hi: float = hi) -> None:
            tick(lo + (hi - lo) * fraction)

        if not path.exists():
            from frfid.progress import compile_notice

            notice = compile_notice("rig")
            if notice:
                say(notice)
            say(f"{path} not found: measuring the built-in {name} ({duration_s:g} s per joint)")
            run_measure(path, MeasureOptions(robot=name, duration_s=duration_s, seed=robot_seed),
                        progress=lambda f, s=sub: s(0.8 * f))
            made.append(f"measured {name} -> {path}")
        if not has_group(path, "fit"):
            say(f"{path}: no /fit: fitting the {name}'s joint models")
            run_fit(path, FitOptions(force=True))
            made.append(f"fitted {name} -> {path}:/fit")
        if needs_tune and not has_group(path, "tune"):
            say(f"{path}: no /tune: tuning the {name}'s controllers at {bandwidth_hz:g} Hz")
            run_tune(path, TuneOptions(bandwidth_hz=bandwidth_hz, force=True)).raise_problems()
            made.append(f"tuned {name} at {bandwidth_hz:g} Hz -> {path}:/tune")
        sub(1.0)
    inputs = read_stored_inputs(master_path, slave_path)
    inputs.made = made
    return inputs


@in_check_session
def run_simulate(
    path: str | Path | None,
    options: SimulateOptions = SimulateOptions(),
    *,
    message: Message | None = None,
    progress: Progress | None = None,
) -> SimulateStageResult:
    """The simulate stage: models -> simulation(s) -> metrics, results file and figures.

    Parameters
    ----------
    path : str or Path or None
        Results file; default ``results/<scenario>.h5``. Replaced if it exists.
    options : SimulateOptions
    message : callable, optional
        ``message(text)``: a line per step (what is simulated, a numba compile notice,
        files made or replaced).
    progress : callable, optional
        ``progress(fraction)``.

    Returns
    -------
    SimulateStageResult

    Raises
    ------
    FrfidError
        A bad option or scenario, an output that cannot be written, an input file in the
        wrong role, or a stage that had to make a missing file failed.

    Examples
    --------
    >>> sim = run_simulate(None, SimulateOptions(environments="impedance",
    ...                    plots=False))  # doctest: +SKIP
    >>> sim.metrics["impedance"]["max_position_error_m"]  # doctest: +SKIP
    """
    o = options
    say = message or (lambda text: None)
    envs = parse_environments(o.environments)
    if o.plant not in ("true", "fitted"):
        raise FrfidError(f"plant {o.plant}: expected true or fitted", parameter="plant")
    scen, out_path, pdir = check_simulate_request(
        o.scenario, envs, rate_hz=o.rate_hz, seed=o.seed, out=path, plot_dir=o.plot_dir,
        plots=o.plots, master_path=o.master_path, slave_path=o.slave_path,
    )
    # a cold kernel: its order-4 robot period compiles in a child meanwhile (the kernel's
    # compile below waits for it instead of compiling it too; frfid.precompile)
    part = _start_part() if o.use_numba else None
    try:
        return _run_simulate(o, envs, scen, out_path, pdir, say, progress)
    finally:
        if part is not None:
            part.stop()


def _start_part() -> Any:
    from frfid.precompile import start_part

    try:
        return start_part()
    except Exception:  # noqa: BLE001 - a helper process must never break the stage
        return None


def _run_simulate(o: SimulateOptions, envs: tuple, scen: Any, out_path: Path, pdir: Path,
                  say: Message, progress: Progress | None) -> SimulateStageResult:
    inputs = gather_inputs(
        o.master_path, o.slave_path, bandwidth_hz=o.bandwidth_hz, duration_s=o.duration_s,
        seed=o.seed, message=say, progress=sub_progress(progress, 0.0, 0.3),
    )
    say(
        f"{o.stage}: the {scen.name} scenario ({float(scen.duration_s):g} s) with the "
        f"{' and the '.join(envs)} environment{'s' if len(envs) > 1 else ''}"
        + (", in parallel" if len(envs) > 1 and o.use_numba else "")
    )
    if o.use_numba:
        notice = compile_notice("simulate")
        if notice:
            say(notice)
    t_sim = time.perf_counter()
    runs, metrics, wall = simulate_environments(
        inputs, scen, envs, plant=o.plant, rate_hz=o.rate_hz, seed=o.seed,
        window_s=o.window_s, use_numba=o.use_numba,
        progress=sub_progress(progress, 0.3, 0.9),
    )
    jit_s = max((r.diagnostics.get("jit_load_s", 0.0) for r in runs.values()), default=0.0)
    wall_all = time.perf_counter() - t_sim - jit_s
    settings = {
        "scenario": scen.name, "scenario_source": scen.source, "environments": list(envs),
        "plant": o.plant, "rate_hz": o.rate_hz, "seed": o.seed, "window_s": o.window_s,
        "use_numba": o.use_numba, "inputs": inputs.sources,
    }
    robot = f"{inputs.master.name}+{inputs.slave.name}"
    before = file_version(out_path) if out_path.exists() else None
    replaced = write_results(out_path, runs, scen.name, metrics, settings, robot=robot,
                             keep_unchanged=True)
    rewritten = before is None or file_version(out_path) != before
    if rewritten:
        say(f"{o.stage}: wrote {out_path}"
            + (" (replaced the previous results)" if replaced else ""))
    else:
        say(f"{o.stage}: kept {out_path} (the same results as the earlier run; file not "
            "rewritten)")
    files: dict[str, Any] = {"results": str(out_path), "plots": []}
    if o.plots:
        from frfid.simulate.plots import plot_results

        say(f"{o.stage}: drawing the figures -> {pdir}")
        files["plots"] = [str(p) for p in plot_results(runs, pdir, o.window_s)]
    sub_progress(progress, 0.0, 1.0)(1.0)
    duration = float(scen.duration_s)
    return SimulateStageResult(
        scenario=scen.name,
        duration_s=duration,
        environments=list(envs),
        settings=settings,
        inputs=inputs.sources,
        made=inputs.made,
        metrics=metrics,
        comparison=comparison_rows(metrics, load_report_results()),
        # the report's figures and the targets belong to the built-in scenario
        report_scenario=scen.source == "report.toml",
        integration=_integration(runs, envs),
        timing={
            env: {"wall_s": w, "realtime_ratio": duration / w if w > 0 else float("inf")}
            for env, w in wall.items()
        },
        timing_all={
            "wall_s": wall_all,
            "jit_load_s": jit_s,
            "simulated_s": duration * len(envs),
            "realtime_ratio": duration * len(envs) / wall_all if wall_all > 0 else float("inf"),
        },
        files=files,
        replaced=replaced,
        rewritten=rewritten,
        runs=runs,
    )


def _integration(runs: dict[str, Any], envs: Sequence[str]) -> dict[str, Any]:
    """The integrator's checks (engine diagnostics): energy-balance drift, J and as a
    fraction of the energy moved; constraint drift max |c|, |cdot| while the holonomic
    constraint holds (lambda > 0), m and m/s; the communication channel's settings and
    energy balance (``channel``: ``settings``, ``energy_j``, J)."""
    return {
        env: {
            key: dict(zip(("master", "slave"), runs[env].diagnostics[key], strict=True))
            for key in ("energy_drift_j", "energy_throughput_j", "energy_drift_relative",
                        "max_constraint_violation_m", "max_constraint_rate_m_s")
        } | {"energy_drift_ok": runs[env].diagnostics["energy_drift_ok"],
             "substeps": runs[env].diagnostics["substeps"],
             "integrator": runs[env].diagnostics["integrator"],
             "channel": {"settings": runs[env].diagnostics["channel"],
                         "energy_j": runs[env].diagnostics["channel_energy_j"]}}
        for env in envs
    }
