"""CLI for the tune stage: ``frfid tune [FILE]``.

Parsing, calling the library and printing only; the numerics live in :mod:`frfid.tune`.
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
    fail,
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



class Basis(StrEnum):
    model = "model"
    frf = "frf"


class NotchMode(StrEnum):
    none = "none"
    auto = "auto"


def register(app: typer.Typer) -> None:
    """Add ``tune`` to the application."""
    app.command("tune")(tune)


def tune(
    file: file_argument("frfid HDF5 file with /fit (for --on model) and/or /frf.") = None,
    robot: RobotFileOption = None,
    joint: Annotated[
        int | None,
        typer.Option(help="Tune only this joint (1-based). Default: every joint.",
                     show_default=False),
    ] = None,
    bandwidth: Annotated[
        float,
        typer.Option(help="Wanted open-loop gain crossover in Hz (|L| = 1 there).")
    ] = defaults.BANDWIDTH_HZ,
    phase_margin: Annotated[
        float,
        typer.Option(help="Phase-margin target at the crossover, deg (0-90)."),
    ] = defaults.PHASE_MARGIN_DEG,
    on: Annotated[
        Basis,
        typer.Option(help="Design on the fitted model (/fit) or directly on the measured FRF"
                     " lines (/frf, non-parametric)."),
    ] = Basis.model,
    integrator_ratio: Annotated[
        float,
        typer.Option(help="Integrator zero wi = 2 pi bandwidth / this (costs atan(1/ratio)"
                     " of phase at crossover: 11.3 deg for 5)."),
    ] = 5.0,
    lowpass_ratio: Annotated[
        float,
        typer.Option(help="Low-pass pole wlp = 2 pi bandwidth x this (costs atan(1/ratio)"
                     " at crossover)."),
    ] = 5.0,
    max_lead_ratio: Annotated[
        float,
        typer.Option(help="Cap on the lead's pole/zero ratio wp/wz (20: at most 64.8 deg of"
                     " lead, 26 dB of extra high-frequency gain)."),
    ] = 20.0,
    rate: Annotated[
        float,
        typer.Option(help="Sample rate of the discrete controller in Hz (Tustin, prewarped at"
                     " the crossover)."),
    ] = defaults.RATE_HZ,
    min_coherence: Annotated[
        float,
        typer.Option(help="FRF lines with a lower coherence are not used (0 keeps all)."),
    ] = defaults.MIN_COHERENCE,
    notch: Annotated[
        NotchMode,
        typer.Option(help="auto: find the flexible modes on the measured FRF (resonance peaks"
                     " above 2x the bandwidth), notch each, design the loop on the notched"
                     " plant and check GM >= 6 dB at every phase crossover on the FRF"
                     " (docs/TUNE.md)."),
    ] = NotchMode.none,
    best_effort: Annotated[
        bool,
        typer.Option("--best-effort", help="When the phase-margin target is out of reach, save"
                     " the best achievable controller (with a warning) instead of failing."),
    ] = False,
    force: force_option("Replace existing /tune/joint<k> groups.") = False,
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="Design and check, but do not write the file.")
    ] = False,
    json_out: json_option("Print the results as JSON.") = False,
    plot: Annotated[
        Path | None,
        typer.Option(help="Write one PNG per joint into this folder: open-loop Bode (model and"
                     " FRF) with margins, |S| and |T|, Nyquist, step response.",
                     show_default=False),
    ] = None,
) -> None:
    """Design each joint's controller C(s) = k (s/wz+1)/(s/wp+1) (s+wi)/s 1/(s/wlp+1).

    The open loop L = H C crosses 0 dB at --bandwidth exactly (on the data
    it is designed on) with the --phase-margin target; the same controller
    is checked on the fitted model (margins, closed-loop poles) and on the
    FRF (margins, Nyquist count), and sampled at --rate. Results go to
    /tune/joint<k>. A target that is out of reach, or a controller that does
    not stabilise its plant, is reported and nothing is saved (exit status 2).
    """
    from frfid.workflow.tune import TuneOptions, run_tune

    options = TuneOptions(
        joint=joint, bandwidth_hz=bandwidth, phase_margin_deg=phase_margin, on=on.value,
        integrator_ratio=integrator_ratio, lowpass_ratio=lowpass_ratio,
        max_lead_ratio=max_lead_ratio, rate_hz=rate, min_coherence=min_coherence,
        notch=notch.value, best_effort=best_effort, force=force, dry_run=dry_run,
        plot_dir=plot,
    )
    with user_errors():
        path = stage_file(file, robot)
        with progress_bar("tuning", enabled=not json_out) as update:
            res = run_tune(path, options, progress=update)
    if json_out:
        print_json(res.to_json())
    else:
        for r in res.results:
            _print_table(r)
        for r in res.results:
            for w in r.warnings:
                err_console.print(f"frfid: warning: {spelled(w)}", markup=False, soft_wrap=True)
        for p in res.plots:
            console.print(f"wrote {p}", markup=False)
    if res.problems:
        fail(spelled("not saved: " + "; ".join(res.problems)))
    if not json_out:
        if res.saved and not res.rewritten:
            console.print(f"kept {path}:/tune (the same design as the earlier one; file not"
                          " rewritten)", markup=False)
        elif res.saved:
            replaced = res.replaced
            note = f" (replaced {', '.join('/tune/' + n for n in replaced)})" if replaced else ""
            console.print(f"wrote {path}:/tune{note}", markup=False)
        else:
            console.print("dry run: nothing written", markup=False)


def _f(v: float | None, fmt: str = ".2f") -> str:
    return "-" if v is None else format(v, fmt)


def _gm(v: float | None) -> str:
    return "inf" if v is None else f"{v:.2f}"


def _crossings(m: Any) -> str:
    if not m.phase_crossovers_hz:
        return "-"
    pairs = list(zip(m.phase_crossovers_hz, m.gain_margins_db, strict=True))
    text = ", ".join(f"{f:.3g} Hz: {g:.1f}" for f, g in pairs[:6])
    return text + (f" (+{len(pairs) - 6} more)" if len(pairs) > 6 else "")


def _stable(m: Any) -> str:
    if m.stable is None:
        return f"undecided ({m.stability_method})"
    word = "yes" if m.stable else f"NO ({m.unstable_closed_loop_poles} RHP)"
    return f"{word} ({m.stability_method})"


def _print_table(r: Any) -> None:
    d = r.design
    p = d.params
    title = (f"{r.plant.name}: designed on the {d.designed_on}, target {d.spec.bandwidth_hz:g} Hz"
             f" / {d.spec.phase_margin_deg:g} deg" + ("" if d.feasible else " (INFEASIBLE)"))
    table = Table(title=title, title_justify="left")
    table.add_column("figure")
    columns = [(name, m) for name, m in (("model", r.margins_model), ("FRF", r.margins_frf))
               if m is not None]
    for name, _ in columns:
        table.add_column(name, justify="right")
    rows = [
        ("crossover (Hz)", lambda m: ", ".join(f"{c:.3f}" for c in m.crossovers_hz) or "-"),
        ("phase margin (deg)", lambda m: _f(m.phase_margin_deg)),
        ("gain margin upper (dB)", lambda m: _gm(m.gain_margin_upper_db)),
        ("gain margin lower (dB)", lambda m: _f(m.gain_margin_lower_db)),
        ("phase crossovers (Hz: GM dB)", _crossings),
        ("peak sensitivity Ms, peak |S| (dB)",
         lambda m: f"{m.peak_sensitivity_db:.2f} at {m.peak_sensitivity_hz:.3g} Hz"),
        ("modulus margin 1/Ms", lambda m: f"{m.modulus_margin:.3f}"),
        ("peak |T| (dB)", lambda m: f"{m.peak_complementary_db:.2f}"),
        ("closed-loop -3 dB bandwidth (Hz)", lambda m: _f(m.closed_loop_bandwidth_hz)),
        ("closed-loop stable", _stable),
    ]
    for label, fn in rows:
        table.add_row(label, *[fn(m) for _, m in columns])
    sampled = _f(r.phase_margin_sampled_deg)
    stable_s = {None: "", True: ", stable", False: ", UNSTABLE"}[r.sampled_stable]
    table.add_row(f"sampled at {r.rate_hz:g} Hz: PM (deg)", f"{sampled}{stable_s}",
                  *([""] * (len(columns) - 1)))
    console.print(table)
    console.print(
        f"  C(s): k = {p.k:.4g} N m/rad, wz = {p.wz:.4g}, wp = {p.wp:.4g}, wi = {p.wi:.4g},"
        f" wlp = {p.wlp:.4g} rad/s (lead ratio {p.lead_ratio:.3g}, lead phase"
        f" {d.lead_phase_deg:.1f} deg)",
        markup=False, highlight=False,
    )
    nd = r.notch_design
    if nd is not None:
        modes = ", ".join(f"{m.f_hz:.3g} Hz ({m.prominence_db:.1f} dB, zeta {m.zeta:.3f})"
                          for m in nd.modes) or "none"
        console.print(f"  flexible modes on the FRF: {modes}", markup=False, highlight=False)
        for n in nd.notches:
            console.print(f"  notch {n.f_hz:.4g} Hz: zeta_z {n.zeta_z:.4g}, zeta_p {n.zeta_p:.4g}"
                          f" (depth {n.depth_db:.1f} dB, width {n.width_hz:.3g} Hz)",
                          markup=False, highlight=False)
        for line in nd.log:
            console.print(f"  repair: {line}", markup=False, highlight=False)
    from frfid.tune.step import step_line, step_metrics

    step = step_metrics(r)
    if step is not None:
        console.print("  " + step_line(step), markup=False, highlight=False)
    if not d.feasible:
        console.print(f"  {d.message}", markup=False, highlight=False)
