"""The ``frfid`` Typer application: measure, show, fit, tune, simulate, pipeline.

Typer and click are used through their public APIs only (``typer.Typer``,
``typer.main.get_command``, ``typer.TyperException``, ``typer.Exit``, ``typer.Abort``);
pyproject.toml pins the typer range the tests run on.
"""

from __future__ import annotations

import contextlib
import sys
from typing import Annotated

import typer

from frfid_cli import analyze, export, fit, measure, report, shape, simulate, sweep, tune
from frfid_cli.common import MarkedStdout, StdoutError

__all__ = ["COMMAND_MODULES", "app", "main"]

HELP = (
    "Closed-loop FRF identification, least-squares transfer-function fits, "
    "loop-shaped controllers and bilateral teleoperation simulation.\n\n"
    "Pipeline: frfid measure -> frfid fit -> frfid tune -> frfid simulate "
    "(or all at once: frfid pipeline)."
)


def _new_app() -> typer.Typer:
    """The root application with its global options and no commands yet."""
    root = typer.Typer(
        name="frfid",
        help=HELP,
        add_completion=False,
        pretty_exceptions_enable=False,
        # Plain help text: flags render as flags (``--force``), not ``--force <bool>``.
        rich_markup_mode=None,
    )
    root.callback()(_root)
    return root


def _version(value: bool) -> None:
    if value:
        from frfid import __version__

        typer.echo(f"frfid {__version__}")
        raise typer.Exit(0)


def _root(
    version: Annotated[bool, typer.Option(
        "--version", callback=_version, is_eager=True,
        help="Print frfid's version and exit.")] = False,
) -> None:
    """frfid's global options (the help text is the application's)."""


_MODULES = (measure, fit, tune, simulate, shape, export, report, analyze, sweep)
# The module that registers each command. A run builds only its command's module (typer
# reads the signature and evaluates the annotations of every command it builds: ~0.1 s
# of CPU for all of them, issue 15 item 4); tests/test_cli_app.py checks this table
# against the full application.
COMMAND_MODULES = {
    "measure": measure, "show": measure, "fit": fit, "tune": tune, "simulate": simulate,
    "pipeline": simulate, "shape": shape, "export": export, "report": report,
    "analyze": analyze, "sweep": sweep,
}

app = _new_app()
for _module in _MODULES:
    _module.register(app)


def _command_for(args: list[str]) -> object:
    """The click command that runs ``args``: the application with only the module of the
    command named first, or the whole application (global options, help, a mistyped
    command name)."""
    module = COMMAND_MODULES.get(args[0]) if args else None
    if module is None:
        return typer.main.get_command(app)
    one = _new_app()
    module.register(one)
    return typer.main.get_command(one)


# Commands whose every option is optional but which cannot run without one.
_NEEDS_ARGUMENTS = {"measure": "expected --robot NAME or --from FILE"}


def _no_arguments(args: list[str], command: object) -> bool:
    """Nothing but (at most) a command name was given: show that command's help."""
    names = getattr(command, "commands", {})
    return not args or (len(args) == 1 and args[0] in names)


def _help_of(command: object, name: str) -> str:
    sub = command.commands[name]  # type: ignore[attr-defined]
    ctx = sub.make_context(f"frfid {name}", [], resilient_parsing=True)
    return ctx.get_help()


def main(argv: list[str] | None = None) -> None:
    """Console-script entry point.

    A usage mistake (unknown option, a value that does not parse, a missing argument)
    prints one line, ``frfid: error: <command>: <what was wrong>``, and exits with
    status 2. Called with no arguments (``frfid``, ``frfid show``), it prints the help
    of that command once, then the one-line error, and exits with status 2.
    """
    from frfid.fileformat import install_signal_handlers

    install_signal_handlers()
    if argv is None and sys.stdout is not None:  # the process's own output: see _run
        sys.stdout = MarkedStdout(sys.stdout)
    try:
        code = _run(argv)
    except BaseException as exc:  # noqa: BLE001 - Ctrl-C / SIGTERM, see _interrupted
        _interrupted(exc)
        raise
    if argv is None:  # the process's own command line: the process is ours to end
        _exit_without_teardown(code)
    sys.exit(code)


