"""CLI for the fit stage: ``frfid fit [FILE]``.

Parsing, calling the library and printing only; the numerics live in :mod:`frfid.fit`.
"""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from frfid import defaults
from frfid_cli.common import (
    RobotFileOption,
    console,
    err_console,
    file_argument,
    force_option,
    json_option,
    print_json,
    progress_bar,
    spelled,
    stage_file,
    user_errors,
)

__all__ = ["register"]



class Weighting(StrEnum):
    auto = "auto"
    std = "std"
    relative = "relative"
    coherence = "coherence"
    uniform = "uniform"
    user = "user"


def register(app: typer.Typer) -> None:
    """Add ``fit`` to the application."""
    app.command("fit")(fit)


def fit(
    file: file_argument("HDF5 file with a /frf group (an frfid measurement or an analyser"
                        " export).") = None,
    robot: RobotFileOption = None,
    order: Annotated[
        str,
        typer.Option(
            help="NUM/DEN: numerator degree / number of poles, fixed integrators included."
            " 0/2 with --integrators 1 is the joint model K/(s (tau s + 1)); 2/4 adds a"
            " resonance/anti-resonance pair.",
        ),
    ] = "0/2",
    integrators: Annotated[
        int, typer.Option(help="Fixed poles at the origin (0, 1 or 2), counted in DEN.")
    ] = 1,
    delay: Annotated[
        bool, typer.Option("--delay", help="Also fit an input delay T >= 0 (s).")
    ] = False,
    minimum_phase: Annotated[
        bool, typer.Option("--minimum-phase", help="Keep the fitted zeros in the left half plane.")
    ] = False,
    weighting: Annotated[
        Weighting,
        typer.Option(
            help="Weight of each line's complex error: std = 1/H_std (auto's choice when the"
            " file has /frf/H_std), relative = 1/|H| (auto's choice otherwise), coherence ="
            " sqrt(g2/(1-g2))/|H|, uniform = 1, user = --weights.",
        ),
    ] = Weighting.auto,
    weights: Annotated[
        Path | None,
        typer.Option(help="Text file with one weight per line of /frf/freq (implies"
                     " --weighting user).", show_default=False),
    ] = None,
    fmin: Annotated[
        float | None,
        typer.Option(help="Lowest fitted frequency in Hz. Default: the lowest usable line"
                     " (see --min-coherence, --max-rel-std).", show_default=False),
    ] = None,
    fmax: Annotated[
        float | None,
        typer.Option(
            help="Highest fitted frequency in Hz. Default for the joint model: 20 Hz, or half"
            " the frequency where a flexible mode starts to show (|H| w^2 falls 10 % below its"
            " running maximum), or the highest usable line, whichever is lowest; other"
            " orders: the highest usable line.",
            show_default=False,
        ),
    ] = None,
    mode_hz: Annotated[
        float | None,
        typer.Option(
            "--mode-band",
            help="Fit the one resonance near this frequency in Hz over its mode band: the"
            " lines around its peak within 20 dB of it (instead of --fmin/--fmax; meant for"
            " --order 2/2 --integrators 0). A wider band holds the neighbouring modes and a"
            " second anti-resonance, which bias a one-mode model's damping.",
            show_default=False,
        ),
    ] = None,
    exclude: Annotated[
        str,
        typer.Option(help="Lines to leave out, in Hz: values or ranges, e.g. 50,99.5-100.5."),
    ] = "",
    min_coherence: Annotated[
        float,
        typer.Option(help="Lines whose coherence is below this are not fitted (0 keeps all)."),
    ] = defaults.MIN_COHERENCE,
    max_rel_std: Annotated[
        float,
        typer.Option(help="Lines whose relative standard deviation H_std/|H| is above this"
                     " are not fitted (inf keeps all)."),
    ] = defaults.MAX_REL_STD,
    all_elements: Annotated[
        bool, typer.Option("--all", help="Also fit the off-diagonal (coupling) elements.")
    ] = False,
    zoh: Annotated[
        bool,
        typer.Option(
            "--zoh/--no-zoh",
            help="When the file records a sample rate fs (/experiment), take the zero-order"
            " hold's half-sample delay 1/(2 fs) s as known: removed from the data before the"
            " fit, not part of the stored model.",
        ),
    ] = True,
    force: force_option("Replace an existing /fit group.") = False,
    json_out: json_option("Print the results as JSON.") = False,
    plot: Annotated[
        Path | None,
        typer.Option(help="Write one Bode PNG per fitted element into this folder.",
                     show_default=False),
    ] = None,
) -> None:
    """Fit transfer functions to each joint's FRF and store them in the file under /fit.

    Weighted complex least squares (Levy start, Sanathanan-Koerner iterations, output-error
    refinement) with stable poles; prints K, tau, J = tau/K, b = 1/K (or the chosen
    order's parameters) with standard errors, and the fit quality ARE, MRE and chi2
    (about 1 when the misfit is measurement noise).
    """
    from frfid.workflow.fit import FitOptions, run_fit

    options = FitOptions(
        order=order, integrators=integrators, delay=delay, minimum_phase=minimum_phase,
        weighting=weighting.value, weights_file=weights, fmin=fmin, fmax=fmax,
        mode_hz=mode_hz, exclude=exclude, min_coherence=min_coherence, max_rel_std=max_rel_std,
        all_elements=all_elements, zoh=zoh, force=force, plot_dir=plot,
    )
    with user_errors():
        path = stage_file(file, robot)
        with progress_bar("fitting", enabled=not json_out) as update:
            res = run_fit(path, options, progress=update)
    if json_out:
        print_json(res.to_json())
        return
    fits = res.fits
    _print_table(fits)
    for r in fits.results:
        for w in r.warnings:
            err_console.print(f"frfid: warning: {spelled(w)}", markup=False, highlight=False)
    for name, reason in fits.skipped.items():
        err_console.print(f"frfid: warning: {name} not fitted: {spelled(reason)}",
                          markup=False)
    if res.rewritten:
        note = " (replaced the earlier /fit)" if res.replaced else ""
        console.print(f"wrote {path}:/fit{note}", markup=False)
    else:
        console.print(f"kept {path}:/fit (the same fit as the earlier one; file not rewritten)",
                      markup=False)
    for p in res.plots:
        console.print(f"wrote {p}", markup=False)


