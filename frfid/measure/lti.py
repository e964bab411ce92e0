"""The few scipy.signal routines the measure path calls, on numpy and scipy.linalg alone.

``import scipy.signal`` costs 1-3 s on the 2-core development machine (it imports
scipy.stats, scipy.interpolate and scipy.optimize, and its array-API layer parses the
docstrings of ~650 functions at import), a third of a whole ``frfid measure --robot slave``
(issue 15 item 4). The rig needs only a periodic Hann window, a Butterworth design, a
zero-phase filter and the transfer-function/state-space conversions, so this module
implements exactly those, step for step as scipy 1.17 computes them (written by hand for
that reason only: scipy.signal's own functions cannot be imported without the package).
The results are bit-identical to scipy.signal's (``tests/test_lti.py`` checks equality,
not closeness, for the built-in robots and a grid of bands, rates and signals); anything
else (another window name, ``FRFID_NO_NUMBA=1``) is passed on to scipy.signal itself.

- :func:`get_window`: ``scipy.signal.get_window`` (``"hann"`` here, others delegated);
- :func:`tf2ss`, :func:`ss2tf`, :func:`cont2discrete` (``"zoh"`` and ``"bilinear"``);
- :func:`butter_sos`: ``scipy.signal.butter(N, Wn, btype, fs=fs, output="sos")``;
- :func:`sosfiltfilt`: ``scipy.signal.sosfiltfilt(sos, x)`` for 1-D ``x`` (the cascade's
  recursion compiled with numba, in scipy's operation order).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from frfid.jitcache import compiled, numba_enabled

__all__ = ["butter_sos", "cont2discrete", "get_window", "sosfiltfilt", "ss2tf", "tf2ss"]


# --------------------------------------------------------------------------- windows


def get_window(window: Any, n: int) -> np.ndarray:
    """``scipy.signal.get_window(window, n)`` (periodic, for spectral analysis).

    ``"hann"`` is computed here; any other window goes to scipy.signal.

    >>> w = get_window("hann", 8)
    >>> bool(w[0] == 0.0 and abs(w[4] - 1.0) < 1e-15)
    True
    """
    if isinstance(window, str) and window == "hann" and isinstance(n, int | np.integer) and n > 0:
        return _general_cosine(int(n), (0.5, 0.5), sym=False)
    from scipy import signal

    return signal.get_window(window, n)


def _general_cosine(m: int, a: Sequence[float], sym: bool) -> np.ndarray:
    if m <= 1:
        return np.ones(m, dtype=np.float64)
    m, truncate = (m, False) if sym else (m + 1, True)
    fac = np.linspace(-np.pi, np.pi, m, dtype=np.float64)
    w = np.zeros(m, dtype=np.float64)
    for k, ak in enumerate(np.asarray(a, dtype=np.float64)):
        w += ak * np.cos(k * fac)
    return w[:-1] if truncate else w


# ------------------------------------------------------ transfer function <-> state space


def _normalize(num: Any, den: Any) -> tuple[np.ndarray, np.ndarray]:
    """scipy.signal.normalize for a 1-D numerator: leading zeros trimmed, den[0] = 1."""
    den = np.atleast_1d(np.asarray(den))
    num = np.atleast_2d(np.asarray(num))
    if den.ndim != 1 or num.ndim > 2 or num.shape[0] != 1:
        raise ValueError("expected 1-D num and den")
    if np.all(den == 0):
        raise ValueError("denominator must have a nonzero element")
    den = den[np.flatnonzero(den)[0]:]
    num, den = num / den[0], den / den[0]
    lead = 0
    for j in range(num.shape[-1]):
        if np.all(np.abs(num[:, j]) <= 1e-14):
            lead += 1
        else:
            break
    if lead:
        num = num[:, min(lead, num.shape[1] - 1):]
    return num[0, :], den


def tf2ss(num: Any, den: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``scipy.signal.tf2ss(num, den)`` (controllable canonical form), single input/output.

    >>> A, B, C, D = tf2ss([1.0], [1.0, 3.0, 2.0])
    >>> A.tolist(), B.ravel().tolist(), C.tolist(), D.tolist()
    ([[-3.0, -2.0], [1.0, 0.0]], [1.0, 0.0], [[0.0, 1.0]], [[0.0]])
    """
    num, den = _normalize(num, den)
    num = np.asarray([num], num.dtype)
    m, k = num.shape[1], len(den)
    if m > k:
        raise ValueError("Improper transfer function. `num` is longer than `den`.")
    num = np.hstack((np.zeros((num.shape[0], k - m), dtype=num.dtype), num))
    d = np.atleast_2d(num[:, 0])
    if k == 1:
        d = d.reshape(num.shape)
        return np.zeros((1, 1)), np.zeros((1, d.shape[1])), np.zeros((d.shape[0], 1)), d
    a = np.r_[-np.array([den[1:]]), np.eye(k - 2, k - 1)]
    b = np.eye(k - 1, 1)
    c = num[:, 1:] - np.outer(num[:, 0], den[1:])
    return a, b, c, d.reshape((c.shape[0], b.shape[1]))


