"""Benchmark of the measure core: ``python bench/run.py measure``.

1. The simulated rig: ``simulate_rig`` for one robot with the defaults (3 experiments x
   100 s at 4 kHz, noise excitation), warm (the numba kernel compiled and cached first).
   Target: at most 3 s. Baseline: the same kernel run by the interpreter
   (``use_numba=False``) on a shorter record, scaled linearly to the full length.
2. (``--estimator`` only; ``bench_estimate`` has the full comparison with the one-FFT-pass
   limit) FRF estimation of 3 experiments x (d + 3 u + 3 y channels) x 400k samples: the
   batched estimator (:func:`frfid.measure.estimate_frf`) against calling
   :func:`scipy.signal.csd` for each pair of channels the estimator needs (same window,
   segment length, overlap and detrend). Target: at least 2x. The numbers are checked to
   agree.
"""

from __future__ import annotations

import time

import numpy as np
from scipy import signal

from frfid.measure import (
    ExcitationSpec,
    SpectralSettings,
    controller_frf,
    cross_spectra,
    estimate_frf,
    simulate_rig,
)
from frfid.measure.estimate import _stack
from frfid.robots import load_robot

TARGET_RIG_S = 3.0
TARGET_SPEEDUP = 2.0
SHORT_S = 0.5  # record of the interpreted baseline, s


def best_of(fn, repeat: int = 3) -> tuple[float, object]:
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def csd_baseline(x: np.ndarray, fs: float, settings: SpectralSettings, pairs) -> np.ndarray:
    """Cross-spectra of the needed channel pairs, one scipy.signal.csd call each."""
    n_exp, n_ch, n = x.shape
    nper = settings.resolved_nperseg(n, fs)
    noverlap = nper - settings.step(nper)
    detrend = False if settings.detrend == "none" else settings.detrend
    G = np.zeros((n_exp, n_ch, n_ch, nper // 2 + 1), complex)
    for e in range(n_exp):
        for a, b in pairs:
            _, g = signal.csd(
                x[e, b], x[e, a], fs, settings.window, nper, noverlap, detrend=detrend
            )
            G[e, a, b] = g
            G[e, b, a] = np.conj(g)
    return G


def needed_pairs(n_in: int, n_out: int) -> list[tuple[int, int]]:
    """Channel pairs the estimator uses: d-d, u-d, y-d, y_i-y_i, u-u and u-y (for H_std)."""
    d, u = 0, list(range(1, 1 + n_in))
    y = list(range(1 + n_in, 1 + n_in + n_out))
    pairs = [(d, d)] + [(a, d) for a in u] + [(i, d) for i in y] + [(i, i) for i in y]
    pairs += [(a, b) for a in u for b in u if a <= b] + [(a, i) for a in u for i in y]
    return pairs


def bench_estimator(exp, robot_name: str) -> None:
    robot = load_robot(robot_name)
    fs = exp.fs_hz
    n_in = n_out = exp.u.shape[2]
    x = _stack(exp.d, exp.u, exp.y)
    print(
        f"estimation: {x.shape[0]} experiments x ({x.shape[1]} channels) x {x.shape[2]} "
        "samples"
    )
    all_pairs = needed_pairs(n_in, n_out)
    minimal = all_pairs[: 1 + n_in + 2 * n_out]  # what H, S, PS and coherence alone need
    for settings in (SpectralSettings(detrend="constant"), SpectralSettings()):
        ctrl = controller_frf(robot, fs)

        def ours(settings=settings, ctrl=ctrl):
            return estimate_frf(exp.d, exp.u, exp.y, fs, controller_frf=ctrl, settings=settings)

        t_ours, frf = best_of(ours, 3)
        t_ref, G_ref = best_of(lambda s=settings: csd_baseline(x, fs, s, all_pairs), 1)
        t_min, _ = best_of(lambda s=settings: csd_baseline(x, fs, s, minimal), 1)
        _, G, _, _ = cross_spectra(x, fs, settings)
        used = np.zeros(G.shape[1:3], bool)
        for a, b in all_pairs:
            used[a, b] = used[b, a] = True
        scale = np.abs(G_ref).max(axis=-1, keepdims=True) + 1e-300
        err = (np.abs(G - G_ref) / scale)[:, used].max()
        # H from the scipy spectra, route PS S^-1, against the batched estimate
        Gdd = G_ref[:, 0, 0].real
        S = (G_ref[:, 1 : 1 + n_in, 0] / Gdd[:, None]).transpose(1, 0, 2)
        PS = (G_ref[:, 1 + n_in :, 0] / Gdd[:, None]).transpose(1, 0, 2)
        k = settings.first_line
        H_ref = np.linalg.solve(
            S[..., k:].transpose(2, 1, 0), PS[..., k:].transpose(2, 1, 0)
        ).transpose(2, 1, 0)
        band = (frf.freq_hz >= 0.1) & (frf.freq_hz <= 200.0)  # the excitation band
        h_err = np.max((np.abs(frf.H - H_ref) / np.abs(H_ref))[..., band])
        print(
            f"  detrend={settings.detrend}, nperseg={settings.resolved_nperseg(x.shape[2], fs)}"
            f", overlap={settings.overlap}, window={settings.window}:"
        )
        print(
            f"    batched estimate_frf (H, H_sens, S, PS, coherence, H_std): {t_ours:.2f} s"
        )
        print(
            f"    scipy.signal.csd per needed pair ({len(all_pairs)} pairs x {x.shape[0]} exp): "
            f"{t_ref:.2f} s -> speed-up {t_ref / t_ours:.1f}x "
            f"({'OK' if t_ref / t_ours >= TARGET_SPEEDUP else 'BELOW'} target {TARGET_SPEEDUP:g}x)"
        )
        print(
            f"    scipy.signal.csd, only the {len(minimal)} pairs of H/S/PS/coherence: "
            f"{t_min:.2f} s -> speed-up {t_min / t_ours:.1f}x"
        )
        print(
            f"    agreement: spectra max rel {err:.1e} (of each spectrum's peak), "
            f"H max rel {h_err:.1e} (0.1-200 Hz)"
        )


def main(argv: list[str] | None = None) -> list[dict]:
    rows: list[dict] = []
    spec = ExcitationSpec()
    for name in ("slave", "master"):
        robot = load_robot(name)
        simulate_rig(robot, spec, duration_s=0.1)  # compile (or load the cache)
        t_fast, _ = best_of(lambda r=robot: simulate_rig(r, spec, 4000.0, 100.0, seed=0), 3)
        t_slow, _ = best_of(lambda r=robot: simulate_rig(
            r, spec, 4000.0, SHORT_S, seed=0, use_numba=False), 1)
        t_slow_full = t_slow * 100.0 / SHORT_S
        print(f"rig {name}: 3 x 100 s at 4 kHz (numba, warm, best of 3): {t_fast:.2f} s; "
              f"interpreted kernel {t_slow:.2f} s for 3 x {SHORT_S} s, scaled to 3 x 100 s: "
              f"{t_slow_full:.0f} s (numba {t_slow_full / t_fast:.0f}x)")
        rows.append({"task": f"rig {name} 3x100 s (warm)", "frfid": t_fast,
                     "baseline": t_slow_full, "baseline_name": "interpreted"})
    if "--estimator" in (argv or []):  # the older scipy comparison (slow: see bench_estimate)
        bench_estimator(simulate_rig(load_robot("slave"), ExcitationSpec(), seed=0), "slave")
    return rows


if __name__ == "__main__":
    main()
