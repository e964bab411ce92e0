"""The HDF5 schema in one place: group and member names, attribute kinds and units.

Every stage's store (:mod:`frfid.measure.store`, :mod:`frfid.fit.store`,
:mod:`frfid.tune.store`, :mod:`frfid.simulate.store`) and the strict reader
(:mod:`frfid.h5check`) take the names from here; docs/FORMAT.md describes them.
Format version 3 (:data:`frfid.fileformat.FORMAT_VERSION`): every numeric attribute's
name ends in its unit (``_hz``, ``_s``, ``_deg``, ``_db``; none for ratios). Version 2
names (:data:`RENAMED_IN_V3`) are still read, by :func:`stored_name`; version 1 files
differ from version 2 only in ``/tune`` (read by :func:`frfid.tune.store.read_tune_records`).

Per-joint groups are ``/<group>/joint<k>``, k = 1..n (the diagonal element of joint k);
:func:`joint_group` makes the name and :func:`joint_number` parses it, the only place
that does.

Examples
--------
>>> joint_group(2), joint_number("joint2"), joint_number("element12")
('joint2', 2, None)
>>> UNITS["fit"]["delay_s"]
's'
>>> stored_name({"fs": 4000.0}, EXPERIMENT, "fs_hz"), stored_name({}, EXPERIMENT, "fs_hz")
('fs', 'fs_hz')
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

__all__ = [
    "CONTROLLER",
    "ENVIRONMENTS",
    "EXPERIMENT",
    "EXPERIMENT_ATTRS",
    "FIT",
    "FRF",
    "GROUPS",
    "JSON_ATTRS",
    "NUMBER_ATTRS",
    "POLY_DATASETS",
    "POSITIVE_ATTRS",
    "RENAMED_IN_V3",
    "RESULT_DATASETS",
    "ROBOT",
    "TUNE",
    "TUNE_ATTRS",
    "UNITS",
    "joint_group",
    "joint_groups",
    "joint_number",
    "older_names",
    "stored_name",
]

#: The environments of a scenario: the groups of a results file.
ENVIRONMENTS = ("impedance", "holonomic")
#: Datasets of a results file's environment group: path in the group ->
#: (:class:`frfid.simulate.SimResult` attribute, unit).
RESULT_DATASETS: dict[str, tuple[str, str]] = {
    "t": ("t", "s"),
    "master/q": ("master_q", "rad"),
    "slave/q": ("slave_q", "rad"),
    "master/pose": ("master_pose", "m, m, rad"),
    "slave/pose": ("slave_pose", "m, m, rad"),
    "master/force": ("master_force", "N"),
    "slave/force": ("slave_force", "N"),
    "master/torque": ("master_torque", "N m"),
    "slave/torque": ("slave_torque", "N m"),
    "operator/pose_desired": ("pose_desired", "m, m, rad"),
    "operator/force_desired": ("force_desired", "N"),
    "operator/torque": ("operator_torque", "N m"),
    "contact": ("contact", "bit 0 master, bit 1 slave"),
}
#: Groups of a measurement file (``/robot`` is a dataset: the robot's TOML text).
EXPERIMENT, FRF, FIT, TUNE, CONTROLLER, ROBOT = (
    "experiment", "frf", "fit", "tune", "controller", "robot")
#: The groups the strict reader checks (a dataset of one of these names is refused).
GROUPS = (EXPERIMENT, FRF, FIT, TUNE, CONTROLLER)
#: JSON-text attributes and the Python type their text holds.
JSON_ATTRS: dict[str, type] = {
    "settings": dict, "excitation": dict, "params": dict, "skipped": dict,
    "gain_margins": dict, "chain": dict, "metrics": dict, "diagnostics": dict,
    "request": dict, "band_hz": list, "band": list, "above_band": dict,
}
#: Numeric attributes that must be positive and finite (version 3 and older names).
POSITIVE_ATTRS = ("fs_hz", "bandwidth_hz", "dt_s", "fs", "bandwidth", "dt")
#: Numeric attributes that must be finite numbers (version 3 and older names).
NUMBER_ATTRS = (
    "duration_s", "crossover_hz", "phase_margin_deg", "phase_margin_target_deg",
    "phase_margin_sampled_deg", "modulus_margin", "closed_loop_bandwidth_hz", "are", "mre",
    "chi2", "delay_s", "known_delay_s", "resolution_hz", "overlap",
    "duration", "phase_margin", "phase_margin_target",
)
#: Polynomial datasets of ``/fit``, ``/tune`` and ``/controller`` joint groups
#: (descending powers; ``*_d``: of z).
POLY_DATASETS = ("num", "den", "num_d", "den_d")

#: Units of the numeric attributes and datasets, per group (version 3 names).
UNITS: dict[str, dict[str, str]] = {
    EXPERIMENT: {"fs_hz": "Hz", "duration_s": "s", "rms_nm": "N m", "d": "N m", "u": "N m",
                 "y": "rad", "t": "s"},
    CONTROLLER: {"fs_hz": "Hz"},
    FRF: {"freq": "Hz", "H": "rad/(N m)", "resolution_hz": "Hz", "nperseg": "samples"},
    FIT: {"band_hz": "Hz", "delay_s": "s", "known_delay_s": "s", "are": "1", "mre": "1"},
    TUNE: {"bandwidth_hz": "Hz", "crossover_hz": "Hz", "phase_margin_deg": "deg",
           "phase_margin_target_deg": "deg", "phase_margin_sampled_deg": "deg",
           "peak_sensitivity_db": "dB", "modulus_margin": "1",
           "closed_loop_bandwidth_hz": "Hz", "dt_s": "s", "sos_prewarp_hz": "Hz"},
}

#: Attributes renamed by format version 3 (the unit suffix): group -> {version-3 name:
#: version-1/2 name}. Writers write the new names; readers take either, since the groups
#: of one file can be of different versions (a stage rewrites only its own group).
RENAMED_IN_V3: dict[str, dict[str, str]] = {
    EXPERIMENT: {"fs_hz": "fs", "duration_s": "duration"},
    CONTROLLER: {"fs_hz": "fs"},
    FIT: {"band_hz": "band"},
    TUNE: {"dt_s": "dt", "bandwidth_hz": "bandwidth", "phase_margin_deg": "phase_margin",
           "phase_margin_target_deg": "phase_margin_target",
           "phase_margin_sampled_deg": "phase_margin_sampled"},
}

#: ``/experiment`` attributes: :class:`frfid.measure.store.StoredExperiments` field ->
#: on-disk name (version 3).
EXPERIMENT_ATTRS: dict[str, str] = {
    "fs_hz": "fs_hz", "duration_s": "duration_s", "raw_dtype": "raw_dtype",
    "excitation": "excitation",
}
#: ``/tune/joint<k>`` attributes: :class:`frfid.tune.store.TuneRecord` field -> on-disk
#: name (version 3: the field names, units in the suffix).
TUNE_ATTRS: dict[str, str] = {
    "dt_s": "dt_s", "crossover_hz": "crossover_hz", "phase_margin_deg": "phase_margin_deg",
    "peak_sensitivity_db": "peak_sensitivity_db", "modulus_margin": "modulus_margin",
    "closed_loop_bandwidth_hz": "closed_loop_bandwidth_hz", "bandwidth_hz": "bandwidth_hz",
    "phase_margin_target_deg": "phase_margin_target_deg",
    "phase_margin_sampled_deg": "phase_margin_sampled_deg", "sos_prewarp_hz": "sos_prewarp_hz",
    "origin": "origin", "designed_on": "designed_on", "created": "created",
    "frfid_version": "frfid_version", "stable_model": "stable_model",
    "stable_frf": "stable_frf", "feasible": "feasible",
    "confirmed_unstable": "confirmed_unstable", "gain_margins": "gain_margins",
    "margins": "margins", "settings": "settings", "warnings": "warnings", "params": "params",
    "step": "step",
}

_JOINT = "joint"


def stored_name(attrs: Any, group: str, name: str) -> str:
    """The name attr ``name`` (version 3) is stored under in ``attrs`` (an h5py
    ``AttributeManager`` or a dict) of a ``group`` member: ``name`` itself, else its
    version-1/2 name (:data:`RENAMED_IN_V3`) when that is present, else ``name``."""
    if name in attrs:
        return name
    old = RENAMED_IN_V3.get(group, {}).get(name)
    return old if old is not None and old in attrs else name


def older_names(group: str) -> set[str]:
    """The version-1/2 names of ``group``'s renamed attributes."""
    return set(RENAMED_IN_V3.get(group, {}).values())


def joint_group(k: int) -> str:
    """The group name of joint ``k`` (1-based): ``"joint<k>"``."""
    return f"{_JOINT}{int(k)}"


def joint_number(name: str) -> int | None:
    """The joint number of a ``joint<k>`` group name, None for any other name."""
    digits = name[len(_JOINT):]
    if not name.startswith(_JOINT) or not (digits.isascii() and digits.isdigit()):
        return None
    return int(digits)


def joint_groups(names: Iterable[str]) -> list[str]:
    """The ``joint<k>`` names among ``names``, in joint order (others left out).

    Examples
    --------
    >>> joint_groups(["joint10", "joint2", "settings", "joint1"])
    ['joint1', 'joint2', 'joint10']
    """
    found = [(joint_number(n), n) for n in names]
    return [n for k, n in sorted((k, n) for k, n in found if k is not None)]
