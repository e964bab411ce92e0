"""One sweep run, end to end: families applied, margins on the sampled plant, simulation.

:class:`SweepContext` holds what every run shares (robots, the nominal fits and their
covariance, the measured FRF for notch design, the scenario, the simulation settings);
it is built once (:func:`prepare_context`) and sent to each worker once. :func:`run_one`
evaluates one point of the parameter space and returns its table row; it never raises
for a run that fails (the row says why). :func:`run_batch` is what a worker task runs.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import math
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from frfid import defaults
from frfid.errors import FrfidError
from frfid.sweep.families import FAMILIES, RunError, RunState

__all__ = [
    "METRIC_COLUMNS",
    "SweepContext",
    "prepare_context",
    "run_batch",
    "run_one",
    "warm_up",
]

# scenario metrics recorded per environment: column suffix -> how to read it from
# compute_metrics' dict and the run's diagnostics
METRIC_COLUMNS: dict[str, Callable[[dict[str, Any], dict[str, Any]], Any]] = {
    "max_position_error_m": lambda m, d: m["max_position_error_m"],
    "max_position_error_outside_m": lambda m, d: m["max_position_error_outside_m"],
    "rms_position_error_m": lambda m, d: m["errors"]["e_pos"]["rms"],
    "max_orientation_error_rad": lambda m, d: m["max_orientation_error_rad"],
    "max_force_error_n": lambda m, d: m["max_force_error_n"],
    "max_force_error_outside_n": lambda m, d: m["max_force_error_outside_n"],
    "rms_force_error_n": lambda m, d: m["errors"]["e_F"]["rms"],
    "slave_penetration_m": lambda m, d: m["penetration_m"]["slave"],
    "energy_drift_ok": lambda m, d: bool(d["energy_drift_ok"]),
    # the channel's energy balance (docs/SIMULATE.md): > 0 generated (active), J
    "channel_generated_j": lambda m, d: d["channel_energy_j"]["generated"],
    "channel_dissipated_j": lambda m, d: (d["channel_energy_j"]["master_dissipated"]
                                          + d["channel_energy_j"]["slave_dissipated"]),
}


@dataclass
class SweepContext:
    """Everything the runs of one sweep share (picklable; sent once to each worker).

    Attributes
    ----------
    seed : int
        The sweep's seed (plant draws).
    master, slave : Robot
    master_fit : list of (num, den)
        The master's fitted joint models (internal model control; plant when fitted).
    nominal : list of JointPlant
        The slave's nominal fit per joint (``model``) with its measured FRF lines.
    plant_mean, plant_cov : list of ndarray
        Per slave joint (K rad/(N m s), tau s) and their covariance from the fit.
    scenario : Scenario
    environments : tuple of str
    plant : {"fitted", "true"}
    rate_hz : float
        Control rate, Hz.
    sim_seed : int
        Seed of the simulator's sensor noise (the same in every run).
    duration_s : float or None
        Simulated time per environment, s (None: the whole scenario).
    window_s : float
        Half-width of the metrics' touch/release windows, s.
    tuned_bandwidth_hz : float
        Default crossover of the design family, Hz.
    sources : dict
        Where the inputs came from.
    """

    seed: int
    master: Any
    slave: Any
    master_fit: list[tuple[np.ndarray, np.ndarray]]
    nominal: list[Any]
    plant_mean: list[np.ndarray]
    plant_cov: list[np.ndarray]
    scenario: Any
    environments: tuple[str, ...]
    plant: str
    rate_hz: float
    sim_seed: int
    duration_s: float | None
    window_s: float
    tuned_bandwidth_hz: float
    sources: dict[str, str] = field(default_factory=dict)
    _designs: dict[tuple, Any] = field(default_factory=dict, repr=False)

    def nominal_models(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """The slave's nominal K/(s(tau s+1)) per joint as (num, den), s in rad/s."""
        return [(np.array([m[0]]), np.array([m[1], 1.0, 0.0])) for m in self.plant_mean]

    @property
    def n_joints(self) -> int:
        """Joints of the slave."""
        return len(self.nominal)

    def digest(self) -> str:
        """A hash of the numeric inputs (fits, covariance, FRF lines, robots, scenario).

        A table resumed against other inputs (a re-measured robot) would mix two
        sweeps; the digest in the table's metadata catches it.
        """
        h = hashlib.sha256()
        for arr in (*self.plant_mean, *self.plant_cov, *(np.r_[n, d] for n, d in
                                                          self.master_fit)):
            h.update(np.ascontiguousarray(arr, dtype=float).tobytes())
        for p in self.nominal:
            if p.frf is not None:
                h.update(np.ascontiguousarray(p.frf).tobytes())
        h.update(self.master.source_text.encode())
        h.update(self.slave.source_text.encode())
        h.update(self.scenario.source_text.encode())
        return h.hexdigest()[:16]

    def predesign(self, values: Sequence[dict[str, Any]], limit: int = 64) -> int:
        """Design every distinct controller set of these runs here, once (cached).

        The designs then travel to the workers with the context, instead of each worker
        designing them again; a sweep with more than ``limit`` distinct designs (e.g.
        random bandwidths) leaves them to the workers. Returns how many were designed.
        """
        keys = set()
        for v in values:
            full = _defaults(v)
            bw = full["design.bandwidth_hz"]
            keys.add((float(self.tuned_bandwidth_hz if bw is None else bw),
                      float(full["design.phase_margin_deg"]), bool(full["design.notch"])))
        if len(keys) > limit:
            return 0
        for key in sorted(keys):
            with contextlib.suppress(RunError):
                self.controllers(*key)
        return len(keys)

    def controllers(self, bandwidth_hz: float, phase_margin_deg: float, notch: bool) -> list:
        """The slave's controllers C(s) designed on the nominal fit (cached per worker).

        The design is :func:`frfid.tune.tune_joint` on the model, as ``frfid tune``
        (``--notch auto`` when ``notch``). The cache travels with the context: designs
        made before it is sent (:meth:`predesign`) are not made again by the workers.

        Raises
        ------
        RunError
            ``design_failed`` with the tune stage's reason.
        """
        key = (bandwidth_hz, phase_margin_deg, notch)
        if key not in self._designs:
            self._designs[key] = _design(self.nominal, bandwidth_hz, phase_margin_deg, notch,
                                         self.rate_hz)
        design = self._designs[key]
        if isinstance(design, RunError):
            raise design
        return design


