"""Gather the simulator's inputs: robots, fitted models and tuned slave controllers.

``frfid simulate`` reads the identified models from the files the earlier stages wrote,

- ``data/master.h5``: ``/fit/joint<k>/{num, den}`` (the master's fitted joint models,
  used by the internal-model compensation and, with ``--plant fitted``, as the plant);
- ``data/slave.h5``: ``/fit/joint<k>/{num, den}`` and ``/tune/joint<k>/{num, den}`` (the
  tuned position controllers C(s), continuous, descending powers of s),

and the robots (kinematics and "true" dynamics) from each file's ``/robot`` text, or the
built-in robot of the file's root attr ``robot``.

A missing file or group is made first, through the stage libraries (never the CLI):
measure the built-in robot (:mod:`frfid.measure`), fit its FRF (:mod:`frfid.fit`), tune
the slave at ``bandwidth_hz`` (:mod:`frfid.tune`), each written to the file and announced
through the ``message`` callback. Existing files are used as they are: their stored
models win over ``bandwidth_hz`` (the message says at which bandwidth they were tuned).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from frfid.errors import FrfidError
from frfid.fileformat import open_for_reading, read_json_attr
from frfid.robots import BUILTIN_ROBOTS, Robot, load_robot, parse_robot

__all__ = [
    "DEFAULT_MASTER_FILE",
    "DEFAULT_SLAVE_FILE",
    "SimInputs",
    "check_input_roles",
    "gather_inputs",
    "read_file_robot",
    "read_joint_models",
    "read_stored_inputs",
]

DEFAULT_MASTER_FILE = Path("data/master.h5")
DEFAULT_SLAVE_FILE = Path("data/slave.h5")

Message = Callable[[str], None]
Progress = Callable[[float], None]
TF = tuple[np.ndarray, np.ndarray]


@dataclass
class SimInputs:
    """Everything :func:`frfid.simulate.run_scenario` needs besides the scenario.

    Attributes
    ----------
    master, slave : Robot
        The robots (their "true" dynamics are the default plant).
    models : frfid.simulate.Models
        ``master_fit``, ``slave_fit`` (fitted joint models) and ``slave_controllers``
        (tuned C(s)), each a list of (num, den), continuous, descending powers of s.
    sources : dict
        Where each part came from (file and group), for the report and the results file.
    made : list of str
        What had to be made first (e.g. ``["measured master", "fitted master", ...]``).
    """

    master: Robot
    slave: Robot
    models: Any
    sources: dict[str, str] = field(default_factory=dict)
    made: list[str] = field(default_factory=list)


def read_joint_models(path: str | Path, group: str) -> list[TF]:
    """Read ``/<group>/joint<k>/{num, den}`` for every joint k = 1..n of a file.

    Parameters
    ----------
    path : str or Path
        An frfid file.
    group : {"fit", "tune"}

    Returns
    -------
    list of (num, den)
        Per joint, in joint order; continuous-time polynomials, descending powers of s.

    Raises
    ------
    FrfidError
        Missing file or group, a joint without ``num``/``den``, or non-finite values.

    Examples
    --------
    >>> read_joint_models("data/slave.h5", "tune")[0]  # doctest: +SKIP
    (array([...]), array([...]))
    """
    path = Path(path)
    with open_for_reading(path) as f:
        if group not in f:
            raise FrfidError(f"{path}: /{group}: missing")
        g = f[group]
        keys = sorted(
            (k for k in g if k.startswith("joint") and k[5:].isdigit()), key=lambda k: int(k[5:])
        )
        if not keys or [int(k[5:]) for k in keys] != list(range(1, len(keys) + 1)):
            raise FrfidError(f"{path}: /{group}: expected groups joint1 .. jointn, got {keys}")
        out = []
        for k in keys:
            out.append(tuple(_poly(path, g[k], f"/{group}/{k}", name) for name in ("num", "den")))
    return out  # type: ignore[return-value]


def _poly(path: Path, g: h5py.Group, where: str, name: str) -> np.ndarray:
    if name not in g:
        raise FrfidError(f"{path}: {where}/{name}: missing")
    arr = np.atleast_1d(np.asarray(g[name][()], dtype=float))
    if arr.ndim != 1 or arr.size == 0 or not np.all(np.isfinite(arr)):
        raise FrfidError(f"{path}: {where}/{name}: expected a finite 1-D polynomial")
    if name == "den" and arr[0] == 0:
        raise FrfidError(f"{path}: {where}/den: leading coefficient is zero")
    return arr


def read_file_robot(path: str | Path, default: str) -> Robot:
    """The robot a file was measured on: its ``/robot`` text, or the built-in named robot.

    Parameters
    ----------
    path : str or Path
    default : str
        Built-in robot used when the file names none (``"master"`` or ``"slave"``).

    Examples
    --------
    >>> read_file_robot("data/slave.h5", "slave").kinematics.model  # doctest: +SKIP
    'serial3r'
    """
    path = Path(path)
    with open_for_reading(path) as f:
        if "robot" in f and isinstance(f["robot"], h5py.Dataset):
            raw = f["robot"][()]
            text = raw.decode() if isinstance(raw, bytes) else str(raw)
            return parse_robot(text, f"{path}:/robot")
        name = f.attrs.get("robot", default)
        name = name.decode() if isinstance(name, bytes) else str(name)
    return load_robot(name if name in BUILTIN_ROBOTS else default)


def _has_group(path: Path, group: str) -> bool:
    with open_for_reading(path) as f:
        return group in f


def _tuned_bandwidth(path: Path) -> float | None:
    with open_for_reading(path) as f:
        g = f.get("tune/joint1")
        if g is None or "bandwidth" not in g.attrs:
            return None
        value = g.attrs["bandwidth"]
        try:
            return float(value)
        except (TypeError, ValueError):
            return read_json_attr(g, "bandwidth")


def check_input_roles(master_path: str | Path, slave_path: str | Path) -> None:
    """Refuse input files in the wrong role before anything is made or written into them.

    An existing ``--master``/``--slave`` file must be an frfid file (not a results file,
    not a file that is not HDF5) of a robot frfid can simulate (a ``/robot`` description
    or a built-in robot; an imported record names neither); a file of the built-in
    master given as ``--slave`` (or the other way round) is refused, as is one file
    given for both roles.

    Raises
    ------
    FrfidError
        ``--slave FILE: ...`` naming the option, the file and what it holds.
    """
    from frfid.fileformat import file_kind

    master_path, slave_path = Path(master_path), Path(slave_path)
    if master_path.exists() and slave_path.exists() and master_path.resolve() == \
            slave_path.resolve():
        raise FrfidError(f"--master {master_path} and --slave {slave_path}: the same file;"
                         " expected the master's and the slave's")
    for role, path in (("master", master_path), ("slave", slave_path)):
        if not path.exists():
            continue
        kind = file_kind(path)
        if kind in ("results", "other"):
            what = "a results file (frfid simulate)" if kind == "results" else "not an HDF5 file"
            raise FrfidError(f"--{role} {path}: {what}; expected the {role}'s measurement")
        with open_for_reading(path) as f:
            has_text = "robot" in f and isinstance(f["robot"], h5py.Dataset)
            name = f.attrs.get("robot", "")
            name = name.decode(errors="replace") if isinstance(name, bytes) else str(name)
        if has_text:
            name = read_file_robot(path, role).name
        elif name and name not in BUILTIN_ROBOTS:
            raise FrfidError(
                f"--{role} {path}: a measurement of {name or 'an unnamed robot'!r} without"
                " a robot description (/robot); the simulator needs a robot measured with"
                " frfid measure --robot"
            )
        other = "slave" if role == "master" else "master"
        if name == other:
            raise FrfidError(f"--{role} {path}: holds the {other}'s measurement (robot"
                             f" {name!r}); expected the {role}'s (are --master and --slave"
                             " swapped?)")


def read_stored_inputs(master_path: str | Path, slave_path: str | Path) -> SimInputs:
    """Read robots, fits and tuned controllers from existing files (nothing is made).

    Parameters
    ----------
    master_path, slave_path : str or Path
        The master's file (needs ``/fit``) and the slave's (needs ``/fit`` and ``/tune``).

    Returns
    -------
    SimInputs

    Raises
    ------
    FrfidError
        A file or group missing, or fewer models than the robot has joints.

    Examples
    --------
    >>> inputs = read_stored_inputs("data/master.h5", "data/slave.h5")  # doctest: +SKIP
    >>> len(inputs.models.slave_controllers)  # doctest: +SKIP
    3
    """
    from frfid.simulate import Models

    master_path, slave_path = Path(master_path), Path(slave_path)
    master = read_file_robot(master_path, "master")
    slave = read_file_robot(slave_path, "slave")
    master_fit = read_joint_models(master_path, "fit")
    slave_fit = read_joint_models(slave_path, "fit")
    controllers = read_joint_models(slave_path, "tune")
    for name, robot, models, where in (
        ("master", master, master_fit, f"{master_path}: /fit"),
        ("slave", slave, slave_fit, f"{slave_path}: /fit"),
        ("slave", slave, controllers, f"{slave_path}: /tune"),
    ):
        if len(models) != robot.n_joints:
            raise FrfidError(
                f"{where}: expected {robot.n_joints} joints for the {name}, got {len(models)}"
            )
    bw = _tuned_bandwidth(slave_path)
    return SimInputs(
        master=master,
        slave=slave,
        models=Models(
            master_fit=master_fit, slave_fit=slave_fit, slave_controllers=controllers,
            source=f"{master_path}:/fit, {slave_path}:/fit and /tune",
        ),
        sources={
            "master_fit": f"{master_path}:/fit",
            "slave_fit": f"{slave_path}:/fit",
            "slave_controllers": f"{slave_path}:/tune"
            + (f" (bandwidth {bw:g} Hz)" if isinstance(bw, float) else ""),
        },
    )


def gather_inputs(
    master_path: str | Path = DEFAULT_MASTER_FILE,
    slave_path: str | Path = DEFAULT_SLAVE_FILE,
    *,
    bandwidth_hz: float = 4.0,
    duration_s: float = 100.0,
    seed: int = 0,
    message: Message | None = None,
    progress: Progress | None = None,
) -> SimInputs:
    """Use the stored models, making whatever is missing first (measure, fit, tune).

    Parameters
    ----------
    master_path, slave_path : str or Path
        Files of the master and the slave (default ``data/master.h5``, ``data/slave.h5``).
    bandwidth_hz : float
        Crossover for tuning the slave when ``/tune`` is missing, Hz.
    duration_s : float
        Length of each measurement experiment when a file is missing, s.
    seed : int
        Seed of the measurement noise (the master uses ``seed``, the slave ``seed + 1``).
    message : callable, optional
        ``message(text)`` announces every file made or changed.
    progress : callable, optional
        ``progress(fraction)`` in [0, 1] over the work done here.

    Returns
    -------
    SimInputs

    Raises
    ------
    FrfidError
        A stage failed (e.g. an infeasible bandwidth) or a file is unreadable.

    Examples
    --------
    >>> inputs = gather_inputs(message=print)  # doctest: +SKIP
    data/master.h5 not found: measuring the built-in master (100 s per joint)
    ...
    """
    say = message or (lambda text: None)
    tick = progress or (lambda fraction: None)
    master_path, slave_path = Path(master_path), Path(slave_path)
    check_input_roles(master_path, slave_path)  # before anything is written into them
    made: list[str] = []
    steps = [
        ("master", master_path, seed, False),
        ("slave", slave_path, seed + 1, True),
    ]
    for i, (name, path, robot_seed, needs_tune) in enumerate(steps):
        lo, hi = i / 2, (i + 1) / 2

        def sub(fraction: float, lo: float = lo, hi: float = hi) -> None:
            tick(lo + (hi - lo) * fraction)

        if not path.exists():
            from frfid.progress import compile_notice

            notice = compile_notice("rig")
            if notice:
                say(notice)
            say(f"{path} not found: measuring the built-in {name} ({duration_s:g} s per joint)")
            measure_robot(name, path, duration_s=duration_s, seed=robot_seed,
                          progress=lambda f, s=sub: s(0.8 * f))
            made.append(f"measured {name} -> {path}")
        if not _has_group(path, "fit"):
            say(f"{path}: no /fit: fitting the {name}'s joint models")
            fit_file(path)
            made.append(f"fitted {name} -> {path}:/fit")
        if needs_tune and not _has_group(path, "tune"):
            say(f"{path}: no /tune: tuning the {name}'s controllers at {bandwidth_hz:g} Hz")
            tune_file(path, bandwidth_hz)
            made.append(f"tuned {name} at {bandwidth_hz:g} Hz -> {path}:/tune")
        sub(1.0)
    inputs = read_stored_inputs(master_path, slave_path)
    inputs.made = made
    return inputs


# ------------------------------------------------------- the chain, through the libraries


def measure_robot(
    name: str,
    path: str | Path,
    *,
    duration_s: float = 100.0,
    seed: int = 0,
    force: bool = False,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Measure a robot on the simulated rig and write its file (``frfid measure``).

    Parameters
    ----------
    name : str
        ``"master"``, ``"slave"`` or a robot ``.toml`` file.
    path : str or Path
        Measurement file to create.
    duration_s : float
        Record length per experiment, s (rate: the measure stage's default, 4 kHz).
    seed : int
    force : bool
        Replace an existing file.
    progress : callable, optional

    Returns
    -------
    dict
        The measure stage's JSON summary (per joint: band, coherence, route agreement).

    Examples
    --------
    >>> measure_robot("slave", "/tmp/slave.h5", duration_s=10, force=True)  # doctest: +SKIP
    """
    from frfid.measure.excitation import ExcitationSpec
    from frfid.measure.workflow import measure_robot_to_file

    result = measure_robot_to_file(
        load_robot(name), ExcitationSpec(), out=path, duration_s=duration_s, seed=seed,
        force=force, progress=progress,
    )
    return result.summary_json()


