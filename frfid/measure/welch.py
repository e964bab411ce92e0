"""Welch cross-spectral matrices in one pass over the samples, chunk by chunk.

:class:`WelchAccumulator` is fed consecutive chunks of a record (any chunk length; the
samples a segment needs from the previous chunk are carried over) and accumulates, per
experiment and line, the sum over segments of ``X X^H`` (X: the windowed, detrended
segment's ``rfft`` of every channel). The result equals feeding the whole record at
once (to rounding) and ``scipy.signal.csd`` for every pair of channels, with scipy's
density scaling.

Per chunk the work is the physical minimum plus a small constant: each segment is read
once by a compiled kernel that removes its mean or least-squares line and windows it into
a buffer (one pass over the segment; the detrend needs a second pass over the same
segment, which is in the L2 cache, and the input checks are sums in that pass), one
batched ``numpy.fft.rfft`` of the buffer into a reused spectra buffer (its rows shared
among the FFT threads; numpy's pocketfft, the same bits as ``scipy.fft.rfft``, and
``scipy.fft`` with its ``scipy.special`` is then not imported on the measure path: ~0.1 s
of start-up), and a compiled kernel that adds ``X_a X_b^*``
for every channel pair ``a <= b`` into the accumulator, blocked over lines (each block's
spectra split into real and imaginary planes, which vectorise, and summed over the
segments straight into that block's part of the sums, which are laid out block by block:
one contiguous stream per block, in L2 while a batch is summed into it). Nothing is
rearranged afterwards: the estimate (:meth:`WelchAccumulator.estimate_lines`) is one
compiled pass over that layout, line by line (S, its inverse, H, coherence and the
H_std quadratic forms of a line from that line's sums). How many segments go into one
``rfft`` call is chosen from the sizes of the L2 and L3 caches (read from ``/sys``): the
batch's spectra fill half of the L3 cache, so that each pass over the sums (one per
batch) serves many segments when the sums outgrow the caches, and it does not collapse
when there are more channels or experiments; the products kernel splits the batch into
planes of a few segments that stay in L2 with the block's sums. Memory is bounded by
that buffer and the accumulator, whatever the record length.

The kernels are hand-written with numba because neither numpy nor scipy has a fused
"segment, detrend, window" step, a batched Hermitian outer-product sum over a stack of
spectra (``numpy.matmul`` on (F, C, K) stacks spends most of its time in per-matrix
overhead for C of a few channels) or a per-line small-matrix estimate that reads such a
layout (numpy's batched ``inv`` and ``einsum`` need (C, C, F) copies and intermediates).
They allocate nothing and run without numba's runtime (NRT). ``FRFID_NO_NUMBA=1`` runs
the same kernels in the interpreter (same spectra, much slower) and forms the estimate
with :func:`frfid.measure.estimate.welch_from_spectra` (the same formulas in numpy).
"""

from __future__ import annotations

import os
import threading
import weakref
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from functools import cache, lru_cache

import numpy as np

from frfid.jitcache import compiled

__all__ = ["WelchAccumulator", "fft_workers", "product_block", "segment_batch"]

DEFAULT_L2_BYTES = 1 << 20  # when /sys does not say
DEFAULT_L3_BYTES = 8 << 20
FFT_BUFFER_L2_MULTIPLE = 8  # samples per rfft call: this many L2 caches of float64
# lines per block of the products and the sums' layout (product_block): a power of two,
# at most this many, with the block's planes and sums in half of the L2 cache
PRODUCT_BLOCK_MAX = 512
PRODUCT_BLOCK_SKEW = 8  # product_block: a power of two less this many lines
PRODUCT_SEGMENTS = 4  # segments per pass of the products' planes (their scratch's depth)
WINDOW_TILE = 64  # sample rows per tile of _window_segments' copy (64 x c doubles: in L1)


@lru_cache(maxsize=4)
def _cache_bytes(level: int, default: int) -> int:
    """Size of the (first) unified or data cache of ``level``, bytes (Linux /sys; else
    ``default``)."""
    base = "/sys/devices/system/cpu/cpu0/cache"
    try:
        for name in sorted(os.listdir(base)):
            with open(os.path.join(base, name, "level")) as fh:
                if fh.read().strip() != str(level):
                    continue
            with open(os.path.join(base, name, "type")) as fh:
                if fh.read().strip() == "Instruction":
                    continue
            with open(os.path.join(base, name, "size")) as fh:
                text = fh.read().strip().upper()
            mult = {"K": 1 << 10, "M": 1 << 20}.get(text[-1:], 1)
            return int(text.rstrip("KM")) * mult
    except (OSError, ValueError):
        pass
    return default


def _l2_cache_bytes() -> int:
    """Size of the (first) unified level-2 cache, bytes (Linux /sys; else 1 MiB)."""
    return _cache_bytes(2, DEFAULT_L2_BYTES)


def _l3_cache_bytes() -> int:
    """Size of the last-level (level-3) cache, bytes (Linux /sys; else 8 MiB)."""
    return _cache_bytes(3, DEFAULT_L3_BYTES)


def product_block(n_channels: int, n_pairs: int, n_seg: int) -> int:
    """Lines per block of the pair products (and of the sums' layout): the largest power of
    two, 16 to ``PRODUCT_BLOCK_MAX``, whose working set (each pair's real and imaginary
    sums and every channel's planes of ``n_seg`` segments, float64) fits in half of the L2
    cache, so it follows the cache as the channels and pairs grow; less
    ``PRODUCT_BLOCK_SKEW`` lines, so that the rows of the sums and of the planes (the
    block's lines each) are not a power of two bytes apart (rows 4 KiB apart alias in the
    load/store unit's address check: the kernel ran ~10 % slower).

    Examples
    --------
    >>> 16 <= product_block(13, 76, 4) <= PRODUCT_BLOCK_MAX
    True
    """
    per_line = 8 * 2 * (n_pairs + n_channels * n_seg)
    block = PRODUCT_BLOCK_MAX
    while block > 16 and block * per_line > _l2_cache_bytes() // 2:
        block //= 2
    return block - PRODUCT_BLOCK_SKEW