def _hold_text(settings: dict[str, Any], known_delay_s: float) -> str:
    """Which input kind was assumed and what hold delay that removed (docs/IMPORT.md)."""
    kind = settings.get("input_kind")
    if known_delay_s:
        return f"held command: 1/(2 fs) = {known_delay_s * 1e3:.4g} ms removed"
    if kind == "command":
        return "held command: none removed (--no-zoh)"
    if kind == "measured":
        return "measured: none (no hold)"
    return "unknown (no /experiment): none"


def _pm(value: float, std: float) -> str:
    return f"{value:.4g} ± {std:.2g}"


def _print_table(fits: Any) -> None:
    for res in fits.results:
        q, a = res.quality, res.above
        table = Table(title=f"{res.name}: {res.structure.form}", title_justify="left")
        table.add_column("parameter")
        table.add_column("value ± std", justify="right")
        for name, p in res.params.items():
            table.add_row(name, _pm(p["value"], p["std"]))
        lo, hi = res.band_hz
        table.add_row("band (Hz)", f"{lo:.3g}-{hi:.3g} ({q.n_lines} lines; {res.band_rule})")
        table.add_row("weighting", res.weighting)
        table.add_row("input, hold delay", _hold_text(fits.settings, res.known_delay_s))
        table.add_row("ARE / MRE", f"{q.are:.2%} / {q.mre:.2%}")
        chi = "-" if q.chi2 is None else f"{q.chi2:.3g} ({q.verdict})"
        table.add_row("chi2", chi)
        if a.n_lines:
            table.add_row("above band", f"ARE {a.are:.1%}, MRE {a.mre:.1%} ({a.n_lines} lines)")
        console.print(table)
        if res.band_rule.startswith("flex guard") and a.n_lines:
            console.print(
                f"note: {res.name}: the FRF shows a flexible mode ({res.band_rule}) that"
                f" {res.structure.form} ignores; fitted below it, to {hi:.3g} Hz; above the"
                f" band the model misses by ARE {a.are:.0%}, MRE {a.mre:.0%} (--order 2/4"
                " fits the mode).",
                markup=False, highlight=False,
            )
