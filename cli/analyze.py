"""CLI for the analyses: ``frfid analyze zwidth | transparency | delay``.

Parsing and printing only; the work is :mod:`frfid.analyze.workflow`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from frfid.describe import strict_json
from frfid_cli.common import console, json_option, print_json, progress_bar, user_errors

__all__ = ["register"]

_PARAMS_HELP = ("Analysis settings (TOML); default the built-in analyze/default.toml "
                "(docs/ANALYZE.md).")
_OUT_HELP = "Results file (HDF5); the analysis' group is replaced, others are kept."
_WORKERS_HELP = ("Local worker processes for the independent simulations; 1 runs in this "
                 "process. Default: chosen by measurement: the cheapest task runs here, and "
                 "the others go to a pool of the CPUs available (at most one per task) only "
                 "if their estimated time here is long enough to pay for the pool's start "
                 "(~7 s): the delay study gets a pool, the default zwidth study does not. The "
                 "results do not depend on it.")
_SCHEDULER_HELP = ("Run on a Dask cluster: the scheduler's address, tcp://host:port "
                   "(pip install \"frfid[cluster]\"), as frfid sweep --scheduler.")
_TIMEOUT_HELP = "Seconds to wait for the Dask scheduler to answer."


def _num(value: Any, fmt: str = ".4g") -> str:
    return "-" if value is None else format(value, fmt)


def _print_zwidth(rep: dict[str, Any]) -> None:
    for r in rep["results"]:
        table = Table(title=f"{rep['robot']} joint {r['joint']} at {r['rate_hz']:g} Hz "
                      f"(physical damping b = {r['physical_damping_n_m_s_per_rad']:.4g} "
                      "N m s/rad)", title_justify="left")
        for col in ("B (N m s/rad)", "largest stable K (N m/rad)", "passive K (Colgate)",
                    "ratio"):
            table.add_column(col, justify="right")
        for b, k, kp, ratio, cens in zip(
                r["damping_n_m_s_per_rad"], r["k_boundary_n_m_per_rad"],
                r["k_passive_n_m_per_rad"], r["ratio_to_passive"], r["censored"], strict=True):
            kp_text = _num(kp) if kp is not None and kp > 0 else "none"
            table.add_row(_num(b), (">= " if cens else "") + _num(k), kp_text, _num(ratio, ".3g"))
        console.print(table)
    for rate, ratio in rep["min_ratio_to_passive"].items():
        console.print(f"{rate} Hz: smallest simulated / passive stiffness ratio "
                      f"{_num(ratio, '.3g')} (>= 1: the boundary is at or above Colgate's line)",
                      highlight=False, markup=False)
    for kind, path in rep["files"].items():
        console.print(f"{kind}: {path}", highlight=False, markup=False)


def register(app: typer.Typer) -> None:
    """Add the ``analyze`` command group to the application."""
    group = typer.Typer(
        help="Teleoperation analyses: Z-width of a haptic joint, frequency-domain "
        "transparency of the two-port, communication delay and passivity control.",
        no_args_is_help=True, rich_markup_mode=None,
    )
    app.add_typer(group, name="analyze")

    @group.command("zwidth")
    def zwidth(
        robot: Annotated[str, typer.Option(
            help="Robot rendering the wall: master, slave or a robot .toml.")] = "master",
        rate_hz: Annotated[float | None, typer.Option(
            "--rate-hz", help="Rendering rate, Hz (default zwidth.rate_hz); the "
            "settings' compare_rates_hz run too.")] = None,
        joint: Annotated[list[int] | None, typer.Option(
            help="Joint number (1-based); repeat for several; default all.")] = None,
        params: Annotated[Path | None, typer.Option(help=_PARAMS_HELP)] = None,
        out: Annotated[Path, typer.Option(help=_OUT_HELP)] = Path("results/analyze.h5"),
        plot: Annotated[Path | None, typer.Option(
            help="Folder for zwidth_<robot>.png; default analyze_plots beside --out.")] = None,
        no_plot: Annotated[bool, typer.Option("--no-plot", help="Write no figure.")] = False,
        workers: Annotated[int | None, typer.Option(help=_WORKERS_HELP)] = None,
        scheduler: Annotated[str | None, typer.Option(help=_SCHEDULER_HELP)] = None,
        timeout: Annotated[float, typer.Option(help=_TIMEOUT_HELP)] = 10.0,
        json: json_option("Print the report as JSON on stdout.") = False,
    ) -> None:
        """Z-width: the stable virtual walls (K, B) each joint renders when sampled.

        Bisection in K for every B of the grid (a simulated joint with its inertia,
        flexible mode, Coulomb friction, encoder quantisation and actuator limit),
        against Colgate & Schenkel's passivity bound K < 2 (b - |B|) / T. The
        bisections of the rates, joints and (with several workers) parts of the
        damping grid run in parallel (--workers, --scheduler).
        """
        from frfid.analyze.workflow import run_zwidth

        with user_errors({"rate_hz": "--rate-hz", "workers": "--workers"}), \
                progress_bar("zwidth", enabled=not json) as update:
            rep = run_zwidth(robot, params=params, rate_hz=rate_hz, joints=joint, out=out,
                             plot_dir=plot, plots=not no_plot, progress=update,
                             workers=workers, scheduler=scheduler, timeout_s=timeout,
                             message=update.say)
        if json:
            print_json(strict_json(rep))
        else:
            _print_zwidth(rep)

    @group.command("transparency")
    def transparency(
        models: Annotated[str, typer.Option(
            help="'files': the fits and tuned controllers stored in --master and --slave "
            "(/fit, /tune); 'robots': the robot files' second-order parts with controllers "
            "designed at 4 Hz.")] = "files",
        master: Annotated[Path, typer.Option(help="The master's frfid file (/fit).")] = Path(
            "data/master.h5"),
        slave: Annotated[Path, typer.Option(
            help="The slave's frfid file (/fit, /tune).")] = Path("data/slave.h5"),
        plant: Annotated[str | None, typer.Option(
            help="Robots' plants: true or fitted (default transparency.plant).")] = None,
        params: Annotated[Path | None, typer.Option(help=_PARAMS_HELP)] = None,
        out: Annotated[Path, typer.Option(help=_OUT_HELP)] = Path("results/analyze.h5"),
        plot: Annotated[Path | None, typer.Option(
            help="Folder for transparency.png; default analyze_plots beside --out.")] = None,
        no_plot: Annotated[bool, typer.Option("--no-plot", help="Write no figure.")] = False,
        json: json_option("Print the report as JSON on stdout.") = False,
    ) -> None:
        """Hybrid matrix H(jw) of the linearised master-controller-slave two-port.

        Convention [F_h; -v_e] = H [v_h; F_e] (Hannaford 1989); prints the transmitted
        impedance Z_t against the impedance environment's Z_e and Llewellyn's
        absolute-stability test.
        """
        from frfid.analyze.workflow import run_transparency

        with user_errors():
            rep = run_transparency(params=params, models=models, master_path=master,
                                   slave_path=slave, plant=plant, out=out, plot_dir=plot,
                                   plots=not no_plot)
        if json:
            print_json(strict_json(rep))
            return
        s = rep["summary"]
        table = Table(title="Z_t / Z_e (transmitted over environment impedance)",
                      title_justify="left")
        for col in ("f (Hz)", "|Z_t/Z_e| (dB)", "phase (deg)"):
            table.add_column(col, justify="right")
        for row in s["at"]:
            table.add_row(f"{row['freq_hz']:.3g}", f"{row['zt_over_ze_db']:+.3f}",
                          f"{row['zt_over_ze_phase_deg']:+.2f}")
        console.print(table)
        console.print(
            f"within 3 dB up to {s['transparent_band_hz']:.3g} Hz; Llewellyn: min eta "
            f"{s['min_llewellyn_eta']:.3g}, min Re h11 {s['min_re_h11']:.3g} N s/m, min Re "
            f"h22 {s['min_re_h22']:.3g} m/(N s): absolutely stable "
            f"{'yes' if s['absolutely_stable'] else 'NO'}", highlight=False, markup=False)
        for kind, path in rep["files"].items():
            console.print(f"{kind}: {path}", highlight=False, markup=False)

    @group.command("delay")
    def delay(
        models: Annotated[str, typer.Option(
            help="'files' (--master, --slave /fit and /tune) or 'robots'.")] = "files",
        master: Annotated[Path, typer.Option(help="The master's frfid file (/fit).")] = Path(
            "data/master.h5"),
        slave: Annotated[Path, typer.Option(
            help="The slave's frfid file (/fit, /tune).")] = Path("data/slave.h5"),
        params: Annotated[Path | None, typer.Option(help=_PARAMS_HELP)] = None,
        out: Annotated[Path, typer.Option(help=_OUT_HELP)] = Path("results/analyze.h5"),
        plot: Annotated[Path | None, typer.Option(
            help="Folder for delay.png; default analyze_plots beside --out.")] = None,
        no_plot: Annotated[bool, typer.Option("--no-plot", help="Write no figure.")] = False,
        workers: Annotated[int | None, typer.Option(help=_WORKERS_HELP)] = None,
        scheduler: Annotated[str | None, typer.Option(help=_SCHEDULER_HELP)] = None,
        timeout: Annotated[float, typer.Option(help=_TIMEOUT_HELP)] = 10.0,
        json: json_option("Print the report as JSON on stdout.") = False,
    ) -> None:
        """Largest stable round-trip delay, and the scenario with passivity control.

        Bisection of the round-trip delay of the plain position/force architecture in
        each environment (stable: no divergence, one contact per touch, bounded force),
        then the scenario with passivity control at the settings' round trip (700 ms)
        and at the grid's. The bisections (one per environment) and the single runs
        run in parallel (--workers, --scheduler).
        """
        from frfid.analyze.workflow import run_delay

        with user_errors({"workers": "--workers"}), \
                progress_bar("delay", enabled=not json) as update:
            rep = run_delay(params=params, models=models, master_path=master,
                            slave_path=slave, out=out, progress=update, plot_dir=plot,
                            plots=not no_plot, workers=workers, scheduler=scheduler,
                            timeout_s=timeout, message=update.say)
        if json:
            print_json(strict_json(rep))
            return
        table = Table(title="communication delay (round trip)", title_justify="left")
        for col in ("environment", "control", "round trip", "result", "max |e_pos|",
                    "max |e_F|", "max |e_F| outside"):
            table.add_column(col, justify="right")
        for env, pl in rep["plain"].items():
            unstable = pl["unstable_round_trip_s"]
            _delay_row(table, env, "none (bisection)", pl["largest_stable"],
                       "largest stable" + ("" if unstable is None
                                           else f" ({1e3 * unstable:.0f} ms not)"))
            for control, runs in rep["passivity"].items():
                _delay_row(table, env, control, runs[env], None)
        console.print(table)
        _print_delay_grid(rep)
        for kind, path in rep["files"].items():
            console.print(f"{kind}: {path}", highlight=False, markup=False)


def _delay_row(table: Table, env: str, control: str, run: dict, result: str | None) -> None:
    """One row of the delay table: a run's round trip, stability and errors."""
    if result is None:
        # the reason without its details (contacts per touch: in --json and the file)
        result = "stable" if run["stable"] else f"NOT stable: {run['reason'].split(' (')[0]}"
    pos = run["max_position_error_m"]
    table.add_row(env, control, f"{1e3 * run['round_trip_s']:.0f} ms", result,
                  _num(None if pos is None else 1e3 * pos, ".3g") + " mm",
                  _num(run["max_force_error_n"], ".3g") + " N",
                  _num(run["max_force_error_outside_n"], ".3g") + " N")


def _print_delay_grid(rep: dict[str, Any]) -> None:
    """Stability of each passivity control at the grid's round trips (max e_pos)."""
    rts = rep["settings"].get("grid_round_trip_s") or []
    if not rts:
        return
    table = Table(title="passivity control across round trips: stable (max |e_pos|) or NOT",
                  title_justify="left")
    table.add_column("environment")
    table.add_column("control")
    for rt in rts:
        table.add_column(f"{1e3 * rt:.0f} ms", justify="right")
    for control, by_env in rep["grid"].items():
        for env, runs in by_env.items():
            cells = [f"{1e3 * r['max_position_error_m']:.3g} mm" if r["stable"] else "NOT"
                     for r in runs]
            table.add_row(env, control, *cells)
    console.print(table)
