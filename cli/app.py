"""The ``frfid`` Typer application: measure, show, fit, tune, simulate, pipeline."""

from __future__ import annotations

import sys

import typer

try:  # typer >= 0.2x vendors click as typer._click
    from typer._click import exceptions as click_exceptions
    from typer._click.utils import echo
except ImportError:  # older typer depends on click itself
    from click import exceptions as click_exceptions
    from click.utils import echo

from frfid_cli import fit, measure, simulate, tune

app = typer.Typer(
    name="frfid",
    help=(
        "Closed-loop FRF identification, least-squares transfer-function fits, "
        "loop-shaped controllers and bilateral teleoperation simulation.\n\n"
        "Pipeline: frfid measure -> frfid fit -> frfid tune -> frfid simulate "
        "(or all at once: frfid pipeline)."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

measure.register(app)
fit.register(app)
tune.register(app)
simulate.register(app)


def main(argv: list[str] | None = None) -> None:
    """Console-script entry point.

    A usage mistake (unknown option, a value that does not parse) prints one line,
    ``frfid: error: <command>: <what was wrong>``, and exits with status 2.
    """
    try:
        code = app(args=argv, prog_name="frfid", standalone_mode=False)
    except click_exceptions.NoArgsIsHelpError as exc:
        echo(exc.ctx.get_help() if exc.ctx else str(exc))
        code = 0
    except click_exceptions.UsageError as exc:
        where = exc.ctx.command_path if exc.ctx else "frfid"
        message = " ".join(exc.format_message().split())
        echo(f"frfid: error: {where}: {message} (see '{where} --help')", err=True)
        code = 2
    except typer.Abort:
        echo("frfid: aborted", err=True)
        code = 130
    sys.exit(code if isinstance(code, int) else 0)
