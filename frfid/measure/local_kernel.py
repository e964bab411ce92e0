"""Compiled LPM line kernel: the local polynomial fits of a block of lines, several
half-widths in one pass (used by :mod:`frfid.measure.local`).

For each experiment e and line k the kernel forms the products that make the LPM normal
equations (``sum |D|^2 r^m``, ``sum D^* r^m``, ``sum D^* Z_c r^s``, ``sum Z_c r^s``,
``sum Z_c^* Z_d`` over the window): the unweighted ones slide from line to line, the
ones weighted by powers of r are summed over ``r = +-1, +-2, ...`` outwards; when ``|r|``
reaches a candidate half-width n its window is complete, and that candidate's small
system is solved (Cholesky, same scaling and pivot rule as the vectorised numpy path
``local._lpm_block``: powers ``(r/n)^s``, D divided by the window's RMS). So the fits of
the nested windows n_1 < n_2 < ... cost one pass over the widest window plus one p x p
solve each; no temporary array per line. Written by hand with numba
(:func:`frfid.jitcache.compiled`): numpy spends most of the time of these tiny per-line
systems in array overhead (``np.linalg.solve`` on stacks costs 10-50 us per 6 x 6 matrix).
``FRFID_NO_NUMBA=1`` runs ``local._lpm_block`` per half-width instead (same numbers to
rounding).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from frfid.jitcache import compiled

__all__ = ["lpm_kernel"]


def _lpm_lines(D, Z, k0, k1, top, ns, R, G, T, Q, S2, PD, AV):  # pragma: no cover
    """LPM fits of lines k0..k1 for every half-width in ns (ascending).

    D (E, K) complex, Z (E, C, K) complex (K = top + 1 lines, DC .. last below Nyquist);
    outputs, candidate-first: G, T, S2 (J, E, C, L), Q (J, C, C, E, L), PD (J, E, L),
    AV (J, L) uint8 (1: the window of that half-width is complete at that line).

    The unweighted window sums (``sum |D|^2``, ``sum D^*``, ``sum D^* Z_c``, ``sum Z_c``,
    ``sum Z_c^* Z_d``) slide from line to line (one line in, one out; summed afresh every
    ``RESYNC`` lines so that rounding cannot accumulate); the sums weighted by ``r^s``,
    s >= 1, are summed over the window at each line, outwards, nested over the
    candidates.
    """
    n_exp, n_ch = Z.shape[0], Z.shape[1]
    m = R + 1
    p = 2 * m
    nm = 2 * R + 1
    n_cand = ns.shape[0]
    n_lines = k1 - k0 + 1
    resync = 256
    m1 = np.zeros((n_cand, nm))  # sum_r r^q, data-free
    for j in range(n_cand):
        for r in range(-ns[j], ns[j] + 1):
            pw = 1.0
            for q in range(nm):
                m1[j, q] += pw
                pw *= r
    s_dd = np.zeros(n_cand)
    s_d = np.zeros(n_cand, np.complex128)
    s_dz = np.zeros((n_cand, n_ch), np.complex128)
    s_z = np.zeros((n_cand, n_ch), np.complex128)
    s_zz = np.zeros((n_cand, n_ch, n_ch), np.complex128)
    valid = np.zeros(n_cand, np.uint8)
    mdd = np.zeros(nm)
    md = np.zeros(nm, np.complex128)
    mdz = np.zeros((n_ch, m), np.complex128)
    mz = np.zeros((n_ch, m), np.complex128)
    inv_pow = np.zeros(nm)
    A = np.zeros((p, p), np.complex128)
    Lc = np.zeros((p, p), np.complex128)
    inv_d = np.zeros(p)
    X = np.zeros((p, n_ch + 1), np.complex128)
    rhs = np.zeros((p, n_ch + 1), np.complex128)
    for e in range(n_exp):
        valid[:] = 0
        for li in range(n_lines):
            k = k0 + li
            mdd[:] = 0.0
            md[:] = 0.0
            mdz[:, :] = 0.0
            mz[:, :] = 0.0
            r_done = 0  # r = 0 adds nothing to the sums weighted by r^s, s >= 1
            for j in range(n_cand):
                n = ns[j]
                if k - n < 1 or k + n > top:
                    for jj in range(j, n_cand):
                        valid[jj] = 0
                    break  # this and every wider window are incomplete here
                if valid[j] == 1 and li % resync != 0:
                    _slide(D, Z, e, k + n, 1.0, j, s_dd, s_d, s_dz, s_z, s_zz)
                    _slide(D, Z, e, k - n - 1, -1.0, j, s_dd, s_d, s_dz, s_z, s_zz)
                else:
                    s_dd[j] = 0.0
                    s_d[j] = 0.0
                    s_dz[j, :] = 0.0
                    s_z[j, :] = 0.0
                    s_zz[j, :, :] = 0.0
                    for i in range(k - n, k + n + 1):
                        _slide(D, Z, e, i, 1.0, j, s_dd, s_d, s_dz, s_z, s_zz)
                    valid[j] = 1
                for r in range(r_done + 1, n + 1):
                    # lines k + r and k - r together: even powers weight their sum, odd
                    # powers their difference
                    dp = D[e, k + r].conjugate()
                    dm = D[e, k - r].conjugate()
                    ap = dp.real * dp.real + dp.imag * dp.imag
                    am = dm.real * dm.real + dm.imag * dm.imag
                    pw = float(r)
                    for q in range(1, nm):
                        if q % 2 == 0:
                            mdd[q] += (ap + am) * pw
                            md[q] += (dp + dm) * pw
                        else:
                            mdd[q] += (ap - am) * pw
                            md[q] += (dp - dm) * pw
                        pw *= r
                    for c in range(n_ch):
                        zp = Z[e, c, k + r]
                        zm = Z[e, c, k - r]
                        dzp = dp * zp
                        dzm = dm * zm
                        pw = float(r)
                        for s in range(1, m):
                            if s % 2 == 0:
                                mdz[c, s] += (dzp + dzm) * pw
                                mz[c, s] += (zp + zm) * pw
                            else:
                                mdz[c, s] += (dzp - dzm) * pw
                                mz[c, s] += (zp - zm) * pw
                            pw *= r
                r_done = n
                mdd[0] = s_dd[j]
                md[0] = s_d[j]
                for c in range(n_ch):
                    mdz[c, 0] = s_dz[j, c]
                    mz[c, 0] = s_z[j, c]
                w = 2 * n + 1
                rms2 = mdd[0] / w
                if rms2 <= 0.0:
                    rms2 = 1.0
                rms = np.sqrt(rms2)
                pw = 1.0
                for q in range(nm):
                    inv_pow[q] = 1.0 / pw
                    pw *= n
                for s in range(m):
                    for t in range(m):
                        sc = inv_pow[s + t]
                        A[s, t] = mdd[s + t] * sc / rms2
                        A[s, m + t] = md[s + t] * sc / rms
                        A[m + s, t] = md[s + t].conjugate() * sc / rms
                        A[m + s, m + t] = m1[j, s + t] * sc
                rhs[:, :] = 0.0
                for c in range(n_ch):
                    for s in range(m):
                        rhs[s, c] = mdz[c, s] * inv_pow[s] / rms
                        rhs[m + s, c] = mz[c, s] * inv_pow[s]
                rhs[0, n_ch] = 1.0
                _chol_solve_small(A, rhs, Lc, inv_d, X)
                dof = w - p
                factor = X[0, n_ch].real / rms2
                for c in range(n_ch):
                    G[j, e, c, li] = X[0, c] / rms
                    T[j, e, c, li] = X[m, c]
                    for c2 in range(c, n_ch):
                        acc = s_zz[j, c, c2]
                        for s in range(p):
                            acc -= rhs[s, c].conjugate() * X[s, c2]
                        sig = acc.conjugate() / dof  # E[V_c V_c2^*]
                        Q[j, c, c2, e, li] = sig * factor
                        Q[j, c2, c, e, li] = sig.conjugate() * factor
                        if c2 == c:
                            S2[j, e, c, li] = max(sig.real, 0.0)
                PD[j, e, li] = mdd[0] / w
                AV[j, li] = 1


def _slide(D, Z, e, i, sign, j, s_dd, s_d, s_dz, s_z, s_zz):  # pragma: no cover
    """Add (sign 1) or remove (-1) line i to candidate j's unweighted window sums."""
    d = D[e, i]
    dc = d.conjugate()
    s_dd[j] += sign * (d.real * d.real + d.imag * d.imag)
    s_d[j] += sign * dc
    n_ch = Z.shape[1]
    for c in range(n_ch):
        z = Z[e, c, i]
        s_dz[j, c] += sign * (dc * z)
        s_z[j, c] += sign * z
        zc = z.conjugate()
        for c2 in range(c, n_ch):
            s_zz[j, c, c2] += sign * (zc * Z[e, c2, i])