def _exit_without_teardown(code: int) -> None:
    """End the process with ``code`` as Python's shutdown would, without its teardown.

    The interpreter's shutdown first waits for the non-daemon threads (``threading``'s
    shutdown, which also stops idle thread pools) and runs the ``atexit`` functions
    (logging's flush, ``weakref.finalize``, frfid's background-compile stop, a
    coverage or module-list dump); both happen here, then the standard streams are
    flushed and the process exits. What is skipped is the rest: every module's
    namespace cleared, several full garbage collections of ~10^5 objects, numba's and
    LLVM's destructors. After a ``frfid measure`` that costs 0.5-0.8 s of CPU on the
    development machine for nothing (every file frfid writes is closed, synced and
    renamed before the command returns; issue 15 item 4). Skipped under a profiler or
    tracer (``python -m cProfile`` writes its report after ``main`` returns) and when
    the private hooks it calls are missing (another Python): then ``sys.exit``.
    """
    import atexit
    import os
    import threading

    shutdown = getattr(threading, "_shutdown", None)
    run_exitfuncs = getattr(atexit, "_run_exitfuncs", None)
    if (shutdown is None or run_exitfuncs is None or sys.getprofile() is not None
            or sys.gettrace() is not None):
        sys.exit(code)
    try:
        shutdown()
        run_exitfuncs()
    except BaseException as exc:  # noqa: BLE001 - Ctrl-C / SIGTERM while waiting for them
        _interrupted(exc)  # 130 / 143 and one line, as during the command
        raise
    try:
        sys.stdout.flush()
    except OSError as exc:  # what Python's exit would report as "Exception ignored"
        code = _output_failed(exc, code)
    except (ValueError, AttributeError):  # closed or replaced: as Python's exit
        code = code or 120
    try:
        sys.stderr.flush()
    except (OSError, ValueError, AttributeError):
        code = code or 120
    os._exit(code)


def _output_failed(exc: OSError, code: int) -> int:
    """One line for output that could not be written (the command's work, e.g. a file it
    wrote, stands); the exit status: the command's, or 2 (1 for a closed pipe, silent, as
    click exits when the pipe closes during the command). Later writes of the standard
    output go nowhere, so the exit's flush does not fail again."""
    import errno
    import os

    if exc.errno == errno.EPIPE:
        code = code or 1
    else:
        from frfid.fileformat import os_error_reason

        code = code or 2
        with contextlib.suppress(OSError, ValueError):
            sys.stderr.write(f"frfid: error: standard output: cannot write"
                             f" ({os_error_reason(exc)}); what was printed is incomplete\n")
            sys.stderr.flush()
    with contextlib.suppress(OSError):
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - the process's last stream
    return code


def _run(argv: list[str] | None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    command = _command_for(args)
    if len(args) == 1 and args[0] in _NEEDS_ARGUMENTS:
        typer.echo(_help_of(command, args[0]), err=True)
        typer.echo(f"frfid: error: frfid {args[0]}: {_NEEDS_ARGUMENTS[args[0]]} "
                   f"(see 'frfid {args[0]} --help')", err=True)
        return 2
    from frfid.h5check import check_session

    try:
        with check_session():
            code = command.main(args=args, prog_name="frfid", standalone_mode=False)
    except StdoutError as exc:  # a print to a full disk: one line, not a traceback
        code = _output_failed(exc, 0)
    except typer.Abort:
        typer.echo("frfid: aborted", err=True)
        code = 130
    except typer.TyperException as exc:  # click's UsageError and friends
        ctx = getattr(exc, "ctx", None)
        code = int(getattr(exc, "exit_code", 1))
        if code == 2 and ctx is not None and _no_arguments(args, command):
            typer.echo(ctx.get_help(), err=True)
        where = ctx.command_path if ctx is not None else "frfid"
        message = " ".join(exc.format_message().split())
        typer.echo(f"frfid: error: {where}: {message} (see '{where} --help')", err=True)
    from frfid.fileformat import signal_received

    if signal_received() is not None:  # a signal some library swallowed: still not success
        _interrupted(KeyboardInterrupt())
    return code if isinstance(code, int) else 0


def _interrupted(exc: BaseException) -> None:
    """SIGINT/SIGTERM: temporary files are gone (the writers' finally blocks ran); exit
    at once with 128 + signal (130, 143), without waiting for worker threads."""
    import os
    import signal

    from frfid.fileformat import Interrupted, signal_received
    from frfid_cli.common import interrupt_note

    if isinstance(exc, Interrupted):
        signum = exc.signum
    elif isinstance(exc, KeyboardInterrupt) or signal_received() is not None:
        signum = signal_received() or signal.SIGINT
    else:
        return
    name = signal.Signals(signum).name
    try:
        sys.stdout.flush()
        sys.stderr.write(f"frfid: interrupted ({name}); {interrupt_note()}\n")
        sys.stderr.flush()
    finally:
        os._exit(128 + signum)
