"""Linear least-squares starts: Levy's method and Sanathanan-Koerner iterations.

For the structure N(s) / (s^k D(s)) with D(0) = 1 the equation error

    eps_i = N(s_i) - H_i exp(s_i T) s_i^k D(s_i)

is linear in the coefficients of N and D (Levy 1959). Dividing it by
``|s_i^k D_prev(s_i)|`` from the previous iteration makes it approach the output error
``H_i - model_i`` (Sanathanan and Koerner 1963); the first iteration (D_prev = 1) already
divides by ``|s_i|^k``, which for the joint model is the weighted fit of 1/H. The points
``s_i`` should be normalised (``j w / w0``) so the columns are of comparable size.

Written by hand: scipy has no ``invfreqs`` (scipy issue open since 2015) and
python-control's ``fitfrd`` does not exist; ``vectfit``-style packages fit a different,
pole-residue form without fixed integrators.
"""

from __future__ import annotations

import numpy as np

from frfid.fit.models import (
    Coefficients,
    ModelStructure,
    denormalise,
    reflect_unstable,
    to_descending,
)

__all__ = ["levy", "levy_fit", "sanathanan_koerner"]


def levy(
    s: np.ndarray,
    H: np.ndarray,
    weights: np.ndarray,
    structure: ModelStructure,
    delay: float = 0.0,
) -> Coefficients:
    """One weighted Levy solve.

    Parameters
    ----------
    s : ndarray, shape (F,), complex
        Evaluation points j w (any consistent frequency scaling).
    H : ndarray, shape (F,), complex
        Data at those points.
    weights : ndarray, shape (F,)
        Non-negative weight per line applied to the equation error.
    structure : ModelStructure
    delay : float
        A known delay (same time scaling as ``s``), removed from the data first.

    Returns
    -------
    Coefficients
        N (ascending) and D (ascending, D(0) = 1) in the scaling of ``s``.

    Examples
    --------
    >>> s = 1j * np.linspace(0.1, 10, 50)
    >>> H = 2.0 / (s * (0.5 * s + 1))
    >>> c = levy(s, H, np.ones(50), ModelStructure())
    >>> np.round([c.num[0], c.den[1]], 6).tolist()
    [2.0, 0.5]
    """
    m1 = structure.num_order + 1
    n = structure.n_free_den
    k = structure.integrators
    Hk = H * np.exp(s * delay) * s**k
    cols = [s**i for i in range(m1)] + [-Hk * s**j for j in range(1, n + 1)]
    A = np.stack(cols, axis=1) * weights[:, None]
    b = Hk * weights
    A_real = np.concatenate([A.real, A.imag])
    b_real = np.concatenate([b.real, b.imag])
    scale = np.linalg.norm(A_real, axis=0)
    scale[scale == 0] = 1.0
    x, *_ = np.linalg.lstsq(A_real / scale, b_real, rcond=None)
    x = x / scale
    return Coefficients(x[:m1], np.concatenate([[1.0], x[m1:]]), delay)


def sanathanan_koerner(
    s: np.ndarray,
    H: np.ndarray,
    weights: np.ndarray,
    structure: ModelStructure,
    delay: float = 0.0,
    max_iter: int = 30,
    rtol: float = 1e-9,
    reflect: bool = True,
) -> tuple[Coefficients, int]:
    """Sanathanan-Koerner iterations started from the Levy solution.

    Parameters
    ----------
    s, H, weights, structure, delay
        As for :func:`levy`; ``weights`` are the output-error weights.
    max_iter : int
        Maximum number of linear solves.
    rtol : float
        Stop when the denominator coefficients change by less than this (relative).
    reflect : bool
        Reflect right-half-plane poles of the result (default); ``False`` returns the
        unconstrained iterate (used to tell whether the data look unstable).

    Returns
    -------
    coef : Coefficients
        The last iterate with right-half-plane poles of D reflected into the left half
        plane (which leaves the SK weight, and so the iteration, unchanged).
    iterations : int

    Examples
    --------
    >>> s = 1j * np.logspace(-1, 1, 40)
    >>> H = 1.0 / (s**2 + 0.2 * s + 1)
    >>> c, _ = sanathanan_koerner(s, H, np.abs(1 / H), ModelStructure(0, 2, 0))
    >>> np.round(c.den, 6).tolist()
    [1.0, 0.2, 1.0]
    """
    k = structure.integrators
    base = weights / np.abs(s) ** k
    den_prev = np.ones(1)
    coef = levy(s, H, base, structure, delay)
    iterations = 1
    for iterations in range(2, max_iter + 1):  # noqa: B007 (used after the loop)
        den_prev = coef.den
        w = base / np.abs(np.polynomial.polynomial.polyval(s, den_prev))
        coef = levy(s, H, w, structure, delay)
        change = np.linalg.norm(coef.den - den_prev) / max(np.linalg.norm(coef.den), 1e-300)
        if change < rtol:
            break
    if reflect:
        coef.den = reflect_unstable(coef.den)
    return coef, iterations


def levy_fit(
    freq_hz: np.ndarray,
    H: np.ndarray,
    structure: ModelStructure,
    weights: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """A plain (single, unweighted by default) Levy fit: the classical baseline.

    Frequencies are normalised by their geometric mean for conditioning only; no SK
    iterations, no refinement, no stability enforcement.

    Parameters
    ----------
    freq_hz : ndarray, shape (F,)
        Lines in Hz.
    H : ndarray, shape (F,), complex
    structure : ModelStructure
    weights : ndarray, shape (F,), optional
        Equation-error weights (default 1).

    Returns
    -------
    num, den : ndarray
        Descending powers of s (s in rad/s), ``den`` including the integrators.

    Examples
    --------
    >>> f = np.logspace(-1, 1, 30)
    >>> s = 2j * np.pi * f
    >>> num, den = levy_fit(f, 3.0 / (s * (0.1 * s + 1)), ModelStructure())
    >>> np.round(num, 6).tolist(), np.round(den, 6).tolist()
    ([3.0], [0.1, 1.0, 0.0])
    """
    omega = 2 * np.pi * np.asarray(freq_hz, dtype=float)
    w0 = float(np.exp(np.mean(np.log(omega))))
    s = 1j * omega / w0
    w = np.ones_like(omega) if weights is None else np.asarray(weights, dtype=float)
    coef = levy(s, np.asarray(H, dtype=complex), w, structure)
    phys = denormalise(coef, structure.integrators, w0, 1.0)
    return to_descending(phys, structure.integrators)

