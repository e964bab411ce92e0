"""Export tuned controllers for a real-time target: SOS text, C, MATLAB .mat, JSON, CSV.

:func:`prepare_export` reads ``/tune`` and discretises each joint's chain into second-order
sections (:mod:`frfid.tune.sos`); :func:`render` turns them into files (name -> bytes) in
one format; :func:`write_all_or_none` puts a set of files into a folder atomically as a
set: written into a temporary folder inside the target, then renamed into place; on any
failure the renamed files are taken back and earlier files restored, so the folder holds
either all the new files or exactly what it held before. :func:`export` does all three.

Formats (docs/EXPORT.md): ``sos`` (``<joint>.sos``, one section per line, loadable with
``numpy.loadtxt``), ``c`` (``frfid_ctrl.h`` + ``frfid_ctrl.c``, :mod:`frfid.tune.ccode`),
``matlab`` (``frfid_ctrl.mat``, v5), ``json`` (``frfid_ctrl.json``), ``csv``
(``frfid_ctrl_sos.csv`` + ``frfid_ctrl_tf.csv``). Layout ``scipy`` writes section rows
``b0 b1 b2 1 a1 a2``; ``cmsis`` writes ``b0 b1 b2 -a1 -a2`` (CMSIS-DSP biquads).
"""

from __future__ import annotations

import io
import json
import math
import os
import shutil
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.signal

from frfid.errors import FrfidError
from frfid.schema import joint_group, joint_groups, joint_number
from frfid.tune.ccode import CController, antiwindup_sign, c_sources, integrator_section
from frfid.tune.chain import Chain
from frfid.tune.sos import METHODS, DiscreteController, discretize_chain
from frfid.tune.store import finite_or_none
from frfid.util import attr_text

if TYPE_CHECKING:
    from frfid.tune.store import TuneRecord

__all__ = [
    "FORMATS",
    "LIMIT_GIVEN",
    "LAYOUTS",
    "JointExport",
    "export",
    "prepare_export",
    "render",
    "write_all_or_none",
]

FORMATS = ("sos", "c", "matlab", "json", "csv")
#: ``limit_source`` of a clamp given by the caller (``u_limit_nm``; ``--limit`` in the CLI),
#: written into the exported files: what it is, not how a command spells it.
LIMIT_GIVEN = "given for every joint (u_limit_nm)"
LAYOUTS = ("scipy", "cmsis")
EXPORT_FORMAT = "frfid-export 1"


@dataclass(frozen=True)
class JointExport:
    """One joint's controller, ready to write.

    Attributes
    ----------
    name : str
        ``"joint<k>"``.
    chain : Chain
        Continuous controller (Hz).
    discrete : DiscreteController
        Sections at the export rate.
    u_limit_nm : float
        Actuator limit |u| (N m), ``inf`` when unknown.
    limit_source : str
        Where ``u_limit_nm`` comes from: the robot file's ``saturation_nm`` or
        :data:`LIMIT_GIVEN` (the caller's ``u_limit_nm``).
    margins : dict
        ``crossover_hz``, ``phase_margin_deg``, ``gain_margin_upper_db``,
        ``gain_margin_lower_db``, ``peak_sensitivity_db`` (Ms, dB), ``modulus_margin``
        (1/Ms, linear) (from /tune; NaN when absent).
    """

    name: str
    chain: Chain
    discrete: DiscreteController
    u_limit_nm: float
    limit_source: str
    margins: dict[str, float]

    def num_den(self) -> tuple[np.ndarray, np.ndarray]:
        """Continuous C(s): descending powers of s (rad/s), denominator monic."""
        return self.chain.num_den()

    def num_den_d(self) -> tuple[np.ndarray, np.ndarray]:
        """Expanded C(z), descending powers of z (same length), common z = 0 roots removed.

        For tools that take polynomial arrays (PLC blocks, MATLAB ``tf``); run the sections.
        """
        b, a = scipy.signal.sos2tf(self.discrete.sos)
        b, a = np.asarray(b, float), np.asarray(a, float)
        while b.size > 1 and b[-1] == 0 and a[-1] == 0:
            b, a = b[:-1], a[:-1]
        return b, a


