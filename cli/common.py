"""Shared CLI helpers: error reporting, JSON output, progress bars."""

from __future__ import annotations

import functools
import json
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any, NoReturn

import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

from frfid.errors import FrfidError
from frfid.progress import Heartbeat
from frfid.util import json_default

__all__ = [
    "PARAMETER_FLAGS", "MarkedStdout", "RobotFileOption", "StageProgress", "StdoutError",
    "console", "fail", "file_argument",
    "flag", "force_option", "interrupt_note", "json_option", "print_json", "progress_bar",
    "set_interrupt_note", "spelled", "stage_file", "user_errors",
]

console = Console()
err_console = Console(stderr=True)


class StdoutError(OSError):
    """A write of the standard output failed (a full disk or ``ulimit -f`` under
    ``frfid ... > FILE``, a closed pipe): raised by :class:`MarkedStdout`, reported by the
    console entry as one line (:func:`frfid_cli.app.main`)."""


class MarkedStdout:
    """The standard output, its write errors raised as :class:`StdoutError` (the same errno:
    click's closed-pipe exit still applies); everything else is the stream's own."""

    def __init__(self, stream: Any) -> None:
        self._stream = stream

    def write(self, text: str) -> int:
        try:
            return self._stream.write(text)
        except OSError as exc:
            raise StdoutError(exc.errno, exc.strerror) from exc

    def flush(self) -> None:
        try:
            self._stream.flush()
        except OSError as exc:
            raise StdoutError(exc.errno, exc.strerror) from exc

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)

_INTERRUPT_NOTE = ["no file was changed by the unfinished step"]


def set_interrupt_note(note: str) -> None:
    """What the line printed on SIGINT/SIGTERM says after ``interrupted (SIGINT);``:
    a command whose work is kept piece by piece (a sweep's table) says so."""
    _INTERRUPT_NOTE[0] = note


def interrupt_note() -> str:
    """The note of :func:`set_interrupt_note` (by default: no file was changed)."""
    return _INTERRUPT_NOTE[0]


#: The one table from the library's parameter names (the fields of frfid.workflow's
#: options, the functions' parameters) to this CLI's flags, where the spellings differ;
#: any other parameter ``x_y`` is the flag ``--x-y`` when the CLI has that flag.
PARAMETER_FLAGS = {
    "fs_hz": "--fs",
    "duration_s": "--duration",
    "rate_hz": "--rate",
    "bandwidth_hz": "--bandwidth",
    "phase_margin_deg": "--phase-margin",
    "plot_dir": "--plot",
    "source": "--from",
    "rms_nm": "--amplitude",
    "band_hz": "--band",
    "period_s": "--period",
    "master_path": "--master",
    "slave_path": "--slave",
    "environments": "--environment",
    "data_dir": "--data",
    "all_elements": "--all",
    "weights_file": "--weights",
    "weights": "--weights",
    "u_limit_nm": "--limit",
    "fmt": "--format",
    "prewarp_hz": "--prewarp",
    "timeout_s": "--timeout",
    "mode_hz": "--mode-band",
}


@functools.cache
def _cli_flags() -> frozenset[str]:
    from frfid_cli.app import app

    command = typer.main.get_command(app)
    return frozenset(
        opt for sub in getattr(command, "commands", {}).values() for p in sub.params
        for opt in getattr(p, "opts", ()) if opt.startswith("--")
    )


def flag(name: str) -> str | None:
    """The CLI flag of a library parameter (None: the CLI has no such flag).

    Examples
    --------
    >>> flag("fs_hz"), flag("min_coherence"), flag("joint1")
    ('--fs', '--min-coherence', None)
    """
    if name in PARAMETER_FLAGS:
        return PARAMETER_FLAGS[name]
    dashed = "--" + name.replace("_", "-")
    return dashed if dashed in _cli_flags() else None


def spelled(text: str) -> str:
    """A library text (a warning, a problem, a step line) with its parameters as flags.

    Examples
    --------
    >>> spelled("joint1: out of reach; lower `bandwidth_hz` or pass `best_effort=True`")
    'joint1: out of reach; lower --bandwidth or pass --best-effort'
    """
    return FrfidError(text).render(flag) if "`" in text else text


def _spelled_json(value: Any) -> Any:
    if isinstance(value, str):
        return spelled(value)
    if isinstance(value, dict):
        return {k: _spelled_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_spelled_json(v) for v in value]
    return value


#: ``--robot`` of the commands that read a stage file: the file ``data/<ROBOT>.h5``.
RobotFileOption = Annotated[
    str | None,
    typer.Option(help="Shortcut for the file data/<ROBOT>.h5 (master or slave).",
                 show_default=False),
]


def file_argument(what: str) -> Any:
    """The optional ``FILE`` argument of a stage command: ``what`` it must hold (help
    text), default ``data/slave.h5``."""
    return Annotated[Path | None, typer.Argument(help=f"{what} Default data/slave.h5.",
                                                 show_default=False)]


def json_option(help: str) -> Any:  # noqa: A002 - Typer's own keyword
    """The ``--json`` switch, with this command's help text."""
    return Annotated[bool, typer.Option("--json", help=help)]


