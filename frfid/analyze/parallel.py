"""The analyses' independent simulations on the sweep's executors (issue 16 item 5).

``frfid analyze delay`` and ``zwidth`` cut their work into tasks that share nothing but
a read-only context, and run them with :func:`frfid.sweep.execute.execute`: in this
process (``workers = 1``), on a local process pool or on a Dask cluster, exactly as
``frfid sweep`` does. A bisection is sequential, so it is one task; what runs in
parallel are the independent ones:

- delay: one task per environment's bisection of the plain architecture, one per
  (control, environment, round trip) of the passivity runs and the grid;
- zwidth: one task per (rate, joint) and, with more than one worker, per part of the
  damping grid (each B's bisection in K is independent of the others').

Every task computes what the serial loop computed, with the same inputs, in the same
order within the task, so the results do not depend on the number of workers or on
the order the tasks finish in (tests/test_analyze_parallel.py checks bit equality).

A failing task does not raise in the worker: it returns the error's message and
parameter, and :func:`run_tasks` raises the :class:`FrfidError` here, in the order the
tasks were given (the first failing task's error, as the serial loop would have).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from frfid.errors import FrfidError

__all__ = [
    "POOL_START_S",
    "DelayContext",
    "ZWidthContext",
    "delay_task",
    "delay_warm_up",
    "run_tasks",
    "zwidth_chunks",
    "zwidth_cost",
    "zwidth_task",
    "zwidth_warm_up",
]

_LOST = "nothing was written: run the analysis again"

#: Seconds a local pool of 2 takes before its first result: the forkserver imports
#: numpy, scipy, numba and python-control, each worker unpickles the inputs and loads
#: the numba kernel. Measured on the idle 2-core machine (16 Dec 2026, 22:56 UTC):
#: ``frfid analyze delay`` 34.3 s on 1 worker, 23.4 s on 2 (23.4 - 34.3 / 2 = 6.3 s);
#: zwidth, ~3 s of simulation, 13.3 s on 1 and 15.1 s on 2. A loaded machine takes
#: longer (~11 s at load 4, a no-op task) but its simulations too, in proportion.
POOL_START_S = 7.0


@dataclass
class DelayContext:
    """What every delay task shares (sent once to each worker)."""

    scenario: Any
    master: Any
    slave: Any
    models: Any
    environments: tuple[str, ...]


@dataclass
class ZWidthContext:
    """What every zwidth task shares: the joints' walls and the settings per rate."""

    walls: list[Any]
    settings: dict[float, Any]  # rate_hz -> ZWidthSettings


def _guarded(fn: Callable[[], Any]) -> tuple[str, Any]:
    """``("ok", value)`` or ``("error", (message, parameter))`` for a FrfidError."""
    try:
        return "ok", fn()
    except FrfidError as exc:
        return "error", (str(exc), exc.parameter)


def _timed(batch: Sequence[tuple[int, dict[str, Any]]],
           one: Callable[[dict[str, Any]], Any]) -> list[dict[str, Any]]:
    rows = []
    for task_id, task in batch:
        cpu0 = time.thread_time()
        status, value = _guarded(lambda task=task: one(task))
        rows.append({"task": task_id, "status": status, "value": value,
                     "cpu_s": time.thread_time() - cpu0})
    return rows


def delay_task(ctx: DelayContext, batch: Sequence[tuple[int, dict[str, Any]]]
               ) -> list[dict[str, Any]]:
    """Run delay tasks: ``{"kind": "bisect", "environment", "hi_s", "tol_s"}`` or
    ``{"kind": "run", "environment", "round_trip_s", "passivity", "traces"}``.

    Returns
    -------
    list of dict
        Per task: ``task`` (its id), ``status`` ("ok" or "error"), ``value`` (the
        bisection's ``(stable_s, unstable_s, runs)`` or the DelayRun; for an error
        ``(message, parameter)``) and ``cpu_s`` (this thread's CPU time, s).
    """
    from frfid.analyze.delay import delay_run, largest_stable_delay

    def one(t: dict[str, Any]) -> Any:
        if t["kind"] == "bisect":
            return largest_stable_delay(ctx.scenario, ctx.master, ctx.slave, ctx.models,
                                        t["environment"], hi_s=t["hi_s"], tol_s=t["tol_s"])
        return delay_run(ctx.scenario, ctx.master, ctx.slave, ctx.models, t["environment"],
                         t["round_trip_s"], t["passivity"], traces=t["traces"])

    return _timed(batch, one)