def _robot_limits(robot: str | None, n: int) -> tuple[list[float], str]:
    if not robot:
        return [math.inf] * n, "unknown (the file names no robot)"
    from frfid.robots import load_robot

    try:
        r = load_robot(robot)
    except FrfidError:
        return [math.inf] * n, f"unknown (robot {robot!r} not found)"
    lims = [float(j.saturation_nm) for j in r.joints]
    return lims + [math.inf] * (n - len(lims)), f"robot {robot} joints[].saturation_nm"


def _float(v: Any) -> float:
    """A stored scalar as float, NaN when none is stored (missing, NaN, not a number)."""
    x = finite_or_none(v)
    return math.nan if x is None else x


def prepare_export(
    path: str | Path,
    joints: Sequence[int] | None = None,
    rate_hz: float | None = None,
    method: str = "tustin",
    prewarp_hz: float | None = None,
    u_limit_nm: float | None = None,
) -> list[JointExport]:
    """Read ``/tune`` of a file and discretise each joint's controller.

    Parameters
    ----------
    path : str or Path
        frfid HDF5 file with ``/tune``.
    joints : sequence of int, optional
        1-based joints (default every tuned joint).
    rate_hz : float, optional
        Default: the rate the joint was tuned for (``settings.rate_hz`` or 1/``dt``).
    method : {"tustin", "zoh", "matched"}
    prewarp_hz : float, optional
        Tustin only; default each joint's crossover (``crossover_hz``, else ``bandwidth``).
    u_limit_nm : float, optional
        Output clamp for every joint; default the robot file's ``saturation_nm``.

    Returns
    -------
    list of JointExport

    Raises
    ------
    FrfidError
        No /tune, a joint not tuned, a joint without a readable chain, a rate below 2x the
        controller's highest pole/zero frequency, a bad method or prewarp.
    """
    from frfid.fileformat import open_for_reading
    from frfid.tune.store import read_tune_records

    path = Path(path)
    if method not in METHODS:
        raise FrfidError(f"method {method}: expected one of {', '.join(METHODS)}",
                         parameter="method")
    if prewarp_hz is not None and method != "tustin":
        raise FrfidError(f"prewarp_hz: applies to `method` tustin only, not {method}",
                         parameter="prewarp_hz")
    if u_limit_nm is not None and not (math.isfinite(u_limit_nm) and u_limit_nm > 0):
        raise FrfidError(f"u_limit_nm {u_limit_nm}: expected a positive torque in N m",
                         parameter="u_limit_nm")
    tunes = read_tune_records(path)
    names = joint_groups(tunes)
    if not names:
        raise FrfidError(f"{path}: /tune: no joint<k> groups (run frfid tune {path})")
    if joints is not None:
        wanted = [joint_group(k) for k in joints]
        for w in wanted:
            if w not in tunes:
                raise FrfidError(f"joint {joint_number(w)}: {path} has /tune for "
                                 f"{', '.join(str(joint_number(n)) for n in names)} only",
                                 parameter="joint")
        names = wanted
    with open_for_reading(path) as f:
        raw = f.attrs.get("robot")
    robot = attr_text(raw)
    n_max = max(int(joint_number(n) or 0) for n in names)
    limits, source = _robot_limits(robot, n_max)
    if u_limit_nm is not None:
        limits, source = [float(u_limit_nm)] * n_max, LIMIT_GIVEN
    out = []
    for name in names:
        e = tunes[name]
        where = f"{path}: /tune/{name}"
        chain = e.chain
        if chain is None:
            raise FrfidError(f"{where}: no controller chain (attr chain) and no params to "
                             "rebuild it from; re-run frfid tune")
        rate = rate_hz if rate_hz is not None else _tuned_rate(e, where)
        pw = prewarp_hz
        if method == "tustin" and pw is None:
            pw = _crossover(e, where)
        try:
            d = discretize_chain(chain, rate, method, pw, norm_hz=pw or _crossover(e, where))
        except FrfidError as exc:
            raise exc.within(where) from None
        k = int(joint_number(name) or 0)
        margins = {key: _float(v) for key, v in e.loop_margins().items()}
        out.append(JointExport(name, chain, d, limits[k - 1], source, margins))
    return out


