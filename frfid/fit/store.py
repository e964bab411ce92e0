"""The ``/fit`` group of an frfid file (format version 2, docs/FORMAT.md section /fit).

Layout:

- ``/fit`` attrs ``created`` (ISO 8601), ``frfid_version``, ``settings`` (JSON: every
  option of the run), ``skipped`` (JSON: off-diagonal elements that could not be fitted,
  with the reason);
- ``/fit/joint<k>`` (k = 1..n, the diagonal element H[k-1, k-1]) and, with ``--all``,
  ``/fit/element<i><j>`` (output i, input j, 1-based) each with datasets ``num``, ``den``
  (descending powers of s, s in rad/s, ``den`` including the integrators) and attrs
  ``form``, ``order``, ``integrators``, ``delay_s`` (the model's fitted delay, s; 0
  without ``--delay``), ``known_delay_s`` (removed from the data before fitting, not part
  of the model: the zero-order hold's 1/(2 fs) when the file records fs), ``params`` (JSON
  ``{name: {"value", "std"}}``), ``band_hz`` (JSON ``[fmin, fmax]`` Hz; ``band`` before
  format version 3), ``band_rule``, ``n_lines``, ``weighting``, ``are``, ``mre``,
  ``chi2`` (NaN without H_std), ``verdict``, ``above_band`` (JSON: n_lines, are, mre,
  chi2 above fmax), ``output``, ``input`` (1-based), ``warnings`` (JSON list of
  one-line strings; absent in files written before it existed).

The file is changed with :func:`frfid.fileformat.update_file` (atomic; /experiment and
/frf are copied byte for byte and never opened for writing by this module).
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from frfid.errors import FrfidError
from frfid.fileformat import (
    content_stamp,
    open_for_reading,
    read_json_attr,
    update_file,
    write_json_attr,
)
from frfid.fit.api import FileFit
from frfid.schema import FIT, stored_name
from frfid.util import attr_text

__all__ = ["FIT_GROUP", "FitRecord", "has_fit", "read_fit_records", "read_fits", "write_fits"]

FIT_GROUP = "fit"


def has_fit(path: str | Path) -> bool:
    """True when the file already holds a ``/fit`` group."""
    with open_for_reading(path) as f:
        return FIT_GROUP in f


def write_fits(fits: FileFit, force: bool = False, stamp: str | None = None) -> bool:
    """Store the fits in ``fits.path`` under ``/fit``, atomically.

    Parameters
    ----------
    fits : FileFit
        From :func:`frfid.fit.api.fit_file`.
    force : bool
        Replace an existing ``/fit`` group (the whole group: fits of elements not in
        this run are removed too). Without it an existing group is an error.
    stamp : str, optional
        :func:`frfid.fileformat.content_stamp` of the file taken before its ``/frf`` was
        read for the fit: when the file's ``/frf`` differs under the update's lock
        (another command replaced the measurement while fitting), nothing is written.

    Returns
    -------
    bool
        True when an earlier ``/fit`` was replaced.

    Raises
    ------
    FrfidError
        ``/fit`` exists and ``force`` is false (the file is left unchanged).
    """
    path = Path(fits.path)
    replaced = has_fit(path)
    if replaced and not force:
        raise FrfidError(f"{path}: /fit: exists from an earlier fit; use `force=True` to"
                         " replace it")
    from frfid import __version__

    def change(f: h5py.File) -> None:
        if stamp is not None and content_stamp(f) != stamp:
            raise FrfidError(f"{path}: /frf changed while fitting (another command replaced the"
                             " measurement); nothing was written: fit again")
        if FIT_GROUP in f:
            if not force:  # landed after the check above, while this one waited for the lock
                raise FrfidError(f"{path}: /fit: exists (written meanwhile by another"
                                 " command); use `force=True` to replace it")
            del f[FIT_GROUP]
        g = f.create_group(FIT_GROUP)
        g.attrs["created"] = datetime.now(UTC).isoformat(timespec="seconds")
        g.attrs["frfid_version"] = __version__
        write_json_attr(g, "settings", fits.settings)
        write_json_attr(g, "skipped", fits.skipped)
        for res in fits.results:
            _write_one(g.create_group(res.name), FitRecord.from_summary(res.summary()))

    update_file(path, change, keep_unchanged=True)
    return replaced


def _nan_if_none(value: float | None) -> float:
    return float("nan") if value is None else float(value)


@dataclass(frozen=True)
class FitRecord:
    """One ``/fit/<element>`` group: what :func:`write_fits` stores and
    :func:`read_fit_records` returns (field = attr or dataset; units in the names).

    Attributes
    ----------
    name : str
        ``joint<k>`` or ``element<i><j>``.
    output, input : int
        1-based element indices.
    form, order : str
        The model structure (``order`` as stored, text).
    integrators : int
    num, den : ndarray
        Descending powers of s, s in rad/s (``den`` includes the integrators).
    delay_s, known_delay_s : float
        The model's fitted delay; the delay removed from the data before fitting (s).
    params : dict
        ``{name: {"value", "std"}}``.
    band_hz : tuple of float
        ``(fmin, fmax)`` of the fit, Hz (attr ``band_hz``).
    band_rule, weighting, verdict : str
    n_lines : int
    are, mre, chi2 : float
        NaN when not computed (``chi2`` without H_std).
    above_band : dict
        ``n_lines``, ``are``, ``mre``, ``chi2``, ``up_to_hz`` above fmax.
    warnings : tuple of str
        Absent in files written before it existed: empty.
    """

    name: str
    output: int
    input: int
    form: str
    order: str
    integrators: int
    num: np.ndarray
    den: np.ndarray
    delay_s: float
    known_delay_s: float
    params: dict[str, Any]
    band_hz: tuple[float, float]
    band_rule: str
    n_lines: int
    weighting: str
    are: float
    mre: float
    chi2: float
    verdict: str
    above_band: dict[str, Any]
    warnings: tuple[str, ...] = ()

    @classmethod
    def from_summary(cls, summary: dict[str, Any]) -> FitRecord:
        """The record of a :meth:`frfid.fit.result.FitResult.summary`."""
        lo, hi = summary["band_hz"]
        return cls(
            name=str(summary["element"]), output=int(summary["output"]),
            input=int(summary["input"]), form=str(summary["form"]),
            order=str(summary["order"]), integrators=int(summary["integrators"]),
            num=np.asarray(summary["num"], dtype=float),
            den=np.asarray(summary["den"], dtype=float),
            delay_s=_nan_if_none(summary["delay_s"]),
            known_delay_s=_nan_if_none(summary["known_delay_s"]),
            params=summary["params"], band_hz=(lo, hi), band_rule=str(summary["band_rule"]),
            n_lines=int(summary["n_lines"]), weighting=str(summary["weighting"]),
            are=_nan_if_none(summary["are"]), mre=_nan_if_none(summary["mre"]),
            chi2=_nan_if_none(summary["chi2"]), verdict=str(summary["verdict"] or ""),
            above_band=summary["above_band"],
            warnings=tuple(summary.get("warnings", ())),
        )

    def as_entry(self) -> dict[str, Any]:
        """The record as :func:`read_fits` gives it: the file's attr names as keys."""
        entry = {k: v for k, v in vars(self).items() if k != "band_hz"}
        del entry["name"]
        entry["band_hz"] = list(self.band_hz)
        entry["warnings"] = list(self.warnings)
        return entry


