"""Benchmark of the Welch FRF estimator against scipy and against the one-FFT-pass limit.

``python bench/run.py estimate`` (or ``python bench/bench_estimate.py``; ``--quick``
leaves out the 1000 s and 3000 s rows of the scaling table; ``--threads`` adds an
interleaved A/B of the Welch kernels on the FFT worker threads against the same kernels in
the calling thread, best of 7 rounds).

Data: ``n_exp`` closed-loop-like experiments, each with d, n_exp inputs u and n_exp
outputs y (drifting, like joint angles) at 4 kHz, seed 0; the default settings (Hann,
16384-sample segments, 50 % overlap, linear detrend). Timed in interleaved rounds
(medians) in this run:

- frfid: :func:`frfid.measure.estimate_frf` with every output (H, H_sens, S, PS,
  coherence, H_std);
- baseline: ``scipy.signal.csd`` once per channel pair the estimator needs;
- a straightforward numpy version (one ``rfft`` of all detrended windowed segments and an
  ``einsum``) for reference;
- the limit: reading every sample once and one windowed ``rfft`` pass over the same
  segments (channel-major contiguous copies of the data made beforehand, so the limit
  does not even pay for frfid's strided reads; each batch windowed into one reused
  buffer; the fastest of scipy's rfft with 8 L2 caches of samples per call, the same
  with one segment per call, and numpy's rfft into a reused spectra buffer (frfid's
  way), timed in the same rounds).

Scaling: the ratio to the limit from 1 to 6 experiments (3 to 13 channels) and from 100 s
to 3000 s records. Records longer than 100 s are streamed through
:class:`frfid.measure.welch.WelchAccumulator` in 100 s chunks (the same chunk repeated, so
no memory or time goes into making 12 M samples; the limit transforms the same number of
segments), then every output is formed (:func:`frfid.measure.estimate.frf_from_accumulator`).

Targets (issue 15): frfid within 2x of the limit in every row; the ratio to the limit
stays within 2x across the table; spectra equal to scipy's to 1e-12 of each spectrum's
peak.
"""

from __future__ import annotations

import sys
import time

import numpy as np
from scipy import fft as sp_fft
from scipy import signal

from frfid.measure import welch
from frfid.measure.estimate import (
    SpectralSettings,
    cross_spectra,
    estimate_frf,
    frf_from_accumulator,
    welch_accumulator,
)
from frfid.measure.welch import fft_workers

FS = 4000.0
SETTINGS = SpectralSettings()
TARGET_TO_LIMIT = 2.0


def make_data(n_exp: int, n_samples: int, seed: int = 0):  # noqa: ANN201
    """d (n_exp, N), u and y (n_exp, N, n_exp): white excitation, responding inputs,
    drifting outputs."""
    rng = np.random.default_rng(seed)
    d = rng.standard_normal((n_exp, n_samples))
    u = 0.5 * rng.standard_normal((n_exp, n_samples, n_exp))
    for e in range(n_exp):
        u[e, :, e] += d[e]
    y = np.cumsum(u, axis=1) * 1e-3 + 1e-4 * rng.standard_normal(u.shape)
    return d, u, y


def channel_major(d, u, y) -> np.ndarray:  # noqa: ANN001
    """(n_exp, C, N) contiguous: what the limit and the scipy baseline read."""
    return np.ascontiguousarray(
        np.concatenate([d[:, None, :], u.transpose(0, 2, 1), y.transpose(0, 2, 1)], axis=1)
    )


def controller(freq_hz: np.ndarray, n: int) -> np.ndarray:
    return np.ones((n, freq_hz.size), complex) * (2.0 + 1j)


