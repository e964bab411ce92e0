"""Read the simulator's inputs: robots, fitted models and tuned slave controllers.

``frfid simulate`` reads the identified models from the files the earlier stages wrote,

- ``data/master.h5``: ``/fit/joint<k>/{num, den}`` (the master's fitted joint models,
  used by the internal-model compensation and, with ``--plant fitted``, as the plant);
- ``data/slave.h5``: ``/fit/joint<k>/{num, den}`` and ``/tune/joint<k>/{num, den}`` (the
  tuned position controllers C(s), continuous, descending powers of s),

and the robots (kinematics and "true" dynamics) from each file's ``/robot`` text, or the
built-in robot of the file's root attr ``robot``.

Only reading happens here; making a missing file first (measure, fit, tune) is the
simulate stage's workflow, :func:`frfid.workflow.simulate.gather_inputs`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from frfid.errors import FrfidError
from frfid.fileformat import open_for_reading
from frfid.robots import BUILTIN_ROBOTS, Robot, load_robot, parse_robot
from frfid.schema import joint_groups, joint_number
from frfid.util import attr_text

__all__ = [
    "SimInputs",
    "check_input_roles",
    "has_group",
    "read_file_robot",
    "read_joint_models",
    "read_stored_inputs",
]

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


def read_joint_models(path: str | Path, group: str, names: tuple[str, str] = ("num", "den")
                      ) -> list[TF]:
    """Read ``/<group>/joint<k>/{num, den}`` for every joint k = 1..n of a file.

    Parameters
    ----------
    path : str or Path
        An frfid file.
    group : {"fit", "tune"}
    names : (str, str)
        The two datasets: ``("num_d", "den_d")`` reads ``/tune``'s discrete controllers
        (descending powers of z).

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
        keys = joint_groups(g)
        if not keys or [joint_number(k) for k in keys] != list(range(1, len(keys) + 1)):
            raise FrfidError(f"{path}: /{group}: expected groups joint1 .. jointn, got {keys}")
        out = []
        for k in keys:
            out.append(tuple(_poly(path, g[k], f"/{group}/{k}", name) for name in names))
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
            return parse_robot(attr_text(raw), f"{path}:/robot")
        name = f.attrs.get("robot", default)
        name = name.decode() if isinstance(name, bytes) else str(name)
    return load_robot(name if name in BUILTIN_ROBOTS else default)


def has_group(path: str | Path, group: str) -> bool:
    """Whether an frfid file holds the group ``/<group>`` (``"fit"``, ``"tune"``)."""
    with open_for_reading(path) as f:
        return group in f


def _discrete_settings(path: Path) -> tuple[float | None, float | None]:
    """Sample rate (Hz, from ``dt``) and Tustin prewarp frequency (Hz) of the stored
    discrete controllers ``/tune/joint<k>/num_d, den_d``; rate None when there are none."""
    from frfid.tune.store import TUNE_GROUP, read_tune_records

    if not has_group(path, TUNE_GROUP):
        return None, None
    records = {k: r for k, r in read_tune_records(path).items() if joint_number(k) is not None}
    if not records or any(r.num_d is None for r in records.values()):
        return None, None
    r = records.get("joint1") or next(iter(records.values()))
    rate = 1.0 / r.dt_s if r.dt_s is not None and r.dt_s > 0 else None
    pw = r.sos_prewarp_hz
    return rate, (float(pw) if pw is not None and np.isfinite(pw) else None)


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
        raise FrfidError(f"master_path {master_path} and `slave_path` {slave_path}: the same file;"
                         " expected the master's and the slave's",
                         parameter="master_path")
    for role, path in (("master", master_path), ("slave", slave_path)):
        if not path.exists():
            continue
        kind = file_kind(path)
        if kind in ("results", "other"):
            what = "a results file (frfid simulate)" if kind == "results" else "not an HDF5 file"
            raise FrfidError(f"{role}_path {path}: {what}; expected the {role}'s measurement",
                             parameter=f"{role}_path")
        with open_for_reading(path) as f:
            has_text = "robot" in f and isinstance(f["robot"], h5py.Dataset)
            name = f.attrs.get("robot", "")
            name = name.decode(errors="replace") if isinstance(name, bytes) else str(name)
        if has_text:
            name = read_file_robot(path, role).name
        elif name and name not in BUILTIN_ROBOTS:
            raise FrfidError(
                f"{role}_path {path}: a measurement of {name or 'an unnamed robot'!r} without"
                " a robot description (/robot); the simulator needs a robot measured with"
                " frfid measure `robot`", parameter=f"{role}_path"
            )
        other = "slave" if role == "master" else "master"
        if name == other:
            raise FrfidError(f"{role}_path {path}: holds the {other}'s measurement (robot"
                             f" {name!r}); expected the {role}'s (are `master_path` and"
                             " `slave_path` swapped?)", parameter=f"{role}_path")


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
    from frfid.tune.store import tuned_bandwidth_hz

    bw = tuned_bandwidth_hz(slave_path)
    rate_hz, prewarp_hz = _discrete_settings(slave_path)
    return SimInputs(
        master=master,
        slave=slave,
        models=Models(
            master_fit=master_fit, slave_fit=slave_fit, slave_controllers=controllers,
            source=f"{master_path}:/fit, {slave_path}:/fit and /tune",
            # the simulator runs the controllers frfid tune stored (num_d, den_d)
            slave_controllers_d=(read_joint_models(slave_path, "tune", ("num_d", "den_d"))
                                 if rate_hz is not None else None),
            controller_rate_hz=rate_hz, prewarp_hz=prewarp_hz,
        ),
        sources={
            "master_fit": f"{master_path}:/fit",
            "slave_fit": f"{slave_path}:/fit",
            "slave_controllers": f"{slave_path}:/tune"
            + (f" (bandwidth {bw:g} Hz)" if isinstance(bw, float) else ""),
        },
    )
