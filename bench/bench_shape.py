"""Benchmark of ``frfid shape``: server time of one page update (2,000 FRF lines, all views).

``python bench/run.py shape`` (or ``python bench/bench_shape.py``). Deterministic: the
plant is the built-in master's joint 2 (true linear FRF with its 24/33 Hz flexible mode,
2 % complex noise, seed 0) on 2,000 log-spaced lines from 0.25 to 250 Hz, with its
rigid part as the model; the controller is ``frfid tune --notch auto``'s chain (gain,
lead, integrator, low-pass, notch).

One update is :func:`frfid.shape.core.update`: the open loop on the lines and on the
model grid, the +-2 sigma band, controller Bode, Nyquist and the Ms circles, Nichols, S
and T, the closed-loop step with its metrics, the margins on the FRF (Nyquist count) and
on the model (closed-loop poles) and the table of what changed. Drawing in the browser
is not included (it runs in the browser).

Baseline, measured in the same run on the same data: python-control doing part of that
work, ``frequency_response`` of the model loop on the lines + ``stability_margins`` of it
+ ``step_response`` of the closed loop (no FRF margins, no Nyquist count on data).
Both run with BLAS single-threaded, as the ``frfid shape`` server runs
(:func:`frfid.shape.single_thread_blas`; the wall time with the default threads is
printed too). Printed: median wall time and process CPU time of each (on a shared
machine CPU time is the server's own cost), their ratio, and the verdict against the
100 ms target.
"""

from __future__ import annotations

import time

import control
import numpy as np

from frfid.robots import load_robot
from frfid.shape import single_thread_blas
from frfid.shape.core import ShapePlant, update
from frfid.tune import DesignSpec, JointPlant, tune_joint

N_LINES = 2000
REPEATS = 30
TARGET_MS = 100.0


def _setup():
    robot = load_robot("master")
    f = np.logspace(np.log10(0.25), np.log10(250.0), N_LINES)
    rng = np.random.default_rng(0)
    k = 1
    h_true = robot.true_frf(f)[k, k]
    noise = (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size)) / np.sqrt(2)
    h = h_true * (1 + 0.02 * noise)
    model = robot.joints[k].rigid_tf()
    plant = ShapePlant("joint2", f, h, h_std=0.02 * np.abs(h_true),
                       coherence=np.full(f.size, 0.99), model=model, n_integrators=1)
    chain = tune_joint(JointPlant("joint2", model, (0.25, 20.0), f, h), DesignSpec(4.0, 45.0),
                       notch="auto").design.chain
    return plant, chain


def _median(fn, clock) -> float:
    times = []
    for _ in range(REPEATS):
        t0 = clock()
        fn()
        times.append(clock() - t0)
    return float(np.median(times))


def main() -> None:
    plant, chain = _setup()
    first = update(chain, plant)
    edited = chain.replace(1, type(chain[1])(chain[1].f_zero_hz * 0.9, chain[1].f_pole_hz))

    def ours():
        update(edited, plant, first)

    loop = plant.model * chain.tf()
    w = 2 * np.pi * plant.freq_hz
    T = control.feedback(loop, 1)
    t = np.linspace(0, 1.0, 600)

    def baseline():
        control.frequency_response(loop, w)
        control.stability_margins(loop, returnall=True)
        control.step_response(T, t)

    ours()
    baseline()
    default_wall = _median(ours, time.perf_counter)
    single_thread_blas()  # as the frfid shape server runs
    wall_o = _median(ours, time.perf_counter)
    cpu_o = _median(ours, time.process_time)
    wall_b = _median(baseline, time.perf_counter)
    cpu_b = _median(baseline, time.process_time)
    print(f"one update, {N_LINES} FRF lines, chain {'+'.join(chain.kinds())}, median of "
          f"{REPEATS}")
    print(f"{'':<58}{'wall (ms)':>10}{'CPU (ms)':>10}")
    print(f"{'frfid.shape.core.update (all views + margins)':<58}{wall_o * 1e3:>10.1f}"
          f"{cpu_o * 1e3:>10.1f}")
    print(f"{'baseline: control freqresp + stability_margins + step':<58}"
          f"{wall_b * 1e3:>10.1f}{cpu_b * 1e3:>10.1f}")
    print(f"ratio update / baseline: wall {wall_o / wall_b:.2f}, CPU {cpu_o / cpu_b:.2f}")
    print(f"(the same update with multi-threaded BLAS, before single_thread_blas(): wall "
          f"{default_wall * 1e3:.1f} ms)")
    verdict = "meets" if cpu_o * 1e3 <= TARGET_MS else "MISSES"
    print(f"target <= {TARGET_MS:g} ms of server time: {verdict} (CPU {cpu_o * 1e3:.1f} ms, "
          f"wall {wall_o * 1e3:.1f} ms)")


if __name__ == "__main__":
    main()