def segment_batch(n_channels: int, nperseg: int) -> int:
    """Segments of all ``n_channels`` transformed per ``rfft`` call (at least 1).

    Each batch's products pass reads and writes the experiment's sums once (block by
    block, :func:`_add_products`), and those sums outgrow the caches with the channels
    (76 pairs x 8193 lines: 10 MB an experiment at 6 experiments), so the batch is as
    large as the last-level cache allows: its spectra (``n_channels`` x ``nperseg / 2 + 1``
    complex) in half of the L3 cache, where the products read them back. At least the
    ``FFT_BUFFER_L2_MULTIPLE`` L2 caches of float64 samples of the time-domain buffer
    (small channel counts: large enough that the per-call overhead is negligible).

    Examples
    --------
    >>> segment_batch(7, 16384) >= 1
    True
    """
    by_l2 = FFT_BUFFER_L2_MULTIPLE * _l2_cache_bytes() // 8 // max(1, n_channels * nperseg)
    by_l3 = _l3_cache_bytes() // 2 // max(1, 16 * n_channels * (nperseg // 2 + 1))
    return max(1, by_l2, by_l3)


def fft_workers() -> int:
    """Threads for the FFTs (Welch's rfft rows, ``scipy.fft``'s workers in the local
    methods) and the Welch kernels (``FRFID_FFT_WORKERS``, default: every core)."""
    value = os.environ.get("FRFID_FFT_WORKERS", "")
    if value.strip().isdigit() and int(value) > 0:
        return int(value)
    return os.cpu_count() or 1


@cache
def _thread_pool(n_threads: int) -> ThreadPoolExecutor:
    """Worker threads for the kernels (numba releases the GIL in them)."""
    return ThreadPoolExecutor(n_threads, thread_name_prefix="frfid-welch")


