"""The ``/tune`` group of an frfid file (format version 3, docs/FORMAT.md section /tune).

Reading: per joint k (1-based), the fitted model ``/fit/joint<k>/{num, den}`` (with its
``band`` and any ``delay_s``) and the diagonal FRF element ``/frf/H[k-1, k-1]`` on the
lines whose coherence is at least ``min_coherence`` (default 0.8, as for the fit):
beyond the excited band an FRF is noise, and margins read there would be fiction.

Writing: ``/tune/joint<k>`` with datasets ``num``, ``den`` (continuous, descending
powers of s, s in rad/s), ``num_d``, ``den_d`` (Tustin, descending powers of z) and
``sos`` (the same C(z) as second-order sections, rows [b0, b1, b2, 1, a1, a2]) and
attrs ``dt_s``, ``sos_prewarp_hz``, ``params`` (JSON: k in N m/rad; wz, wp, wi, wlp in rad/s),
``bandwidth_hz`` (requested crossover), ``crossover_hz``, ``phase_margin_deg``,
``phase_margin_target_deg``, ``phase_margin_sampled_deg``, ``gain_margins`` (JSON),
``peak_sensitivity_db`` (peak |S| = Ms, dB), ``modulus_margin`` (1/Ms, linear),
``closed_loop_bandwidth_hz``, ``designed_on``, ``feasible``, ``settings`` (JSON),
``margins`` (JSON: on the model and on the FRF), ``warnings`` (JSON), ``step`` (JSON:
closed-loop step metrics on the model, continuous and sampled, :mod:`frfid.tune.step`;
null without a model; absent in older files), ``created``, ``frfid_version``, ``chain`` (JSON
of :meth:`frfid.tune.chain.Chain.to_dict`: the controller as an ordered chain of
elements, frequencies in Hz; ``num``/``den`` are its expansion) and ``origin``
(``"designed"`` by ``frfid tune``, ``"shaped"`` by hand). Files written before the chain
existed lack both: :func:`read_tunes` then rebuilds the chain from ``params`` (those
files were all written by ``frfid tune``, so ``origin`` reads as ``"designed"``). The
file is changed only through :func:`frfid.fileformat.update_file` (atomic; /experiment,
/frf and /fit are copied unchanged). An existing ``/tune/joint<k>`` is replaced only
with ``force``; other joints' groups are kept.

Format version 1 stored the peak of |S| in dB under ``modulus_margin`` (and
``modulus_margin_db`` in the ``margins`` JSON); :func:`read_tunes` recognises such a
group (it has no ``peak_sensitivity_db``) and returns it with today's meanings, so
callers never see the old convention. Format version 3 renamed ``dt``, ``bandwidth``,
``phase_margin``, ``phase_margin_target``, ``phase_margin_sampled`` (the unit suffix);
the older names are still read (:func:`frfid.schema.stored_name`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import control
import h5py
import numpy as np

from frfid import defaults, schema
from frfid.errors import FrfidError
from frfid.fileformat import (
    mark_format_version,
    open_for_reading,
    read_json_attr,
    update_file,
    write_json_attr,
)
from frfid.schema import joint_group, joint_groups, joint_number
from frfid.tune.chain import Chain, chain_from_params
from frfid.tune.evaluate import JointPlant, TuneResult
from frfid.tune.step import step_metrics
from frfid.tune.structure import ControllerParams
from frfid.util import attr_text

__all__ = [
    "DEFAULT_MIN_COHERENCE",
    "TUNE_GROUP",
    "TuneRecord",
    "describe_tunes",
    "existing_tunes",
    "finite_or_none",
    "loop_margin_fields",
    "read_joint_plants",
    "read_tune_records",
    "read_tunes",
    "sos_lines",
    "tuned_bandwidth_hz",
    "write_record",
    "write_tunes",
]

TUNE_GROUP = "tune"
DEFAULT_MIN_COHERENCE = defaults.MIN_COHERENCE
PADE_ORDER = 3


def _joint_count(f: h5py.File, path: Path) -> int:
    if "frf" in f and "H" in f["frf"]:
        shape = f["frf"]["H"].shape
        if len(shape) != 3:
            raise FrfidError(f"{path}: /frf/H: expected shape (n_out, n_in, F), got {shape}")
        return int(min(shape[0], shape[1]))
    if "fit" in f:
        ks = [joint_number(n) for n in joint_groups(f["fit"])]
        if ks:
            return max(ks)  # type: ignore[type-var]
    raise FrfidError(f"{path}: neither /frf nor /fit/joint<k>: nothing to tune (run frfid "
                     "measure and frfid fit first)")


def _read_model(g: h5py.Group, where: str) -> tuple[control.TransferFunction, Any]:
    for key in ("num", "den"):
        if key not in g:
            raise FrfidError(f"{where}/{key}: missing")
    num = np.atleast_1d(np.asarray(g["num"][()], dtype=float))
    den = np.atleast_1d(np.asarray(g["den"][()], dtype=float))
    if not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))) or not np.any(den):
        raise FrfidError(f"{where}: num/den: expected finite coefficients, den not all zero")
    model = control.tf(num, den)
    delay = float(g.attrs.get("delay_s", 0.0) or 0.0)
    if np.isfinite(delay) and delay > 0:
        pn, pd = control.pade(delay, PADE_ORDER)
        model = model * control.tf(pn, pd)
    band = None
    band_attr = schema.stored_name(g.attrs, schema.FIT, "band_hz")
    if band_attr in g.attrs:
        raw = read_json_attr(g, band_attr)
        arr = np.asarray(raw, dtype=float).ravel()
        if arr.size == 2 and np.all(np.isfinite(arr)) and 0 < arr[0] < arr[1]:
            band = (float(arr[0]), float(arr[1]))
    return model, band


def read_joint_plants(
    path: str | Path,
    joints: Sequence[int] | None = None,
    min_coherence: float = DEFAULT_MIN_COHERENCE,
) -> list[JointPlant]:
    """Read what the file knows about each joint's plant.

    Parameters
    ----------
    path : str or Path
    joints : sequence of int, optional
        1-based joint numbers (default all).
    min_coherence : float
        FRF lines with a lower coherence are dropped (0 keeps all).

    Returns
    -------
    list of JointPlant
        ``model``/``fit_band_hz`` None without ``/fit/joint<k>``; ``freq_hz``/``frf``
        None without ``/frf``.

    Raises
    ------
    FrfidError
        Not an HDF5 file, nothing to tune, a joint that does not exist, bad /fit data.

    Examples
    --------
    >>> read_joint_plants("missing.h5")
    Traceback (most recent call last):
    ...
    frfid.errors.FrfidError: missing.h5: file not found
    """
    path = Path(path)
    if not 0 <= min_coherence <= 1:
        raise FrfidError(f"min_coherence {min_coherence}: expected a value in [0, 1]",
                         parameter="min_coherence")
    with open_for_reading(path) as f:
        n = _joint_count(f, path)
        wanted = list(range(1, n + 1)) if joints is None else list(joints)
        for k in wanted:
            if not 1 <= k <= n:
                raise FrfidError(f"joint {k}: {path} has joints 1..{n}", parameter="joint")
        has_frf = "frf" in f
    frf = None
    if has_frf:
        from frfid.fileformat import read_frf

        frf = read_frf(path)
    plants = []
    with open_for_reading(path) as f:
        for k in wanted:
            name = joint_group(k)
            model, band = None, None
            if "fit" in f and name in f["fit"]:
                model, band = _read_model(f["fit"][name], f"{path}: /fit/{name}")
            freq, h = None, None
            if frf is not None:
                h_all = frf.H[k - 1, k - 1]
                keep = np.isfinite(h_all) & (h_all != 0)
                if frf.coherence is not None:
                    coh = np.nan_to_num(np.asarray(frf.coherence[k - 1, k - 1], float), nan=0.0)
                    keep &= coh >= min_coherence
                if keep.sum() >= 3:
                    freq, h = frf.freq_hz[keep], h_all[keep]
            plants.append(JointPlant(name, model, band, freq, h))
    return plants


def existing_tunes(path: str | Path, names: Sequence[str]) -> list[str]:
    """Which of ``names`` (e.g. ``"joint1"``) already have a ``/tune/<name>`` group."""
    with open_for_reading(path) as f:
        if TUNE_GROUP not in f:
            return []
        return [n for n in names if n in f[TUNE_GROUP]]


def _none_to_nan(v: float | None) -> float:
    return float("nan") if v is None else float(v)


@dataclass(frozen=True)
class TuneRecord:
    """One ``/tune/joint<k>`` group: what the writers store (:func:`write_tunes` through
    :meth:`from_result`, :func:`frfid.shape.io.write_shaped`) and
    :func:`read_tune_records` returns. Field names carry their units; the on-disk names
    are :data:`frfid.schema.TUNE_ATTRS`'.

    Attributes
    ----------
    name : str
        ``joint<k>``.
    num, den : ndarray
        C(s), descending powers of s, s in rad/s (rad -> N m).
    num_d, den_d : ndarray or None
        C(z) (Tustin), descending powers of z (None: a group holding C(s) only, which
        the simulator discretises itself).
    dt_s : float or None
        Sample period of C(z), s.
    chain : Chain or None
        The controller as elements (None: an old file without ``chain`` and ``params``).
    origin : str
        ``"designed"`` (``frfid tune``) or ``"shaped"`` (``frfid shape``).
    designed_on : str
    crossover_hz, phase_margin_deg, peak_sensitivity_db : float
        The loop's crossover (Hz), phase margin (deg), peak |S| = Ms (dB); NaN: none.
    modulus_margin, closed_loop_bandwidth_hz : float
        1/Ms (linear); the closed loop's -3 dB bandwidth (Hz).
    gain_margins : dict
        ``upper_db``, ``lower_db``, ``phase_crossovers_hz``, ``gain_margins_db``.
    margins, settings : dict
        On the model and on the FRF; the run's options.
    warnings : tuple of str
    created, frfid_version : str
    bandwidth_hz, phase_margin_target_deg, phase_margin_sampled_deg, sos_prewarp_hz : float or None
        Requested crossover (Hz), target and sampled phase margin (deg), prewarp of the
        sections (Hz): designed groups only (None for shaped ones).
    sos : ndarray or None
        C(z) as second-order sections, rows [b0, b1, b2, 1, a1, a2]; designed groups only.
    params : dict or None
        k in N m/rad; wz, wp, wi, wlp in rad/s; designed groups only.
    feasible : bool or None
        Designed groups only (None reads as feasible).
    step : dict or None
        :func:`frfid.tune.step.step_metrics` (null without a model).
    stable_model, stable_frf : str or None
        ``"true"``, ``"false"``, ``"undecided"``: shaped groups only.
    confirmed_unstable : bool or None
        Shaped groups only.
    extra : dict
        Attributes this frfid does not know (kept, written back unchanged).
    upgraded_from_v1 : bool
        Read from a format-version-1 group (peak |S| stored as ``modulus_margin``).
    """

    name: str
    num: np.ndarray
    den: np.ndarray
    num_d: np.ndarray | None
    den_d: np.ndarray | None
    dt_s: float | None
    chain: Chain | None
    origin: str
    designed_on: str
    crossover_hz: float
    phase_margin_deg: float
    gain_margins: dict[str, Any]
    peak_sensitivity_db: float
    modulus_margin: float
    closed_loop_bandwidth_hz: float
    margins: dict[str, Any]
    settings: dict[str, Any]
    warnings: tuple[str, ...] = ()
    created: str = ""
    frfid_version: str = ""
    bandwidth_hz: float | None = None
    phase_margin_target_deg: float | None = None
    phase_margin_sampled_deg: float | None = None
    sos_prewarp_hz: float | None = None
    sos: np.ndarray | None = None
    params: dict[str, Any] | None = None
    feasible: bool | None = None
    step: dict[str, Any] | None = None
    stable_model: str | None = None
    stable_frf: str | None = None
    confirmed_unstable: bool | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    upgraded_from_v1: bool = False

    @property
    def controller(self) -> control.TransferFunction:
        """C(s) (s in rad/s)."""
        return control.tf(self.num, self.den)

    @property
    def controller_d(self) -> control.TransferFunction:
        """C(z) at ``dt_s``.

        Raises
        ------
        FrfidError
            The group holds C(s) only.
        """
        if self.num_d is None or self.den_d is None or self.dt_s is None:
            raise FrfidError(f"/tune/{self.name}: num_d, den_d, dt: missing (C(s) only)")
        return control.tf(self.num_d, self.den_d, float(self.dt_s))

    @classmethod
    def from_result(cls, r: TuneResult, created: str = "", version: str = "") -> TuneRecord:
        """The record ``frfid tune`` stores for a :class:`~frfid.tune.evaluate.TuneResult`."""
        chain = r.design.chain
        num, den = chain.num_den()
        s = r.summary()
        return cls(
            name=r.plant.name, num=np.asarray(num, dtype=float),
            den=np.asarray(den, dtype=float),
            num_d=np.asarray(r.controller_d.num[0][0], dtype=float),
            den_d=np.asarray(r.controller_d.den[0][0], dtype=float),
            dt_s=float(r.controller_d.dt), chain=chain, origin="designed",
            designed_on=r.design.designed_on,
            **loop_margin_fields(r.margins, s["crossover_hz"]),
            margins={"model": s["margins_model"], "frf": s["margins_frf"]},
            settings={**r.design.spec.as_dict(), "rate_hz": r.rate_hz,
                      "designed_on": r.design.designed_on,
                      "notch": "auto" if r.notch_design is not None else "none"},
            warnings=tuple(r.warnings), created=created, frfid_version=version,
            bandwidth_hz=float(r.design.spec.bandwidth_hz),
            phase_margin_target_deg=float(r.design.spec.phase_margin_deg),
            phase_margin_sampled_deg=_none_to_nan(r.phase_margin_sampled_deg),
            sos_prewarp_hz=float(r.controller_sos.prewarp_hz),
            sos=np.asarray(r.controller_sos.sos, dtype=float),
            params=r.design.params.as_dict(), feasible=bool(r.design.feasible),
            step=step_metrics(r),
        )

    def loop_margins(self) -> dict[str, float | None]:
        """The loop's stored margins as plain floats, None where none is stored (NaN,
        missing or not a number): what ``frfid show`` and ``frfid export`` report.

        Returns
        -------
        dict
            ``crossover_hz`` (Hz), ``phase_margin_deg`` (deg), ``gain_margin_upper_db``,
            ``gain_margin_lower_db``, ``peak_sensitivity_db`` (Ms, dB) and
            ``modulus_margin`` (1/Ms, linear).
        """
        gm = self.gain_margins if isinstance(self.gain_margins, dict) else {}
        return {
            "crossover_hz": finite_or_none(self.crossover_hz),
            "phase_margin_deg": finite_or_none(self.phase_margin_deg),
            "gain_margin_upper_db": finite_or_none(gm.get("upper_db")),
            "gain_margin_lower_db": finite_or_none(gm.get("lower_db")),
            "peak_sensitivity_db": finite_or_none(self.peak_sensitivity_db),
            "modulus_margin": finite_or_none(self.modulus_margin),
        }

    def as_entry(self) -> dict[str, Any]:
        """The record as :func:`read_tunes` gives it: the file's names as keys (format
        version 2 names; v1 groups upgraded), plus ``controller``/``controller_d``."""
        entry: dict[str, Any] = {k: getattr(self, k) for k in _POLYS
                                 if getattr(self, k) is not None}
        if self.sos is not None:
            entry["sos"] = self.sos
        for fld, attr in schema.TUNE_ATTRS.items():
            value = getattr(self, fld)
            if value is not None:
                entry[attr] = list(value) if fld == "warnings" else value
        if self.params is not None:
            entry["params_units"] = _PARAMS_UNITS
        entry.update(self.extra)
        entry["chain"] = self.chain
        entry["controller"] = self.controller
        if self.dt_s is not None and "num_d" in entry and "den_d" in entry:
            entry["controller_d"] = self.controller_d
        if self.upgraded_from_v1:
            entry["format_version_read"] = 1
        return entry


def loop_margin_fields(m: Any, crossover_hz: float | None) -> dict[str, Any]:
    """The margin fields of a :class:`TuneRecord` from a
    :class:`frfid.tune.margins.LoopMargins` (``crossover_hz`` Hz: the crossover the group
    reports). Shared by ``frfid tune`` and ``frfid shape``."""
    return {
        "crossover_hz": _none_to_nan(crossover_hz),
        "phase_margin_deg": _none_to_nan(m.phase_margin_deg),
        "gain_margins": {
            "upper_db": m.gain_margin_upper_db,
            "lower_db": m.gain_margin_lower_db,
            "phase_crossovers_hz": m.phase_crossovers_hz,
            "gain_margins_db": m.gain_margins_db,
        },
        "peak_sensitivity_db": float(m.peak_sensitivity_db),
        "modulus_margin": float(m.modulus_margin),
        "closed_loop_bandwidth_hz": _none_to_nan(m.closed_loop_bandwidth_hz),
    }


_POLYS = ("num", "den", "num_d", "den_d")
_POLY_UNITS = {
    "num": "descending powers of s, s in rad/s; rad -> N m",
    "den": "descending powers of s, s in rad/s",
    "num_d": "descending powers of z, dt in attr dt_s",
    "den_d": "descending powers of z, dt in attr dt_s",
}
_SOS_UNITS = ("second-order sections [b0, b1, b2, 1, a1, a2] (scipy layout), "
              "Tustin at 1/dt prewarped at attr sos_prewarp_hz")
_PARAMS_UNITS = "k in N m/rad; wz, wp, wi, wlp in rad/s"
#: Field kinds of :class:`TuneRecord` (on-disk names: :data:`frfid.schema.TUNE_ATTRS`).
_FLOATS = ("dt_s", "crossover_hz", "phase_margin_deg", "peak_sensitivity_db",
           "modulus_margin", "closed_loop_bandwidth_hz", "bandwidth_hz",
           "phase_margin_target_deg", "phase_margin_sampled_deg", "sos_prewarp_hz")
_TEXTS = ("origin", "designed_on", "created", "frfid_version", "stable_model", "stable_frf")
_FLAGS = ("feasible", "confirmed_unstable")
_JSONS = ("gain_margins", "margins", "settings", "warnings", "params", "step")
#: Written even when None (JSON null): ``step`` of a designed group.
_NULL_KEPT = ("step",)


def write_record(g: h5py.Group, rec: TuneRecord) -> None:
    """Write a :class:`TuneRecord` into the (empty) group ``g`` (``/tune/joint<k>``)."""
    names = schema.TUNE_ATTRS
    if rec.sos is not None:
        g.create_dataset("sos", data=rec.sos)
        g["sos"].attrs["units"] = _SOS_UNITS
    for key, units in _POLY_UNITS.items():
        if getattr(rec, key) is not None:
            g.create_dataset(key, data=np.asarray(getattr(rec, key), dtype=float))
            g[key].attrs["units"] = units
    if rec.params is not None:
        g.attrs["params_units"] = _PARAMS_UNITS
    for fld in (*_FLOATS, *_TEXTS):
        if getattr(rec, fld) is not None:
            g.attrs[names[fld]] = getattr(rec, fld)
    for fld in _FLAGS:
        if getattr(rec, fld) is not None:
            g.attrs[names[fld]] = bool(getattr(rec, fld))
    for fld in _JSONS:
        value = getattr(rec, fld)
        if value is not None or (fld in _NULL_KEPT and rec.origin == "designed"):
            write_json_attr(g, names[fld], list(value) if fld == "warnings" else value)
    if rec.chain is not None:
        g.attrs["chain"] = rec.chain.to_json()
    for key, value in rec.extra.items():
        g.attrs[key] = value


def _float_or_none(g: h5py.Group, key: str, where: str) -> float | None:
    if key not in g.attrs:
        return None
    try:
        return float(np.asarray(g.attrs[key]).item())
    except (TypeError, ValueError):
        raise FrfidError(f"{where}: attr {key}: expected a number, got "
                         f"{g.attrs[key]!r}") from None


def _read_record(g: h5py.Group, name: str, where: str) -> TuneRecord:
    names = {fld: schema.stored_name(g.attrs, schema.TUNE, attr)
             for fld, attr in schema.TUNE_ATTRS.items()}
    discrete = [k for k in _POLYS[2:] if k in g] + [names["dt_s"]] * (names["dt_s"] in g.attrs)
    missing = [k for k in _POLYS[:2] if k not in g] + [
        k for k in (*_POLYS[2:], names["dt_s"]) if discrete and k not in discrete]
    if missing:
        raise FrfidError(f"{where}: {missing[0]}: missing (expected a group written by "
                         "frfid tune or frfid shape)")
    polys = {k: np.atleast_1d(np.asarray(g[k][()], dtype=float)) if k in g else None
             for k in _POLYS}
    values: dict[str, Any] = {fld: _float_or_none(g, names[fld], where) for fld in _FLOATS}
    values.update({fld: attr_text(g.attrs[names[fld]]) if names[fld] in g.attrs else None
                   for fld in _TEXTS})
    values.update({fld: bool(g.attrs[names[fld]]) if names[fld] in g.attrs else None
                   for fld in _FLAGS})
    values.update({fld: read_json_attr(g, names[fld]) for fld in _JSONS})
    values["warnings"] = tuple(values["warnings"] or ())
    for fld in ("gain_margins", "margins", "settings"):
        values[fld] = values[fld] or {}
    for fld in ("created", "frfid_version"):
        values[fld] = values[fld] or ""
    values["origin"] = values["origin"] or "designed"
    values["designed_on"] = values["designed_on"] or ""
    upgraded = "peak_sensitivity_db" not in g.attrs
    if upgraded:
        _upgrade_v1(values)
    for fld in ("crossover_hz", "phase_margin_deg", "peak_sensitivity_db", "modulus_margin",
                "closed_loop_bandwidth_hz"):
        values[fld] = float("nan") if values[fld] is None else values[fld]
    sos = np.atleast_2d(np.asarray(g["sos"][()], dtype=float)) if "sos" in g else None
    known = {*schema.TUNE_ATTRS.values(), *schema.older_names(schema.TUNE), "params_units",
             "chain"}
    extra = {k: (attr_text(v) if isinstance(v, bytes) else v)
             for k, v in g.attrs.items() if k not in known}
    return TuneRecord(name=name, **polys, chain=_read_chain(g, values["params"], where),
                      sos=sos, extra=extra, upgraded_from_v1=upgraded, **values)


def read_tune_records(path: str | Path) -> dict[str, TuneRecord]:
    """Read every ``/tune/joint<k>`` group of a file as the records the writers stored.

    Format-version-1 groups are returned with today's meanings (``upgraded_from_v1``).

    Returns
    -------
    dict
        ``{"joint1": TuneRecord, ...}``, in the file's order.

    Raises
    ------
    FrfidError
        No ``/tune`` group, or a group without its controller (one line naming the file
        and the member).

    Examples
    --------
    >>> read_tune_records("missing.h5")
    Traceback (most recent call last):
    ...
    frfid.errors.FrfidError: missing.h5: file not found
    """
    path = Path(path)
    with open_for_reading(path) as f:
        if TUNE_GROUP not in f:
            raise FrfidError(f"{path}: /tune: missing (run frfid tune {path} first)")
        return {name: _read_record(g, name, f"{path}: /tune/{name}")
                for name, g in f[TUNE_GROUP].items()}


def write_tunes(path: str | Path, results: Sequence[TuneResult], force: bool = False,
                stamp: str | None = None) -> list[str]:
    """Store controllers under ``/tune/joint<k>``, atomically.

    Parameters
    ----------
    path : str or Path
    results : sequence of TuneResult
        All must be ``ok``: a controller with a problem is never saved.
    force : bool
        Replace existing ``/tune/joint<k>`` groups of these joints.
    stamp : str, optional
        :func:`frfid.fileformat.content_stamp` of ``/frf`` and ``/fit`` taken before they
        were read for the design: when they differ under the update's lock (another
        command re-fitted or re-measured meanwhile), nothing is written.

    Returns
    -------
    list of str
        The joint groups that were replaced.

    Raises
    ------
    FrfidError
        A result has a problem, or a group exists and ``force`` is false (the file is
        left unchanged in both cases).
    """
    path = Path(path)
    bad = [p for r in results for p in r.problems]
    if bad:
        raise FrfidError("not saved: " + "; ".join(bad))
    names = [r.plant.name for r in results]
    replaced = existing_tunes(path, names)
    if replaced and not force:
        raise FrfidError(
            f"{path}: /tune/{replaced[0]}: exists from an earlier tune; use `force=True` to"
            " replace it"
        )
    from frfid import __version__

    created = datetime.now(UTC).isoformat(timespec="seconds")

    def change(f: h5py.File) -> None:
        if stamp is not None:
            from frfid.fileformat import content_stamp

            if content_stamp(f, ("frf", "fit")) != stamp:
                raise FrfidError(f"{path}: /fit or /frf changed while tuning (another command"
                                 " re-fitted or re-measured it); nothing was written: tune again")
        mark_format_version(f)
        g = f.require_group(TUNE_GROUP)
        g.attrs["created"] = created
        g.attrs["frfid_version"] = __version__
        for r in results:
            if r.plant.name in g:
                if not force:  # landed after the check above, while this one waited
                    raise FrfidError(f"{path}: /tune/{r.plant.name}: exists (written meanwhile"
                                     " by another command); use `force=True` to replace it")
                del g[r.plant.name]
            write_record(g.create_group(r.plant.name),
                         TuneRecord.from_result(r, created, __version__))

    update_file(path, change, keep_unchanged=True)
    return replaced


def read_tunes(path: str | Path) -> dict[str, dict[str, Any]]:
    """Read every ``/tune/joint<k>`` of a file as dicts (:meth:`TuneRecord.as_entry`).

    Returns
    -------
    dict
        ``{"joint1": {"num", "den", "num_d", "den_d": ndarray, "dt": float,
        "params": dict, "controller": control.TransferFunction,
        "controller_d": control.TransferFunction, ...attrs}}``.

    Raises
    ------
    FrfidError
        No ``/tune`` group.

    Examples
    --------
    >>> read_tunes("missing.h5")
    Traceback (most recent call last):
    ...
    frfid.errors.FrfidError: missing.h5: file not found
    """
    return {name: rec.as_entry() for name, rec in read_tune_records(path).items()}


def _read_chain(g: h5py.Group, params: Any, where: str) -> Chain | None:
    """The stored chain; for older files the report's chain rebuilt from ``params``."""
    if "chain" in g.attrs:
        return Chain.from_json(attr_text(g.attrs["chain"]), f"{where}: attr chain")
    if isinstance(params, dict):
        try:
            return chain_from_params(ControllerParams(
                *(float(params[k]) for k in ("k", "wz", "wp", "wi", "wlp"))))
        except (KeyError, TypeError, ValueError, FrfidError):
            return None
    return None