def limit_pass(xs: np.ndarray, repeat: int = 1, batch: int | None = None,
               fft: str = "scipy") -> None:
    """Read every sample once and rfft every windowed segment (the same segments): each
    batch of segments windowed into one reused buffer (as frfid's window step writes its
    buffer: no fresh pages per batch), then its rfft with frfid's FFT threads:
    ``fft="scipy"``: one ``scipy.fft.rfft`` call (``workers``); ``"numpy"``: frfid's own
    way, ``numpy.fft.rfft`` of the buffer's rows into one reused spectra buffer, the rows
    shared among the threads. The batch: ``batch`` segments, default :func:`limit_batch`
    (its own, not frfid's). The benchmark times three of these and takes the fastest
    (:func:`limit_times`)."""
    n_exp, n_ch, n = xs.shape
    nper = SETTINGS.resolved_nperseg(n, FS)
    step = SETTINGS.step(nper)
    win = signal.get_window(SETTINGS.window, nper)
    segs = np.lib.stride_tricks.sliding_window_view(xs, nper, axis=-1)[..., ::step, :]
    batch = limit_batch(n_ch, nper) if batch is None else batch
    buf = np.empty((n_ch, batch, nper))
    spec = np.empty((n_ch * batch, nper // 2 + 1), complex) if fft == "numpy" else None
    workers = fft_workers()
    pool = welch._thread_pool(workers - 1) if workers > 1 else None
    for _ in range(repeat):
        for e in range(n_exp):
            for k0 in range(0, segs.shape[2], batch):
                part = segs[e, :, k0 : k0 + batch]
                out = np.multiply(part, win, out=buf[:, : part.shape[1]])
                if spec is None:
                    sp_fft.rfft(out, axis=-1, workers=workers, overwrite_x=True)
                    continue
                rows = out.reshape(-1, nper)
                cuts = [t * rows.shape[0] // workers for t in range(workers + 1)]
                jobs = [pool.submit(np.fft.rfft, rows[lo:hi], axis=-1, out=spec[lo:hi])
                        for lo, hi in zip(cuts[1:-1], cuts[2:], strict=True)] if pool else []
                np.fft.rfft(rows[: cuts[1]], axis=-1, out=spec[: cuts[1]])
                for j in jobs:
                    j.result()


def limit_batch(n_ch: int, nperseg: int) -> int:
    """Segments per rfft call of the limit: a buffer of 8 L2 caches of samples (at least
    one segment), the batch frfid used up to stop 25 (its rfft calls' overhead negligible,
    buffer and spectra in the last-level cache)."""
    return max(1, 8 * welch._l2_cache_bytes() // 8 // (n_ch * nperseg))


def limit_times(t: dict[str, float], *names: str) -> float:
    """The limit's time: the fastest of its three ways (``name``: scipy's rfft, the default
    batch; ``name + "_1"``: one segment per call; ``name + "_np"``: numpy's rfft into a
    reused buffer, as frfid), medians of the same rounds; each of ``names`` is one run."""
    return float(np.median([min(t[n], t[n + "_1"], t[n + "_np"]) for n in names]))


def limit_funcs(name: str, xs: np.ndarray, repeat: int = 1) -> dict:
    """The three timed ways of the limit, keyed as :func:`limit_times` reads them."""
    return {
        name: lambda: limit_pass(xs, repeat),
        name + "_1": lambda: limit_pass(xs, repeat, batch=1),
        name + "_np": lambda: limit_pass(xs, repeat, fft="numpy"),
    }


def needed_pairs(n_in: int, n_out: int) -> list[tuple[int, int]]:
    """Channel pairs the estimator uses: d-d, u-d, y-d, y_i-y_i, u-u and u-y (H_std)."""
    d, u = 0, list(range(1, 1 + n_in))
    y = list(range(1 + n_in, 1 + n_in + n_out))
    pairs = [(d, d)] + [(a, d) for a in u] + [(i, d) for i in y] + [(i, i) for i in y]
    return pairs + [(a, b) for a in u for b in u if a <= b] + [(a, i) for a in u for i in y]


def scipy_csd(xs: np.ndarray, pairs) -> np.ndarray:  # noqa: ANN001
    n_exp, n_ch, n = xs.shape
    nper = SETTINGS.resolved_nperseg(n, FS)
    nover = nper - SETTINGS.step(nper)
    G = np.zeros((n_exp, n_ch, n_ch, nper // 2 + 1), complex)
    for e in range(n_exp):
        for a, b in pairs:
            _, g = signal.csd(xs[e, b], xs[e, a], FS, SETTINGS.window, nper, nover,
                              detrend=SETTINGS.detrend)
            G[e, a, b] = g
            G[e, b, a] = np.conj(g)
    return G


def numpy_straightforward(xs: np.ndarray) -> np.ndarray:
    n = xs.shape[-1]
    nper = SETTINGS.resolved_nperseg(n, FS)
    win = signal.get_window(SETTINGS.window, nper)
    segs = np.lib.stride_tricks.sliding_window_view(xs, nper, axis=-1)[
        ..., :: SETTINGS.step(nper), :
    ]
    X = np.fft.rfft(signal.detrend(segs, axis=-1, type=SETTINGS.detrend) * win, axis=-1)
    return np.einsum("eakf,ebkf->eabf", X, np.conj(X))


def frfid_stream(d, u, y, repeat: int):  # noqa: ANN001, ANN201
    """Every output from a record of ``repeat`` copies of (d, u, y), fed chunk by chunk."""
    n_exp, n, n_in = u.shape
    acc = welch_accumulator(n_exp, 1 + 2 * n_in, n * repeat, FS, SETTINGS, n_in=n_in)
    for _ in range(repeat):
        acc.feed([d[:, :, None], u, y])
    return frf_from_accumulator(acc, FS, n_in, settings=SETTINGS,
                                controller_frf=lambda f: controller(f, n_in))


def interleaved(funcs: dict, rounds: int) -> dict[str, float]:
    """Median wall time of each function, the functions called in turn in each round."""
    times: dict[str, list[float]] = {k: [] for k in funcs}
    for _ in range(rounds):
        for name, fn in funcs.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {k: float(np.median(v)) for k, v in times.items()}


def headline(rows: list) -> None:
    n_exp, n = 3, 400_000
    d, u, y = make_data(n_exp, n)
    xs = channel_major(d, u, y)
    pairs = needed_pairs(n_exp, n_exp)
    ctrl = lambda f: controller(f, n_exp)  # noqa: E731
    estimate_frf(d, u, y, FS, controller_frf=ctrl)  # compile / load the kernels
    t = interleaved({
        **limit_funcs("limit", xs),
        "frfid": lambda: estimate_frf(d, u, y, FS, controller_frf=ctrl),
    }, 5)
    ref: list[np.ndarray] = []
    t.update(interleaved({
        "scipy": lambda: ref.append(scipy_csd(xs, pairs)),
        "numpy": lambda: numpy_straightforward(xs),
        **limit_funcs("limit2", xs),
        "frfid2": lambda: estimate_frf(d, u, y, FS, controller_frf=ctrl),
    }, 1))
    t_f = float(np.median([t["frfid"], t["frfid2"]]))
    t_l = limit_times(t, "limit", "limit2")
    _, G, _, _ = cross_spectra(xs, FS, SETTINGS)
    G_ref = ref[-1]
    err = max(
        float(np.abs(G[e, a, b] - G_ref[e, a, b]).max() / np.abs(G_ref[e, a, b]).max())
        for e in range(n_exp) for a, b in pairs
    )
    print(f"data: {n_exp} experiments x {xs.shape[1]} channels x {n} samples at {FS:g} Hz, "
          f"nperseg {SETTINGS.resolved_nperseg(n, FS)}, FFT workers {fft_workers()}")
    print(f"  limit (read once + one windowed rfft pass): {t_l:.3f} s")
    print(f"  frfid estimate_frf, every output          : {t_f:.3f} s = {t_f / t_l:.2f}x limit")
    print(f"  scipy.signal.csd, {len(pairs)} pairs x {n_exp}        : {t['scipy']:.3f} s "
          f"(frfid {t['scipy'] / t_f:.1f}x faster)")
    print(f"  numpy straightforward (rfft + einsum)     : {t['numpy']:.3f} s "
          f"(frfid {t['numpy'] / t_f:.1f}x faster)")
    print(f"  spectra vs scipy: max |G - G_scipy| / max|G_scipy| = {err:.1e} "
          f"({'OK' if err <= 1e-12 else 'ABOVE'} 1e-12)")
    rows.append({
        "task": "FRF estimate 3x7x400k", "frfid": t_f, "baseline": t["scipy"],
        "baseline_name": "scipy csd", "limit": t_l, "target": TARGET_TO_LIMIT,
    })


def scaling(rows: list, quick: bool) -> None:
    cases = [(1, 100, 1, 3), (3, 100, 1, 3), (6, 100, 1, 3)]
    if not quick:
        cases += [(3, 1000, 10, 1), (1, 3000, 30, 1)]
    print("scaling (frfid every output; limit = one windowed rfft pass; interleaved medians):")
    print("  exp  channels  record_s   samples    frfid_s   limit_s   frfid/limit")
    ratios = []
    for n_exp, dur, repeat, rounds in cases:
        n = int(100 * FS)
        d, u, y = make_data(n_exp, n, seed=n_exp)
        xs = channel_major(d, u, y)
        frfid_stream(d, u, y, 1)
        t = interleaved({
            **limit_funcs("limit", xs, repeat),
            "frfid": lambda d=d, u=u, y=y, r=repeat: frfid_stream(d, u, y, r),
        }, rounds)
        t["limit"] = limit_times(t, "limit")
        ratio = t["frfid"] / t["limit"]
        ratios.append(ratio)
        print(f"  {n_exp:3d}  {xs.shape[1]:8d}  {dur:8d}  {n * repeat:9d}  {t['frfid']:9.3f}"
              f"  {t['limit']:8.3f}  {ratio:8.2f}", flush=True)
        rows.append({
            "task": f"FRF {n_exp} exp x {dur} s", "frfid": t["frfid"], "baseline": None,
            "baseline_name": "", "limit": t["limit"], "target": TARGET_TO_LIMIT,
        })
    spread = max(ratios) / min(ratios)
    print(f"  ratio to the limit {min(ratios):.2f}-{max(ratios):.2f}: spread {spread:.2f}x "
          f"({'linear: within 2x' if spread <= 2 else 'NOT within 2x'}); "
          f"every row within {TARGET_TO_LIMIT:g}x of the limit: "
          f"{'yes' if max(ratios) <= TARGET_TO_LIMIT else 'NO'}")


def threads_ab(rounds: int = 7) -> None:
    """Best-of-``rounds`` wall time of every output with the window and product kernels on
    the FFT worker threads (the default) and in the calling thread, interleaved."""
    from frfid.measure import welch

    print(f"Welch kernels on {fft_workers()} threads vs 1 (best of {rounds}, interleaved):")
    for n_exp in (1, 3, 6):
        d, u, y = make_data(n_exp, int(100 * FS), seed=n_exp)
        frfid_stream(d, u, y, 1)
        t: dict[str, list[float]] = {"threads": [], "one": []}
        for r in range(rounds):
            for name in ("threads", "one") if r % 2 == 0 else ("one", "threads"):
                welch._KERNEL_THREADS = None if name == "threads" else 1
                t0 = time.perf_counter()
                frfid_stream(d, u, y, 1)
                t[name].append(time.perf_counter() - t0)
        welch._KERNEL_THREADS = None
        a, b = min(t["threads"]), min(t["one"])
        print(f"  {n_exp} exp x 100 s: threads {a:.3f} s, one {b:.3f} s: {b / a:.2f}x", flush=True)


def main(argv: list[str] | None = None) -> list[dict]:
    argv = sys.argv[1:] if argv is None else argv
    rows: list[dict] = []
    headline(rows)
    scaling(rows, quick="--quick" in argv)
    if "--threads" in argv:
        threads_ab()
    return rows


if __name__ == "__main__":
    main()
