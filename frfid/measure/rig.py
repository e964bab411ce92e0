"""The simulated rig: closed-loop noise-injection experiments on a robot's "true" joints.

Experiment k excites joint ``excited[k]``: an excitation d (N m) is added to that joint's
controller output while every joint runs in closed loop about the set point 0 with its
measurement controller. Per sample n (period T = 1/fs), in this order:

1. measured angle ``y_m[n] = q round(y[n] / q) + e[n]``: the plant angle quantised by the
   encoder (step q = 2 pi / counts) plus white sensor noise e (std ``noise_std_rad``);
   the controller and the recording both see y_m;
2. controller (Tustin discretisation of the continuous C_i(s) of the robot file, with
   direct feed-through): ``c[n] = C_i(z) (0 - y_m)``;
3. plant input ``u[n] = clip(c[n] + d[n] (excited joint only), +-saturation_nm)``; u is
   recorded as the saturated value the plant receives. Sign convention: ``u = d - C y``;
4. joint torques ``w = M u - coulomb_nm tanh(v / friction_velocity_rad_s)``
   (:func:`frfid.physics.joint_torque`, shared with the simulator), M the input
   coupling of the robot file, v the joint velocity at the sample (``C A x``; exact since
   every joint model has relative degree >= 2);
5. plant state update with w held over the sample (zero-order hold): the linear part
   ``robot.joints[i].linear_tf()`` discretised exactly (``scipy.signal.cont2discrete``,
   ``"zoh"``), one block per joint.

With the imperfections switched off (``imperfections=False``: no friction, no saturation,
no quantisation, no sensor noise) the loop is linear and the sampled plant from u[n] to
y[n] is exactly :func:`sampled_true_frf` (the ZOH equivalent of ``robot.true_frf``; it
differs from the continuous FRF by the hold's half-sample delay, about 9 degrees at
200 Hz at 4 kHz).

The sample loop is a plain-Python function over numpy arrays, compiled with numba
(:func:`frfid.jitcache.compiled`); ``use_numba=False`` or the environment variable
``FRFID_NO_NUMBA=1`` runs the same function in the interpreter (same numbers, 100-200x
slower). Written by hand because no library simulates a sampled nonlinear MIMO loop
at this speed (``scipy.signal.dlsim`` and ``control.forced_response`` are linear only).
"""

from __future__ import annotations

import math
import os
import queue
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_EXCEPTION, ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from frfid.errors import FrfidError
from frfid.jitcache import compiled, numba_enabled
from frfid.measure.estimate import MultisineInfo
from frfid.measure.excitation import ExcitationSpec, make_excitation, period_samples
from frfid.measure.lti import cont2discrete, tf2ss
from frfid.physics import joint_torque as _joint_torque
from frfid.robots import Robot

__all__ = [
    "Experiments",
    "controller_frf",
    "discrete_controllers",
    "rig_threads",
    "sampled_true_frf",
    "simulate_rig",
    "simulate_rig_streamed",
]

# samples per chunk of a streamed rig run (33 s at 4 kHz): small enough that the sink works
# on one chunk while the rig computes the next within an experiment (a 100 s record is 4
# chunks; with 2**19 it was one, and the last experiment's Welch sums and writes all waited
# for its whole run), large enough that the per-chunk costs stay small (issue 15 item 4)
STREAM_CHUNK_SAMPLES = 2**17


