"""The fit stage's workflow: a file's ``/frf`` -> fitted models -> ``/fit`` (-> figures).

:func:`run_fit` (``path, FitOptions -> FitStageResult``) is what ``frfid fit`` and the
pipeline call; the numerics are :func:`frfid.fit.api.fit_file` / :func:`frfid.fit.fit_frf`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from frfid import defaults
from frfid.errors import FrfidError
from frfid.h5check import in_check_session
from frfid.workflow.common import Progress, check_plot_folder

__all__ = ["FitOptions", "FitStageResult", "run_fit"]


@dataclass(frozen=True)
class FitOptions:
    """The settings of one fit run (``frfid fit``'s options, Python names).

    Attributes
    ----------
    order : str
        ``"NUM/DEN"``: numerator degree / number of poles, fixed integrators included.
    integrators : int
        Fixed poles at the origin (0, 1 or 2), counted in DEN.
    delay : bool
        Also fit an input delay T >= 0, s.
    minimum_phase : bool
        Keep the fitted zeros in the left half plane.
    weighting : {"auto", "std", "relative", "coherence", "uniform", "user"}
    weights_file : Path or None
        Text file with one weight per FRF line (implies ``weighting="user"``).
    fmin, fmax : float or None
        Fitted band, Hz (None: chosen from the data, :mod:`frfid.fit.band`).
    mode_hz : float or None
        Fit the resonance near this frequency over its mode band (the lines within 20 dB
        of its peak, :func:`frfid.fit.band.mode_band`) instead of ``fmin``/``fmax``.
    exclude : str
        Lines to leave out, Hz: ``"50,99.5-100.5"``.
    min_coherence : float
        Lines below this coherence are not fitted.
    max_rel_std : float
        Lines whose H_std/|H| is above this are not fitted.
    all_elements : bool
        Also fit the off-diagonal elements.
    zoh : bool
        Remove the zero-order hold's known delay 1/(2 fs) of a held-command record.
    force : bool
        Replace an existing ``/fit``.
    plot_dir : Path or None
        Write one Bode figure per fitted element into this folder.
    """

    order: str = "0/2"
    integrators: int = 1
    delay: bool = False
    minimum_phase: bool = False
    weighting: str = "auto"
    weights_file: Path | None = None
    fmin: float | None = None
    fmax: float | None = None
    mode_hz: float | None = None
    exclude: str = ""
    min_coherence: float = defaults.MIN_COHERENCE
    max_rel_std: float = defaults.MAX_REL_STD
    all_elements: bool = False
    zoh: bool = True
    force: bool = False
    plot_dir: Path | None = None


@dataclass
class FitStageResult:
    """What one fit run produced.

    Attributes
    ----------
    path : Path
        The file whose ``/fit`` was written.
    fits : frfid.fit.api.FileFit
        Every element's :class:`frfid.fit.result.FitResult`, the skipped ones, the settings.
    replaced : bool
        An earlier ``/fit`` was replaced.
    plots : list of Path
        Figures written.
    rewritten : bool
        The file was written. False when the new ``/fit`` equals the earlier one (a re-run
        on the same measurement with the same settings): the file, its timestamps and its
        modification time are kept (:func:`frfid.fileformat.update_file`,
        ``keep_unchanged``).
    """

    path: Path
    fits: Any
    replaced: bool
    plots: list[Path] = field(default_factory=list)
    rewritten: bool = True

    def to_json(self) -> dict[str, Any]:
        """The run as a JSON-serialisable dict (what ``frfid fit --json`` prints)."""
        return {
            "file": str(self.path),
            "replaced": self.replaced,
            "rewritten": self.rewritten,
            "fits": [r.summary() for r in self.fits.results],
            "skipped": self.fits.skipped,
            "plots": [str(p) for p in self.plots],
        }


@in_check_session
def run_fit(
    path: str | Path, options: FitOptions = FitOptions(), *, progress: Progress | None = None
) -> FitStageResult:
    """The fit stage: fit each joint's FRF and store the models under ``/fit``.

    Parameters
    ----------
    path : str or Path
        An frfid file (or any HDF5 file with ``/frf``).
    options : FitOptions
    progress : callable, optional
        ``progress(fraction)`` over the elements fitted.

    Returns
    -------
    FitStageResult

    Raises
    ------
    FrfidError
        A bad option, an unreadable ``/frf``, an existing ``/fit`` without ``force``
        (checked before fitting), or a diagonal element that cannot be fitted.

    Examples
    --------
    >>> res = run_fit("data/slave.h5", FitOptions(force=True))  # doctest: +SKIP
    >>> res.fits.results[0].value("K")  # doctest: +SKIP
    """
    from frfid.fileformat import check_updatable, content_stamp, file_version, read_frf
    from frfid.fit.api import fit_file, load_weights
    from frfid.fit.band import parse_exclude
    from frfid.fit.store import has_fit, write_fits

    path = Path(path)
    o = options
    check_plot_folder(o.plot_dir)
    stamp = content_stamp(path)  # before the read: a measurement landed meanwhile is not fitted
    frf = read_frf(path)
    if has_fit(path) and not o.force:
        raise FrfidError(f"{path}: /fit: exists from an earlier fit; use `force=True` to"
                         " replace it")
    check_updatable(path)  # a read-only file fails now, not after the fit
    user_w = None if o.weights_file is None else load_weights(o.weights_file, frf.freq_hz.size)
    fits = fit_file(
        path, all_elements=o.all_elements, zoh=o.zoh, progress=progress, frf=frf,
        order=o.order, integrators=o.integrators, delay=o.delay,
        minimum_phase=o.minimum_phase, weighting=o.weighting, weights=user_w, fmin=o.fmin,
        fmax=o.fmax, mode_hz=o.mode_hz, exclude=parse_exclude(o.exclude),
        min_coherence=o.min_coherence,
        max_rel_std=o.max_rel_std,
    )
    plots = []
    if o.plot_dir is not None:
        from frfid.fit.plots import plot_file_fits

        plots = plot_file_fits(fits, frf, o.plot_dir)
    before = file_version(path)
    replaced = write_fits(fits, force=o.force, stamp=stamp)
    return FitStageResult(path=path, fits=fits, replaced=replaced, plots=plots,
                          rewritten=file_version(path) != before)
