"""Telling the user what long work is doing: numba compile notices and heartbeat lines.

Nothing here prints: the functions return the text, the CLI prints it.

- :func:`compile_notice` says, before a numba kernel's first call in a process, whether it
  is about to be compiled (once per install, tens of seconds) or loaded from numba's
  on-disk cache (about a second).
- :class:`Heartbeat` decides when output that is not a terminal (a pipe, CI, a notebook's
  ``!frfid pipeline``) gets a "still working" line, so that it is never silent for more
  than ``interval_s`` (default 10 s; environment variable ``FRFID_PROGRESS_INTERVAL_S``).

Examples
--------
>>> clock = iter([0.0, 4.0, 12.0, 15.0]).__next__
>>> beat = Heartbeat(interval_s=10.0, clock=clock)
>>> beat.said("simulating both environments")
>>> beat.poll() is None
True
>>> beat.update(0.5)
>>> beat.poll()
'still working: 50 % done, 15 s elapsed (simulating both environments)'
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = [
    "KERNELS",
    "Heartbeat",
    "KernelInfo",
    "compile_notice",
    "is_compile_notice",
    "default_interval_s",
    "format_elapsed",
    "dispatcher_state",
    "kernel_state",
]


@dataclass(frozen=True)
class KernelInfo:
    """A numba-compiled kernel of frfid.

    Attributes
    ----------
    what : str
        What it is, for the user ("the closed-loop rig kernel").
    compile_s : float
        About how long a cold compile takes on a 2-core machine, s (measured with an
        empty ``NUMBA_CACHE_DIR``; see docs/PROGRESS.md).
    """

    what: str
    compile_s: float


KERNELS: dict[str, KernelInfo] = {
    # measured on the 2-core development machine, fresh NUMBA_CACHE_DIR (see docs)
    "rig": KernelInfo("the closed-loop rig kernel (measure)", 10.0),
    # stop 26: the kernel for the built-in state orders only, its order-4 robot period in
    # a second process (frfid.precompile): the critical process 0.59x the CPU of stop 25's
    # one-process compile (49 s against 83 s at load 5.5-6); stop 25's estimate was 90 s
    "simulate": KernelInfo("the teleoperation simulator kernel (simulate)", 50.0),
}


def _dispatcher(name: str) -> Any:
    """The numba dispatcher of a kernel, or ``None`` (numba disabled or unavailable)."""
    try:
        if name == "rig":
            from frfid.jitcache import numba_enabled
            from frfid.measure import rig

            if not numba_enabled():
                return None
            return rig._kernel(True)
        if name == "simulate":
            from frfid.simulate import engine

            return engine._kernel if hasattr(engine._kernel, "py_func") else None
    except Exception:  # noqa: BLE001 - a notice must never break the work it announces
        return None
    raise KeyError(name)


def kernel_state(name: str) -> str:
    """Where the next call of a kernel gets its machine code from.

    Parameters
    ----------
    name : {"rig", "simulate"}

    Returns
    -------
    str
        ``"ready"`` (already compiled in this process), ``"cached"`` (numba's on-disk
        cache holds it: a load of about a second), ``"cold"`` (it will be compiled),
        ``"unknown"`` (numba's cache cannot be inspected) or ``"disabled"`` (pure-numpy
        path, ``FRFID_NO_NUMBA=1``).
    """
    disp = _dispatcher(name)
    return "disabled" if disp is None else dispatcher_state(disp)


def dispatcher_state(disp: Any) -> str:
    """:func:`kernel_state` of one numba dispatcher: ``"ready"``, ``"cached"``, ``"cold"``
    or ``"unknown"`` (not a dispatcher whose cache can be inspected)."""
    if getattr(disp, "signatures", None):
        return "ready"
    try:
        # numba's FunctionCache: its index file exists once the kernel has been cached
        index = Path(disp._cache._cache_file._index_path)
    except AttributeError:
        return "unknown"
    return "cached" if index.is_file() else "cold"


def compile_notice(name: str) -> str | None:
    """The line to print before a kernel's first call in this process, or ``None``.

    Examples
    --------
    >>> compile_notice("rig") is None or "numba" in compile_notice("rig")
    True
    """
    info = KERNELS[name]
    state = kernel_state(name)
    if state in ("ready", "disabled"):
        return None
    if state == "cached":
        return f"loading {info.what} from numba's cache (about 1 s)"
    once = (
        f"compiling {info.what} with numba: this happens once (the result is cached "
        f"for later runs) and takes about {info.compile_s:.0f} s on an idle 2-core machine"
    )
    return once if state == "cold" else once.replace("compiling", "compiling (or loading)", 1)


def is_compile_notice(text: str) -> bool:
    """Whether ``text`` is a :func:`compile_notice` line (a kernel being loaded or compiled).

    Examples
    --------
    >>> is_compile_notice("loading the rig kernel from numba's cache (about 1 s)")
    True
    >>> is_compile_notice("measuring joint 1")
    False
    """
    return text.startswith(("loading ", "compiling ")) and "numba" in text


def format_elapsed(seconds: float) -> str:
    """``"12 s"`` or ``"2 min 05 s"``.

    Examples
    --------
    >>> format_elapsed(125.2)
    '2 min 05 s'
    """
    s = int(round(max(seconds, 0.0)))
    return f"{s} s" if s < 60 else f"{s // 60} min {s % 60:02d} s"


def default_interval_s() -> float:
    """The heartbeat interval: ``FRFID_PROGRESS_INTERVAL_S`` or 10 s."""
    try:
        value = float(os.environ.get("FRFID_PROGRESS_INTERVAL_S", "10"))
    except ValueError:
        return 10.0
    return value if value > 0 else 10.0


class Heartbeat:
    """When a non-terminal output needs a "still working" line.

    Every printed line resets the timer (:meth:`said`); :meth:`poll`, called often (e.g.
    once a second from a thread), returns a line once ``interval_s`` has passed without
    output, naming the stage, the fraction done and the elapsed time.

    Parameters
    ----------
    interval_s : float, optional
        Longest silence, s (default :func:`default_interval_s`).
    clock : callable, optional
        Monotonic clock in s (default :func:`time.monotonic`); tests pass a fake one.
    """

    def __init__(self, interval_s: float | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.interval_s = default_interval_s() if interval_s is None else float(interval_s)
        self._clock = clock
        self._start = self._last = clock()
        self.stage = ""
        self.fraction: float | None = None
        self._after_notice: tuple[str, float | None] | None = None

    def said(self, text: str | None = None) -> None:
        """A line was printed now; ``text`` (if given) names the current stage.

        A kernel notice (:func:`compile_notice`'s line) names the stage only until the
        work moves on (the next :meth:`update` with a larger fraction): the stage named
        before it is then the stage again, so a heartbeat during the simulation does not
        say "loading ... kernel" long after the kernel was loaded.
        """
        if text:
            short = text if len(text) <= 70 else text[:67] + "..."
            if is_compile_notice(text):
                self._after_notice = (self.stage, self.fraction)
            else:
                self._after_notice = None
            self.stage = short
        self._last = self._clock()

    def update(self, fraction: float) -> None:
        """The work's fraction done, 0..1."""
        self.fraction = min(max(float(fraction), 0.0), 1.0)
        if self._after_notice is not None:
            stage, at = self._after_notice
            if at is None or self.fraction > at:
                self.stage, self._after_notice = stage, None

    def poll(self) -> str | None:
        """The line to print now, or ``None`` (something was printed recently)."""
        now = self._clock()
        if now - self._last < self.interval_s:
            return None
        self._last = now
        done = "" if self.fraction is None else f"{100 * self.fraction:.0f} % done, "
        line = f"still working: {done}{format_elapsed(now - self._start)} elapsed"
        return line + (f" ({self.stage})" if self.stage else "")