def fit_file(path: str | Path) -> list[dict[str, Any]]:
    """Fit every joint's default model to a file's ``/frf`` and store ``/fit`` (replacing).

    Returns
    -------
    list of dict
        Per joint the fit's summary (num, den, params, are, mre, ...).

    Examples
    --------
    >>> [row["params"]["K"]["value"] for row in fit_file("/tmp/slave.h5")]  # doctest: +SKIP
    """
    from frfid.fit.api import fit_file as fit_frf_file
    from frfid.fit.store import write_fits

    fits = fit_frf_file(path)
    write_fits(fits, force=True)
    return [r.summary() for r in fits.results]


def _plain(value: Any) -> Any:
    """numpy scalars and arrays as plain Python values (for the JSON report)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value.item() if isinstance(value, np.generic) else value


def _param(params: Any, key: str) -> float | None:
    if not isinstance(params, dict) or key not in params:
        return None
    value = params[key]
    return float(value["value"] if isinstance(value, dict) else value)


def stage_summaries(master_path: str | Path, slave_path: str | Path) -> dict[str, Any]:
    """What the fit and tune stages stored, per robot and joint (for the pipeline report).

    Returns
    -------
    dict
        ``{"fit": {"master": [...], "slave": [...]}, "tune": {"joint1": {...}, ...}}``;
        fit rows: ``joint``, ``K``, ``tau``, ``are``, ``mre``, ``band_hz``; tune rows:
        ``crossover_hz`` (the design bandwidth), ``phase_margin_deg``, ``gain_margins``,
        ``peak_sensitivity_db``, ``params``, ``designed_on``.

    Examples
    --------
    >>> stage_summaries("data/master.h5", "data/slave.h5")["tune"]["joint1"]  # doctest: +SKIP
    """
    from frfid.fit.store import read_fits
    from frfid.tune.store import read_tunes

    out: dict[str, Any] = {"fit": {}, "tune": {}}
    for robot, path in (("master", Path(master_path)), ("slave", Path(slave_path))):
        fits = read_fits(path) if _has_group(path, "fit") else {}
        out["fit"][robot] = [
            {
                "joint": key, "K": _param(g.get("params"), "K"),
                "tau": _param(g.get("params"), "tau"), "are": _plain(g.get("are")),
                "mre": _plain(g.get("mre")), "band_hz": _plain(g.get("band")),
            }
            for key, g in sorted(fits.items()) if key.startswith("joint")
        ]
        if robot == "slave" and _has_group(path, "tune"):
            for key, g in sorted(read_tunes(path).items()):
                if not key.startswith("joint"):
                    continue
                out["tune"][key] = {
                    "crossover_hz": _plain(g.get("crossover_hz") or g.get("bandwidth")),
                    "phase_margin_deg": _plain(g.get("phase_margin")),
                    "gain_margins": g.get("gain_margins"),
                    "peak_sensitivity_db": _plain(g.get("peak_sensitivity_db")),
                    "params": g.get("params"),
                    "designed_on": g.get("designed_on"),
                }
    return out


def tune_file(path: str | Path, bandwidth_hz: float = 4.0) -> list[dict[str, Any]]:
    """Tune every joint of a file on its fitted model and store ``/tune`` (replacing).

    Uses the tune stage's defaults (45 deg phase-margin target, design on the model,
    Tustin at 1 kHz). A design that fails its checks is never saved: the tune stage's
    error says why.

    Returns
    -------
    list of dict
        Per joint: ``joint``, ``crossover_hz``, ``phase_margin_deg``.

    Examples
    --------
    >>> tune_file("/tmp/slave.h5", 4.0)[0]["crossover_hz"]  # doctest: +SKIP
    4.0
    """
    from frfid.tune import DesignSpec, tune_joint
    from frfid.tune.store import read_joint_plants, write_tunes

    spec = DesignSpec(bandwidth_hz)
    results = [tune_joint(plant, spec) for plant in read_joint_plants(path)]
    write_tunes(path, results, force=True)
    return [
        {"joint": r.plant.name, "crossover_hz": getattr(r.margins, "crossover_hz", None),
         "phase_margin_deg": getattr(r.margins, "phase_margin_deg", None)}
        for r in results
    ]