@dataclass
class Experiments:
    """The recorded signals of one experiment per excited joint.

    Attributes
    ----------
    fs_hz : float
        Sample rate, Hz.
    t : ndarray, shape (N,)
        Time of each sample, s (``arange(N) / fs``).
    d : ndarray, shape (n_exp, N)
        Injected excitation, N m.
    u : ndarray, shape (n_exp, N, n)
        Plant input of every joint (after saturation), N m.
    y : ndarray, shape (n_exp, N, n)
        Measured angle of every joint (quantised, with sensor noise), rad.
    excited : tuple of int
        0-based joint excited in each experiment.
    excitation : ExcitationSpec
        The excitation settings.
    rms_nm : tuple of float
        RMS of d actually used in each experiment, N m.
    lines_hz : ndarray, shape (L,), or None
        Multisine: excited lines in Hz (the same in every experiment); noise: None.
    period_samples : int or None
        Multisine: period in samples; N is a whole number of periods.
    bins : ndarray of int, shape (L,), or None
        Multisine: excited DFT bins of one period.
    controllers : list of (ndarray, ndarray)
        The discrete measurement controllers that ran, ``(num, den)`` in descending powers
        of z (Tustin at fs), one per joint.
    seed : int or None
    imperfections : bool
        Whether friction, saturation, quantisation and sensor noise were simulated.
    """

    fs_hz: float
    t: np.ndarray
    d: np.ndarray
    u: np.ndarray
    y: np.ndarray
    excited: tuple[int, ...]
    excitation: ExcitationSpec
    rms_nm: tuple[float, ...] = ()
    lines_hz: np.ndarray | None = None
    period_samples: int | None = None
    bins: np.ndarray | None = None
    controllers: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    seed: int | None = None
    imperfections: bool = True
    length: int | None = None  # record length when the samples were streamed, not kept

    @property
    def n_samples(self) -> int:
        """Samples per experiment N."""
        return self.d.shape[1] if self.length is None else self.length

    @property
    def duration_s(self) -> float:
        """Record length N / fs, s."""
        return self.n_samples / self.fs_hz

    def multisine_info(self) -> MultisineInfo | None:
        """The estimator's multisine description, or None for noise excitation."""
        if self.period_samples is None or self.bins is None:
            return None
        return MultisineInfo(self.period_samples, self.bins, self.excitation.transient_periods)