def force_option(help: str) -> Any:  # noqa: A002 - Typer's own keyword
    """The ``--force`` switch, with this command's help text (what it replaces)."""
    return Annotated[bool, typer.Option("--force", help=help)]


def fail(message: str) -> NoReturn:
    """Print ``frfid: error: <message>`` on stderr and exit with status 2."""
    err_console.print(f"frfid: error: {message}", markup=False, highlight=False, soft_wrap=True)
    raise typer.Exit(code=2)


@contextmanager
def user_errors(flags: dict[str, str] | None = None) -> Iterator[None]:
    """Turn :class:`FrfidError` (and OS write errors, MemoryError) into one line, exit 2.

    ``flags`` spells parameters this command's way where it differs from
    :data:`PARAMETER_FLAGS` (``frfid analyze zwidth --rate-hz``).
    """
    try:
        yield
    except FrfidError as exc:
        fail(exc.render(lambda name: (flags or {}).get(name) or flag(name)))
    except StdoutError:  # not a file the stage wrote: the console entry reports it
        raise
    except OSError as exc:  # a write (plots, folders) the stage did not map: name the file
        from frfid.fileformat import write_error

        fail(str(write_error(exc.filename or "?", exc)))
    except MemoryError:
        fail("out of memory: the request is larger than this machine can hold (see the"
             " limits in docs/RELIABILITY.md)")




def print_json(value: Any) -> None:
    """Print a value as JSON on stdout (numpy values converted, the library's texts
    naming parameters as flags, :func:`spelled`)."""
    sys.stdout.write(json.dumps(_spelled_json(value), indent=2, default=json_default) + "\n")


class StageProgress:
    """What :func:`progress_bar` yields: ``update(fraction)`` and ``update.say(text)``.

    Calling it moves the bar (a terminal) or the heartbeat's "% done" (a pipe);
    :meth:`say` prints ``frfid: <text>`` on stderr (above the bar on a terminal) and
    names the current stage.
    """

    def __init__(self, enabled: bool, prog: Progress | None = None, task: Any = None,
                 heartbeat: Heartbeat | None = None) -> None:
        self._enabled, self._prog, self._task, self._beat = enabled, prog, task, heartbeat

    def __call__(self, fraction: float) -> None:
        fraction = min(max(fraction, 0.0), 1.0)
        if self._prog is not None:
            self._prog.update(self._task, completed=fraction)
        if self._beat is not None:
            self._beat.update(fraction)

    def say(self, text: str) -> None:
        if not self._enabled:
            return
        text = spelled(text)
        err_console.print(f"frfid: {text}", markup=False, highlight=False, soft_wrap=True)
        if self._beat is not None:
            self._beat.said(text)
        if self._prog is not None:
            self._prog.update(self._task, description=_short(text))


def _short(text: str, width: int = 36) -> str:
    return text if len(text) <= width else text[: width - 3] + "..."


@contextmanager
def progress_bar(description: str, enabled: bool = True) -> Iterator[StageProgress]:
    """Progress on stderr; yields a :class:`StageProgress` (``update(fraction)``).

    On a terminal: a rich bar with a spinner and the elapsed time, which keep moving
    while a long step (a numba compile) gives no fraction. Not a terminal (a pipe, CI):
    no bar (it would leave control characters and blank lines in a captured stderr), but
    a heartbeat line ``frfid: still working: 45 % done, 32 s elapsed (<stage>)`` whenever
    nothing was printed for ``FRFID_PROGRESS_INTERVAL_S`` (default 10 s). Disabled
    (``--json``): silent.
    """
    if not enabled:
        yield StageProgress(False)
        return
    if not err_console.is_terminal:
        beat = Heartbeat()
        stop = threading.Event()

        def run() -> None:
            while not stop.wait(min(1.0, beat.interval_s / 4)):
                line = beat.poll()
                if line is not None:
                    err_console.print(f"frfid: {line}", markup=False, highlight=False,
                                      soft_wrap=True)

        thread = threading.Thread(target=run, name="frfid-heartbeat", daemon=True)
        thread.start()
        try:
            yield StageProgress(True, heartbeat=beat)
        finally:
            stop.set()
            thread.join()
        return
    with Progress(
        SpinnerColumn(),
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.percentage:>3.0f}%"),
        TimeElapsedColumn(),
        console=err_console,
        transient=True,
    ) as prog:
        task = prog.add_task(_short(description), total=1.0)
        yield StageProgress(True, prog, task)


def stage_file(file: Path | None, robot: str | None, default: Path = Path("data/slave.h5")) -> Path:
    """The frfid file a later stage works on: FILE, or ``data/<robot>.h5`` for --robot.

    Raises
    ------
    FrfidError
        Both given, or a robot other than master/slave.
    """
    if robot is not None:
        if file is not None:
            raise FrfidError(f"--robot {robot} and FILE {file}: give one of them, not both")
        if robot not in ("master", "slave"):
            raise FrfidError(f"--robot {robot}: expected master or slave (or give a FILE)")
        return Path("data") / f"{robot}.h5"
    return default if file is None else file