def _chol_solve_small(A, B, L, inv_d, X):  # pragma: no cover - both paths
    """X = A^-1 B for one small Hermitian PSD A (p, p), B (p, q); pivots below 1e-12 of
    their diagonal give that unknown 0 (as ``local._chol_solve``)."""
    p = A.shape[0]
    q = B.shape[1]
    for j in range(p):
        s = A[j, j].real
        for k in range(j):
            s -= L[j, k].real ** 2 + L[j, k].imag ** 2
        if s > 1e-12 * abs(A[j, j].real):
            L[j, j] = np.sqrt(s)
            inv_d[j] = 1.0 / np.sqrt(s)
        else:
            L[j, j] = 0.0
            inv_d[j] = 0.0
        for i in range(j + 1, p):
            acc = A[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k].conjugate()
            L[i, j] = acc * inv_d[j]
    for c in range(q):
        for i in range(p):
            acc = B[i, c]
            for k in range(i):
                acc -= L[i, k] * X[k, c]
            X[i, c] = acc * inv_d[i]
        for i in range(p - 1, -1, -1):
            acc = X[i, c]
            for k in range(i + 1, p):
                acc -= L[k, i].conjugate() * X[k, c]
            X[i, c] = acc * inv_d[i]


_JIT: dict[str, Callable] = {}