def discrete_controllers(robot: Robot, fs_hz: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """The measurement controllers as they run on the rig: Tustin at ``fs_hz``.

    Returns
    -------
    list of (num, den)
        Per joint, coefficients in descending powers of z, ``den[0] == 1``; the controller
        maps the angle error (rad) to torque (N m).

    Examples
    --------
    >>> from frfid.robots import load_robot
    >>> num, den = discrete_controllers(load_robot("slave"), 4000.0)[0]
    >>> num.shape, den.shape
    ((2,), (2,))
    """
    _check_fs(fs_hz)
    out = []
    for joint in robot.joints:
        numd, dend, _ = cont2discrete(
            (list(joint.controller_num), list(joint.controller_den)), 1.0 / fs_hz, "bilinear"
        )
        numd, dend = np.atleast_1d(np.squeeze(numd)), np.atleast_1d(np.squeeze(dend))
        out.append((numd / dend[0], dend / dend[0]))
    return out


def controller_frf(
    robot: Robot, fs_hz: float | None = None
) -> Callable[[np.ndarray], np.ndarray]:
    """A ``freq_hz -> C (n, F)`` function for :func:`~frfid.measure.estimate.estimate_frf`.

    Parameters
    ----------
    robot : Robot
    fs_hz : float, optional
        Given: the discrete (Tustin) controllers that ran, evaluated at
        ``z = exp(j 2 pi f / fs)`` -- use this for route 1 on rig data. None: the
        continuous C_i(j 2 pi f).

    Examples
    --------
    >>> from frfid.robots import load_robot
    >>> c = controller_frf(load_robot("slave"), 4000.0)
    >>> c(np.array([1.0, 10.0])).shape
    (3, 2)
    """
    if fs_hz is None:
        return robot.controller_frf
    ctrls = discrete_controllers(robot, fs_hz)

    def frf(freq_hz: np.ndarray) -> np.ndarray:
        z = np.exp(2j * np.pi * np.asarray(freq_hz, dtype=float) / fs_hz)
        return np.array([np.polyval(n, z) / np.polyval(d, z) for n, d in ctrls])

    return frf


def sampled_true_frf(robot: Robot, freq_hz: np.ndarray, fs_hz: float) -> np.ndarray:
    """The exact FRF of the sampled linear rig, u[n] -> y[n] (ZOH equivalent plant).

    Parameters
    ----------
    robot : Robot
    freq_hz : array_like, shape (F,)
        Frequencies in Hz (below fs/2).
    fs_hz : float
        Sample rate, Hz.

    Returns
    -------
    ndarray, shape (n, n, F), complex
        ``diag(H_i,zoh(exp(j 2 pi f / fs))) @ M``, rad per N m.

    Examples
    --------
    >>> from frfid.robots import load_robot
    >>> robot = load_robot("slave")
    >>> Hd = sampled_true_frf(robot, [1.0], 4000.0)
    >>> bool(abs(Hd[0, 0, 0] / robot.true_frf([1.0])[0, 0, 0] - 1) < 1e-3)
    True
    """
    _check_fs(fs_hz)
    f = np.atleast_1d(np.asarray(freq_hz, dtype=float))
    z = np.exp(2j * np.pi * f / fs_hz)
    diag = []
    for joint in robot.joints:
        num, den = joint.linear_num_den()
        numd, dend, _ = cont2discrete((num, den), 1.0 / fs_hz, "zoh")
        diag.append(np.polyval(np.squeeze(numd), z) / np.polyval(np.squeeze(dend), z))
    return np.array(diag)[:, None, :] * robot.coupling[:, :, None]


def simulate_rig(
    robot: Robot,
    spec: ExcitationSpec,
    fs_hz: float = 4000.0,
    duration_s: float = 100.0,
    seed: int | None = 0,
    progress: Callable[[float], None] | None = None,
    use_numba: bool = True,
    *,
    excited: Sequence[int] | None = None,
    imperfections: bool = True,
) -> Experiments:
    """Run the closed-loop experiments on the simulated rig (one per excited joint).

    Parameters
    ----------
    robot : Robot
        Joint dynamics, coupling, imperfections and measurement controllers.
    spec : ExcitationSpec
        Excitation; ``spec.rms_nm = None`` uses each excited joint's ``excitation_rms_nm``.
    fs_hz : float
        Sample (and control) rate, Hz.
    duration_s : float
        Record length per experiment, s. For a multisine it is rounded down to a whole
        number of periods, which must be at least ``transient_periods + 2``.
    seed : int or None
        Seed of :func:`numpy.random.default_rng`; experiment k draws its excitation, then
        its sensor noise, from the k-th ``SeedSequence(seed).spawn`` child.
    progress : callable, optional
        ``progress(fraction)`` after each experiment (each chunk when streamed),
        fraction in (0, 1].
    use_numba : bool
        Use the compiled kernel (also disabled by ``FRFID_NO_NUMBA=1``).
    excited : sequence of int, optional
        0-based joints to excite, one experiment each; default all joints in order.
    imperfections : bool
        Simulate friction, saturation, encoder quantisation and sensor noise (default).
        False gives the linear loop (for checking the estimator against exact values).

    Returns
    -------
    Experiments

    Examples
    --------
    >>> from frfid.robots import load_robot
    >>> from frfid.measure.excitation import ExcitationSpec
    >>> exp = simulate_rig(load_robot("slave"), ExcitationSpec(), fs_hz=1000.0, duration_s=2.0)
    >>> exp.u.shape
    (3, 2000, 3)
    """
    _check_fs(fs_hz)
    n = robot.n_joints
    exc, n_samples, per = _check_run(robot, spec, fs_hz, duration_s, excited)
    d = np.empty((len(exc), n_samples))
    u = np.empty((len(exc), n_samples, n))
    y = np.empty((len(exc), n_samples, n))

    def keep(k: int, start: int, dk: np.ndarray, uk: np.ndarray, yk: np.ndarray) -> None:
        d[k, start : start + dk.shape[0]] = dk  # u and y were written in place

    exp = _run(robot, spec, fs_hz, n_samples, per, seed, exc, imperfections, keep,
               n_samples, progress, use_numba, out=(u, y))
    exp.d, exp.u, exp.y = d, u, y
    exp.t = np.arange(n_samples) / fs_hz
    return exp


def simulate_rig_streamed(
    robot: Robot,
    spec: ExcitationSpec,
    fs_hz: float = 4000.0,
    duration_s: float = 100.0,
    seed: int | None = 0,
    *,
    sink: Callable[[int, int, np.ndarray, np.ndarray, np.ndarray], None],
    chunk_samples: int = STREAM_CHUNK_SAMPLES,
    progress: Callable[[float], None] | None = None,
    use_numba: bool = True,
    excited: Sequence[int] | None = None,
    imperfections: bool = True,
    prepare: Sequence[Callable[[], Any]] = (),
) -> Experiments:
    """:func:`simulate_rig`, delivering the record chunk by chunk instead of keeping it.

    ``sink(k, start, d, u, y)`` receives experiment k's samples ``start .. start + L``
    (``d`` (L,), ``u`` and ``y`` (L, n); the buffers are reused after the call returns);
    the rig's state (plant, controllers, random streams) carries over from chunk to chunk,
    so the samples equal :func:`simulate_rig`'s. The experiments run in
    :func:`rig_threads` worker threads, a chunk ahead, and ``sink`` is called from the
    calling thread (:func:`_pipelined`), in order of ``start`` for each experiment (chunks
    of different experiments in the order they are ready); ``FRFID_RIG_PIPELINE=0`` calls
    it from the experiment threads instead (concurrently for different experiments, one
    after the other with one thread). Memory: per running experiment its
    excitation (8 bytes a sample) and a few chunk buffers, whatever the duration.
    ``prepare``: functions of no arguments the sink needs to have run (imports, kernel
    loads), called in the calling thread before the first chunk: pipelined, while the rig
    computes it (so is the rig's own model: the plant discretisation), else before the run.

    Returns
    -------
    Experiments
        Everything but the samples: ``d``, ``u``, ``y`` and ``t`` are empty and
        :attr:`Experiments.n_samples` is the record length.
    """
    _check_fs(fs_hz)
    n = robot.n_joints
    exc, n_samples, per = _check_run(robot, spec, fs_hz, duration_s, excited)
    exp = _run(robot, spec, fs_hz, n_samples, per, seed, exc, imperfections, sink,
               max(1, int(chunk_samples)), progress, use_numba, prepare=tuple(prepare))
    exp.d, exp.u, exp.y = np.empty((len(exc), 0)), np.empty((len(exc), 0, n)), np.empty(
        (len(exc), 0, n))
    exp.t = np.empty(0)
    exp.length = n_samples
    return exp


def _check_run(
    robot: Robot, spec: ExcitationSpec, fs_hz: float, duration_s: float,
    excited: Sequence[int] | None,
) -> tuple[tuple[int, ...], int, int | None]:
    """Validated excited joints, record length (samples) and multisine period (or None)."""
    n = robot.n_joints
    exc = tuple(range(n)) if excited is None else tuple(int(k) for k in excited)
    if not exc or any(k < 0 or k >= n for k in exc):
        raise FrfidError(f"excited: expected joints in 0..{n - 1}, got {list(exc)}")
    if not (np.isfinite(duration_s) and duration_s > 0):
        raise FrfidError(f"duration: expected a positive number of seconds, got {duration_s}")
    n_samples = int(round(duration_s * fs_hz))
    per = None
    if spec.kind == "multisine":
        per = period_samples(spec, fs_hz)
        n_per = n_samples // per
        if n_per < spec.transient_periods + 2:
            raise FrfidError(
                f"duration: {duration_s} s holds {n_per} multisine periods of {per / fs_hz:g} s;"
                f" expected at least transient_periods + 2 = {spec.transient_periods + 2}"
            )
        n_samples = n_per * per
    if n_samples < 16:
        raise FrfidError(f"duration: {duration_s} s at {fs_hz} Hz is fewer than 16 samples")
    return exc, n_samples, per


def _run(
    robot: Robot, spec: ExcitationSpec, fs_hz: float, n_samples: int, per: int | None,
    seed: int | None, exc: tuple[int, ...], imperfections: bool,
    sink: Callable[[int, int, np.ndarray, np.ndarray, np.ndarray], None],
    chunk: int, progress: Callable[[float], None] | None, use_numba: bool,
    out: tuple[np.ndarray, np.ndarray] | None = None,
    prepare: tuple[Callable[[], Any], ...] = (),
) -> Experiments:
    """Run the experiments, ``chunk`` samples at a time, handing each chunk to ``sink``
    (``out``: (u, y) arrays of the whole record that the kernel fills in place;
    ``prepare``: see :func:`simulate_rig_streamed`)."""
    n = robot.n_joints
    # built once, by the first who needs it: in a pipelined run the calling thread builds
    # it (scipy.linalg's import and the matrix exponentials) while the workers draw the
    # first excitations, which do not need it
    model = _Once(lambda: _build_model(robot, fs_hz, imperfections))
    kernel = _kernel(numba_enabled(use_numba))
    children = np.random.SeedSequence(seed).spawn(len(exc))
    noise_std = np.array([j.noise_std_rad for j in robot.joints]) if imperfections else None
    chunk = min(chunk, n_samples)
    n_chunks = -(-n_samples // chunk)
    ticks = _Ticks(progress, len(exc) * n_chunks)

    def deliver(k: int, start: int, dk: np.ndarray, uk: np.ndarray, yk: np.ndarray) -> None:
        sink(k, start, dk, uk, yk)
        ticks()

    def experiment(k: int, stop: threading.Event | None = None,
                   hand: Callable[..., None] | None = None,
                   ) -> tuple[float, np.ndarray | None, np.ndarray | None]:
        """Experiment k, its chunks to ``deliver`` (or to ``hand``: the pipelined run,
        which delivers them in another thread, so each chunk gets its own buffers)."""
        joint = exc[k]
        rng = np.random.default_rng(children[k])
        rms = spec.rms_nm if spec.rms_nm is not None else robot.joints[joint].excitation_rms_nm
        ex = make_excitation(spec, n_samples, fs_hz, rms, rng)
        dk = ex.signal
        if out is None and hand is None:  # reused: deliver returns before the next chunk
            u_buf, y_buf = np.empty((chunk, n)), np.empty((chunk, n))
        arrays = model.get()
        m, r = arrays[0].shape[1], arrays[6].shape[1]
        x, z = np.zeros((n, m)), np.zeros((n, r))
        work = np.zeros((5, max(n, m, r)))  # the kernel's scratch (it allocates nothing)
        for c in range(n_chunks):
            if stop is not None and stop.is_set():  # another experiment failed, or a signal
                raise _CancelledError
            start = c * chunk
            end = min(n_samples, start + chunk)
            length = end - start
            # the noise is drawn chunk by chunk from the same stream: the same samples
            # as one draw of the whole record
            if noise_std is not None:
                noise = rng.standard_normal((length, n)) * noise_std
            else:
                noise = np.zeros((length, n))
            if out is None and hand is not None:
                uk, yk = np.empty((length, n)), np.empty((length, n))
            elif out is None:
                uk, yk = u_buf[:length], y_buf[:length]
            else:
                uk, yk = out[0][k, start:end], out[1][k, start:end]
            kernel(*arrays, dk[start:end], joint, noise, uk, yk, x, z, work)
            (deliver if hand is None else hand)(k, start, dk[start:end], uk, yk)
        return float(rms), ex.lines_hz, ex.bins

    if out is not None or not _pipelining():
        model.get()  # before any experiment starts (an unusable robot fails first)
    done = _each_experiment(experiment, len(exc), deliver if out is None else None,
                            prepare=(model.get, *prepare))
    rms_used = [d[0] for d in done]
    lines, bins = done[-1][1], done[-1][2]
    return Experiments(
        fs_hz=float(fs_hz),
        t=np.empty(0),
        d=np.empty((len(exc), 0)),
        u=np.empty((len(exc), 0, n)),
        y=np.empty((len(exc), 0, n)),
        excited=exc,
        excitation=spec,
        rms_nm=tuple(rms_used),
        lines_hz=lines,
        period_samples=per,
        bins=bins,
        controllers=discrete_controllers(robot, fs_hz),
        seed=seed,
        imperfections=imperfections,
    )


# --------------------------------------------------------------------------- internals


def rig_threads(n_experiments: int) -> int:
    """Experiments run at once: one per core (``FRFID_RIG_THREADS`` overrides), at least
    one, at most one per experiment. Each experiment has its own random stream (a
    ``SeedSequence`` child), so the samples do not depend on it. A value that is not a
    whole number >= 1 is refused (it fell back silently, or raised ValueError for a digit
    like '²'); a larger one than the experiments is capped.

    Why one per core: a streamed run is pipelined (:func:`_pipelined`: the experiments in
    these worker threads, their chunks' Welch sums and file writes in the calling thread),
    so two workers and the sink share the 2 cores of the development machine. Measured
    in-process (a slave measurement, 3 x 100 s at 4 kHz, 6 interleaved rounds at raised
    priority on the shared machine, load ~2.8): 1.26 s median with two workers and
    2**17-sample chunks against 1.50 s with one worker and 2**19-sample chunks (stop 24's
    default), three workers 1.20 s. Before the pipeline took every experiment's chunks,
    one thread was the faster default (stop 24: 4.62 s against 5.67 s for the whole
    command at load ~4).
    """
    env = os.environ.get("FRFID_RIG_THREADS", "").strip()
    if not env:
        return max(1, min(os.cpu_count() or 1, n_experiments))
    if not (env.isascii() and env.isdigit() and int(env[:18]) >= 1):
        raise FrfidError(f"FRFID_RIG_THREADS {env[:40]!r}: expected a whole number of threads"
                         " >= 1 (unset: one per core)")
    return max(1, min(int(env[:18]) if len(env) <= 18 else n_experiments, n_experiments))


class _CancelledError(Exception):
    """An experiment thread stops early (another one failed, or the caller was interrupted)."""


def _each_experiment(run: Callable[..., Any], n_experiments: int,
                     deliver: Callable[..., None] | None = None,
                     prepare: tuple[Callable[[], Any], ...] = ()) -> list[Any]:
    """``[run(k) for k in range(n_experiments)]``, on :func:`rig_threads` threads (the
    kernel, the FFTs and the filter release the GIL, so experiments overlap on cores).

    ``run(k, stop)`` checks the event ``stop`` between chunks: when one experiment raises,
    or the waiting thread is interrupted (SIGINT/SIGTERM raise in the main thread), the
    others stop after their current chunk, the queued ones never start, and the first
    error propagates once every thread has returned (so the caller's file is no longer
    written to when its ``finally`` removes it). With ``deliver`` (a streamed run: the
    chunks go to a Welch accumulator and a file) the run is pipelined
    (:func:`_pipelined`: the experiments in the threads, ``deliver`` in the calling
    thread) unless ``FRFID_RIG_PIPELINE=0``, which calls the sink from the experiment
    threads as a run without ``deliver`` does. ``prepare``: called in the calling thread
    before the first ``deliver`` (pipelined: while the workers compute; otherwise before
    any experiment starts).
    """
    workers = rig_threads(n_experiments)
    if deliver is not None and _pipelining():
        return _pipelined(run, n_experiments, deliver, workers, prepare)
    for step in prepare:
        step()
    if workers == 1:
        return [run(k) for k in range(n_experiments)]
    stop = threading.Event()
    pool = ThreadPoolExecutor(workers, thread_name_prefix="frfid-rig")
    try:
        futures = [pool.submit(run, k, stop) for k in range(n_experiments)]
        wait(futures, return_when=FIRST_EXCEPTION)
        for f in futures:  # the first failure, not the others' cancellations after it
            if f.done() and not f.cancelled() and f.exception() is not None:
                raise f.exception()
        return [f.result() for f in futures]
    except BaseException:
        stop.set()
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _pipelining() -> bool:
    """Whether a streamed run is pipelined (:func:`_pipelined`; ``FRFID_RIG_PIPELINE=0``
    turns it off)."""
    return os.environ.get("FRFID_RIG_PIPELINE", "").strip() != "0"


class _Once:
    """A value computed once, by the first thread that asks (the others wait for it); an
    error is kept and raised again to every caller."""

    def __init__(self, make: Callable[[], Any]) -> None:
        self._make, self._lock = make, threading.Lock()
        self._value: Any = None
        self._error: BaseException | None = None
        self._done = False

    def get(self) -> Any:
        with self._lock:
            if not self._done:
                try:
                    self._value = self._make()
                except BaseException as exc:
                    self._error = exc
                    raise
                finally:
                    self._done = True
            if self._error is not None:
                raise self._error
            return self._value


_DONE = object()  # a pipelined worker's last item


class _Failed:
    """A pipelined worker's error, handed to the calling thread."""

    def __init__(self, error: BaseException) -> None:
        self.error = error


def _pipelined(run: Callable[..., Any], n_experiments: int,
               deliver: Callable[..., None], producers: int = 1,
               prepare: tuple[Callable[[], Any], ...] = ()) -> list[Any]:
    """The experiments in ``producers`` worker threads (excitation, noise draws, the rig
    kernel; each worker takes the next experiment not yet started), each chunk handed to
    the calling thread, which ``deliver``s it (the Welch accumulator and the file writes)
    while the workers compute the next ones: the rig and the sink overlap on the cores
    instead of alternating. The samples and the order of ``deliver`` calls per experiment
    are those of the sequential run (an experiment's chunks come from one worker, in
    order); chunks of different experiments arrive in the order they are ready. At most
    one chunk waits in the queue (and one more per worker). An error on either side, or a
    signal in the calling thread, stops the workers after their current chunk; the first
    error propagates once every worker has returned. ``prepare``: called in the calling
    thread once the workers have started (work the sink needs that does not depend on
    the samples: imports, kernel loads)."""
    chunks: queue.Queue = queue.Queue(maxsize=1)
    stop = threading.Event()
    results: list[Any] = [None] * n_experiments
    pending = iter(range(n_experiments))
    taking = threading.Lock()

    def put(item: Any) -> None:
        while not stop.is_set():
            try:
                chunks.put(item, timeout=0.05)
                return
            except queue.Full:
                continue
        raise _CancelledError

    def next_experiment() -> int | None:
        with taking:
            return next(pending, None)

    def work() -> None:
        try:
            while (k := next_experiment()) is not None:
                results[k] = run(k, stop, lambda *chunk: put(chunk))
            put(_DONE)
        except _CancelledError:
            return
        except BaseException as exc:  # noqa: BLE001 - handed to the calling thread
            try:
                put(_Failed(exc))
            except _CancelledError:
                return

    workers = [threading.Thread(target=work, name=f"frfid-rig-{i}", daemon=True)
               for i in range(max(1, min(producers, n_experiments)))]
    for worker in workers:
        worker.start()
    finished = 0
    try:
        for step in prepare:
            step()
        while finished < len(workers):
            try:
                item = chunks.get(timeout=0.05)
            except queue.Empty:
                if not any(w.is_alive() for w in workers) and chunks.empty():
                    raise RuntimeError("the rig's worker threads ended without a result"
                                       ) from None
                continue
            if item is _DONE:
                finished += 1
            elif isinstance(item, _Failed):
                raise item.error
            else:
                deliver(*item)
        return results
    finally:
        stop.set()
        for worker in workers:
            worker.join()


class _Ticks:
    """A progress callback counting finished chunks over all experiments (monotonic when
    experiments run in parallel threads)."""

    def __init__(self, progress: Callable[[float], None] | None, total: int) -> None:
        self.progress, self.total, self.done = progress, total, 0
        self.lock = threading.Lock()

    def __call__(self) -> None:
        if self.progress is None:
            return
        with self.lock:
            self.done += 1
            self.progress(self.done / self.total)


def _check_fs(fs_hz: float) -> None:
    if not (np.isfinite(fs_hz) and fs_hz > 0):
        raise FrfidError(f"fs: expected a positive sample rate in Hz, got {fs_hz}")


def _build_model(robot: Robot, fs_hz: float, imperfections: bool) -> tuple:
    """Arrays for the kernel: per-joint plant and controller blocks, padded to equal size."""
    n = robot.n_joints
    dt = 1.0 / fs_hz
    plants = []
    for joint in robot.joints:
        A, B, C, D = tf2ss(*joint.linear_num_den())
        if np.any(D != 0) or abs(float((C @ B)[0, 0])) > 1e-12 * max(1.0, float(np.abs(C).sum())):
            raise FrfidError(f"{robot.source}: joint {joint.name}: expected relative degree >= 2")
        Ad, Bd, _, _, _ = cont2discrete((A, B, C, D), dt, "zoh")
        plants.append((Ad, Bd[:, 0], C[0], (C @ A)[0]))
    m = max(p[0].shape[0] for p in plants)
    pa, pb = np.zeros((n, m, m)), np.zeros((n, m))
    pcy, pcv = np.zeros((n, m)), np.zeros((n, m))
    nx = np.zeros(n, np.int64)
    for i, (Ad, Bd, Cy, Cv) in enumerate(plants):
        k = Ad.shape[0]
        nx[i] = k
        pa[i, :k, :k], pb[i, :k], pcy[i, :k], pcv[i, :k] = Ad, Bd, Cy, Cv
    ctrls = []
    for numd, dend in discrete_controllers(robot, fs_hz):
        Ak, Bk, Ck, Dk = tf2ss(numd, dend)
        ctrls.append((np.atleast_2d(Ak), np.ravel(Bk), np.ravel(Ck), float(np.ravel(Dk)[0])))
    r = max(1, max(c[0].shape[0] for c in ctrls))
    ka, kb, kc = np.zeros((n, r, r)), np.zeros((n, r)), np.zeros((n, r))
    kd, nz = np.zeros(n), np.zeros(n, np.int64)
    for i, (Ak, Bk, Ck, Dk) in enumerate(ctrls):
        k = Ak.shape[0] if Ak.size else 0
        nz[i] = k
        ka[i, :k, :k], kb[i, :k], kc[i, :k], kd[i] = Ak, Bk, Ck, Dk
    joints = robot.joints
    if imperfections:
        coulomb = np.array([j.coulomb_nm for j in joints])
        sat = np.array([j.saturation_nm for j in joints])
        quant = np.array([j.quantisation_rad for j in joints])
    else:
        coulomb, sat, quant = np.zeros(n), np.full(n, np.inf), np.zeros(n)
    v0 = float(robot.friction_velocity_rad_s)
    M = np.ascontiguousarray(robot.coupling, dtype=float)
    return (pa, pb, pcy, pcv, nx, M, ka, kb, kc, kd, nz, coulomb, v0, sat, quant)


def _closed_loop(
    pa, pb, pcy, pcv, nx, M, ka, kb, kc, kd, nz, coulomb, v0, sat, quant, d, excited, noise,
    u_out, y_out, x, z, work,
):  # pragma: no cover - exercised through both paths in tests
    """A stretch of one experiment of the sampled loop (see the module docstring); fills
    u_out, y_out and advances the plant and controller states x, z in place (so that a
    record simulated in chunks equals the one-shot run).

    Shapes: pa (n, m, m), pb/pcy/pcv (n, m), nx (n,), M (n, n), ka (n, r, r), kb/kc (n, r),
    kd/nz (n,), coulomb/sat/quant (n,), d (N,), noise (N, n), u_out/y_out (N, n),
    x (n, m), z (n, r), work (5, >= max(n, m, r)) scratch: the kernel allocates nothing,
    so it is compiled without numba's runtime (:func:`_kernel`).
    """
    n = pa.shape[0]
    xn = work[0]
    zn = work[1]
    ym = work[2]
    vel = work[3]
    u = work[4, :n]  # its length is the joints' (joint_torque sums over it)
    for k in range(d.shape[0]):
        for i in range(n):
            yi = 0.0
            vi = 0.0
            for a in range(nx[i]):
                yi += pcy[i, a] * x[i, a]
                vi += pcv[i, a] * x[i, a]
            if quant[i] > 0.0:
                yi = quant[i] * math.floor(yi / quant[i] + 0.5)
            ym[i] = yi + noise[k, i]
            vel[i] = vi
        for i in range(n):
            e = -ym[i]
            c = kd[i] * e
            for a in range(nz[i]):
                c += kc[i, a] * z[i, a]
            for a in range(nz[i]):
                acc = kb[i, a] * e
                for b in range(nz[i]):
                    acc += ka[i, a, b] * z[i, b]
                zn[a] = acc
            for a in range(nz[i]):
                z[i, a] = zn[a]
            if i == excited:
                c += d[k]
            if c > sat[i]:
                c = sat[i]
            elif c < -sat[i]:
                c = -sat[i]
            u[i] = c
            u_out[k, i] = c
            y_out[k, i] = ym[i]
        for i in range(n):
            w = _joint_torque(M, u, coulomb, v0, vel[i], i)
            for a in range(nx[i]):
                acc = pb[i, a] * w
                for b in range(nx[i]):
                    acc += pa[i, a, b] * x[i, b]
                xn[a] = acc
            for a in range(nx[i]):
                x[i, a] = xn[a]


def _kernel(use_numba: bool) -> Callable:
    """The rig's kernel, compiled without numba's runtime (``_nrt=False``: it allocates
    nothing and only indexes its arguments), so that loading it from the cache in a fresh
    process needs neither the runtime's start-up nor numba's array-allocation module
    (:func:`frfid.jitcache.compiled`), or the interpreted function."""
    if not use_numba:
        return _closed_loop
    return compiled(_closed_loop, helpers=("_joint_torque",), _nrt=False)
