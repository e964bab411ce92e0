"""The HDF5 schema in one place: group and member names, attribute kinds and units.

Every stage's store (:mod:`frfid.measure.store`, :mod:`frfid.fit.store`,
:mod:`frfid.tune.store`, :mod:`frfid.simulate.store`) and the strict reader
(:mod:`frfid.h5check`) take the names from here; docs/FORMAT.md describes them.
Format version 2 (:data:`frfid.fileformat.FORMAT_VERSION`); version 1 files differ only
in ``/tune`` (read by :func:`frfid.tune.store.read_tunes`).

Per-joint groups are ``/<group>/joint<k>``, k = 1..n (the diagonal element of joint k);
:func:`joint_group` makes the name and :func:`joint_number` parses it, the only place
that does.

Examples
--------
>>> joint_group(2), joint_number("joint2"), joint_number("element12")
('joint2', 2, None)
>>> UNITS["fit"]["delay_s"]
's'
"""

from __future__ import annotations

from collections.abc import Iterable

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
    "ROBOT",
    "TUNE",
    "TUNE_ATTRS",
    "UNITS",
    "joint_group",
    "joint_groups",
    "joint_number",
]

#: The environments of a scenario: the groups of a results file.
ENVIRONMENTS = ("impedance", "holonomic")
#: Groups of a measurement file (``/robot`` is a dataset: the robot's TOML text).
EXPERIMENT, FRF, FIT, TUNE, CONTROLLER, ROBOT = (
    "experiment", "frf", "fit", "tune", "controller", "robot")
#: The groups the strict reader checks (a dataset of one of these names is refused).
GROUPS = (EXPERIMENT, FRF, FIT, TUNE, CONTROLLER)
#: JSON-text attributes and the Python type their text holds.
JSON_ATTRS: dict[str, type] = {
    "settings": dict, "excitation": dict, "params": dict, "skipped": dict,
    "gain_margins": dict, "chain": dict, "metrics": dict, "diagnostics": dict,
    "request": dict, "band": list, "above_band": dict,
}
#: Numeric attributes that must be positive and finite.
POSITIVE_ATTRS = ("fs", "bandwidth", "dt")
#: Numeric attributes that must be finite numbers.
NUMBER_ATTRS = (
    "duration", "crossover_hz", "phase_margin", "phase_margin_target", "modulus_margin",
    "closed_loop_bandwidth_hz", "are", "mre", "chi2", "delay_s", "known_delay_s",
    "resolution_hz", "overlap",
)
#: Polynomial datasets of ``/fit``, ``/tune`` and ``/controller`` joint groups
#: (descending powers; ``*_d``: of z).
POLY_DATASETS = ("num", "den", "num_d", "den_d")

#: Units of the numeric attributes and datasets, per group (names without a unit suffix
#: are v1/v2 names kept for old files; new names carry the suffix: ``crossover_hz``).
UNITS: dict[str, dict[str, str]] = {
    EXPERIMENT: {"fs": "Hz", "duration": "s", "rms_nm": "N m", "d": "N m", "u": "N m",
                 "y": "rad", "t": "s"},
    FRF: {"freq": "Hz", "H": "rad/(N m)", "resolution_hz": "Hz", "nperseg": "samples"},
    FIT: {"band": "Hz", "delay_s": "s", "known_delay_s": "s", "are": "1", "mre": "1"},
    TUNE: {"bandwidth": "Hz", "crossover_hz": "Hz", "phase_margin": "deg",
           "phase_margin_target": "deg", "peak_sensitivity_db": "dB", "modulus_margin": "1",
           "closed_loop_bandwidth_hz": "Hz", "dt": "s"},
}

#: ``/experiment`` attributes: :class:`frfid.measure.store.StoredExperiments` field ->
#: on-disk name (format version 2 names).
EXPERIMENT_ATTRS: dict[str, str] = {
    "fs_hz": "fs", "duration_s": "duration", "raw_dtype": "raw_dtype",
    "excitation": "excitation",
}
#: ``/tune/joint<k>`` attributes: :class:`frfid.tune.store.TuneRecord` field -> on-disk
#: name (the fields carry the unit suffix; format version 2 names).
TUNE_ATTRS: dict[str, str] = {
    "dt_s": "dt", "crossover_hz": "crossover_hz", "phase_margin_deg": "phase_margin",
    "peak_sensitivity_db": "peak_sensitivity_db", "modulus_margin": "modulus_margin",
    "closed_loop_bandwidth_hz": "closed_loop_bandwidth_hz", "bandwidth_hz": "bandwidth",
    "phase_margin_target_deg": "phase_margin_target",
    "phase_margin_sampled_deg": "phase_margin_sampled", "sos_prewarp_hz": "sos_prewarp_hz",
    "origin": "origin", "designed_on": "designed_on", "created": "created",
    "frfid_version": "frfid_version", "stable_model": "stable_model",
    "stable_frf": "stable_frf", "feasible": "feasible",
    "confirmed_unstable": "confirmed_unstable", "gain_margins": "gain_margins",
    "margins": "margins", "settings": "settings", "warnings": "warnings", "params": "params",
    "step": "step",
}

_JOINT = "joint"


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
