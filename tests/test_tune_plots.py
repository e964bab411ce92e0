"""frfid.tune.plots: one PNG per joint, with and without a model."""

from __future__ import annotations

import numpy as np
import pytest

from frfid.robots import load_robot
from frfid.tune.design import DesignSpec
from frfid.tune.evaluate import JointPlant, tune_joint
from frfid.tune.margins import tf_response
from frfid.tune.plots import plot_tune

F_HZ = np.arange(1, 401) * 0.25


@pytest.mark.parametrize("with_model", [True, False])
def test_plot_is_a_png(tmp_path, with_model):
    j = load_robot("master").joints[1]
    plant = JointPlant("joint2", j.rigid_tf() if with_model else None, (0.25, 20.0), F_HZ,
                       tf_response(j.linear_tf(), 2 * np.pi * F_HZ))
    r = tune_joint(plant, DesignSpec(4.0), on="model" if with_model else "frf")
    out = plot_tune(r, tmp_path / "sub" / "j2.png")
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