class _Feeds:
    """How many accumulators are working at once in this process (the rig's experiment
    threads feed one each): the kernels use the worker threads only while one is, so
    nested threads never oversubscribe the cores."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.active = 0

    def __enter__(self) -> _Feeds:
        with self.lock:
            self.active += 1
        return self

    def __exit__(self, *exc: object) -> None:
        with self.lock:
            self.active -= 1


_FEEDS = _Feeds()
_KERNEL_THREADS: int | None = None  # None: fft_workers(); bench_estimate --threads sets 1


def _call_all(calls: list[tuple]) -> None:
    for fn, *args in calls:
        fn(*args)


def _run(tasks: list[list[tuple]], threads: int) -> None:
    """Run each task (a list of ``(fn, *args)`` called in turn): the first in this thread,
    the others at the same time in the worker threads (the kernels release the GIL)."""
    tasks = [t for t in tasks if t]
    if threads < 2 or len(tasks) < 2:
        for t in tasks:
            _call_all(t)
        return
    pool = _thread_pool(threads - 1)
    futures = [pool.submit(_call_all, t) for t in tasks[1:]]
    try:
        _call_all(tasks[0])
    finally:
        for f in futures:
            f.result()


def _rfft_rows(rows: np.ndarray, out: np.ndarray) -> None:
    """``out = rfft(rows)`` along the last axis (numpy's pocketfft, the same transform and
    the same bits as ``scipy.fft.rfft``; it releases the GIL, so the calls of
    :func:`_run` run at the same time), written into ``out``."""
    np.fft.rfft(rows, axis=-1, out=out)


# --------------------------------------------------------------------------- kernels


def _window_segments(src, starts, win, tc, detrend, out, ch0, k0, ref, spread,
                     bad):  # pragma: no cover
    """Detrend and window segments of ``src`` into ``out``; check each channel's samples.

    src (L, c) float64 (samples x channels, any strides); starts (K,) int64 segment starts;
    win, tc (M,) window and centred time ``n - (M - 1) / 2``; detrend 0 none, 1 mean,
    2 least-squares line; out (C, >= k0 + K, M): channel ``ch0 + j`` of segment k gets the
    result at ``out[ch0 + j, k0 + k]``.
    ref, spread, bad (C,): each channel's reference sample (its first), the running sum of
    ``|v - ref|`` (zero while every sample equals the first: a constant channel) and the
    running sum of ``v - v`` (NaN once a sample is NaN or infinite), for the input checks
    at no extra pass over the record.
    Each segment is copied in tiles of ``WINDOW_TILE`` sample rows (the one read of the
    record: a tile of a row-major record is read contiguously and stays in L1 while each
    channel's part of it is written out contiguously), then each channel's row is reduced
    and detrended and windowed in place while it is in cache.
    """
    m = win.shape[0]
    c = src.shape[1]
    tcc = 0.0
    for n in range(m):
        tcc += tc[n] * tc[n]
    for k in range(starts.shape[0]):
        seg = src[starts[k] : starts[k] + m]  # (views indexed from 0: no wraparound test)
        if c == 1:  # one channel (d, or u and y of one joint): a plain strided copy
            col = seg[:, 0]
            row = out[ch0, k0 + k]
            for n in range(m):
                row[n] = col[n]
        else:  # rows of WINDOW_TILE samples: each tile's rows are read once, in L1
            for n0 in range(0, m, WINDOW_TILE):
                tile = seg[n0 : min(m, n0 + WINDOW_TILE)]
                for j in range(c):
                    row = out[ch0 + j, k0 + k, n0:]
                    for n in range(tile.shape[0]):
                        row[n] = tile[n, j]
        for j in range(c):
            row = out[ch0 + j, k0 + k]
            nan, s0, s1, dev = _row_sums(row, tc, ref[ch0 + j])
            bad[ch0 + j] += nan
            spread[ch0 + j] += dev
            mean = 0.0
            slope = 0.0
            if detrend > 0:
                mean = s0 / m
                if detrend == 2:
                    slope = s1 / tcc
            for n in range(m):
                row[n] = (row[n] - mean - slope * tc[n]) * win[n]


def _row_sums(row, tc, ref):  # pragma: no cover - both paths
    """``(sum(v - v), sum(v), sum(tc v), sum |v - ref|)`` of ``row``: compiled on its own
    with reassociation allowed (the four sums vectorise; each is a fixed sequence of
    operations for a row length, so the same bits on every call), inlined by LLVM."""
    z = 0.0
    a = 0.0
    b = 0.0
    dev = 0.0
    for n in range(row.shape[0]):
        v = row[n]
        z += v - v
        a += v
        b += tc[n] * v
        dev += abs(v - ref)
    return z, a, b, dev


def _add_products(Xf, xp, acc, pa, pb, ib0, ib1):  # pragma: no cover - both paths
    """``acc[ib, p] += sum_k X[a, k, f] conj(X[b, k, f])`` for the pairs ``p = (pa[p], pb[p])``
    and the line blocks ``ib0 <= ib < ib1`` (``f = ib * B + j``, B = acc.shape[3]: the
    block's lines, :func:`product_block`).

    Xf (C, K, 2 F) float64: the spectra X (C, K, F) complex128 viewed as (real, imaginary)
    pairs; acc (n_blocks, P, 2, B) float64: per block of lines, each
    pair's real and imaginary sums, contiguous (the block's accumulator is read and written
    once per call, as one stream, and stays in L2 while it is summed into); pa/pb (P,)
    int64. The block's spectra are split into real and imaginary planes (which
    vectorise) in the scratch xp (C, Ks, 2, B) float64 (one per thread:
    the kernel allocates nothing), ``Ks`` segments at a time: the block's sums stay in L2
    for all K segments of the call however many there are (one pass over the sums per
    call: the batch can be large when the sums do not fit in the caches), while the
    planes of Ks segments stay in L2 too. Runs of four consecutive pairs with the same
    channel a (the wanted pairs come in row order) are summed in one loop that loads
    ``X_a`` once for the four products; each sum is the same sequence of operations as
    for a single pair, segment after segment in order, so any split of the segments
    between calls or sub-batches gives the same bits. Blocks are independent: any split
    of ``[ib0, ib1)`` between calls gives the same bits.
    """
    n_ch, n_all, n2f = Xf.shape
    n_f = n2f // 2
    n_pair = pa.shape[0]
    block = acc.shape[3]
    n_sub = xp.shape[1]
    for ib in range(ib0, ib1):
        f0 = ib * block
        nb = min(n_f, f0 + block) - f0
        g = acc[ib]
        for s0 in range(0, n_all, n_sub):
            n_seg = min(n_all, s0 + n_sub) - s0
            for a in range(n_ch):
                for k in range(n_seg):
                    src = Xf[a, s0 + k, 2 * f0 : 2 * (f0 + nb)]
                    re = xp[a, k, 0]
                    im = xp[a, k, 1]
                    for j in range(nb):
                        re[j] = src[2 * j]
                        im[j] = src[2 * j + 1]
            p = 0
            while p < n_pair:
                a = pa[p]
                q = p + 1
                while q < n_pair and q - p < 4 and pa[q] == a:
                    q += 1
                if q - p == 4:
                    b0, b1, b2, b3 = pb[p], pb[p + 1], pb[p + 2], pb[p + 3]
                    for k in range(n_seg):
                        for j in range(nb):
                            ar = xp[a, k, 0, j]
                            ai = xp[a, k, 1, j]
                            r, i = xp[b0, k, 0, j], xp[b0, k, 1, j]
                            g[p, 0, j] += ar * r + ai * i
                            g[p, 1, j] += ai * r - ar * i
                            r, i = xp[b1, k, 0, j], xp[b1, k, 1, j]
                            g[p + 1, 0, j] += ar * r + ai * i
                            g[p + 1, 1, j] += ai * r - ar * i
                            r, i = xp[b2, k, 0, j], xp[b2, k, 1, j]
                            g[p + 2, 0, j] += ar * r + ai * i
                            g[p + 2, 1, j] += ai * r - ar * i
                            r, i = xp[b3, k, 0, j], xp[b3, k, 1, j]
                            g[p + 3, 0, j] += ar * r + ai * i
                            g[p + 3, 1, j] += ai * r - ar * i
                else:
                    for s in range(p, q):
                        b = pb[s]
                        for k in range(n_seg):
                            for j in range(nb):
                                ar = xp[a, k, 0, j]
                                ai = xp[a, k, 1, j]
                                r, i = xp[b, k, 0, j], xp[b, k, 1, j]
                                g[s, 0, j] += ar * r + ai * i
                                g[s, 1, j] += ai * r - ar * i
                p = q


def _flush(acc, pa, pb, sums):  # pragma: no cover - both paths
    """``sums[pa[p], pb[p], f] += acc[ib, p, 0, j] + 1j acc[ib, p, 1, j]`` (``f = ib *
    B + j < F``, B = acc.shape[3]): one experiment's block-laid sums (n_blocks, P, 2, B)
    added into the pairs of its (C, C, F) complex sums, pair by pair
    (each pair's row in order), in one pass over both."""
    n_f = sums.shape[2]
    block = acc.shape[3]
    for p in range(pa.shape[0]):
        row = sums[pa[p], pb[p]]
        for ib in range(acc.shape[0]):
            f0 = ib * block
            for j in range(min(n_f, f0 + block) - f0):
                row[f0 + j] += complex(acc[ib, p, 0, j], acc[ib, p, 1, j])


def _line_estimates(acc, pidx, order, lines, n_eff, S, PS, coh, H, var, Sinv, lu, tmp, l0,
                    l1):  # pragma: no cover - both paths
    """Every Welch output on the lines ``lines[l0:l1]`` straight from the block-laid sums.

    acc (n_exp, n_blocks, P, 2, B) float64: the accumulator's sums (B lines a block);
    pidx (C, C) int64: the pair index of channels ``a <= b`` in acc (channel 0 d, then
    n_in inputs u, then n_out outputs y); order (n_in,) int64: the experiment exciting
    input j; lines (L,) int64 ascending: the line of each output column; n_eff: effective
    averages. Writes, at column l: S (n_in, n_in, L) = G_ud / G_dd, PS (n_out, n_in, L) =
    G_yd / G_dd, Sinv (S^-1; holds the identity on entry), H = PS S^-1, coh (n_out, n_in,
    L) = |G_yd|^2 / (G_dd G_yy) (clipped to [0, 1], NaN as 0) and adds into var (n_out,
    n_in, L; zero on entry) sum_k G_vv[k, i] |S^-1[k, j]|^2 / (G_dd[k] n_eff), with the
    residual spectrum ``G_vv = G_yy - 2 Re(H G_uy) + H G_uu H^*`` (at least 0): the
    formulas of :func:`frfid.measure.estimate.welch_from_spectra`, per line. A run of
    consecutive lines in one block of sums is done together, each step in a loop over the
    run (the block's sums are read row by row, contiguously). lu (n_in, n_in) complex128
    and tmp (3, B) float64 are scratch (one per thread: nothing
    allocated).
    Returns 0, or 1 if S is singular on a line (an exact zero pivot, as LAPACK's).
    """
    n_in = S.shape[0]
    n_out = PS.shape[0]
    block = acc.shape[4]
    pdd = pidx[0, 0]
    la = l0
    while la < l1:
        ib = lines[la] // block
        f0 = ib * block
        lb = la + 1  # a run of consecutive lines in one block: column l is line j0 + l
        while lb < l1 and lines[lb] < f0 + block and lines[lb] == lines[lb - 1] + 1:
            lb += 1
        j0 = lines[la] - f0 - la
        nl = lb - la
        jl = j0 + la  # the run's first line in the block (views indexed from 0 below)
        for c in range(n_in):  # column c: experiment order[c]
            g = acc[order[c], ib]
            gdd = g[pdd, 0, jl : jl + nl]
            for a in range(n_in):
                p = pidx[0, 1 + a]
                gr, gi, out = g[p, 0, jl : jl + nl], g[p, 1, jl : jl + nl], S[a, c, la:lb]
                for n in range(nl):
                    out[n] = complex(gr[n] / gdd[n], -gi[n] / gdd[n])
            for i in range(n_out):
                p = pidx[0, 1 + n_in + i]
                q = pidx[1 + n_in + i, 1 + n_in + i]
                gr, gi, gyy = g[p, 0, jl : jl + nl], g[p, 1, jl : jl + nl], g[q, 0, jl : jl + nl]
                out, ch = PS[i, c, la:lb], coh[i, c, la:lb]
                for n in range(nl):
                    re, im = gr[n], gi[n]
                    out[n] = complex(re / gdd[n], -im / gdd[n])
                    r = (re * re + im * im) / (gdd[n] * gyy[n])
                    ch[n] = 0.0 if r != r else min(max(r, 0.0), 1.0)
        for l in range(la, lb):  # S^-1: LU with partial pivoting (largest |re| + |im|)
            for a in range(n_in):
                for b in range(n_in):
                    lu[a, b] = S[a, b, l]
            for k in range(n_in):
                piv = k
                best = abs(lu[k, k].real) + abs(lu[k, k].imag)
                for a in range(k + 1, n_in):
                    v = abs(lu[a, k].real) + abs(lu[a, k].imag)
                    if v > best:
                        piv, best = a, v
                if best == 0.0:
                    return 1
                if piv != k:  # whole rows, and the same rows of the identity in Sinv
                    for b in range(n_in):
                        lu[k, b], lu[piv, b] = lu[piv, b], lu[k, b]
                        Sinv[k, b, l], Sinv[piv, b, l] = Sinv[piv, b, l], Sinv[k, b, l]
                for a in range(k + 1, n_in):
                    lu[a, k] = lu[a, k] / lu[k, k]
                    for b in range(k + 1, n_in):
                        lu[a, b] -= lu[a, k] * lu[k, b]
            for b in range(n_in):  # L U X = P I: forward (unit lower), then back
                for a in range(n_in):
                    x = Sinv[a, b, l]
                    for q in range(a):
                        x -= lu[a, q] * Sinv[q, b, l]
                    Sinv[a, b, l] = x
                for a in range(n_in - 1, -1, -1):
                    x = Sinv[a, b, l]
                    for q in range(a + 1, n_in):
                        x -= lu[a, q] * Sinv[q, b, l]
                    Sinv[a, b, l] = x / lu[a, a]
        for i in range(n_out):  # H = PS S^-1
            for c in range(n_in):
                for l in range(la, lb):
                    h = 0j
                    for a in range(n_in):
                        h += PS[i, a, l] * Sinv[a, c, l]
                    H[i, c, l] = h
        cross, quad, w = tmp[0], tmp[1], tmp[2]
        for k in range(n_in):  # experiment exciting input k: its residual spectra
            g = acc[order[k], ib]
            gdd = g[pdd, 0, jl : jl + nl]
            for i in range(n_out):
                yi = 1 + n_in + i
                for n in range(nl):
                    cross[n] = 0.0
                    quad[n] = 0.0
                for a in range(n_in):
                    p = pidx[1 + a, yi]
                    ha = H[i, a, la:lb]
                    gr, gi = g[p, 0, jl : jl + nl], g[p, 1, jl : jl + nl]
                    gaa = g[pidx[1 + a, 1 + a], 0, jl : jl + nl]
                    for n in range(nl):
                        h = ha[n]
                        cross[n] += h.real * gr[n] - h.imag * gi[n]
                        quad[n] += (h.real * h.real + h.imag * h.imag) * gaa[n]
                    for b in range(a + 1, n_in):
                        p = pidx[1 + a, 1 + b]
                        hbs = H[i, b, la:lb]
                        gr, gi = g[p, 0, jl : jl + nl], g[p, 1, jl : jl + nl]
                        for n in range(nl):
                            h = ha[n]
                            hb = hbs[n]
                            pr = h.real * hb.real + h.imag * hb.imag  # H_ia conj(H_ib)
                            pi = h.imag * hb.real - h.real * hb.imag
                            quad[n] += 2.0 * (pr * gr[n] - pi * gi[n])
                gyy = g[pidx[yi, yi], 0, jl : jl + nl]
                for n in range(nl):
                    gvv = gyy[n] - 2.0 * cross[n] + quad[n]
                    gvv = 0.0 if gvv < 0.0 else gvv
                    w[n] = gvv / (gdd[n] * n_eff)
                for c in range(n_in):
                    sv, vv = Sinv[k, c, la:lb], var[i, c, la:lb]
                    for n in range(nl):
                        z = sv[n]
                        vv[n] += w[n] * (z.real * z.real + z.imag * z.imag)
        la = lb
    return 0


_JIT: dict[str, Callable] = {}


def _kernels(use_numba: bool) -> tuple[Callable, Callable, Callable, Callable]:
    """The four kernels (window, products, flush, line estimates), compiled (cached on disk
    by numba) or interpreted."""
    if not use_numba:
        return _window_segments, _add_products, _flush, _line_estimates
    if not _JIT:
        import numba

        # Explicit signatures: one compilation each ('A' layout: the caller's record may be
        # strided); 'contract' lets LLVM fuse multiply-adds (rounding differs by ~1e-16);
        # no NRT (the kernels allocate nothing: no reference counts, no NRT start-up).
        fast = {"fastmath": {"contract"}, "_nrt": False}
        t = numba.types
        src = t.Array(t.float64, 2, "A", readonly=True)  # accepts writable arrays too
        vec = t.float64[::1]
        arr3, arr4 = t.float64[:, :, ::1], t.float64[:, :, :, ::1]
        idx = t.int64[::1]
        g = globals()
        if not hasattr(g["_row_sums"], "py_func"):  # its own flags, inlined by LLVM
            g["_row_sums"] = numba.njit(
                nogil=True, error_model="numpy", _nrt=False, forceinline=True,
                fastmath={"contract", "reassoc"})(_row_sums)
        _JIT["window"] = compiled(
            _window_segments,
            t.void(src, idx, vec, vec, t.int64, arr3, t.int64, t.int64, vec, vec, vec),
            **fast,
        )
        _JIT["products"] = compiled(
            _add_products, t.void(arr3, arr4, arr4, idx, idx, t.int64, t.int64), **fast)
        _JIT["flush"] = compiled(
            _flush, t.void(arr4, idx, idx, t.complex128[:, :, ::1]), **fast)
        cplx3 = t.complex128[:, :, ::1]
        _JIT["lines"] = compiled(
            _line_estimates,
            t.int64(t.float64[:, :, :, :, ::1], t.int64[:, ::1], idx, idx, t.float64, cplx3,
                    cplx3, arr3, cplx3, arr3, cplx3, t.complex128[:, ::1], t.float64[:, ::1],
                    t.int64, t.int64),
            **fast,
        )
    return _JIT["window"], _JIT["products"], _JIT["flush"], _JIT["lines"]


# the sums' block and the rfft input buffer of the last accumulator collected, kept for
# the next one: blocks of tens of MB, freshly mapped from the system, cost their page
# faults (several times a memset) on every estimate (glibc maps blocks above 32 MB anew)
_SPARE: dict[str, np.ndarray | None] = {"block": None, "buffer": None, "spectra": None}
# reentrant: an accumulator in a reference cycle is collected (and gives its blocks back)
# whenever the collector runs, which can be inside _reused or _give_back in the same thread
# (a plain Lock deadlocked there; hos26)
_SPARE_LOCK = threading.RLock()


def _reused(kind: str, size: int) -> np.ndarray | None:
    """The spare float64 block of ``kind`` if it has ``size`` elements (taken), else None."""
    with _SPARE_LOCK:
        block = _SPARE[kind]
        if block is None or block.size != size:
            return None
        _SPARE[kind] = None
        return block


def _zeroed_sums(shape: tuple[int, ...]) -> np.ndarray:
    """A zeroed float64 array for an accumulator's sums (the spare block, zeroed in
    place, if it has the size)."""
    block = _reused("block", int(np.prod(shape)))
    if block is None:
        return np.zeros(shape)
    block.fill(0.0)
    return block.reshape(shape)


def _give_back(blocks: dict[str, np.ndarray | None]) -> None:
    """Keep a collected accumulator's blocks for the next accumulator (one of each)."""
    with _SPARE_LOCK:
        for kind, block in blocks.items():
            if block is not None:
                _SPARE[kind] = block


class WelchAccumulator:
    """Welch sums of ``X X^H`` over segments, fed chunk by chunk.

    Parameters
    ----------
    n_exp : int
        Experiments (independent records, each with the same channels).
    n_channels : int
        Channels C per experiment.
    window : ndarray, shape (M,)
        The window (its length is the segment length).
    step : int
        Hop between segment starts, samples.
    detrend : {"none", "constant", "linear"}
    use_numba : bool
        Compiled kernels (also off with ``FRFID_NO_NUMBA=1``).
    pairs : ndarray of bool, shape (C, C), optional
        The channel pairs ``(a, b)`` wanted (either triangle; default all): the others are
        not computed and are NaN in :meth:`density`.

    Examples
    --------
    >>> from scipy import signal
    >>> rng = np.random.default_rng(0)
    >>> x = rng.standard_normal((1, 2, 3000))
    >>> acc = WelchAccumulator(1, 2, signal.get_window("hann", 256), 128, "constant")
    >>> for k in range(0, 3000, 700):
    ...     acc.feed([x[:, :, k:k + 700].transpose(0, 2, 1)])
    >>> _, g = signal.csd(x[0, 1], x[0, 0], 1.0, "hann", 256, 128)
    >>> bool(np.allclose(acc.density(1.0)[0, 0, 1], g, rtol=1e-12, atol=0))
    True
    """

    def __init__(
        self,
        n_exp: int,
        n_channels: int,
        window: np.ndarray,
        step: int,
        detrend: str = "linear",
        use_numba: bool = True,
        pairs: np.ndarray | None = None,
    ) -> None:
        from frfid.jitcache import numba_enabled

        self.window = np.array(window, dtype=float)  # its own (writable) copy
        self.nperseg = m = self.window.size
        self.step = int(step)
        self.n_exp, self.n_channels = int(n_exp), int(n_channels)
        self._detrend = {"none": 0, "constant": 1, "linear": 2}[detrend]
        self._tc = np.arange(m) - (m - 1) / 2.0
        self.compiled = numba_enabled(use_numba)  # the kernels are numba's (else Python)
        (self._window_kernel, self._product_kernel, self._flush_kernel,
         self._line_kernel) = _kernels(self.compiled)
        self.n_f = m // 2 + 1
        self.n_segments = 0
        self.n_samples = 0  # samples fed so far (per experiment and channel)
        self._carry = np.zeros((self.n_exp, 0, self.n_channels))  # samples not yet used
        # per experiment and channel: its first sample, sum |v - first| (0: constant so
        # far) and sum (v - v) (NaN once a sample was not finite)
        self._ref = np.zeros((self.n_exp, self.n_channels))
        self._spread = np.zeros((self.n_exp, self.n_channels))
        self._bad = np.zeros((self.n_exp, self.n_channels))
        wanted = np.ones((n_channels, n_channels), bool) if pairs is None else np.asarray(pairs)
        wanted = np.triu(wanted | wanted.T)
        self.pairs = wanted
        pa, pb = np.nonzero(wanted)
        self._pa = np.ascontiguousarray(pa, dtype=np.int64)
        self._pb = np.ascontiguousarray(pb, dtype=np.int64)
        self._batch = segment_batch(self.n_channels, m)
        self._sub = min(self._batch, PRODUCT_SEGMENTS)  # the planes' segments (see _planes)
        self._block = product_block(self.n_channels, pa.size, self._sub)
        self._n_blocks = -(-self.n_f // self._block)
        # the sums, per experiment in blocks of lines: (n_exp, n_blocks, P, 2, block)
        self._acc = _zeroed_sums((self.n_exp, self._n_blocks, pa.size, 2, self._block))
        self._workers = fft_workers()
        self._flat: np.ndarray | None = None  # the rfft input buffer (see _buffer)
        self._spec: np.ndarray | None = None  # the rfft output buffer (see _spectra)
        # given back when collected
        self._blocks = {"block": self._acc, "buffer": None, "spectra": None}
        weakref.finalize(self, _give_back, self._blocks)
        self._xp: np.ndarray | None = None  # the products' scratch planes (see _planes)

    def feed(self, blocks: list[np.ndarray]) -> None:
        """Add the next chunk of samples.

        Parameters
        ----------
        blocks : list of ndarray, each (n_exp, L, c_i)
            The chunk's channels in groups (e.g. d[:, :, None], u, y), the same L for all,
            ``sum c_i == n_channels``; any strides and float dtype.
        """
        blocks = [np.asarray(b, dtype=np.float64) for b in blocks]  # no copy if float64
        length = blocks[0].shape[1]
        if length == 0:
            return
        if self.n_samples == 0:  # each channel's first sample: the reference of checks()
            self._ref[:] = np.concatenate([b[:, 0] for b in blocks], axis=1)
        m, step = self.nperseg, self.step
        lc = self._carry.shape[1]
        # segments starting in the carried samples: from a small joined copy
        pieces: list[tuple[list[np.ndarray], np.ndarray]] = []
        if lc:
            head = min(length, m)
            joined = np.concatenate(
                [self._carry, np.concatenate([b[:, :head] for b in blocks], axis=2)], axis=1
            )
            n_join = (joined.shape[1] - m) // step + 1 if joined.shape[1] >= m else 0
            n_join = min(n_join, (lc - 1) // step + 1)
            if n_join > 0:
                pieces.append(([joined], np.arange(n_join) * step))
            first = n_join * step - lc  # next segment start, relative to this chunk
        else:
            first = 0
        if first >= 0 and first + m <= length:
            n_seg = (length - first - m) // step + 1
            pieces.append((list(blocks), first + np.arange(n_seg) * step))
            first += n_seg * step
        self._process(pieces)  # the joined ones and the chunk's in the same batches
        # carry every sample from the next segment's start on
        start = lc + first  # in the joined (carry + chunk) coordinates
        if start < lc:
            tail = np.concatenate(
                [self._carry[:, start:], np.concatenate(blocks, axis=2)], axis=1
            )
        else:
            tail = np.concatenate([b[:, start - lc :] for b in blocks], axis=2)
        self._carry = np.array(tail, dtype=float)  # a copy: never a view of the caller's data
        self.n_samples += length

    @classmethod
    def stacked(cls, accs: list[WelchAccumulator]) -> WelchAccumulator:
        """One accumulator whose experiments are those of ``accs`` (each fed separately,
        e.g. one experiment after the other), in order; same window, step and pairs."""
        first = accs[0]
        for a in accs[1:]:
            if (a.n_segments != first.n_segments or a.step != first.step
                    or not np.array_equal(a.window, first.window)
                    or not np.array_equal(a.pairs, first.pairs)):
                raise ValueError("stacked: accumulators with different segments")
        out = cls.__new__(cls)
        out.__dict__.update(first.__dict__)
        out.n_exp = sum(a.n_exp for a in accs)
        out._flat = out._spec = out._xp = None  # its own buffers, not the first one's
        out._blocks = {}
        for name in ("_acc", "_ref", "_spread", "_bad", "_carry"):
            setattr(out, name, np.concatenate([getattr(a, name) for a in accs], axis=0))
        return out

    def checks(self) -> tuple[np.ndarray, np.ndarray]:
        """``(varies, finite)`` per experiment and channel, (n_exp, C) bool each, over every
        sample fed so far (those no segment uses yet included): whether some sample differs
        from the channel's first one, and whether every sample is finite."""
        spread, bad = self._spread.copy(), self._bad.copy()
        if self._carry.shape[1]:  # samples waiting for a segment: checked here
            tail = self._carry
            with np.errstate(invalid="ignore"):
                spread = spread + np.sum(np.abs(tail - self._ref[:, None]), axis=1)
                bad = bad + np.sum(tail - tail, axis=1)
        return spread > 0, np.isfinite(bad)

    def _process(self, pieces: list[tuple[list[np.ndarray], np.ndarray]]) -> None:
        """Window, transform and accumulate the segments of ``pieces``, each ``(blocks,
        starts)``: the segments at ``starts`` of those blocks, in order (the carried ones
        first), cut into batches of up to ``segment_batch`` segments across the pieces (a
        streamed chunk's segments that start in the carried samples join the chunk's
        first batch instead of a batch of their own).

        The products of every batch are summed straight into the experiment's sums, which
        are laid out block by block of lines (one contiguous stream per block, in L2 while
        a batch is summed into it): nothing is rearranged per chunk; the estimate reads
        that layout directly (:meth:`estimate_lines`). Each sum gets the segments in the
        same order however they are cut into batches, so the same bits."""
        total = sum(st.size for _, st in pieces)
        with _FEEDS:
            for e in range(self.n_exp):
                for g0 in range(0, total, self._batch):
                    g1 = min(total, g0 + self._batch)
                    batch, off = [], 0
                    for blocks, st in pieces:  # each piece's part of [g0, g1)
                        lo, hi = max(g0, off), min(g1, off + st.size)
                        if hi > lo:
                            part = np.ascontiguousarray(st[lo - off : hi - off], dtype=np.int64)
                            batch.append((blocks, part))
                        off += st.size
                    self._batch_products(batch, e, g1 - g0)
                    self.n_segments += g1 - g0 if e == 0 else 0

    def _batch_products(self, pieces: list[tuple[list[np.ndarray], np.ndarray]], e: int,
                        n_seg: int) -> None:
        """Window, transform and accumulate one batch of experiment ``e``'s segments (the
        ``n_seg`` segments of ``pieces``, each ``(blocks, starts)``, in order). With
        :func:`fft_workers` threads and no other accumulator working, the segments of the
        window step (each thread checking into its own sums, added up after) and the line
        blocks of the products (disjoint parts of the accumulator) are shared among the
        threads: the same operations on each element in the same order, so the same bits
        with any number of threads."""
        threads = self._workers if _KERNEL_THREADS is None else _KERNEL_THREADS
        threads = threads if _FEEDS.active == 1 else 1
        buf = self._buffer(n_seg)
        n_t = min(threads, n_seg)
        cuts = [t * n_seg // n_t for t in range(n_t + 1)]
        checks = np.zeros((n_t - 1, 2, self.n_channels))  # threads 1.. : their sums
        tasks = []
        for t, (k0, k1) in enumerate(zip(cuts[:-1], cuts[1:], strict=True)):
            spread, bad = (self._spread[e], self._bad[e]) if t == 0 else checks[t - 1]
            task, off = [], 0
            for blocks, starts in pieces:  # this thread's segments of each piece
                lo, hi = max(k0, off), min(k1, off + starts.size)
                ch = 0
                for b in blocks:
                    src = b[e]
                    if hi > lo:
                        task.append((self._window_kernel, src, starts[lo - off : hi - off],
                                     self.window, self._tc, self._detrend, buf, ch, int(lo),
                                     self._ref[e], spread, bad))
                    ch += src.shape[1]
                off += starts.size
            tasks.append(task)
        _run(tasks, threads)
        if checks.size:
            self._spread[e] += checks[:, 0].sum(axis=0)
            self._bad[e] += checks[:, 1].sum(axis=0)
        X = self._spectra(n_seg)
        rows, spec = buf.reshape(-1, self.nperseg), X.reshape(-1, self.n_f)
        n_r = min(self._workers, rows.shape[0])  # the FFT's threads (FRFID_FFT_WORKERS)
        cuts = [t * rows.shape[0] // n_r for t in range(n_r + 1)]
        _run([[(_rfft_rows, rows[lo:hi], spec[lo:hi])]
              for lo, hi in zip(cuts[:-1], cuts[1:], strict=True)],
             n_r if _FEEDS.active == 1 else 1)
        Xf = X.view(np.float64)
        edges = [t * self._n_blocks // threads for t in range(threads + 1)]
        xp = self._planes(threads)
        _run([[(self._product_kernel, Xf, xp[t], self._acc[e], self._pa, self._pb, int(lo),
                int(hi))]
              for t, (lo, hi) in enumerate(zip(edges[:-1], edges[1:], strict=True))
              if hi > lo], threads)

    def _planes(self, threads: int) -> np.ndarray:
        """The products kernel's scratch, one (C, PRODUCT_SEGMENTS, 2, block) per thread."""
        if self._xp is None or self._xp.shape[0] < threads:
            self._xp = np.empty((threads, self.n_channels, self._sub, 2, self._block))
        return self._xp

    def upper_sums(self) -> np.ndarray:
        """The unscaled sums ``sum_k X_a X_b^*``, (n_exp, C, C, F) complex (a new array,
        gathered from the block layout): only the wanted pairs' upper triangle ``a <= b`` is
        filled, the rest is zero."""
        if self.n_segments == 0:
            raise ValueError("no complete segment fed")
        sums = np.zeros((self.n_exp, self.n_channels, self.n_channels, self.n_f), complex)
        for e in range(self.n_exp):
            self._flush_kernel(self._acc[e], self._pa, self._pb, sums[e])
        return sums

    def _buffer(self, n_seg: int) -> np.ndarray:
        """The (C, n_seg, M) rfft input buffer, contiguous: one block reused for every
        batch (a fresh one per batch costs its page faults whenever the allocator returns
        it to the system)."""
        size = self.n_channels * self._batch * self.nperseg
        if self._flat is None or self._flat.size != size:
            self._flat = self._spare_block("buffer", size)
        return self._flat[: self.n_channels * n_seg * self.nperseg].reshape(
            self.n_channels, n_seg, self.nperseg)

    def _spectra(self, n_seg: int) -> np.ndarray:
        """The (C, n_seg, F) complex rfft output buffer, contiguous, reused like
        :meth:`_buffer` (numpy's rfft writes into it: no fresh array per batch)."""
        size = 2 * self.n_channels * self._batch * self.n_f
        if self._spec is None or self._spec.size != size:
            self._spec = self._spare_block("spectra", size)
        return self._spec[: 2 * self.n_channels * n_seg * self.n_f].view(np.complex128).reshape(
            self.n_channels, n_seg, self.n_f)

    def _spare_block(self, kind: str, size: int) -> np.ndarray:
        """A flat float64 block of ``size`` for this accumulator: a spare one of ``kind``
        given back by a collected accumulator, else a new one; kept in ``_blocks`` so that
        it is given back in turn."""
        block = _reused(kind, size)
        block = np.empty(size) if block is None else block
        self._blocks[kind] = block
        return block

    def estimate_lines(
        self, n_in: int, order: np.ndarray, first_line: int, n_eff: float
    ) -> tuple[np.ndarray, ...]:
        """Every Welch output per line, straight from the accumulated sums (one compiled
        pass over them, the lines shared among the :func:`fft_workers` threads).

        The channels are (d, n_in inputs, outputs); ``order[j]`` is the experiment exciting
        input j; the lines are those from ``first_line`` with excitation power in every
        experiment. Returns ``(lines, S, PS, coh, H, var, S_inv)`` as
        :func:`frfid.measure.estimate.welch_from_spectra` (same formulas, to rounding) with
        the line indices (L,) instead of the frequencies. Raises
        ``numpy.linalg.LinAlgError`` when S is singular on a line.
        """
        if self.n_segments == 0:
            raise ValueError("no complete segment fed")
        c, n_out = self.n_channels, self.n_channels - 1 - n_in
        pidx = np.full((c, c), -1, dtype=np.int64)
        pidx[self._pa, self._pb] = np.arange(self._pa.size)
        iu, iy = np.arange(1, 1 + n_in), np.arange(1 + n_in, c)
        need = np.concatenate([pidx[0], pidx[np.ix_(iu, iu)][np.triu_indices(n_in)],
                               pidx[np.ix_(iu, iy)].ravel(), pidx[iy, iy]])
        if np.any(need < 0):
            raise ValueError("estimate_lines: the estimator's pairs were not accumulated")
        gdd = self._acc[:, :, pidx[0, 0], 0, :].reshape(self.n_exp, -1)[:, first_line:self.n_f]
        powered = np.all(gdd > 0, axis=0)  # lines with excitation power at all
        lines = first_line + (np.arange(powered.size) if np.all(powered)
                              else np.nonzero(powered)[0])
        n_l = lines.size
        S = np.zeros((n_in, n_in, n_l), complex)
        PS = np.empty((n_out, n_in, n_l), complex)
        H = np.empty((n_out, n_in, n_l), complex)
        Sinv = np.zeros((n_in, n_in, n_l), complex)
        Sinv[np.arange(n_in), np.arange(n_in)] = 1.0  # the identity, solved in place
        coh = np.empty((n_out, n_in, n_l))
        var = np.zeros((n_out, n_in, n_l))
        order = np.ascontiguousarray(order, dtype=np.int64)
        lines = np.ascontiguousarray(lines, dtype=np.int64)
        threads = self._workers if _KERNEL_THREADS is None else _KERNEL_THREADS
        threads = max(1, min(threads if _FEEDS.active == 0 else 1, n_l))
        edges = np.linspace(0, n_l, threads + 1).round().astype(int)
        status = np.zeros(threads, dtype=np.int64)

        def part(t: int, lo: int, hi: int) -> None:
            lu = np.empty((n_in, n_in), complex)
            tmp = np.empty((3, self._block))
            status[t] = self._line_kernel(self._acc, pidx, order, lines, float(n_eff), S, PS,
                                          coh, H, var, Sinv, lu, tmp, lo, hi)

        _run([[(part, t, int(lo), int(hi))]
              for t, (lo, hi) in enumerate(zip(edges[:-1], edges[1:], strict=True))], threads)
        if np.any(status):
            raise np.linalg.LinAlgError("singular input sensitivity S")
        return lines, S, PS, coh, H, var, Sinv

    def density(self, fs_hz: float) -> np.ndarray:
        """One-sided cross-spectral densities ``G[e, a, b, f]`` (scipy's csd of b, a).

        Units channel_a * channel_b / Hz; ``2 / (fs sum w^2 K)`` times the sums, halved at
        DC and (even M) Nyquist; the lower triangle is the conjugate of the upper one.
        """
        if self.n_segments == 0:
            raise ValueError("no complete segment fed")
        scale = np.full(
            self.n_f, 2.0 / (fs_hz * float(np.sum(self.window**2)) * self.n_segments)
        )
        scale[0] /= 2
        if self.nperseg % 2 == 0:
            scale[-1] /= 2
        G = self.upper_sums() * scale  # the fills below touch only entries
        G[:, ~(self.pairs | self.pairs.T)] = np.nan
        iu = np.tril_indices(self.n_channels, -1)
        G[:, iu[0], iu[1]] = np.conj(G[:, iu[1], iu[0]])
        return G
