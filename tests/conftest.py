"""Shared fixtures: small measured files of the built-in robots, made once per test session.

``slave_h5`` and ``master_h5`` are real ``frfid measure`` outputs (simulated rig, default
noise excitation, 4 kHz, seed 0) with 20 s records instead of 100 s, so later stages
(fit, tune, simulate) can test on them without waiting for a full measurement. Treat
them as read-only (they are shared by every test of the session): copy one
(``shutil.copy(slave_h5, tmp_path)``) before adding groups to it.
"""

from __future__ import annotations

from pathlib import Path

import pytest

FIXTURE_DURATION_S = 20.0
FIXTURE_FS_HZ = 4000.0
FIXTURE_SEED = 0


def _measure(tmp_path_factory: pytest.TempPathFactory, robot: str) -> Path:
    from frfid.measure.excitation import ExcitationSpec
    from frfid.measure.workflow import load, measure_robot_to_file

    out = tmp_path_factory.mktemp(f"measured_{robot}") / f"{robot}.h5"
    measure_robot_to_file(
        load(robot),
        ExcitationSpec(),
        out=out,
        fs_hz=FIXTURE_FS_HZ,
        duration_s=FIXTURE_DURATION_S,
        seed=FIXTURE_SEED,
    )
    return out


@pytest.fixture(scope="session")
def slave_h5(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A measured slave file (3 x 20 s at 4 kHz, noise, seed 0); do not modify."""
    return _measure(tmp_path_factory, "slave")


@pytest.fixture(scope="session")
def master_h5(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A measured master file (3 x 20 s at 4 kHz, noise, seed 0); do not modify."""
    return _measure(tmp_path_factory, "master")