def _tuned_rate(e: TuneRecord, where: str) -> float:
    settings = e.settings
    rate = settings.get("rate_hz") if isinstance(settings, dict) else None
    if rate is None and _float(e.dt_s) > 0:
        rate = 1.0 / _float(e.dt_s)
    rate = _float(rate)
    if not (math.isfinite(rate) and rate > 0):
        raise FrfidError(f"{where}: no sample rate stored (settings.rate_hz, dt); give `rate_hz`")
    return rate


def _crossover(e: TuneRecord, where: str) -> float:
    for v in (_float(e.crossover_hz), _float(e.bandwidth_hz)):
        if math.isfinite(v) and v > 0:
            return v
    raise FrfidError(f"{where}: no crossover_hz or bandwidth to prewarp at; give `prewarp_hz`")


def _coeffs(j: JointExport, layout: str, float32: bool) -> np.ndarray:
    sos = j.discrete.sos.copy()
    if float32:
        sos = sos.astype(np.float32).astype(float)
    if layout == "cmsis":
        # + 0.0 turns -0.0 into 0.0
        return np.column_stack([sos[:, 0], sos[:, 1], sos[:, 2], -sos[:, 4] + 0.0,
                                -sos[:, 5] + 0.0])
    return sos


def _fmt(v: float, float32: bool) -> str:
    return f"{float(v):.9g}" if float32 else repr(float(v))


def _columns(layout: str) -> list[str]:
    return (["b0", "b1", "b2", "minus_a1", "minus_a2"] if layout == "cmsis"
            else ["b0", "b1", "b2", "a0", "a1", "a2"])


def _describe(j: JointExport) -> str:
    d = j.discrete
    pw = f" prewarped at {d.prewarp_hz:g} Hz" if d.prewarp_hz else ""
    return f"{d.method}{pw} at {d.rate_hz:g} Hz"


def _render_sos(js: Sequence[JointExport], layout: str, float32: bool) -> dict[str, bytes]:
    files = {}
    for j in js:
        lines = [f"# frfid export: {j.name}, {_describe(j)}, {len(j.discrete.sos)} sections",
                 f"# layout {layout}: " + " ".join(_columns(layout)),
                 f"# output limit |u| <= {j.u_limit_nm:g} N m ({j.limit_source})"]
        lines += [" ".join(_fmt(v, float32) for v in row) for row in _coeffs(j, layout, float32)]
        files[f"{j.name}.sos"] = ("\n".join(lines) + "\n").encode()
    return files


def _joint_record(j: JointExport, layout: str, float32: bool) -> dict[str, Any]:
    num, den = j.num_den()
    nd, dd = j.num_den_d()
    rnd = (lambda a: np.asarray(a, np.float32).astype(float)) if float32 else np.asarray
    k = integrator_section(j.discrete.sos)
    return {
        "name": j.name,
        "chain": j.chain.to_dict(),
        "num": np.asarray(num).tolist(), "den": np.asarray(den).tolist(),
        "num_d": rnd(nd).tolist(), "den_d": rnd(dd).tolist(),
        "sos": _coeffs(j, layout, float32).tolist(),
        "sos_columns": _columns(layout),
        "rate_hz": j.discrete.rate_hz, "Ts": j.discrete.dt,
        "method": j.discrete.method, "prewarp_hz": j.discrete.prewarp_hz,
        "u_limit_nm": None if not math.isfinite(j.u_limit_nm) else j.u_limit_nm,
        "u_limit_source": j.limit_source,
        "integrator_section": k,
        "antiwindup_sign": antiwindup_sign(j.discrete.sos, k),
        "margins": {key: (None if not math.isfinite(v) else v) for key, v in j.margins.items()},
    }