def ss2tf(a: np.ndarray, b: np.ndarray, c: np.ndarray,
          d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``scipy.signal.ss2tf(A, B, C, D)`` for 2-D arrays with n >= 1 states, input 0."""
    a, b, c, d = (np.atleast_2d(np.asarray(x)) for x in (a, b, c, d))
    b, d = b[:, 0:1], d[:, 0:1]
    den = np.poly(a)
    n = a.shape[0]
    type_test = a[:, 0] + b[:, 0] + c[0, :] + d + 0.0
    num = np.empty((d.shape[0], n + 1), type_test.dtype)
    for k in range(d.shape[0]):
        num[k] = np.poly(a - np.dot(b, np.atleast_2d(c[k, :]))) + (d[k] - 1) * den
    return num, den


def cont2discrete(system: tuple, dt: float, method: str = "zoh") -> tuple:
    """``scipy.signal.cont2discrete(system, dt, method)`` for ``"zoh"`` and ``"bilinear"``.

    ``system`` is ``(num, den)`` (returns ``(num_d, den_d, dt)``) or ``(A, B, C, D)``
    (returns ``(Ad, Bd, Cd, Dd, dt)``).
    """
    if len(system) == 2:
        sysd = cont2discrete(tf2ss(system[0], system[1]), dt, method)
        return (*ss2tf(*sysd[:4]), dt)
    if len(system) != 4:
        raise ValueError("expected (num, den) or (A, B, C, D)")
    from scipy import linalg

    a, b, c, d = system
    if method == "bilinear":
        alpha = 0.5
        ima = np.eye(a.shape[0]) - alpha * dt * a
        ad = linalg.solve(ima, np.eye(a.shape[0]) + (1.0 - alpha) * dt * a)
        bd = linalg.solve(ima, dt * b)
        cd = linalg.solve(ima.transpose(), c.transpose()).transpose()
        return ad, bd, cd, d + alpha * np.dot(c, bd), dt
    if method != "zoh":
        raise ValueError(f"method {method!r}: expected 'zoh' or 'bilinear'")
    em = np.vstack((np.hstack((a, b)),
                    np.hstack((np.zeros((b.shape[1], a.shape[0])),
                               np.zeros((b.shape[1], b.shape[1]))))))
    ms = linalg.expm(dt * em)[:a.shape[0], :]
    return ms[:, 0:a.shape[1]], ms[:, a.shape[1]:], c, d, dt


# ----------------------------------------------------------------- Butterworth design


def butter_sos(order: int, wn: float | Sequence[float], btype: str, fs: float) -> np.ndarray:
    """``scipy.signal.butter(order, wn, btype, fs=fs, output="sos")``, digital.

    ``btype`` is ``"lowpass"``, ``"highpass"`` or ``"bandpass"``; ``wn`` in Hz.

    >>> sos = butter_sos(2, 100.0, "lowpass", 1000.0)
    >>> sos.shape, bool(abs(sos[0, 3] - 1.0) < 1e-15)
    ((1, 6), True)
    """
    wn = np.asarray(wn, dtype=np.float64) / (fs / 2)
    if np.any(wn <= 0) or np.any(wn >= 1):
        raise ValueError(f"critical frequencies must be 0 < Wn < fs/2 (fs={fs})")
    m = np.arange(-order + 1, order, 2, dtype=np.float64)
    z, p, k = np.asarray([], dtype=np.float64), -np.exp(1j * np.pi * m / (2 * order)), 1.0
    warped = 2 * 2.0 * np.tan(np.pi * wn / 2.0)
    if btype == "lowpass":
        z, p, k = _lp2lp_zpk(z, p, k, float(warped))
    elif btype == "highpass":
        z, p, k = _lp2hp_zpk(z, p, k, float(warped))
    elif btype == "bandpass":
        z, p, k = _lp2bp_zpk(z, p, k, float(np.sqrt(warped[0] * warped[1])),
                        float(warped[1] - warped[0]))
    else:
        raise ValueError(f"btype {btype!r}: expected lowpass, highpass or bandpass")
    fs2 = 2.0 * 2.0
    degree = p.shape[0] - z.shape[0]
    z_z = np.concatenate(((fs2 + z) / (fs2 - z), -np.ones(degree)))
    p_z = (fs2 + p) / (fs2 - p)
    k_z = k * np.real(np.prod(fs2 - z) / np.prod(fs2 - p))
    return _zpk2sos(z_z, p_z, k_z)


def _lp2lp_zpk(z: np.ndarray, p: np.ndarray, k: float, wo: float) -> tuple:
    """scipy.signal.lp2lp_zpk."""
    return wo * z, wo * p, k * wo ** (p.shape[0] - z.shape[0])


def _lp2hp_zpk(z: np.ndarray, p: np.ndarray, k: float, wo: float) -> tuple:
    """scipy.signal.lp2hp_zpk."""
    degree = p.shape[0] - z.shape[0]
    return (np.concatenate((wo / z, np.zeros(degree))), wo / p,
            k * np.real(np.prod(-z) / np.prod(-p)))


def _lp2bp_zpk(z: np.ndarray, p: np.ndarray, k: float, wo: float, bw: float) -> tuple:
    """scipy.signal.lp2bp_zpk."""
    degree = p.shape[0] - z.shape[0]
    z_lp = (z * bw / 2).astype(np.complex128)
    p_lp = (p * bw / 2).astype(np.complex128)
    z_bp = np.concatenate((z_lp + np.sqrt(z_lp**2 - wo**2), z_lp - np.sqrt(z_lp**2 - wo**2)))
    p_bp = np.concatenate((p_lp + np.sqrt(p_lp**2 - wo**2), p_lp - np.sqrt(p_lp**2 - wo**2)))
    return np.concatenate((z_bp, np.zeros(degree))), p_bp, k * bw**degree


def _cplxreal(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """scipy.signal's _cplxreal: complex pairs (positive imaginary part) and reals."""
    z = np.atleast_1d(z)
    if z.size == 0:
        return z, z
    tol = 100 * np.finfo((1.0 * z).dtype).eps
    z = z[np.lexsort((abs(z.imag), z.real))]
    real = abs(z.imag) <= tol * abs(z)
    zr = z[real].real
    if len(zr) == len(z):
        return np.array([]), zr
    z = z[~real]
    zp, zn = z[z.imag > 0], z[z.imag < 0]
    if len(zp) != len(zn):
        raise ValueError("Array contains complex value with no matching conjugate.")
    same = np.diff(zp.real) <= tol * abs(zp[:-1])
    diffs = np.diff(np.concatenate(([0], same, [0])))
    for start, stop in zip(np.nonzero(diffs > 0)[0], np.nonzero(diffs < 0)[0] + 1, strict=True):
        for chunk in (zp[start:stop], zn[start:stop]):
            chunk[...] = chunk[np.lexsort([abs(chunk.imag)])]
    if any(abs(zp - zn.conj()) > tol * abs(zn)):
        raise ValueError("Array contains complex value with no matching conjugate.")
    return (zp + zn.conj()) / 2, zr


def _poly(zeros: Any) -> np.ndarray:
    """scipy.signal's polynomial from its roots (real when they come in conjugate pairs)."""
    zeros = np.atleast_1d(np.asarray(zeros))
    if zeros.shape[0] == 0:
        return np.asarray(1.0, dtype=np.real(zeros).dtype)
    a = np.ones((1,), dtype=zeros.dtype)
    one = np.ones_like(zeros[0])
    for zero in zeros:
        a = np.convolve(a, np.stack((one, -zero)), mode="full")
    if np.iscomplexobj(a):
        roots = np.asarray(zeros, dtype=np.complex128)
        if np.all(np.sort(np.imag(roots)) == np.sort(np.imag(np.conj(roots)))):
            a = np.asarray(np.real(a)).copy()
    return a


def _section(z: list, p: list) -> np.ndarray:
    """One second-order section from its zeros and poles (gain 1), as scipy builds it."""
    sos = np.zeros(6)
    zz, pp = np.asarray(z), np.asarray(p)
    k = np.asarray(1, dtype=np.result_type(np.real(zz), np.real(pp), 1))
    if np.issubdtype(k.dtype, np.integer):
        k = k.astype(np.float64)
    b = np.atleast_1d(np.multiply(np.atleast_1d(k), _poly(zz)))
    a = np.atleast_1d(_poly(pp))
    sos[3 - len(b):3] = b
    sos[6 - len(a):6] = a
    return sos


def _nearest(fro: np.ndarray, to: complex, which: str) -> int:
    order = np.argsort(np.abs(fro - to))
    if which == "any":
        return int(order[0])
    mask = np.isreal(fro[order])
    if which == "complex":
        mask = ~mask
    return int(order[np.nonzero(mask)[0][0]])


def _zpk2sos(z: np.ndarray, p: np.ndarray, k: float) -> np.ndarray:
    """scipy.signal.zpk2sos with its digital default, ``pairing="nearest"``."""
    p = np.concatenate((p, np.zeros(max(len(z) - len(p), 0))))
    z = np.concatenate((z, np.zeros(max(len(p) - len(z), 0))))
    n_sections = (max(len(p), len(z)) + 1) // 2
    if len(p) % 2 == 1:
        p, z = np.concatenate((p, [0.0])), np.concatenate((z, [0.0]))
    z, p = np.concatenate(_cplxreal(z)), np.concatenate(_cplxreal(p))
    k = np.asarray(k).real

    def worst(q: np.ndarray) -> int:
        return int(np.argmin(np.abs(1 - np.abs(q))))

    sos = np.zeros((n_sections, 6))
    for si in range(n_sections - 1, -1, -1):
        i = worst(p)
        p1, p = p[i], np.delete(p, i)
        if np.isreal(p1) and np.isreal(p).sum() == 0:
            i = _nearest(z, p1, "real")
            z1, z = z[i], np.delete(z, i)
            sos[si] = _section([z1, 0], [p1, 0])
        elif (len(p) + 1 == len(z) and not np.isreal(p1) and np.isreal(p).sum() == 1
              and np.isreal(z).sum() == 1):
            i = _nearest(z, p1, "complex")
            z1, z = z[i], np.delete(z, i)
            sos[si] = _section([z1, z1.conj()], [p1, p1.conj()])
        else:
            if np.isreal(p1):
                reals = np.flatnonzero(np.isreal(p))
                i = reals[worst(p[reals])]
                p2, p = p[i], np.delete(p, i)
            else:
                p2 = p1.conj()
            if len(z) > 0:
                i = _nearest(z, p1, "any")
                z1, z = z[i], np.delete(z, i)
                if not np.isreal(z1):
                    sos[si] = _section([z1, z1.conj()], [p1, p2])
                elif len(z) > 0:
                    i = _nearest(z, p1, "real")
                    z2, z = z[i], np.delete(z, i)
                    sos[si] = _section([z1, z2], [p1, p2])
                else:
                    sos[si] = _section([z1], [p1, p2])
            else:
                sos[si] = _section([], [p1, p2])
    sos[0][:3] *= k
    return sos


# ------------------------------------------------------------------ zero-phase filter


def _sosfilt_zi(sos: np.ndarray) -> np.ndarray:
    """scipy.signal.sosfilt_zi: the cascade's steady state for a unit step input."""
    from scipy import linalg

    zi = np.empty((sos.shape[0], 2), dtype=sos.dtype)
    scale = 1.0
    for s in range(sos.shape[0]):
        b, a = sos[s, :3], sos[s, 3:]
        # scipy.signal.lfilter_zi of (b, a), a[0] == 1 and both of length 3
        if a[0] != 1.0:
            b, a = b / a[0], a / a[0]
        iminus_a = np.eye(2) - linalg.companion(a).T
        zi[s, ...] = scale * np.linalg.solve(iminus_a, b[1:] - a[1:] * b[0])
        scale *= np.sum(b) / np.sum(a)
    return zi


def _sosfilt(sos: np.ndarray, x: np.ndarray, zi: np.ndarray) -> None:
    """The cascade's recursion in place on ``x`` (n,) with state ``zi`` (sections, 2), in
    the operation order of scipy.signal's compiled ``_sosfilt`` (so bit-identical)."""
    for n in range(x.shape[0]):
        x_cur = x[n]
        for s in range(sos.shape[0]):
            x_new = sos[s, 0] * x_cur + zi[s, 0]
            zi[s, 0] = sos[s, 1] * x_cur - sos[s, 4] * x_new + zi[s, 1]
            zi[s, 1] = sos[s, 2] * x_cur - sos[s, 5] * x_new
            x_cur = x_new
        x[n] = x_cur


def sosfiltfilt(sos: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``scipy.signal.sosfiltfilt(sos, x)`` for a 1-D float64 ``x`` (odd padding).

    With ``FRFID_NO_NUMBA=1`` scipy.signal's own function is called (same numbers).
    """
    sos = np.asarray(sos, dtype=np.float64)
    x = np.asarray(x)
    if not numba_enabled() or x.ndim != 1 or x.dtype != np.float64:
        from scipy import signal

        return signal.sosfiltfilt(sos, x)
    if sos.ndim != 2 or sos.shape[1] != 6 or not np.all(sos[:, 3] == 1):
        raise ValueError("sos: expected shape (n_sections, 6) with a0 == 1")
    ntaps = 2 * sos.shape[0] + 1 - min((sos[:, 2] == 0).sum(), (sos[:, 5] == 0).sum())
    edge = int(ntaps) * 3
    if x.shape[0] <= edge:
        raise ValueError(f"The length of the input vector x must be greater than padlen, "
                         f"which is {edge}.")
    ext = np.concatenate((2 * x[0:1] - x[edge:0:-1], x, 2 * x[-1:] - x[-2:-(edge + 2):-1]))
    zi = _sosfilt_zi(sos)
    kernel = compiled(_sosfilt, _nrt=False)  # allocates nothing: no numba runtime needed
    y = np.array(ext, np.float64, order="C")
    kernel(sos, y, np.ascontiguousarray(zi * y[0]))
    y = np.array(y[::-1], np.float64, order="C")
    kernel(sos, y, np.ascontiguousarray(zi * y[0]))
    return y[::-1][edge:-edge]
