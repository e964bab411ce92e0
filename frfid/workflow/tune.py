"""The tune stage's workflow: a file's ``/fit`` and ``/frf`` -> controllers -> ``/tune``.

:func:`run_tune` (``path, TuneOptions -> TuneStageResult``) is what ``frfid tune`` and the
pipeline call; the numerics are :func:`frfid.tune.evaluate.tune_joint`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from frfid import defaults
from frfid.errors import FrfidError
from frfid.h5check import in_check_session
from frfid.workflow.common import Progress, check_plot_folder

__all__ = ["TuneOptions", "TuneStageResult", "run_tune"]


@dataclass(frozen=True)
class TuneOptions:
    """The settings of one tune run (``frfid tune``'s options, Python names).

    Attributes
    ----------
    joint : int or None
        Tune only this joint (1-based); None: every joint.
    bandwidth_hz : float
        Wanted open-loop gain crossover, Hz.
    phase_margin_deg : float
        Phase-margin target at the crossover, deg.
    on : {"model", "frf"}
        Design on the fitted model (``/fit``) or on the measured FRF lines (``/frf``).
    integrator_ratio, lowpass_ratio, max_lead_ratio : float
        See :class:`frfid.tune.design.DesignSpec`.
    rate_hz : float
        Sample rate of the discrete controller, Hz.
    min_coherence : float
        FRF lines with a lower coherence are not used.
    notch : {"none", "auto"}
        Notch the flexible modes found on the FRF (docs/TUNE.md).
    best_effort : bool
        Save the best achievable controller when the phase-margin target is out of reach.
    force : bool
        Replace existing ``/tune/joint<k>`` groups.
    dry_run : bool
        Design and check, but do not write the file.
    plot_dir : Path or None
        Write one figure per joint into this folder.
    """

    joint: int | None = None
    bandwidth_hz: float = defaults.BANDWIDTH_HZ
    phase_margin_deg: float = defaults.PHASE_MARGIN_DEG
    on: str = "model"
    integrator_ratio: float = 5.0
    lowpass_ratio: float = 5.0
    max_lead_ratio: float = 20.0
    rate_hz: float = defaults.RATE_HZ
    min_coherence: float = defaults.MIN_COHERENCE
    notch: str = "none"
    best_effort: bool = False
    force: bool = False
    dry_run: bool = False
    plot_dir: Path | None = None


@dataclass
class TuneStageResult:
    """What one tune run produced.

    Attributes
    ----------
    path : Path
    results : list of frfid.tune.evaluate.TuneResult
        One per joint tuned.
    saved : bool
        ``/tune`` was written (no problems, not a dry run).
    replaced : list of str
        The ``/tune/joint<k>`` groups replaced.
    problems : list of str
        Why a controller is not acceptable (then nothing was saved).
    plots : list of Path
    rewritten : bool
        The file was written. False when nothing was saved, or when the new ``/tune``
        groups equal the earlier ones (a re-run with the same fit and settings): the file,
        its timestamps and its modification time are kept
        (:func:`frfid.fileformat.update_file`, ``keep_unchanged``).
    """

    path: Path
    results: list[Any]
    saved: bool
    replaced: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    plots: list[Path] = field(default_factory=list)
    rewritten: bool = False

    def to_json(self) -> dict[str, Any]:
        """The run as a JSON-serialisable dict (what ``frfid tune --json`` prints)."""
        from frfid.tune.step import step_metrics

        return {
            "file": str(self.path),
            "saved": self.saved,
            "replaced": self.replaced,
            "rewritten": self.rewritten,
            "joints": [{**r.summary(), "step": step_metrics(r)} for r in self.results],
            "problems": self.problems,
            "plots": [str(p) for p in self.plots],
        }

    def raise_problems(self) -> None:
        """Raise the stage's one-line error when a controller was not acceptable.

        Raises
        ------
        FrfidError
            ``not saved: <problem>; <problem>...``
        """
        if self.problems:
            raise FrfidError("not saved: " + "; ".join(self.problems))


@in_check_session
def run_tune(
    path: str | Path, options: TuneOptions = TuneOptions(), *, progress: Progress | None = None
) -> TuneStageResult:
    """The tune stage: design, check and (when acceptable) store each joint's controller.

    A design with a problem (target out of reach, a loop it does not stabilise) is
    reported in ``problems`` and nothing is saved; :meth:`TuneStageResult.raise_problems`
    turns that into the stage's error.

    Parameters
    ----------
    path : str or Path
        An frfid file with ``/fit`` (``on="model"``) and/or ``/frf``.
    options : TuneOptions
    progress : callable, optional
        ``progress(fraction)`` over the joints.

    Returns
    -------
    TuneStageResult

    Raises
    ------
    FrfidError
        A bad option, a missing file or group, or existing groups without ``force``
        (checked before designing).

    Examples
    --------
    >>> res = run_tune("data/slave.h5", TuneOptions(bandwidth_hz=3.0, force=True))  # doctest: +SKIP
    >>> res.raise_problems()  # doctest: +SKIP
    """
    from frfid.fileformat import check_updatable
    from frfid.tune.design import DesignSpec
    from frfid.tune.evaluate import tune_joint
    from frfid.tune.store import existing_tunes, read_joint_plants, write_tunes

    path = Path(path)
    o = options
    check_plot_folder(o.plot_dir)
    if not path.exists():
        raise FrfidError(f"{path}: file not found (make it with frfid measure, then frfid fit)")
    spec = DesignSpec(o.bandwidth_hz, o.phase_margin_deg, o.integrator_ratio, o.lowpass_ratio,
                      o.max_lead_ratio)
    from frfid.fileformat import content_stamp, file_version

    stamp = content_stamp(path, ("frf", "fit"))  # before the read: see write_tunes
    plants = read_joint_plants(path, None if o.joint is None else [o.joint], o.min_coherence)
    clash = existing_tunes(path, [p.name for p in plants])
    if clash and not o.force and not o.dry_run:
        raise FrfidError(
            f"{path}: /tune/{clash[0]}: exists from an earlier tune; use `force=True` to replace it"
        )
    if not o.dry_run:
        check_updatable(path)  # a read-only file fails now, not after the design
    results = []
    for i, plant in enumerate(plants):
        results.append(tune_joint(plant, spec, o.on, o.rate_hz, o.best_effort, o.notch))
        if progress is not None:
            progress((i + 1) / len(plants))
    plots = []
    if o.plot_dir is not None:
        from frfid.tune.plots import plot_tune

        plots = [plot_tune(r, Path(o.plot_dir) / f"tune_{r.plant.name}.png") for r in results]
    problems = [p for r in results for p in r.problems]
    replaced: list[str] = []
    saved = rewritten = False
    if not problems and not o.dry_run:
        before = file_version(path)
        replaced = write_tunes(path, results, force=o.force, stamp=stamp)
        saved, rewritten = True, file_version(path) != before
    return TuneStageResult(path=path, results=results, saved=saved, replaced=replaced,
                           problems=problems, plots=plots, rewritten=rewritten)