def _render_json(js: Sequence[JointExport], layout: str, float32: bool) -> dict[str, bytes]:
    doc = {"format": EXPORT_FORMAT, "layout": layout,
           "precision": "float32" if float32 else "float64",
           "joints": [_joint_record(j, layout, float32) for j in js]}
    return {"frfid_ctrl.json": (json.dumps(doc, indent=2) + "\n").encode()}


def _render_csv(js: Sequence[JointExport], layout: str, float32: bool) -> dict[str, bytes]:
    sos_lines = [",".join(["joint", "section", "rate_hz", *_columns(layout)])]
    for j in js:
        for i, row in enumerate(_coeffs(j, layout, float32)):
            sos_lines.append(",".join([j.name, str(i), _fmt(j.discrete.rate_hz, False),
                                       *(_fmt(v, float32) for v in row)]))
    tf_lines = ["joint,array,rate_hz,coefficients (descending powers of z)"]
    for j in js:
        for label, arr in zip(("num_d", "den_d"), j.num_den_d(), strict=True):
            tf_lines.append(",".join([j.name, label, _fmt(j.discrete.rate_hz, False),
                                      *(_fmt(v, float32) for v in arr)]))
    return {"frfid_ctrl_sos.csv": ("\n".join(sos_lines) + "\n").encode(),
            "frfid_ctrl_tf.csv": ("\n".join(tf_lines) + "\n").encode()}


def _render_matlab(js: Sequence[JointExport], layout: str, float32: bool) -> dict[str, bytes]:
    import scipy.io

    dtype = np.float32 if float32 else np.float64
    data: dict[str, Any] = {}
    for j in js:
        num, den = j.num_den()
        nd, dd = j.num_den_d()
        data[j.name] = {
            "num": np.asarray(num, float), "den": np.asarray(den, float),
            "num_d": np.asarray(nd, dtype), "den_d": np.asarray(dd, dtype),
            "sos": np.asarray(_coeffs(j, layout, float32), dtype),
            "Ts": j.discrete.dt, "rate_hz": j.discrete.rate_hz,
            "method": j.discrete.method,
            "prewarp_hz": j.discrete.prewarp_hz if j.discrete.prewarp_hz else float("nan"),
            "u_limit_nm": j.u_limit_nm,
            "margins": dict(j.margins),
            "chain": j.chain.to_json(),
        }
    data["frfid_export"] = {"format": EXPORT_FORMAT, "layout": layout,
                            "joints": np.array([j.name for j in js], dtype=object)}
    buf = io.BytesIO()
    scipy.io.savemat(buf, data, format="5", do_compression=False, oned_as="row")
    return {"frfid_ctrl.mat": buf.getvalue()}


def _render_c(js: Sequence[JointExport], layout: str, float32: bool) -> dict[str, bytes]:
    ctrls = [CController(j.name, j.discrete.sos, j.u_limit_nm, j.discrete.rate_hz,
                         f"{_describe(j)}; |u| <= {j.u_limit_nm:g} N m ({j.limit_source})")
             for j in js]
    header, source = c_sources(ctrls, float32=float32)
    return {"frfid_ctrl.h": header.encode(), "frfid_ctrl.c": source.encode()}


_RENDERERS: dict[str, Callable[[Sequence[JointExport], str, bool], dict[str, bytes]]] = {
    "sos": _render_sos, "c": _render_c, "matlab": _render_matlab, "json": _render_json,
    "csv": _render_csv,
}