def _peak_db_to_modulus_margin(peak_db: Any) -> float | None:
    if peak_db is None:
        return None
    v = float(peak_db)
    return float(10 ** (-v / 20)) if np.isfinite(v) else float("nan")


def _upgrade_v1(values: dict[str, Any]) -> None:
    """Give a format-version-1 tune group's fields the version-2 meanings, in place.

    Version 1 had ``modulus_margin`` = peak of |S| in dB (and ``modulus_margin_db`` in
    each ``margins`` entry); version 2 has ``peak_sensitivity_db`` for that peak and
    ``modulus_margin`` = 1/Ms (linear).
    """
    if values.get("modulus_margin") is not None:
        values["peak_sensitivity_db"] = float(values["modulus_margin"])
        values["modulus_margin"] = _peak_db_to_modulus_margin(values["peak_sensitivity_db"])
    for m in (values.get("margins") or {}).values():
        if isinstance(m, dict) and "modulus_margin_db" in m:
            m["peak_sensitivity_db"] = m.pop("modulus_margin_db")
            m["modulus_margin"] = _peak_db_to_modulus_margin(m["peak_sensitivity_db"])


def tuned_bandwidth_hz(path: str | Path) -> float | None:
    """The bandwidth ``/tune/joint1`` was designed for (Hz); None without one (no
    ``/tune``, no ``joint1``, a shaped controller or a non-finite value)."""
    with open_for_reading(path) as f:
        if TUNE_GROUP not in f or "joint1" not in f[TUNE_GROUP]:
            return None
    bw = read_tune_records(path)["joint1"].bandwidth_hz
    return bw if bw is not None and np.isfinite(bw) else None