#: Attributes of a ``/fit/<element>`` group per kind.
_TEXT_ATTRS = ("form", "order", "band_rule", "weighting", "verdict")
_INT_ATTRS = ("integrators", "n_lines", "output", "input")
_FLOAT_ATTRS = ("delay_s", "known_delay_s", "are", "mre", "chi2")


def _write_one(g: h5py.Group, rec: FitRecord) -> None:
    for key in ("num", "den"):
        g.create_dataset(key, data=getattr(rec, key))
        g[key].attrs["units"] = "descending powers of s, s in rad/s"
    for key in _TEXT_ATTRS:
        g.attrs[key] = getattr(rec, key)
    for key in _INT_ATTRS:
        g.attrs[key] = getattr(rec, key)
    for key in _FLOAT_ATTRS:
        g.attrs[key] = getattr(rec, key)
    write_json_attr(g, "params", rec.params)
    write_json_attr(g, "band_hz", list(rec.band_hz))
    write_json_attr(g, "above_band", rec.above_band)
    write_json_attr(g, "warnings", list(rec.warnings))


def _read_one(g: h5py.Group, name: str) -> FitRecord:
    band_attr = stored_name(g.attrs, FIT, "band_hz")  # "band" before format version 3
    where = f"{g.file.filename}: {g.name}"
    missing = [k for k in ("num", "den") if k not in g] + [
        k for k in (*_TEXT_ATTRS, *_INT_ATTRS, *_FLOAT_ATTRS, "params", band_attr, "above_band")
        if k not in g.attrs]
    if missing:
        raise FrfidError(f"{where}: {missing[0]}: missing (expected a group written by "
                         "frfid fit)")
    attrs = g.attrs
    band = read_json_attr(g, band_attr)
    if not (isinstance(band, list) and len(band) == 2):
        raise FrfidError(f"{where}: {band_attr}: expected [fmin_hz, fmax_hz], got {band!r}")
    try:
        return FitRecord(
            name=name, num=g["num"][()], den=g["den"][()],
            **{k: attr_text(attrs[k]) for k in _TEXT_ATTRS},
            **{k: int(attrs[k]) for k in _INT_ATTRS},
            **{k: float(attrs[k]) for k in _FLOAT_ATTRS},
            params=read_json_attr(g, "params"), band_hz=(band[0], band[1]),
            above_band=read_json_attr(g, "above_band"),
            warnings=tuple(read_json_attr(g, "warnings", [])),
        )
    except (TypeError, ValueError) as exc:
        raise FrfidError(f"{where}: expected a group written by frfid fit ({exc})") from None


def read_fit_records(path: str | Path) -> dict[str, FitRecord]:
    """Read every ``/fit/<element>`` group of a file as the records :func:`write_fits` wrote.

    Returns
    -------
    dict
        ``{"joint1": FitRecord, ..., "element12": FitRecord}``, in the file's order.

    Raises
    ------
    FrfidError
        No ``/fit`` group (run ``frfid fit`` first).

    Examples
    --------
    >>> read_fit_records("data/slave.h5")["joint1"].band_hz  # doctest: +SKIP
    (0.25, 60.0)
    """
    path = Path(path)
    with open_for_reading(path) as f:
        if FIT_GROUP not in f:
            raise FrfidError(f"{path}: /fit: missing (run frfid fit {path} first)")
        return {name: _read_one(g, name) for name, g in f[FIT_GROUP].items()}


def read_fits(path: str | Path) -> dict[str, dict[str, Any]]:
    """Read every fit of a file's ``/fit`` group.

    Returns
    -------
    dict
        ``{"joint1": {"num": ndarray, "den": ndarray, "params": {...}, "band_hz": [..],
        "are": .., ...}, ...}``: the datasets and attributes listed in the module docstring.

    Raises
    ------
    FrfidError
        No ``/fit`` group (run ``frfid fit`` first).

    Examples
    --------
    >>> read_fits("missing.h5")
    Traceback (most recent call last):
    ...
    frfid.errors.FrfidError: missing.h5: file not found
    """
    return {name: rec.as_entry() for name, rec in read_fit_records(path).items()}
