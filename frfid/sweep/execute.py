"""Running a sweep's batches: in this process, on a local process pool, or on Dask.

Three executors with one contract, :func:`execute`: the batches are submitted, every
finished batch's rows are handed to ``on_rows`` as soon as it finishes (in completion
order, not run order), and the context (:class:`~frfid.sweep.run.SweepContext`) is sent
to each worker once, where the numba kernel is loaded (compiled once per install) before
the first batch.

- ``workers == 1`` and no scheduler: this process, no pool (the 1-worker baseline);
- otherwise the standard library's :class:`concurrent.futures.ProcessPoolExecutor`
  with ``workers`` processes (forkserver start: a worker is forked from a clean server
  that imported frfid once, never from a process that holds threads);
- ``scheduler="tcp://host:port"``: a running Dask distributed scheduler
  (``pip install "frfid[cluster]"``) through :class:`distributed.Client`; the context is
  scattered to every worker (``broadcast=True``) and each task is one batch.

Nothing here is a scheduler of its own: queues, retries and placement are the pool's or
Dask's.

The task is the sweep's :func:`~frfid.sweep.run.run_batch` by default; ``run`` and ``warm``
make the same executors run any picklable, module-level ``run(ctx, batch) -> list`` with
its ``warm(ctx) -> seconds`` (``frfid analyze delay | zwidth`` do: :mod:`frfid.analyze.
parallel`).
"""

from __future__ import annotations

import multiprocessing
import os
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from contextlib import contextmanager
from typing import Any

from frfid.errors import FrfidError
from frfid.sweep.run import SweepContext, run_batch, warm_up

__all__ = ["Batch", "connect_scheduler", "default_workers", "execute", "make_batches"]

Batch = list[tuple[int, dict[str, Any]]]
OnRows = Callable[[list[dict[str, Any]]], None]
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")

_WORKER_CONTEXT: SweepContext | None = None
_WORKER_RUN: Callable[[Any, Batch], list] = run_batch
_SWEEP_LOST = "the runs finished so far are in the table: run the sweep again to resume"


def default_workers() -> int:
    """Processes of the local pool by default: the CPUs this process may use.

    Examples
    --------
    >>> default_workers() >= 1
    True
    """
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except AttributeError:  # not Linux
        return max(os.cpu_count() or 1, 1)


