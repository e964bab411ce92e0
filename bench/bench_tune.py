"""Benchmark of frfid tune: time per joint, and one design evaluated on model vs FRF.

``python bench/run.py tune`` (or ``python bench/bench_tune.py``). Deterministic: the
plants are the built-in robots, the "model" is each joint's true second-order part (what
a perfect fit returns), the "FRF" the robot's true linear FRF on a default measurement's
lines (0.25 Hz steps to 200 Hz) with 2 % complex noise (seed 0), so the master's
flexible modes are in the FRF and not in the model.

Printed:

1. time per joint: the design alone, and :func:`frfid.tune.tune_joint` (design, margins
   on model and FRF, Nyquist count, Tustin, sampled-loop check), median of repeats;
2. baseline in the same run: python-control's ``stability_margins`` on the same model
   loop (time and values) against frfid's ``margins_from_model`` and ``margins_from_frf``;
3. per joint the margins of the same controller on the model and on the FRF, side by side.
"""

from __future__ import annotations

import time

import control
import numpy as np

from frfid.robots import load_robot
from frfid.tune import DesignSpec, JointPlant, design_on_model, tune_joint
from frfid.tune.margins import margins_from_frf, margins_from_model

FREQ_HZ = np.arange(1, 801) * 0.25
NOISE = 0.02
REPEATS = 20


def _median_time(fn, repeats: int = REPEATS) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def _plants(robot: str, rng: np.random.Generator) -> list[JointPlant]:
    r = load_robot(robot)
    H = r.true_frf(FREQ_HZ)
    out = []
    for k, j in enumerate(r.joints):
        noise = (rng.standard_normal(FREQ_HZ.size) + 1j * rng.standard_normal(FREQ_HZ.size))
        h = H[k, k] * (1 + NOISE * noise / np.sqrt(2))
        out.append(JointPlant(f"joint{k + 1}", j.rigid_tf(), (0.25, 20.0), FREQ_HZ, h))
    return out


def _fmt(v: float | None, width: int = 7, fmt: str = ".2f") -> str:
    return f"{'inf' if v is None else format(v, fmt):>{width}}"


def main() -> None:
    rng = np.random.default_rng(0)
    spec = DesignSpec(4.0, 45.0)
    plants = {robot: _plants(robot, rng) for robot in ("slave", "master")}

    print(f"timing: median of {REPEATS} runs per joint, 4 Hz / 45 deg, {FREQ_HZ.size} FRF lines")
    print(f"{'joint':<14}{'design (ms)':>12}{'tune_joint (ms)':>17}"
          f"{'frfid model margins (ms)':>26}{'control.stability_margins (ms)':>32}{'ratio':>7}")
    for robot, ps in plants.items():
        for p in ps:
            t_design = _median_time(lambda p=p: design_on_model(p.model, spec))
            t_tune = _median_time(lambda p=p: tune_joint(p, spec), repeats=5)
            loop = p.model * design_on_model(p.model, spec).controller
            t_ours = _median_time(lambda loop=loop: margins_from_model(loop))
            t_ref = _median_time(lambda loop=loop: control.stability_margins(loop,
                                                                             returnall=True))
            print(f"{robot + ' ' + p.name:<14}{t_design * 1e3:>12.2f}{t_tune * 1e3:>17.1f}"
                  f"{t_ours * 1e3:>26.2f}{t_ref * 1e3:>32.2f}{t_ours / t_ref:>7.2f}")

    print("\naccuracy vs the baseline python-control stability_margins on the model loop "
          "(max |difference| over the 6 joints)")
    d_pm, d_gm, d_ms, d_pm_frf = [], [], [], []
    for ps in plants.values():
        for p in ps:
            loop = p.model * design_on_model(p.model, spec).controller
            gm, pm, sm, *_ = control.stability_margins(loop)
            m = margins_from_model(loop)
            f = np.logspace(-1, 3, 20000)
            mf = margins_from_frf(f, loop(2j * np.pi * f), 2)
            d_pm.append(abs(m.phase_margin_deg - pm))
            d_gm.append(abs(m.gain_margin_upper_db - 20 * np.log10(gm)))
            d_ms.append(abs(m.peak_sensitivity_db + 20 * np.log10(sm)))
            d_pm_frf.append(abs(mf.phase_margin_deg - pm))
    print(f"  frfid on the model:  PM {max(d_pm):.2e} deg, GM {max(d_gm):.2e} dB, "
          f"peak|S| {max(d_ms):.2e} dB")
    print(f"  frfid on a dense noise-free FRF of the model (20000 lines): "
          f"PM {max(d_pm_frf):.2e} deg")

    print("\nthe same controller (designed on the model) on the model | on the noisy FRF")
    head = (f"{'joint':<14}{'fc model':>9}{'fc FRF':>8}{'PM mod':>8}{'PM FRF':>8}"
            f"{'GM+ mod':>8}{'GM+ FRF':>8}{'GM- FRF':>8}{'|S| mod':>8}{'|S| FRF':>8}"
            f"{'BW mod':>8}{'BW FRF':>8}  stable (poles | Nyquist), FRF phase crossovers (Hz)")
    print(head)
    for robot, ps in plants.items():
        for p in ps:
            r = tune_joint(p, spec)
            mm, mf = r.margins_model, r.margins_frf
            pcs = ", ".join(f"{f:.1f}" for f in mf.phase_crossovers_hz[:5])
            print(f"{robot + ' ' + p.name:<14}{_fmt(mm.crossover_near(4.0), 9, '.3f')}"
                  f"{_fmt(mf.crossover_near(4.0), 8, '.3f')}"
                  f"{_fmt(mm.phase_margin_deg, 8)}{_fmt(mf.phase_margin_deg, 8)}"
                  f"{_fmt(mm.gain_margin_upper_db, 8)}{_fmt(mf.gain_margin_upper_db, 8)}"
                  f"{_fmt(mf.gain_margin_lower_db, 8) if mf.gain_margin_lower_db else '       -'}"
                  f"{_fmt(mm.peak_sensitivity_db, 8)}{_fmt(mf.peak_sensitivity_db, 8)}"
                  f"{_fmt(mm.closed_loop_bandwidth_hz, 8)}{_fmt(mf.closed_loop_bandwidth_hz, 8)}"
                  f"  {mm.stable} | {mf.stable}, {pcs}")


if __name__ == "__main__":
    main()
