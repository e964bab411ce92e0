"""Benchmark of ``frfid fit``: the default SISO fit against a plain linear Levy fit.

Data: the slave's shoulder joint K / (s (tau s + 1)), K = 1.25, tau = 0.1 s, on a Welch
grid like ``frfid measure``'s (0.244 Hz lines up to 2 kHz, 8192 lines) with 3 % relative
complex noise and its H_std, 20 seeds. Both fits use the same lines (the default band,
0.24-20 Hz). Figures: median wall time of one fit (fit_frf on the full 8192-line element:
band selection, weights, SK, refinement, standard errors and quality included; the
baseline only solves Levy's least-squares problem on the band), and the accuracy
(RMS over seeds of the relative errors of K and tau, and the mean ARE).

Target (issue 3): the default fit takes at most 20 ms.
"""

from __future__ import annotations

import time

import numpy as np

from frfid.fit import fit_frf
from frfid.fit.linear import levy_fit
from frfid.fit.models import ModelStructure

K_TRUE, TAU_TRUE = 1.25, 0.1
REL_NOISE = 0.03
SEEDS = 20
REPEATS = 15


def _data(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    f = np.arange(1, 8193) * 4000.0 / 16384
    s = 2j * np.pi * f
    H0 = K_TRUE / (s * (TAU_TRUE * s + 1))
    rng = np.random.default_rng(seed)
    e = (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size)) / np.sqrt(2)
    return f, H0 * (1 + REL_NOISE * e), REL_NOISE * np.abs(H0)


def _median_time(func, repeats: int = REPEATS) -> float:
    func()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        func()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def _are(f: np.ndarray, H: np.ndarray, num: np.ndarray, den: np.ndarray) -> float:
    s = 2j * np.pi * f
    model = np.polyval(num, s) / np.polyval(den, s)
    return float(np.linalg.norm(H - model) / np.linalg.norm(H))


def main() -> None:
    joint = ModelStructure()
    err_fit, err_levy, are_fit, are_levy = [], [], [], []
    for seed in range(SEEDS):
        f, H, std = _data(seed)
        r = fit_frf(f, H, std)
        band = (f >= r.band_hz[0]) & (f <= r.band_hz[1])
        num, den = levy_fit(f[band], H[band], joint)
        err_fit.append([r.value("K") / K_TRUE - 1, r.value("tau") / TAU_TRUE - 1])
        err_levy.append([num[0] / K_TRUE - 1, den[0] / TAU_TRUE - 1])
        are_fit.append(r.quality.are)
        are_levy.append(_are(f[band], H[band], num, den))
    rms_fit = np.sqrt(np.mean(np.square(err_fit), axis=0))
    rms_levy = np.sqrt(np.mean(np.square(err_levy), axis=0))

    f, H, std = _data(0)
    r = fit_frf(f, H, std)
    band = (f >= r.band_hz[0]) & (f <= r.band_hz[1])
    t_fit = _median_time(lambda: fit_frf(f, H, std))
    t_levy = _median_time(lambda: levy_fit(f[band], H[band], joint))
    f2 = np.arange(1, 100001) * 0.02
    s2 = 2j * np.pi * f2
    H2 = K_TRUE / (s2 * (TAU_TRUE * s2 + 1)) * (1 + REL_NOISE * np.random.default_rng(1)
                                                  .standard_normal(f2.size))
    t_dense = _median_time(lambda: fit_frf(f2, H2, REL_NOISE * np.abs(H2)), repeats=5)

    print(f"data: K/(s(tau s+1)), K={K_TRUE}, tau={TAU_TRUE} s, {REL_NOISE:.0%} complex noise,"
          f" {f.size} lines, band {r.band_hz[0]:.3g}-{r.band_hz[1]:.3g} Hz"
          f" ({r.quality.n_lines} lines), {SEEDS} seeds")
    print(f"frfid fit (SK + refinement, 1/H_std): median {t_fit * 1e3:7.2f} ms per fit"
          f"   RMS error K {rms_fit[0]:.3%}  tau {rms_fit[1]:.3%}  mean ARE"
          f" {np.mean(are_fit):.3%}")
    print(f"plain Levy (linear LS, baseline)    : median {t_levy * 1e3:7.2f} ms per fit"
          f"   RMS error K {rms_levy[0]:.3%}  tau {rms_levy[1]:.3%}  mean ARE"
          f" {np.mean(are_levy):.3%}")
    print(f"ratio fit / Levy: time {t_fit / t_levy:.1f}x, K error"
          f" {rms_fit[0] / rms_levy[0]:.2f}x, tau error {rms_fit[1] / rms_levy[1]:.2f}x")
    print(f"dense grid (0.02 Hz, 100000 lines, 1000 in band): median {t_dense * 1e3:.2f} ms")
    verdict = "met" if t_fit <= 0.020 else "MISSED"
    print(f"target: default SISO fit <= 20 ms: {verdict} ({t_fit * 1e3:.2f} ms)")


if __name__ == "__main__":
    main()