def make_batches(runs: Sequence[tuple[int, dict[str, Any]]], workers: int,
                 batch: int = 0) -> list[Batch]:
    """Cut the runs into batches (tasks) of ``batch`` runs.

    ``batch = 0`` chooses: about four batches per worker (so that a slow batch does not
    leave a worker idle at the end), at most 16 runs each (so results arrive every few
    seconds).

    Examples
    --------
    >>> [len(b) for b in make_batches([(i, {}) for i in range(10)], workers=2)]
    [2, 2, 2, 2, 2]
    """
    if not runs:
        return []
    size = batch or max(1, min(16, -(-len(runs) // (4 * max(workers, 1)))))
    return [list(runs[i:i + size]) for i in range(0, len(runs), size)]


def execute(
    ctx: SweepContext,
    batches: Sequence[Batch],
    on_rows: OnRows,
    *,
    workers: int = 1,
    scheduler: Any = None,
    timeout_s: float = 10.0,
    message: Callable[[str], None] | None = None,
    run: Callable[[Any, Batch], list] = run_batch,
    warm: Callable[[Any], float] = warm_up,
    lost: str = _SWEEP_LOST,
) -> dict[str, Any]:
    """Run every batch and hand each finished batch's rows to ``on_rows``.

    Parameters
    ----------
    ctx : SweepContext
    batches : sequence of Batch
    on_rows : callable
        Called in this process with each finished batch's rows.
    workers : int
        Processes of the local pool (1: this process).
    scheduler : str or distributed.Client, optional
        Address of a Dask scheduler (``tcp://host:port``), or a client of one
        (:func:`connect_scheduler`; closed here when done).
    timeout_s : float
        How long to wait for the scheduler to answer, s.
    message : callable, optional
    run : callable
        ``run(ctx, batch) -> list`` of rows, module-level (pickled by reference);
        default the sweep's :func:`~frfid.sweep.run.run_batch`.
    warm : callable
        ``warm(ctx) -> seconds``, once in each worker before its first batch (default
        the sweep's :func:`~frfid.sweep.run.warm_up`).
    lost : str
        What a worker's death leaves, for its error message.

    Returns
    -------
    dict
        ``executor`` ("serial", "process-pool" or "dask"), ``workers`` and ``warm_up_s``
        (the slowest worker's kernel load, s).

    Raises
    ------
    FrfidError
        The scheduler does not answer within ``timeout_s``, distributed is not
        installed, or a worker died (the rows received so far were handed over).
    """
    say = message or (lambda text: None)
    job = _Job(run, warm, lost)
    if scheduler:
        return _run_dask(ctx, batches, on_rows, scheduler, timeout_s, say, job)
    if workers <= 1:
        warm_s = warm(ctx)
        for batch in batches:  # in this process a row is handed over as soon as it is done
            for item in batch:
                on_rows(run(ctx, [item]))
        return {"executor": "serial", "workers": 1, "warm_up_s": warm_s}
    return _run_pool(ctx, batches, on_rows, workers, say, job)


class _Job:
    """The task pair of one :func:`execute` (picklable: module-level functions)."""

    def __init__(self, run: Callable[[Any, Batch], list], warm: Callable[[Any], float],
                 lost: str) -> None:
        self.run, self.warm, self.lost = run, warm, lost


# ------------------------------------------------------------------------ process pool


def _init_worker(ctx: SweepContext, job: _Job) -> None:
    global _WORKER_CONTEXT, _WORKER_RUN
    _WORKER_CONTEXT, _WORKER_RUN = ctx, job.run
    job.warm(ctx)


def _pool_batch(batch: Batch) -> list[dict[str, Any]]:
    assert _WORKER_CONTEXT is not None, "worker not initialised"
    return _WORKER_RUN(_WORKER_CONTEXT, batch)


@contextmanager
def _single_threaded_children() -> Iterator[None]:
    """Workers' BLAS single-threaded: the pool already uses every core."""
    saved = {k: os.environ.get(k) for k in _THREAD_VARS}
    os.environ.update({k: "1" for k in _THREAD_VARS})
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _run_pool(ctx: SweepContext, batches: Sequence[Batch], on_rows: OnRows, workers: int,
              say: Callable[[str], None], job: _Job) -> dict[str, Any]:
    from concurrent.futures.process import BrokenProcessPool

    mp = multiprocessing.get_context("forkserver")
    mp.set_forkserver_preload(sorted({"frfid.sweep.run", "frfid.simulate.engine",
                                      job.run.__module__}))
    say(f"starting {workers} worker processes (each loads the simulator kernel once)")
    with _single_threaded_children():
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp,
                                   initializer=_init_worker, initargs=(ctx, job))
    try:
        pending = {pool.submit(_pool_batch, batch) for batch in batches}
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                try:
                    rows = fut.result()
                except BrokenProcessPool as exc:
                    raise FrfidError(f"a worker process died ({exc}); {job.lost}") from None
                on_rows(rows)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    return {"executor": "process-pool", "workers": workers, "warm_up_s": None}


# --------------------------------------------------------------------------------- dask


def _connect(client_class: Any, address: str, timeout_s: float) -> Any:
    """A :class:`distributed.Client` of ``address``, or FrfidError after ``timeout_s``.

    The client is made in a helper thread: ``Client(timeout=...)`` bounds the TCP
    connect, but a peer that accepts the connection and never answers the handshake
    (a wrong service on that port, a stalled scheduler) would hold it forever
    (distributed 2026.11); the thread is left behind, as a daemon, in that case.
    """
    box: dict[str, Any] = {}

    def connect() -> None:
        try:
            box["client"] = client_class(address, timeout=timeout_s, set_as_default=False)
        except BaseException as exc:  # noqa: BLE001 - handed to the caller below
            box["error"] = exc

    thread = threading.Thread(target=connect, name="frfid-dask-connect", daemon=True)
    thread.start()
    thread.join(timeout_s + 2.0)
    if "client" in box:
        return box["client"]
    exc = box.get("error")
    detail = f" ({' '.join(str(exc).split())})" if exc is not None else " (no handshake)"
    raise FrfidError(f"scheduler {address}: no Dask scheduler answered within "
                     f"{timeout_s:g} s{detail}", parameter="scheduler")


def connect_scheduler(address: str, timeout_s: float = 10.0) -> Any:
    """A :class:`distributed.Client` of the scheduler at ``address``.

    Raises
    ------
    FrfidError
        distributed is not installed, or no scheduler answered within ``timeout_s``.
    """
    try:
        from distributed import Client
    except ImportError:
        raise FrfidError(f"scheduler {address}: needs Dask's distributed package: pip "
                         "install \"frfid[cluster]\"", parameter="scheduler") from None
    return _connect(Client, address, timeout_s)


def _run_dask(ctx: SweepContext, batches: Sequence[Batch], on_rows: OnRows, scheduler: Any,
              timeout_s: float, say: Callable[[str], None], job: _Job) -> dict[str, Any]:
    if isinstance(scheduler, str):
        say(f"connecting to the Dask scheduler at {scheduler} (timeout {timeout_s:g} s)")
        client = connect_scheduler(scheduler, timeout_s)
    else:
        client = scheduler
    address = client.scheduler.address
    try:
        with client.as_current():
            return _dask_batches(client, ctx, batches, on_rows, address, timeout_s, say, job)
    except TimeoutError as exc:
        raise FrfidError(f"scheduler {address}: no worker joined within {timeout_s:g} s "
                         f"({exc})", parameter="scheduler") from None
    finally:
        client.close()


def _dask_batches(client: Any, ctx: SweepContext, batches: Sequence[Batch], on_rows: OnRows,
                  address: str, timeout_s: float, say: Callable[[str], None],
                  job: _Job) -> dict[str, Any]:
    from distributed import as_completed

    n = len(client.scheduler_info(n_workers=-1).get("workers", {}))
    if n == 0:
        say("the scheduler has no workers yet: waiting for one")
        client.wait_for_workers(1, timeout=timeout_s)
    n = len(client.scheduler_info(n_workers=-1).get("workers", {}))
    say(f"{n} Dask worker(s): sending the inputs and loading the simulator kernel")
    warm = client.run(job.warm, ctx)
    remote = client.scatter(ctx, broadcast=True)
    futures = [client.submit(job.run, remote, batch, pure=False) for batch in batches]
    for fut in as_completed(futures):
        try:
            rows = fut.result()
        except Exception as exc:  # noqa: BLE001 - a task Dask gave up on
            raise FrfidError(f"scheduler {address}: a task failed on a worker "
                             f"({type(exc).__name__}: {exc}); {job.lost}",
                             parameter="scheduler") from None
        on_rows(rows)
        fut.release()
    return {"executor": "dask", "workers": n,
            "warm_up_s": max(warm.values()) if warm else None}
