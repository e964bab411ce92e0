"""Figures drawn from stored files (frfid.figures) and the tune figure's Nichols chart."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure


@pytest.fixture(scope="module")
def tuned(slave_h5, tmp_path_factory) -> Path:
    from frfid.workflow import FitOptions, TuneOptions, run_fit, run_tune

    path = Path(shutil.copy(slave_h5, tmp_path_factory.mktemp("figs") / "slave.h5"))
    run_fit(path, FitOptions(force=True))
    run_tune(path, TuneOptions(bandwidth_hz=3.0, force=True)).raise_problems()
    return path


def test_every_stage_of_a_file_is_drawn(tuned, tmp_path) -> None:
    from frfid.figures import file_figures, save_file_figures

    figs = file_figures(tuned)
    assert list(figs) == ["slave_bode", "slave_fit_joint1", "slave_fit_joint2",
                          "slave_fit_joint3", "slave_tune_joint1", "slave_tune_joint2",
                          "slave_tune_joint3"]
    assert all(isinstance(f, Figure) for f in figs.values())
    written = save_file_figures([tuned], tmp_path / "plots")
    assert [p.name for p in written] == [f"{n}.png" for n in figs]
    assert all(p.read_bytes()[:4] == b"\x89PNG" for p in written)


def test_stored_tune_figure_nichols_crosses_at_the_stored_margin(tuned) -> None:
    from frfid.tune.plots import stored_tune_figure
    from frfid.tune.store import read_joint_plants, read_tunes

    plant = read_joint_plants(tuned)[1]
    entry = read_tunes(tuned)[plant.name]
    fig = stored_tune_figure(plant, tuned)
    nichols = next(ax for ax in fig.axes if ax.get_title().startswith("Nichols"))
    model = next(line for line in nichols.get_lines() if line.get_label() == "L on the model")
    ph, mag = np.asarray(model.get_xdata()), np.asarray(model.get_ydata())
    k = np.flatnonzero(np.diff(np.sign(mag)))[0]  # the 0 dB crossing
    ph0 = ph[k] + (ph[k + 1] - ph[k]) * (0 - mag[k]) / (mag[k + 1] - mag[k])
    assert ph0 == pytest.approx(-180 + float(entry["phase_margin_deg"]), abs=0.2)
    # the |S| = peak contour touches the curve: min |1 + L| over the curve is 1/Ms
    L = 10 ** (mag / 20) * np.exp(1j * np.radians(ph))
    ms = 10 ** (float(entry["peak_sensitivity_db"]) / 20)
    assert np.min(np.abs(1 + L)) == pytest.approx(1 / ms, rel=5e-3)
    step = next(ax for ax in fig.axes if ax.get_title() == "closed-loop step response")
    text = " ".join(t.get_text() for t in step.texts)
    assert f"overshoot {entry['step']['continuous']['overshoot_pct']:.1f} %" in text
