"""Benchmark of ``frfid tune --notch auto`` on the built-in master: margins and time.

``python bench/run.py notch`` (or ``python bench/bench_notch.py [FILE]``). The plant is
``data/master.h5`` (made by ``frfid measure --robot master && frfid fit --robot master``)
when it exists, else the master's true linear FRF on a default measurement's lines with
2 % complex noise (seed 0) and its true rigid part as the model.

Printed, per joint, at 4 Hz and 8 Hz (45 deg target, designed on the model and on the
FRF): the flexible modes found, the notches, and on the measured FRF the crossover, the
phase margin, the smallest |GM| over every phase crossover and the Nyquist verdict;
beside it the same without notches (the baseline, measured in the same run), and the
time of one automatic-notch design against one plain design.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from frfid.errors import FrfidError
from frfid.robots import load_robot
from frfid.tune import DesignSpec, JointPlant, tune_joint
from frfid.tune.store import read_joint_plants

FREQ_HZ = np.arange(1, 801) * 0.25
NOISE = 0.02


def _plants(path: Path | None) -> tuple[str, list[JointPlant]]:
    if path is not None and path.exists():
        return str(path), read_joint_plants(path)
    r = load_robot("master")
    rng = np.random.default_rng(0)
    H = r.true_frf(FREQ_HZ)
    out = []
    for k, j in enumerate(r.joints):
        noise = rng.standard_normal(FREQ_HZ.size) + 1j * rng.standard_normal(FREQ_HZ.size)
        out.append(JointPlant(f"joint{k + 1}", j.rigid_tf(), (0.25, 20.0), FREQ_HZ,
                              H[k, k] * (1 + NOISE * noise / np.sqrt(2))))
    return "true master FRF + 2 % noise (no data/master.h5)", out


def _min_gm(m) -> float:
    return min((abs(g) for g in m.gain_margins_db), default=float("inf"))


def _time(fn, repeats: int = 3) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main(file: str | None = None) -> None:
    source, plants = _plants(Path(file) if file else Path("data/master.h5"))
    print(f"plant: {source}")
    head = (f"{'bw':>4} {'on':<6}{'joint':<8}{'notches (Hz: zeta_z/zeta_p)':<30}"
            f"{'fc':>7}{'PM':>7}{'min|GM|':>9}{'stable':>8}  | no notch:{'PM':>7}"
            f"{'min|GM|':>9}{'stable':>8}")
    print(head)
    for bw in (4.0, 8.0):
        spec = DesignSpec(bw, 45.0)
        for on in ("model", "frf"):
            for p in plants:
                try:
                    r = tune_joint(p, spec, on, notch="auto")
                    b = tune_joint(p, spec, on)
                except FrfidError as exc:
                    print(f"{bw:>4g} {on:<6}{p.name:<8}not designed: {exc}")
                    continue
                m, mb = r.margins_frf, b.margins_frf
                notes = ", ".join(f"{n.f_hz:.1f}: {n.zeta_z:.3f}/{n.zeta_p:.3f}"
                                  for n in r.notch_design.notches) or "-"
                fc = m.crossover_near(bw)
                print(f"{bw:>4g} {on:<6}{p.name:<8}{notes:<30}{fc:>7.3f}"
                      f"{m.phase_margin_deg:>7.2f}{_min_gm(m):>9.2f}{str(m.stable):>8}  |"
                      f"{'':>9}{mb.phase_margin_deg:>7.2f}{_min_gm(mb):>9.2f}"
                      f"{str(mb.stable):>8}")
    spec = DesignSpec(4.0, 45.0)
    p = plants[1]
    t_auto = _time(lambda: tune_joint(p, spec, "model", notch="auto"))
    t_plain = _time(lambda: tune_joint(p, spec, "model"))
    print(f"\ntime per joint ({p.name}, 4 Hz, on the model): notch auto {t_auto * 1e3:.0f} ms,"
          f" baseline plain design {t_plain * 1e3:.0f} ms, ratio {t_auto / t_plain:.2f}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else None)