def _design(nominal, bandwidth_hz, phase_margin_deg, notch, rate_hz) -> list | RunError:
    from frfid.tune import DesignSpec, tune_joint

    try:
        spec = DesignSpec(bandwidth_hz, phase_margin_deg)
        out = []
        for plant in nominal:
            r = tune_joint(plant, spec, notch="auto" if notch else "none", rate_hz=rate_hz)
            if not r.ok:
                return RunError("design_failed", f"{plant.name}: " + "; ".join(r.problems))
            out.append(r.controller)
        return out
    except FrfidError as exc:
        return RunError("design_failed", str(exc))


def prepare_context(spec: Any, message: Callable[[str], None] | None = None) -> SweepContext:
    """Read (or make, as ``frfid simulate`` does: :func:`frfid.workflow.simulate.gather_inputs`)
    the inputs of a sweep.

    The master's fits come from its ``/fit``; the slave's joint models are fitted again
    from its ``/frf`` with ``frfid fit``'s defaults (the ``/fit`` group keeps standard
    errors, the draws need the full covariance of K and tau).

    Parameters
    ----------
    spec : SweepSpec
    message : callable, optional
        Announces files made first.

    Raises
    ------
    FrfidError
        Unreadable inputs, a slave whose fit is not the joint model K/(s(tau s+1)).
    """
    from frfid.fit import fit_file
    from frfid.simulate import load_scenario
    from frfid.simulate.inputs import check_input_roles, read_stored_inputs
    from frfid.tune.store import read_joint_plants, tuned_bandwidth_hz
    from frfid.workflow.simulate import gather_inputs

    scenario = load_scenario(spec.scenario)
    if _complete(spec.master, ("fit",)) and _complete(spec.slave, ("fit", "tune")):
        check_input_roles(spec.master, spec.slave)
        inputs = read_stored_inputs(spec.master, spec.slave)
    else:  # make what is missing first, as frfid simulate does
        inputs = gather_inputs(spec.master, spec.slave, seed=spec.sim_seed, message=message)
    fits = fit_file(spec.slave).results
    plants = read_joint_plants(spec.slave)
    means, covs = [], []
    for res, plant in zip(fits, plants, strict=True):
        if not res.structure.is_joint_model:
            raise FrfidError(f"{spec.slave}: {res.name}: expected the joint model "
                             "K/(s(tau s+1)) for plant draws")
        import control

        means.append(np.array([res.value("K"), res.value("tau")]))
        covs.append(np.asarray(res.covariance, dtype=float)[:2, :2])
        plant.model = control.tf(res.num, res.den)
    bw = tuned_bandwidth_hz(spec.slave)
    return SweepContext(
        seed=spec.seed, master=inputs.master, slave=inputs.slave,
        master_fit=inputs.models.master_fit, nominal=plants, plant_mean=means,
        plant_cov=covs, scenario=scenario, environments=spec.environments, plant=spec.plant,
        rate_hz=spec.rate_hz, sim_seed=spec.sim_seed, duration_s=spec.duration_s,
        window_s=spec.window_s,
        tuned_bandwidth_hz=defaults.BANDWIDTH_HZ if bw is None else bw,
        sources={"master_fit": f"{spec.master}:/fit",
                 "slave_fit": f"{spec.slave}:/frf (fitted again for the covariance)"},
    )