def delay_warm_up(ctx: DelayContext) -> float:
    """Load the simulator's numba kernel in this process (5 ms of each environment), s."""
    from frfid.simulate import run_scenario

    t0 = time.perf_counter()
    for env in ctx.environments:
        run_scenario(ctx.scenario, ctx.master, ctx.slave, ctx.models, env, duration_s=0.005)
    return time.perf_counter() - t0


def zwidth_task(ctx: ZWidthContext, batch: Sequence[tuple[int, dict[str, Any]]]
                ) -> list[dict[str, Any]]:
    """Run zwidth tasks ``{"rate_hz", "wall" (index into ctx.walls), "damping" (list)}``.

    Returns
    -------
    list of dict
        As :func:`delay_task`; ``value`` the (4, n) array of
        :func:`~frfid.analyze.zwidth.zwidth_brackets`.
    """
    from frfid.analyze.zwidth import zwidth_brackets

    def one(t: dict[str, Any]) -> Any:
        return zwidth_brackets(ctx.walls[t["wall"]], ctx.settings[t["rate_hz"]],
                               np.asarray(t["damping"], float))

    return _timed(batch, one)


def zwidth_warm_up(ctx: ZWidthContext) -> float:
    """Load the wall kernel in this process (a few samples of one wall), s."""
    from frfid.analyze.zwidth import wall_stable

    t0 = time.perf_counter()
    if ctx.walls:
        wall_stable(ctx.walls[0], np.array([1.0]), np.array([0.0]), 1000.0, duration_s=0.032)
    return time.perf_counter() - t0


def zwidth_chunks(n_damping: int, n_pairs: int, workers: int) -> int:
    """Parts to cut each (rate, joint)'s damping grid into: about 4 tasks per worker.

    One part (the serial loop's single vectorised bisection) with one worker.

    Examples
    --------
    >>> zwidth_chunks(9, 9, 1), zwidth_chunks(9, 3, 2), zwidth_chunks(2, 2, 8)
    (1, 3, 2)
    """
    if workers <= 1:
        return 1
    return max(1, min(n_damping, math.ceil(4 * workers / max(n_pairs, 1))))


def zwidth_cost(settings: Any, n_damping: int) -> float:
    """Plant substeps one bisection step of ``n_damping`` walls simulates (the relative
    cost of a zwidth task: at low rates the substeps, not the samples, set it).

    Examples
    --------
    >>> from frfid.analyze.zwidth import ZWidthSettings
    >>> [zwidth_cost(ZWidthSettings(rate_hz=r, duration_s=1.0), 1) for r in (250, 1000, 4000)]
    [2000.0, 2000.0, 4000.0]
    """
    substeps = max(1, math.ceil(1.0 / settings.rate_hz / settings.max_substep_s - 1e-9))
    return float(settings.duration_s * settings.rate_hz * substeps * n_damping)


