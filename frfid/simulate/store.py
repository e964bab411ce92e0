"""The results file of ``frfid simulate``: ``results/<scenario>.h5`` (docs/FORMAT.md).

Layout (frfid HDF5 format version 3, section "results file"):

- root attrs as every frfid file (``format``, ``format_version``, ``robot``, ``created``,
  ``frfid_version``) with ``robot = "<master>+<slave>"``, plus ``kind = "results"``,
  ``scenario`` (its name) and ``settings`` (JSON: how the run was made);
- one group per simulated environment, ``/impedance`` and/or ``/holonomic``, holding
  ``t`` (N,) s; ``master/q``, ``slave/q`` (N, 3) rad; ``master/pose``, ``slave/pose``
  (N, 3) [x m, y m, phi rad]; ``master/force``, ``slave/force`` (N,) N (normal, positive
  into the surface); ``master/torque``, ``slave/torque`` (N, 3) N m;
  ``operator/pose_desired`` (N, 3), ``operator/force_desired`` (N,) N,
  ``operator/torque`` (N, 3) N m; ``contact`` (N,) int8 (bit 0 master, bit 1 slave);
  attrs ``metrics``, ``settings``, ``events``, ``diagnostics`` (JSON; NaN stored as null).

Results are derived data that a rerun reproduces exactly (same seed), so unlike the
measurement files an existing results file is replaced, atomically, and the caller is told
(:func:`write_results` returns whether it replaced one) rather than refused.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from frfid.errors import FrfidError
from frfid.fileformat import (
    check_output,
    open_for_reading,
    read_json_attr,
    write_json_attr,
    write_new_file,
    write_root_attrs,
)
from frfid.schema import ENVIRONMENTS, RESULT_DATASETS
from frfid.simulate.record import StoredRun
from frfid.util import attr_text

__all__ = [
    "ENVIRONMENTS", "RESULT_DATASETS", "StoredRun", "describe_results", "read_results",
    "stored_run", "write_results", "write_runs",
]

_OPTIONAL = {"operator/torque"}


def _check_run(env: str, run: Any) -> int:
    """Validate shapes and finiteness of one run; return N."""
    t = np.asarray(run.t)
    n = t.shape[0] if t.ndim == 1 else -1
    if n < 1:
        raise FrfidError(f"results/{env}: t: expected a 1-D array of sample times")
    for path, (attr, _unit) in RESULT_DATASETS.items():
        value = getattr(run, attr, None)
        if value is None:
            if path in _OPTIONAL:
                continue
            raise FrfidError(f"results/{env}: {path}: missing (attribute {attr})")
        arr = np.asarray(value)
        if arr.shape[0] != n:
            raise FrfidError(f"results/{env}: {path}: expected {n} samples, got shape {arr.shape}")
        if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
            raise FrfidError(f"results/{env}: {path}: non-finite values")
    return n


def write_results(
    path: str | Path,
    runs: Mapping[str, Any],
    scenario: str,
    metrics: Mapping[str, Mapping[str, Any]] | None = None,
    settings: Mapping[str, Any] | None = None,
    robot: str = "master+slave",
    keep_unchanged: bool = False,
) -> bool:
    """Write (or atomically replace) a results file.

    Parameters
    ----------
    path : str or Path
        Target, e.g. ``results/report.h5``; the folder is created.
    runs : mapping
        ``{"impedance": SimResult, "holonomic": SimResult}`` (either may be absent).
    scenario : str
        Scenario name, stored as a root attr.
    metrics : mapping, optional
        ``{environment: compute_metrics(...)}``, stored as the group's ``metrics`` attr.
    settings : mapping, optional
        How the run was made (rate, plant, seed, inputs...), JSON; root attr and per group.
    robot : str
        Root attr ``robot``.
    keep_unchanged : bool
        Leave an existing file that already holds these results untouched
        (:func:`write_runs`).

    Returns
    -------
    bool
        True when an existing file was replaced (or, with ``keep_unchanged``, kept).

    Raises
    ------
    FrfidError
        No run, an unknown environment, or arrays of the wrong shape or non-finite.

    Examples
    --------
    >>> import tempfile
    >>> from types import SimpleNamespace
    >>> n = 3
    >>> run = SimpleNamespace(t=np.arange(n) / 1e3, contact=np.zeros(n, np.int8),
    ...     master_force=np.zeros(n), slave_force=np.zeros(n), force_desired=np.zeros(n),
    ...     **{a: np.zeros((n, 3)) for a in ("master_q", "slave_q", "master_pose",
    ...        "slave_pose", "pose_desired", "master_torque", "slave_torque")})
    >>> out = Path(tempfile.mkdtemp()) / "demo.h5"
    >>> write_results(out, {"impedance": run}, "demo")
    False
    >>> read_results(out)["impedance"].t.shape
    (3,)
    """
    metrics = metrics or {}
    settings = dict(settings or {})
    records = {env: stored_run(env, run, metrics.get(env, {}), settings)
               for env, run in runs.items()}
    return write_runs(path, records, scenario, settings, robot, keep_unchanged=keep_unchanged)


def stored_run(environment: str, run: Any, metrics: Mapping[str, Any] | None = None,
               settings: Mapping[str, Any] | None = None) -> StoredRun:
    """The :class:`StoredRun` of a run (a :class:`~frfid.simulate.SimResult` or anything
    with its array attributes; the arrays are not copied)."""
    return StoredRun(
        environment=environment,
        **{attr: getattr(run, attr, None) for attr, _unit in RESULT_DATASETS.values()},
        diagnostics=dict(getattr(run, "diagnostics", None) or {}),
        events=getattr(run, "events", None),
        metrics=dict(metrics or {}), settings=dict(settings or {}),
    )


def write_runs(
    path: str | Path,
    records: Mapping[str, StoredRun],
    scenario: str,
    settings: Mapping[str, Any] | None = None,
    robot: str = "master+slave",
    keep_unchanged: bool = False,
) -> bool:
    """Write (or atomically replace) a results file from :class:`StoredRun` records (what
    :func:`read_results` returns); ``settings`` is the root attr.

    With ``keep_unchanged``, an existing results file whose content equals what would be
    written is left as it is (its bytes, inode and modification time): every dataset's
    dtype, shape and values, every attribute and the members, compared as
    :func:`frfid.fileformat.unchanged_by` compares (``created`` ignored), and the
    ``diagnostics`` attrs equal but for the run's own timings (:data:`RUN_TIMINGS`: the
    kept file holds the timings of the run that wrote it). This spares a re-run that
    computes the same numbers (a warm ``frfid pipeline``) the gzip and write of ~20 MB
    (0.7-1 s CPU). The new content is made in memory without compression and compared
    with the file; a file that cannot be read or differs is written as without it (an
    output that may not be replaced is refused as without it).
    :func:`frfid.fileformat.file_version` before and after tells whether it was written.

    Returns
    -------
    bool
        True when an existing file was replaced (or kept).

    Raises
    ------
    FrfidError
        No record, an unknown environment, or arrays of the wrong shape or non-finite.
    """
    if not records:
        raise FrfidError(f"{path}: no simulated environment to write")
    for env, rec in records.items():
        if env not in ENVIRONMENTS:
            raise FrfidError(f"{path}: environment {env!r}: expected one of {ENVIRONMENTS}")
        _check_run(env, rec)
    path = Path(path)
    existed = path.exists()

    def fill(f: h5py.File, compress: bool = True) -> None:
        write_root_attrs(f, robot)
        f.attrs["kind"] = "results"
        f.attrs["scenario"] = scenario
        write_json_attr(f, "settings", _jsonable(dict(settings or {})))
        for env, rec in records.items():
            _write_run(f.create_group(env), rec, compress=compress)

    if keep_unchanged and existed:
        check_output(path, "results", force=True, option=str(path) + ":")
        if _holds(path, fill):
            return existed
    write_new_file(path, fill, force=True, kind="results")
    return existed


#: ``diagnostics`` keys that time the run itself: they differ between two runs that
#: compute the same numbers (:func:`write_runs`'s ``keep_unchanged`` does not compare them).
RUN_TIMINGS = frozenset({"wall_time_s", "jit_load_s", "realtime_factor"})


def _holds(path: Path, fill: Any) -> bool:
    """Whether the results file ``path`` already holds what ``fill`` writes (see
    :func:`write_runs`); False when it cannot be read or anything differs."""
    import json

    from frfid.fileformat import _same_content, memory_file

    def untimed(text: Any) -> str:
        d = json.loads(attr_text(text))
        if not isinstance(d, dict):
            raise ValueError("diagnostics: expected a JSON object")
        # as JSON text: 1, 1.0 and true (or 0.0 and -0.0) are not the same
        return json.dumps({k: v for k, v in d.items() if k not in RUN_TIMINGS})

    try:
        with open_for_reading(path) as src, memory_file() as mem:
            fill(mem, compress=False)
            for env in mem:
                old, new = src.get(env), mem[env]
                if not isinstance(old, h5py.Group) or "diagnostics" not in old.attrs:
                    return False
                if untimed(old.attrs["diagnostics"]) != untimed(new.attrs["diagnostics"]):
                    return False
                new.attrs["diagnostics"] = old.attrs["diagnostics"]  # equal but the timings
            return _same_content(src, mem)
    except Exception:  # noqa: BLE001 - unreadable or malformed: the ordinary write replaces it
        return False


def _write_run(g: h5py.Group, rec: StoredRun, compress: bool = True) -> None:
    for dpath, (attr, unit) in RESULT_DATASETS.items():
        value = getattr(rec, attr)
        if value is None:
            continue
        arr = np.asarray(value)
        arr = arr.astype(np.int8) if dpath == "contact" else arr.astype(float)
        # shuffle + gzip level 1: 12 % smaller and 30 % faster than level 4 alone
        # on the report's runs (noisy float64 compresses little at any level)
        ds = (g.create_dataset(dpath, data=arr, compression="gzip", compression_opts=1,
                               shuffle=True) if compress else g.create_dataset(dpath, data=arr))
        ds.attrs["units"] = unit
    write_json_attr(g, "metrics", _jsonable(rec.metrics))
    write_json_attr(g, "settings", _jsonable(rec.settings))
    write_json_attr(g, "events", _jsonable(rec.events))
    write_json_attr(g, "diagnostics", _jsonable(rec.diagnostics or {}))


def _jsonable(value: Any) -> Any:
    """Recursively turn numpy values, tuples and dataclass-like objects into JSON types.

    Non-finite floats become None (JSON null), which every JSON reader accepts.
    """
    if isinstance(value, float | np.floating):
        return float(value) if np.isfinite(value) else None
    if value is None or isinstance(value, bool | int | str):
        return value
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if hasattr(value, "__dict__"):
        return {k: _jsonable(v) for k, v in vars(value).items() if not k.startswith("_")}
    return str(value)


def read_results(path: str | Path) -> dict[str, StoredRun]:
    """Read every environment's run from a results file.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    dict
        ``{environment: StoredRun}`` for the groups present.

    Raises
    ------
    FrfidError
        Missing file, not HDF5, not a results file, or a dataset missing.

    Examples
    --------
    >>> read_results("results/report.h5")["holonomic"].slave_pose.shape  # doctest: +SKIP
    (45501, 3)
    """
    path = Path(path)
    out: dict[str, StoredRun] = {}
    with open_for_reading(path) as f:
        if f.attrs.get("kind") != "results":
            raise FrfidError(f"{path}: not a results file (root attr kind != 'results')")
        for env in ENVIRONMENTS:
            if env not in f:
                continue
            g = f[env]
            arrays: dict[str, Any] = {}
            for dpath, (attr, _unit) in RESULT_DATASETS.items():
                if dpath not in g:
                    if dpath in _OPTIONAL:
                        arrays[attr] = None
                        continue
                    raise FrfidError(f"{path}: /{env}/{dpath}: missing")
                arrays[attr] = g[dpath][()]
            out[env] = StoredRun(
                environment=env,
                events=read_json_attr(g, "events"),
                diagnostics=read_json_attr(g, "diagnostics", {}),
                metrics=read_json_attr(g, "metrics", {}),
                settings=read_json_attr(g, "settings", {}),
                **arrays,
            )
    if not out:
        raise FrfidError(f"{path}: no /impedance or /holonomic group")
    return out


#: metrics of the results summary: key in the metrics -> (label, unit)
SUMMARY_METRICS: dict[str, tuple[str, str]] = {
    "max_position_error_m": ("max |e_pos| master-slave", "m"),
    "max_position_error_outside_m": ("max |e_pos| outside windows", "m"),
    "max_orientation_error_rad": ("max |e_phi|", "rad"),
    "max_force_error_n": ("max |e_F|", "N"),
    "max_force_error_outside_n": ("max |e_F| outside windows", "N"),
    "position_error_pct": ("max |e_pos| / trajectory", "%"),
    "force_error_pct_outside": ("max |e_F| outside / peak F_d", "%"),
    "operator_position_error_pct": ("operator max |e_opos| / trajectory", "%"),
    "operator_force_error_pct": ("operator max |e_Fo| / peak F_d", "%"),
}


def describe_results(path: str | Path) -> dict[str, Any]:
    """A JSON-ready summary of a results file (what ``frfid show`` prints).

    Returns
    -------
    dict
        ``scenario``, ``settings`` (plant, rate_hz, seed, inputs), and per environment
        ``duration_s``, ``samples``, ``metrics`` (rows ``{"key", "label", "unit",
        "value"}`` of :data:`SUMMARY_METRICS`), ``errors`` (the max/RMS table of every
        error signal), ``penetration_m``, ``contacts_per_touch``, ``energy_drift_ok``.

    Raises
    ------
    FrfidError
        As :func:`read_results`.
    """
    path = Path(path)
    runs = read_results(path)
    with open_for_reading(path) as f:
        scenario = attr_text(f.attrs.get("scenario", ""))
        settings = read_json_attr(f, "settings", {}) or {}
    out: dict[str, Any] = {
        "scenario": scenario,
        "settings": {k: settings.get(k) for k in ("plant", "rate_hz", "seed", "window_s",
                                                   "inputs", "scenario_source")},
        "environments": {},
    }
    for env, run in runs.items():
        m = run.metrics or {}
        t = np.asarray(run.t)
        out["environments"][env] = {
            "duration_s": float(t[-1] - t[0]) if t.size else 0.0,
            "samples": int(t.size),
            "metrics": [
                {"key": key, "label": label, "unit": unit, "value": m.get(key)}
                for key, (label, unit) in SUMMARY_METRICS.items() if key in m
            ],
            "errors": m.get("errors", {}),
            "penetration_m": m.get("penetration_m"),
            "contacts_per_touch": m.get("contacts_per_touch"),
            "one_contact_per_touch": m.get("one_contact_per_touch"),
            "energy_drift_ok": (run.diagnostics or {}).get("energy_drift_ok"),
        }
    return out