def _complete(path: Path, groups: tuple[str, ...]) -> bool:
    """The file exists and holds every group (one cheap look, no validation)."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            return all(g in f for g in groups)
    except OSError:
        return False  # missing or not HDF5: gather_inputs says what is wrong


def _defaults(values: dict[str, Any]) -> dict[str, Any]:
    out = {f"{f.name}.{p.name}": p.default for f in FAMILIES for p in f.params}
    out.update(values)
    return out


def _margins(ctx: SweepContext, state: RunState) -> dict[str, Any]:
    import control

    from frfid.tune.margins import margins_from_model, model_grid

    row: dict[str, Any] = {}
    pms, gms, peaks, stable = [], [], [], True
    for j, ((num, den), c) in enumerate(zip(state.plant_models, state.controllers,
                                            strict=True)):
        loop = control.tf(num, den) * c
        w = model_grid(loop)
        m = margins_from_model(loop, w[w <= np.pi * ctx.rate_hz])
        gm = math.inf if m.gain_margin_upper_db is None else m.gain_margin_upper_db
        pm = math.nan if m.phase_margin_deg is None else m.phase_margin_deg
        k = f"joint{j + 1}"
        row[f"{k}.crossover_hz"] = math.nan if m.crossover_hz is None else m.crossover_hz
        row[f"{k}.phase_margin_deg"] = pm
        row[f"{k}.gain_margin_db"] = gm
        row[f"{k}.peak_sensitivity_db"] = m.peak_sensitivity_db
        row[f"{k}.stable"] = bool(m.stable)
        pms.append(pm)
        gms.append(gm)
        peaks.append(m.peak_sensitivity_db)
        stable &= bool(m.stable)
    row["min_phase_margin_deg"] = float(np.min(pms))
    row["min_gain_margin_db"] = float(np.min(gms))
    row["max_peak_sensitivity_db"] = float(np.max(peaks))
    row["loop_stable"] = stable
    return row


def _slave_robot(ctx: SweepContext, state: RunState) -> Any:
    """The slave simulated: with the true plant, its joints scaled by the draw."""
    if ctx.plant != "true":
        return ctx.slave
    joints = []
    for joint, (num, den), mean in zip(ctx.slave.joints, state.plant_models, ctx.plant_mean,
                                       strict=True):
        joints.append(dataclasses.replace(joint, gain=joint.gain * float(num[0]) / mean[0],
                                          tau_s=joint.tau_s * float(den[0]) / mean[1]))
    return dataclasses.replace(ctx.slave, joints=tuple(joints))


def _simulate(ctx: SweepContext, state: RunState) -> dict[str, Any]:
    from frfid.simulate import Models, run_scenario
    from frfid.simulate.metrics import compute_metrics

    models = Models(
        master_fit=ctx.master_fit, slave_fit=state.plant_models,
        slave_controllers=[(np.asarray(c.num[0][0], float), np.asarray(c.den[0][0], float))
                           for c in state.controllers],
        source="frfid sweep",
    )
    slave = _slave_robot(ctx, state)
    scen = state.scenario
    row: dict[str, Any] = {}
    for env in ctx.environments:
        res = run_scenario(scen, ctx.master, slave, models, env, plant=ctx.plant,
                           rate_hz=ctx.rate_hz, seed=ctx.sim_seed, duration_s=ctx.duration_s,
                           **state.sim_kwargs)
        metrics = compute_metrics(
            res, surface_y_m=scen.surface_y_m, window_s=ctx.window_s,
            boundary_layer_m=scen.holonomic.boundary_layer_m if env == "holonomic" else None,
        )
        for name, read in METRIC_COLUMNS.items():
            row[f"{env}.{name}"] = read(metrics, res.diagnostics)
    return row


def run_one(ctx: SweepContext, run_id: int, values: dict[str, Any]) -> dict[str, Any]:
    """Evaluate one run; never raises for the run's own failure.

    Parameters
    ----------
    ctx : SweepContext
    run_id : int
    values : dict
        ``{"family.parameter": value}`` of the varied parameters.

    Returns
    -------
    dict
        The table row: ``run_id``, ``status`` (``ok``, ``unstable`` (a closed loop on
        the sampled plant is unstable; simulated anyway), ``diverged``,
        ``design_failed``, ``failed``, ``error``), ``reason`` (one line, "" when ok),
        ``stable`` (every loop stable and no simulation diverged), the parameters, the
        sampled plant, the margins and the scenario metrics (missing after a failure),
        ``wall_s`` and ``cpu_s`` (the run's wall and CPU time in its worker thread, s).
    """
    t0, cpu0 = time.perf_counter(), time.thread_time()
    row: dict[str, Any] = {"run_id": run_id, "status": "ok", "reason": "", **values}
    state = RunState(ctx, _defaults(values), ctx.nominal_models(), ctx.scenario)
    try:
        for family in FAMILIES:
            family.apply(state, state.family_values(family.name))
        row.update(state.outputs)
        row.update(_margins(ctx, state))
        if not row["loop_stable"]:
            row["status"] = "unstable"
            unstable = [f"joint{j + 1}" for j in range(ctx.n_joints)
                        if not row[f"joint{j + 1}.stable"]]
            row["reason"] = "closed loop unstable on the sampled plant: " + ", ".join(unstable)
        row.update(_simulate(ctx, state))
    except RunError as exc:
        row.update(state.outputs)
        row["status"], row["reason"] = exc.status, str(exc)
    except FrfidError as exc:
        row.update(state.outputs)
        row["status"] = "diverged" if "diverged" in str(exc) else "failed"
        row["reason"] = str(exc)
    except Exception as exc:  # noqa: BLE001 - one bad run never stops the sweep
        row.update(state.outputs)
        where = traceback.extract_tb(exc.__traceback__)[-1]
        row["status"] = "error"
        row["reason"] = " ".join(f"{type(exc).__name__}: {exc} (at {Path(where.filename).name}"
                                 f":{where.lineno})".split())
    row["stable"] = bool(row.get("loop_stable", False)) and row["status"] in ("ok",)
    row["wall_s"] = time.perf_counter() - t0
    row["cpu_s"] = time.thread_time() - cpu0
    return row


def run_batch(ctx: SweepContext, batch: Sequence[tuple[int, dict[str, Any]]]) -> list[dict]:
    """Run a batch of ``(run_id, values)`` in this process; one row per run."""
    return [run_one(ctx, run_id, values) for run_id, values in batch]


def warm_up(ctx: SweepContext) -> float:
    """Load (or compile, once per install) the simulator's numba kernel in this process.

    A few milliseconds of the scenario with the nominal models, so that the first real
    run of a worker is not charged the kernel's load. Returns the wall time, s.
    """
    from frfid.simulate import models_from_robots, run_scenario

    t0 = time.perf_counter()
    models = models_from_robots(ctx.master, ctx.slave)
    models.master_fit = ctx.master_fit
    for env in ctx.environments:
        run_scenario(ctx.scenario, ctx.master, ctx.slave, models, env, plant=ctx.plant,
                     rate_hz=ctx.rate_hz, seed=ctx.sim_seed, duration_s=0.005)
    return time.perf_counter() - t0