def render(
    joints: Sequence[JointExport], fmt: str, layout: str = "scipy", float32: bool = False
) -> dict[str, bytes]:
    """The files of one format: ``{file name: content}``.

    Raises
    ------
    FrfidError
        Unknown format or layout; ``--layout cmsis`` with ``c`` (the C code has its own
        struct layout).
    """
    if fmt not in FORMATS:
        raise FrfidError(f"fmt {fmt}: expected one of {', '.join(FORMATS)}", parameter="fmt")
    if layout not in LAYOUTS:
        raise FrfidError(f"layout {layout}: expected one of {', '.join(LAYOUTS)}",
                         parameter="layout")
    if fmt == "c" and layout != "scipy":
        raise FrfidError("layout cmsis: applies to sos, json, csv and matlab, not c",
                         parameter="layout")
    return _RENDERERS[fmt](joints, layout, float32)


def write_all_or_none(out_dir: str | Path, files: dict[str, bytes]) -> list[Path]:
    """Write ``files`` into ``out_dir`` as a set: all of them, or nothing changes.

    The folder is created if missing (its parent must exist). Files are written and
    fsynced in a temporary folder inside ``out_dir``, then renamed into place; existing
    files of the same names are moved aside first and restored if any step fails.

    Raises
    ------
    FrfidError
        The folder cannot be created or written (the message names it).
    """
    out = Path(out_dir)
    created = False
    try:
        if out.exists() and not out.is_dir():
            raise FrfidError(f"out {out}: exists and is not a folder", parameter="out")
        if not out.exists():
            if not out.parent.is_dir():
                raise FrfidError(f"out {out}: the parent folder {out.parent} does not exist",
                                 parameter="out")
            out.mkdir()
            created = True
        tmp = Path(tempfile.mkdtemp(prefix=".frfid-export-", dir=out))
    except OSError as exc:
        raise FrfidError(f"out {out}: cannot write there ({exc.strerror or exc})",
                         parameter="out") from None
    moved: list[tuple[Path, Path | None]] = []  # (target, backup or None)
    try:
        (tmp / "new").mkdir()
        (tmp / "old").mkdir()
        for name, data in files.items():
            p = tmp / "new" / name
            with open(p, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
        for name in files:
            target = out / name
            backup = None
            if target.exists() or target.is_symlink():
                backup = tmp / "old" / name
                os.replace(target, backup)
            moved.append((target, backup))
            os.replace(tmp / "new" / name, target)
    except OSError as exc:
        _undo(moved)
        shutil.rmtree(tmp, ignore_errors=True)
        if created:
            shutil.rmtree(out, ignore_errors=True)
        raise FrfidError(f"out {out}: cannot write there ({exc.strerror or exc}); "
                         "nothing was changed", parameter="out") from None
    except BaseException:
        _undo(moved)
        shutil.rmtree(tmp, ignore_errors=True)
        if created:
            shutil.rmtree(out, ignore_errors=True)
        raise
    shutil.rmtree(tmp, ignore_errors=True)
    return [out / n for n in files]


def _undo(moved: list[tuple[Path, Path | None]]) -> None:
    for target, backup in reversed(moved):
        try:
            if target.exists() or target.is_symlink():
                target.unlink()
            if backup is not None:
                os.replace(backup, target)
        except OSError:
            pass


def export(
    path: str | Path,
    out_dir: str | Path,
    fmt: str,
    joints: Sequence[int] | None = None,
    rate_hz: float | None = None,
    method: str = "tustin",
    prewarp_hz: float | None = None,
    float32: bool = False,
    layout: str = "scipy",
    u_limit_nm: float | None = None,
) -> tuple[list[JointExport], list[Path]]:
    """Read, discretise, render and write: the library behind ``frfid export``.

    Returns
    -------
    joints : list of JointExport
    written : list of Path
    """
    js = prepare_export(path, joints, rate_hz, method, prewarp_hz, u_limit_nm)
    files = render(js, fmt, layout, float32)
    return js, write_all_or_none(out_dir, files)