def lpm_kernel() -> Callable:
    """The compiled :func:`_lpm_lines` (compiled on first use, cached on disk)."""
    if "lpm" not in _JIT:
        _JIT["lpm"] = compiled(_lpm_lines, helpers=("_chol_solve_small", "_slide"),
                               fastmath={"contract"})
    return _JIT["lpm"]


def _select_closed_loop(G, T, Q, S2, PD, AV, ns, sel, kappa2, half, n_in, out0,
                        S, PS, COH, H, VAR, TU, TY, NSEL):  # pragma: no cover
    """Lepski's choice per experiment and line, then the closed-loop FRF of the lines
    ``sel`` of one block (as ``local._select`` then ``local._closed_loop_block``).

    Inputs are :func:`_lpm_lines`' outputs (J candidates, E = n_in experiments, C
    channels, L lines of the block); the outputs S, TU (n_in, n_in, F), PS, COH, H, VAR,
    TY (n_out, n_in, F) and NSEL (E, F) are written at columns ``out0 .. out0 + sel.size
    - 1``. Returns 1 where some S was singular on a kept line (else 0).
    """
    n_cand, n_exp, n_ch, n_lines = G.shape
    n_out = n_ch - n_in
    # the noise variance averaged over the available lines within +-half (this block),
    # summed in the order of local._neighbour_mean's cumulative sums
    var = np.zeros((n_cand, n_exp, n_ch, n_lines))
    csum = np.zeros(n_lines + 1)
    cnum = np.zeros(n_lines + 1)
    for j in range(n_cand):
        for i in range(n_lines):
            cnum[i + 1] = cnum[i] + (1.0 if AV[j, i] else 0.0)
        for e in range(n_exp):
            for c in range(n_ch):
                for i in range(n_lines):
                    csum[i + 1] = csum[i] + S2[j, e, c, i] * (1.0 if AV[j, i] else 0.0)
                for i in range(n_lines):
                    lo = max(i - half, 0)
                    hi = min(i + half + 1, n_lines)
                    mean = (csum[hi] - csum[lo]) / max(cnum[hi] - cnum[lo], 1.0)
                    s2 = S2[j, e, c, i]
                    v = Q[j, c, c, e, i].real
                    var[j, e, c, i] = (v / s2 if s2 > 0 else 0.0) * mean
    chosen = np.zeros(n_exp, np.int64)
    sm = np.zeros((n_in, n_in), np.complex128)
    inv = np.zeros((n_in, n_in), np.complex128)
    h = np.zeros((n_out, n_in), np.complex128)
    quad = np.zeros((n_exp, n_out))
    w = np.zeros(n_ch, np.complex128)
    singular = 0
    for o in range(sel.shape[0]):
        li = sel[o]
        col = out0 + o
        for e in range(n_exp):
            pick = 0
            if n_cand > 1:
                for i in range(1, n_cand):
                    ok = AV[i, li] != 0
                    for j in range(i):
                        if not ok:
                            break
                        for c in range(n_ch):
                            gj = G[j, e, c, li]
                            diff = abs(G[i, e, c, li] - gj) ** 2
                            if not diff <= kappa2 * var[j, e, c, li] + 1e-24 * abs(gj) ** 2:
                                ok = False
                                break
                    if not ok:
                        break
                    pick = i
            chosen[e] = pick
            NSEL[e, col] = ns[pick]
        for a in range(n_in):
            for e in range(n_exp):
                sm[a, e] = G[chosen[e], e, a, li]
        if _invert_small(sm, inv) == 0:
            singular = 1
            continue
        for i in range(n_out):
            for b in range(n_in):
                acc = 0j
                for a in range(n_in):
                    acc += G[chosen[a], a, n_in + i, li] * inv[a, b]
                h[i, b] = acc
        for e in range(n_exp):
            j = chosen[e]
            pd = PD[j, e, li]
            for i in range(n_out):
                w[:] = 0.0
                for a in range(n_in):
                    w[a] = -h[i, a]
                w[n_in + i] = 1.0
                acc = 0.0
                for c in range(n_ch):
                    if w[c] == 0:
                        continue
                    for c2 in range(n_ch):
                        if w[c2] != 0:
                            acc += (w[c] * w[c2].conjugate() * Q[j, c, c2, e, li]).real
                quad[e, i] = max(acc, 0.0)
                g = G[j, e, n_in + i, li]
                explained = (g.real * g.real + g.imag * g.imag) * pd
                tot = explained + S2[j, e, n_in + i, li]
                cval = explained / tot if tot > 0 else 0.0
                if not cval >= 0.0:  # NaN
                    cval = 0.0
                COH[i, e, col] = min(max(cval, 0.0), 1.0)
                PS[i, e, col] = g
                TY[i, e, col] = T[j, e, n_in + i, li]
            for a in range(n_in):
                S[a, e, col] = G[j, e, a, li]
                TU[a, e, col] = T[j, e, a, li]
        for i in range(n_out):
            for b in range(n_in):
                H[i, b, col] = h[i, b]
                acc = 0.0
                for k in range(n_exp):
                    x = inv[k, b]
                    acc += quad[k, i] * (x.real * x.real + x.imag * x.imag)
                VAR[i, b, col] = acc
    return singular


