"""One simulated run as a record: what the engine returns and what a results file holds.

Plain dataclasses (no numba), so :mod:`frfid.simulate.store` and ``frfid show`` read a
results file without loading the simulator. :class:`SimResult` is what
:func:`frfid.simulate.engine.run_scenario` returns; :class:`StoredRun` is one environment
group of a results file (a :class:`SimResult` with the metrics and settings stored
beside it): :func:`frfid.simulate.store.write_runs` writes it and
:func:`frfid.simulate.store.read_results` returns it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["SimResult", "StoredRun"]


@dataclass
class SimResult:
    """One simulated run (N samples at the control rate).

    Attributes
    ----------
    environment : str
        "impedance" or "holonomic".
    t : ndarray, shape (N,)
        s.
    master_q, slave_q : ndarray, shape (N, 3)
        True joint angles, rad.
    master_pose, slave_pose : ndarray, shape (N, 3)
        [x m, y m, phi rad] from the true angles.
    master_force, slave_force : ndarray, shape (N,)
        Normal contact forces, N, positive pushing into the surface.
    pose_desired : ndarray, shape (N, 3)
        The operator's desired master pose.
    force_desired : ndarray, shape (N,)
        The operator's desired force, N.
    master_torque, slave_torque : ndarray, shape (N, 3)
        Controller torques applied during [t_k, t_k+1) (after saturation), N m.
    operator_torque : ndarray, shape (N, 3), or None
        N m (None: read from a results file written before it was stored).
    contact : ndarray, shape (N,), int8
        Bit 0 master in contact, bit 1 slave in contact.
    diagnostics : dict
        See :func:`run_scenario`.
    events : dict
        Commanded ``{"touch": [...], "release": [...]}`` times, s.
    """

    environment: str
    t: np.ndarray
    master_q: np.ndarray
    slave_q: np.ndarray
    master_pose: np.ndarray
    slave_pose: np.ndarray
    master_force: np.ndarray
    slave_force: np.ndarray
    pose_desired: np.ndarray
    force_desired: np.ndarray
    master_torque: np.ndarray
    slave_torque: np.ndarray
    operator_torque: np.ndarray | None
    contact: np.ndarray
    diagnostics: dict[str, Any] = field(default_factory=dict)
    events: dict[str, list[float]] = field(default_factory=dict)


@dataclass
class StoredRun(SimResult):
    """One environment's run in a results file: a :class:`SimResult` and what was stored
    with it.

    Attributes
    ----------
    metrics : dict
        :func:`frfid.simulate.metrics.compute_metrics` of the run (JSON; NaN as None).
    settings : dict
        How the run was made (rate, plant, seed, inputs, ...).
    """

    metrics: dict[str, Any] = field(default_factory=dict)
    settings: dict[str, Any] = field(default_factory=dict)
