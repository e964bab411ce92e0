"""Every figure of an frfid file, drawn from what the file stores.

:func:`file_figures` returns, for a measurement file, the Bode + coherence grid of
``/frf`` (over the excited band), one fit figure per ``/fit/joint<k>`` and one loop figure
per ``/tune/joint<k>``; for a results file, the four figures of each environment. Used by
``frfid pipeline --plot DIR`` (:func:`save_file_figures`) and ``frfid report``. Figures are
:class:`matplotlib.figure.Figure` objects (no pyplot).

Examples
--------
>>> figs = file_figures("data/slave.h5")  # doctest: +SKIP
>>> sorted(figs)[:2]  # doctest: +SKIP
['slave_bode', 'slave_fit_joint1']
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from frfid.errors import FrfidError
from frfid.fileformat import open_for_reading, read_json_attr
from frfid.schema import joint_number
from frfid.util import attr_text

__all__ = ["file_figures", "save_file_figures"]


def _groups_and_kind(path: Path) -> tuple[set[str], str | None, Any]:
    with open_for_reading(path) as f:
        kind = f.attrs.get("kind")
        kind = kind.decode() if isinstance(kind, bytes) else kind
        exc = read_json_attr(f["experiment"], "excitation", {}) if "experiment" in f else {}
        return set(f.keys()), kind, exc


def _bode_band(frf: Any, excitation: Any) -> tuple[float, float] | None:
    band = (excitation or {}).get("band_hz") if isinstance(excitation, dict) else None
    if not band or len(band) != 2:
        return None
    lo, hi = float(band[0]), float(band[1])
    keep = (frf.freq_hz >= lo) & (frf.freq_hz <= hi)
    return (lo, hi) if keep.sum() >= 2 else None


def file_figures(path: str | Path, window_s: float | None = None) -> dict[str, Any]:
    """The figures of one frfid file, by name (``<file stem>_<what>``).

    Parameters
    ----------
    path : str or Path
    window_s : float, optional
        Results files: half-width of the shaded touch/release windows, s (default: the
        file's setting, else 0.2 s).

    Returns
    -------
    dict
        Name -> :class:`matplotlib.figure.Figure`, in drawing order.

    Raises
    ------
    FrfidError
        The file does not read.
    """
    path = Path(path)
    groups, kind, excitation = _groups_and_kind(path)
    stem = path.stem
    figs: dict[str, Any] = {}
    if kind == "results":
        from frfid.simulate.plots import run_figures
        from frfid.simulate.store import read_results

        for env, run in read_results(path).items():
            w = window_s if window_s is not None else float(
                (run.settings or {}).get("window_s") or 0.2)
            for name, fig in run_figures(run, w).items():
                figs[f"{stem}_{env}_{name}"] = fig
        return figs
    if "frf" not in groups:
        return figs
    from frfid.fileformat import read_frf, read_frf_units
    from frfid.measure.plots import bode_figure

    frf = read_frf(path)
    units = read_frf_units(path)
    with open_for_reading(path) as f:
        robot = f.attrs.get("robot", stem)
    robot = attr_text(robot)
    figs[f"{stem}_bode"] = bode_figure(frf, title=robot, units=units,
                                       band_hz=_bode_band(frf, excitation))
    if "fit" in groups:
        from frfid.fit.plots import stored_fit_figure
        from frfid.fit.store import read_fits

        for name, entry in read_fits(path).items():
            number = joint_number(name)
            if number is None:
                continue
            k = number - 1
            if k >= min(frf.shape):
                continue
            std = None if frf.H_std is None else np.real(frf.H_std[k, k])
            figs[f"{stem}_fit_{name}"] = stored_fit_figure(name, entry, frf.freq_hz,
                                                           frf.H[k, k], std, units)
    if "tune" in groups:
        from frfid.tune.plots import stored_tune_figure
        from frfid.tune.store import read_joint_plants, read_tune_records

        tuned = set(read_tune_records(path))
        for plant in read_joint_plants(path):
            if plant.name in tuned:
                figs[f"{stem}_tune_{plant.name}"] = stored_tune_figure(plant, path)
    return figs


def save_file_figures(
    paths: list[str | Path], out_dir: str | Path, *, dpi: int = 100,
    message: Callable[[str], None] | None = None,
) -> list[Path]:
    """Write every figure of every file in ``paths`` as ``out_dir/<name>.png``.

    A file's figures are drawn only when its content changed since they were last
    written (:func:`frfid.figcache.save_figures`): a warm pipeline keeps them.

    Raises
    ------
    FrfidError
        ``out_dir`` cannot be created.
    """
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FrfidError(f"plot_dir {out}: cannot create the folder ({exc.strerror})",
                         parameter="plot_dir") from None
    from frfid.figcache import hdf5_digest, save_figures

    written = []
    for p in paths:
        files, drawn = save_figures(lambda p=p: file_figures(p), out, f"{Path(p).stem}_",
                                    hdf5_digest(p, dpi), dpi=dpi)
        if message is not None:
            message(f"figures of {p} -> {out}" + ("" if drawn else " (unchanged: kept)"))
        written += files
    return written
