"""The ``frfid`` Typer application: measure, show, fit, tune, simulate, pipeline."""

from __future__ import annotations

import typer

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


def main() -> None:
    """Console-script entry point."""
    app()