def _auto(ctx: Any, tasks: Sequence[dict[str, Any]], weights: Sequence[float],
          workers: int, on_rows: Callable, job: dict[str, Any],
          message: Callable[[str], None] | None) -> tuple[dict[str, Any], list[int]]:
    """The default: time the cheapest task here, then run the others on ``workers``
    processes only if their estimated serial time exceeds what the pool saves it.

    With n workers the pool saves (1 - 1/n) of the serial time S and costs its start,
    :data:`POOL_START_S`: worth it when S > POOL_START_S n / (n - 1) (14 s for 2).

    Returns
    -------
    info : dict
        The executor's of the remaining tasks, plus ``probe_s`` and ``estimate_s``.
    order : list of int
        The task ids in the order they were handed over.
    """
    from frfid.sweep.execute import execute

    probe = min(range(len(tasks)), key=lambda i: weights[i])
    t0 = time.perf_counter()
    first = execute(ctx, [[(probe, tasks[probe])]], on_rows, workers=1, **job)
    probe_s = max(time.perf_counter() - t0 - first["warm_up_s"], 0.0)
    rest = [i for i in range(len(tasks)) if i != probe]
    estimate = probe_s / max(weights[probe], 1e-12) * sum(weights[i] for i in rest)
    n = workers if estimate > POOL_START_S * workers / (workers - 1) else 1
    if message is not None:
        message(f"the other {len(rest)} tasks: ~{estimate:.1f} s in this process (one took "
                f"{probe_s:.2f} s); {'starting ' + str(n) + ' workers' if n > 1 else 'no pool'}"
                f" (a pool takes ~{POOL_START_S:g} s to start; --workers N to choose)")
    info = execute(ctx, [[(i, tasks[i])] for i in rest], on_rows, workers=n, **job)
    return {**info, "probe_s": probe_s, "estimate_s": estimate}, [probe, *rest]


def run_tasks(ctx: Any, tasks: Sequence[dict[str, Any]], run: Callable, warm: Callable,
              weights: Sequence[float], *, workers: int | None = 1,
              scheduler: str | None = None,
              timeout_s: float = 10.0, progress: Callable[[float], None] | None = None,
              message: Callable[[str], None] | None = None) -> tuple[list[Any], dict]:
    """Run ``tasks`` (one batch each) on the sweep's executors; values in task order.

    Parameters
    ----------
    ctx : DelayContext or ZWidthContext
    tasks : sequence of dict
        In the order of submission (put the long ones early).
    run, warm : callable
        :func:`delay_task` / :func:`delay_warm_up` or the zwidth pair.
    weights : sequence of float
        Relative cost of each task (its share of the progress bar).
    workers : int or None
        Local processes (1: this process); None chooses by measurement: the cheapest
        task (by ``weights``) runs here first, and the others go to a pool of the CPUs
        available (at most one per task) only if their serial time, estimated from it,
        is long enough to pay for the pool's start (:func:`_auto`).
    scheduler : str, optional
        A Dask scheduler's address, ``tcp://host:port``.
    timeout_s : float
        How long to wait for the scheduler, s.
    progress, message : callable, optional

    Returns
    -------
    values : list
        Each task's value, in the order of ``tasks``.
    info : dict
        The executor's (``executor``, ``workers``, ``warm_up_s``), plus ``tasks``,
        ``wall_s`` and ``cpu_s`` (the tasks' CPU time summed, s).

    Raises
    ------
    FrfidError
        A task's error (the first in task order), or the executor's.
    """
    from frfid.sweep.execute import default_workers, execute

    rows: dict[int, dict[str, Any]] = {}
    total = float(sum(weights)) or 1.0
    done = [0.0]

    def on_rows(batch_rows: list[dict[str, Any]]) -> None:
        for row in batch_rows:
            rows[row["task"]] = row
            done[0] += weights[row["task"]]
        if progress is not None:
            progress(done[0] / total)

    t0 = time.perf_counter()
    job = {"message": message, "run": run, "warm": warm, "lost": _LOST}
    n_auto = 1 if workers is not None or scheduler else min(default_workers(), len(tasks))
    if n_auto > 1:
        info, _ = _auto(ctx, tasks, weights, n_auto, on_rows, job, message)
    else:
        info = execute(ctx, [[(i, t)] for i, t in enumerate(tasks)], on_rows,
                       workers=workers or 1, scheduler=scheduler, timeout_s=timeout_s,
                       **job)
    wall = time.perf_counter() - t0
    ordered = [rows[i] for i in range(len(tasks))]
    for row in ordered:
        if row["status"] == "error":
            text, parameter = row["value"]
            raise FrfidError(text, parameter=parameter)
    cpu = sum(r["cpu_s"] for r in ordered)
    if message is not None:
        message(f"{len(tasks)} tasks on {info['executor']} ({info['workers']} worker(s)): "
                f"{wall:.1f} s wall, {cpu:.1f} s CPU")
    return [r["value"] for r in ordered], {**info, "tasks": len(tasks), "wall_s": wall,
                                           "cpu_s": cpu}