def sos_lines(path: str | Path) -> list[str]:
    """Text lines with each ``/tune/joint<k>``'s discrete sections (for ``frfid show``).

    Empty when the file has no /tune or its groups have no ``sos`` (older files).
    """
    out: list[str] = []
    with open_for_reading(path) as f:
        if TUNE_GROUP not in f:
            return out
    for name, r in read_tune_records(path).items():
        if r.sos is None or not r.dt_s:
            continue
        pw = float("nan") if r.sos_prewarp_hz is None else r.sos_prewarp_hz
        out.append(f"/tune/{name}/sos: C(z) as {len(r.sos)} second-order sections, Tustin at"
                   f" {1 / r.dt_s:g} Hz prewarped at {pw:.6g} Hz; rows b0 b1 b2 a0 a1 a2:")
        out += ["    " + " ".join(f"{v: .10g}" for v in row) for row in r.sos]
    return out


def finite_or_none(value: Any) -> float | None:
    """A stored scalar as float; None when it is missing, not a number, NaN or infinite.

    >>> finite_or_none(np.float64(2.5)), finite_or_none(float("nan")), finite_or_none(None)
    (2.5, None, None)
    """
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return v if np.isfinite(v) else None


def describe_tunes(path: str | Path) -> dict[str, dict[str, Any]]:
    """A JSON-ready summary of every ``/tune/joint<k>`` (what ``frfid show`` prints).

    Returns
    -------
    dict
        Per joint: ``designed_on``, ``origin``, ``feasible``, ``bandwidth_hz`` (target),
        ``crossover_hz``, ``phase_margin_deg`` (and ``_target_deg``, ``_sampled_deg``),
        ``gain_margin_upper_db``, ``gain_margin_lower_db``, ``peak_sensitivity_db``
        (Ms, the peak of |S|), ``modulus_margin`` (1/Ms), ``closed_loop_bandwidth_hz``,
        ``controller`` (``params`` with k in
        N m/rad and the corner frequencies in Hz, ``chain`` as stored, continuous
        ``num``/``den`` in s with s in rad/s), ``discrete`` (``dt`` s, ``rate_hz``,
        ``num``/``den`` in z), ``step`` (:func:`frfid.tune.step.step_metrics`, or None)
        and ``warnings``.

    Raises
    ------
    FrfidError
        Missing file or no ``/tune``.
    """
    out: dict[str, dict[str, Any]] = {}
    for name, r in sorted(read_tune_records(path).items(), key=lambda kv: kv[0]):
        params = r.params or {}
        margins = r.loop_margins()
        dt = finite_or_none(r.dt_s)
        out[name] = {
            "designed_on": r.designed_on or None,
            "origin": r.origin,
            "feasible": r.feasible is not False,
            "bandwidth_hz": finite_or_none(r.bandwidth_hz),
            "crossover_hz": margins.pop("crossover_hz"),
            "phase_margin_deg": margins.pop("phase_margin_deg"),
            "phase_margin_target_deg": finite_or_none(r.phase_margin_target_deg),
            "phase_margin_sampled_deg": finite_or_none(r.phase_margin_sampled_deg),
            **margins,
            "closed_loop_bandwidth_hz": finite_or_none(r.closed_loop_bandwidth_hz),
            "controller": {
                "params": {
                    "k_nm_per_rad": finite_or_none(params.get("k")),
                    **{f"f{key[1:]}_hz":
                       (finite_or_none(params.get(key)) or 0.0) / (2 * np.pi)
                       for key in ("wz", "wp", "wi", "wlp") if key in params},
                },
                "chain": r.chain.to_dict() if r.chain is not None else None,
                "num": r.num.tolist(),
                "den": r.den.tolist(),
            },
            "discrete": {
                "dt_s": dt,
                "rate_hz": 1.0 / dt if dt else None,
                "method": "Tustin",
                "num": None if r.num_d is None else r.num_d.tolist(),
                "den": None if r.den_d is None else r.den_d.tolist(),
            },
            "step": r.step,
            "warnings": list(r.warnings),
        }
    return out
