"""Shared CLI helpers: error reporting, JSON output, progress bars."""

from __future__ import annotations

import json
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from frfid.errors import FrfidError

__all__ = ["console", "fail", "print_json", "progress_bar", "stage_file", "user_errors"]

console = Console()
err_console = Console(stderr=True)


def fail(message: str) -> NoReturn:
    """Print ``frfid: error: <message>`` on stderr and exit with status 2."""
    err_console.print(f"frfid: error: {message}", markup=False, highlight=False, soft_wrap=True)
    raise typer.Exit(code=2)


@contextmanager
def user_errors() -> Iterator[None]:
    """Turn :class:`FrfidError` into a one-line message and exit status 2."""
    try:
        yield
    except FrfidError as exc:
        fail(str(exc))


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def print_json(value: Any) -> None:
    """Print a value as JSON on stdout (numpy values converted)."""
    sys.stdout.write(json.dumps(value, indent=2, default=_json_default) + "\n")


@contextmanager
def progress_bar(description: str, enabled: bool = True) -> Iterator[Callable[[float], None]]:
    """A rich progress bar on stderr; yields ``update(fraction_done)``.

    Disabled (a no-op callback) when ``enabled`` is false, e.g. with ``--json``, and
    when stderr is not a terminal (rich would leave a blank line in a captured stderr,
    in front of a one-line ``frfid: error: ...``).
    """
    if not enabled or not err_console.is_terminal:
        yield lambda fraction: None
        return
    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.percentage:>3.0f}%"),
        TimeElapsedColumn(),
        console=err_console,
        transient=True,
    ) as prog:
        task = prog.add_task(description, total=1.0)
        yield lambda fraction: prog.update(task, completed=min(max(fraction, 0.0), 1.0))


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