def _invert_small(A, out):  # pragma: no cover - both paths
    """out = A^-1 for one small complex matrix (Gauss-Jordan, partial pivoting, as
    LAPACK's getrf); returns 0 (out undefined) when a pivot is exactly zero."""
    n = A.shape[0]
    M = A.copy()
    for i in range(n):
        for j in range(n):
            out[i, j] = 1.0 if i == j else 0.0
    for c in range(n):
        piv = c
        best = abs(M[c, c].real) + abs(M[c, c].imag)
        for r in range(c + 1, n):
            v = abs(M[r, c].real) + abs(M[r, c].imag)
            if v > best:
                best, piv = v, r
        if best == 0.0:
            return 0
        if piv != c:
            for j in range(n):
                M[c, j], M[piv, j] = M[piv, j], M[c, j]
                out[c, j], out[piv, j] = out[piv, j], out[c, j]
        inv_p = 1.0 / M[c, c]
        for j in range(n):
            M[c, j] *= inv_p
            out[c, j] *= inv_p
        for r in range(n):
            if r != c:
                f = M[r, c]
                if f != 0:
                    for j in range(n):
                        M[r, j] -= f * M[c, j]
                        out[r, j] -= f * out[c, j]
    return 1


def select_kernel() -> Callable:
    """The compiled :func:`_select_closed_loop` (compiled on first use, cached on disk)."""
    if "select" not in _JIT:
        _JIT["select"] = compiled(_select_closed_loop, helpers=("_invert_small",))
    return _JIT["select"]
