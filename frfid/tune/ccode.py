"""C99 code for the discrete controllers, and the Python reference of its step.

:func:`c_sources` writes a header and a source file: one constant coefficient struct per
joint and ``frfid_ctrl_init`` / ``frfid_ctrl_reset`` / ``frfid_ctrl_step`` running the
second-order sections in direct form II transposed (the form ``scipy.signal.sosfilt``
uses), with the output clamped to the actuator limit and conditional-integration
anti-wind-up. No allocation, no libm, no other header than ``<stddef.h>``.

The step (per sample x, sections i = 0..n-1 with states z1[i], z2[i]), exactly:

1. ``w = x``; for each section: ``y = b0 w + z1``, ``n1 = b1 w - a1 y + z2``,
   ``n2 = b2 w - a2 y``, ``w = y``; ``v = w`` is the unclamped output. The integrating
   section k (below) runs the same recursion, ``n1 = z1 + (b0 + b1) w`` since a1 = -1,
   with the sum compensated (Kahan; coefficient ``bi = b0 + b1``, compensation state
   ``e``): ``t = bi w - e``, ``n1 = z1 + t``, ``e' = (n1 - z1) - t``, ``n2 = 0``. In
   float32 a plain accumulator drifts by ~sqrt(N) eps relative over N samples (1.1e-5
   after 1e5 samples of noise); compensated, it stays at a few eps. (So never compile
   with ``-ffast-math``/``-Ofast``, which may remove the compensation.)
2. ``u = min(max(v, u_min), u_max)``.
3. Anti-wind-up (conditional integration): let ``k`` be the integrating section (the one
   with its pole at z = 1: ``a1 == -1, a2 == 0``; ``-1`` if none) and ``d = n1[k] -
   z1[k]`` the change its update would make to its integral state. If ``v > u_max`` and
   ``aw_sign * d > 0``, or ``v < u_min`` and ``aw_sign * d < 0``, section k keeps its
   old states (``n1[k] = z1[k]``, ``e' = e``): the integral does not grow further
   into the saturation, and resumes as soon as the output leaves it or the error turns.
   ``aw_sign`` is the sign of the DC gain of the sections after k (how the integral
   state moves the output; +1 when there are none).
4. ``z1 = n1``, ``z2 = n2``, ``e = e'``; return ``u``.

With the clamp never reached the output equals ``scipy.signal.sosfilt`` on the sections
:func:`effective_sos` gives (the coefficients as the code holds them) to rounding.
:func:`step_reference` is the same law in Python, the reference the tests compare the
compiled code with.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = [
    "CController",
    "antiwindup_sign",
    "c_sources",
    "effective_sos",
    "integrator_section",
    "step_reference",
]


@dataclass(frozen=True)
class CController:
    """What the C code needs for one joint.

    Attributes
    ----------
    name : str
        C identifier suffix, e.g. ``"joint1"``.
    sos : ndarray, shape (n, 6)
        Rows ``[b0, b1, b2, 1, a1, a2]``.
    u_limit : float
        Output clamp |u| <= u_limit (N m); ``inf`` for none.
    rate_hz : float
    comment : str
        One line for the struct's comment (method, prewarp, where the limit comes from).
    """

    name: str
    sos: np.ndarray
    u_limit: float
    rate_hz: float
    comment: str = ""


def integrator_section(sos: np.ndarray) -> int:
    """Index of the first section with its pole at z = 1 (a1 == -1, a2 == 0), else -1."""
    for i, row in enumerate(np.atleast_2d(sos)):
        if row[4] == -1.0 and row[5] == 0.0:
            return i
    return -1


def antiwindup_sign(sos: np.ndarray, k: int) -> float:
    """Sign of the DC gain of the sections after ``k`` (+1 if none or not finite)."""
    g = 1.0
    for row in np.atleast_2d(sos)[k + 1:]:
        den = row[3] + row[4] + row[5]
        num = row[0] + row[1] + row[2]
        if den != 0 and num != 0:
            g *= np.sign(num / den)
    return 1.0 if g >= 0 else -1.0


def _coeff_table(sos: np.ndarray, float32: bool) -> tuple[np.ndarray, float]:
    """Rows (b0, b1, b2, a1, a2) as the code stores them, and bi = b0 + b1 of section k."""
    sos = np.atleast_2d(np.asarray(sos, dtype=float))
    rows = sos[:, [0, 1, 2, 4, 5]] / sos[:, 3:4]
    k = integrator_section(sos)
    bi = float(rows[k, 0] + rows[k, 1]) if k >= 0 else 0.0
    if float32:
        rows = rows.astype(np.float32).astype(float)
        bi = float(np.float32(bi))
    return rows, bi


def effective_sos(sos: np.ndarray, float32: bool = False) -> np.ndarray:
    """The sections the generated code realises exactly (float32: its rounded coefficients).

    The integrating section's b1 is ``bi - b0`` with the stored ``bi`` and ``b0``.
    """
    rows, bi = _coeff_table(sos, float32)
    k = integrator_section(sos)
    if k >= 0:
        rows[k, 1] = bi - rows[k, 0]
    return np.ascontiguousarray(np.column_stack([rows[:, :3], np.ones(rows.shape[0]), rows[:, 3:]]))


def step_reference(
    sos: np.ndarray, x: np.ndarray, u_limit: float = np.inf, dtype: type = np.float64
) -> np.ndarray:
    """The C step law (module docstring) in Python: outputs u for inputs x.

    Parameters
    ----------
    sos : array_like, shape (n, 6)
    x : array_like, shape (N,)
    u_limit : float
        Clamp |u| <= u_limit; ``inf`` for none.
    dtype : numpy float type
        Arithmetic precision (np.float64 or np.float32).

    Returns
    -------
    ndarray, shape (N,)

    Examples
    --------
    >>> import scipy.signal
    >>> sos = np.array([[0.5, 0.5, 0.0, 1.0, -1.0, 0.0]])   # an integrator
    >>> x = np.ones(5)
    >>> step_reference(sos, x).tolist() == scipy.signal.sosfilt(sos, x).tolist()
    True
    >>> step_reference(sos, x, u_limit=1.2).tolist()
    [0.5, 1.2, 1.2, 1.2, 1.2]
    """
    sos = np.atleast_2d(np.asarray(sos, dtype=float))
    rows, bi_ = _coeff_table(sos, dtype == np.float32)
    rows = rows.astype(dtype)
    b0, b1, b2, a1, a2 = (rows[:, j] for j in range(5))
    bi = dtype(bi_)
    n = sos.shape[0]
    k = integrator_section(sos)
    s = dtype(antiwindup_sign(sos, k))
    hi, lo = dtype(u_limit), dtype(-u_limit)
    z1 = np.zeros(n, dtype)
    z2 = np.zeros(n, dtype)
    e = dtype(0)
    out = np.empty(len(x), dtype)
    xs = np.asarray(x).astype(dtype)
    for t in range(len(xs)):
        w = xs[t]
        n1 = np.empty(n, dtype)
        n2 = np.empty(n, dtype)
        ne = e
        for i in range(n):
            y = b0[i] * w + z1[i]
            if i == k:
                tt = bi * w - e
                n1[i] = z1[i] + tt
                ne = (n1[i] - z1[i]) - tt
                n2[i] = dtype(0)
            else:
                n1[i] = b1[i] * w - a1[i] * y + z2[i]
                n2[i] = b2[i] * w - a2[i] * y
            w = y
        v = w
        u = min(max(v, lo), hi)
        if k >= 0:
            d = n1[k] - z1[k]
            if (v > hi and s * d > 0) or (v < lo and s * d < 0):
                n1[k], n2[k], ne = z1[k], z2[k], e
        z1, z2, e = n1, n2, ne
        out[t] = u
    return out


def _num(v: float, float32: bool) -> str:
    """A C literal that round-trips exactly (9 digits for float, 17 for double)."""
    text = f"{float(np.float32(v)):.9g}" if float32 else f"{float(v):.17g}"
    if not any(c in text for c in ".eE"):
        text += ".0"
    return text + ("f" if float32 else "")


def _limit(v: float, float32: bool) -> str:
    if not np.isfinite(v):
        return "FRFID_CTRL_NO_LIMIT"
    return _num(v, float32)


def c_sources(
    controllers: Sequence[CController], float32: bool = False, header_name: str = "frfid_ctrl.h"
) -> tuple[str, str]:
    """The header and the source file (C99) for these controllers.

    Returns
    -------
    header, source : str
    """
    nmax = max(c.sos.shape[0] for c in controllers)
    real = "float" if float32 else "double"
    big = "3.0e38f" if float32 else "1.0e308"
    guard = "FRFID_CTRL_H"
    h = [
        "/* frfid controllers: cascaded second-order sections, direct form II transposed.",
        " * Generated by frfid export; C99, no allocation, no libm. See docs/EXPORT.md. */",
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
        f"typedef {real} frfid_real;",
        f"#define FRFID_CTRL_MAX_SECTIONS {nmax}",
        f"#define FRFID_CTRL_N_JOINTS {len(controllers)}",
        f"#define FRFID_CTRL_NO_LIMIT {big}",
        "",
        "/* One section: y = (b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2) w",
        " * (a0 = 1; a1, a2 with scipy's sign, CMSIS-DSP stores -a1, -a2). */",
        "typedef struct { frfid_real b0, b1, b2, a1, a2; } frfid_biquad;",
        "",
        "typedef struct {",
        "    const char *name;",
        "    frfid_real rate_hz;          /* sample rate the coefficients are for, Hz */",
        "    int n_sections;",
        "    frfid_biquad s[FRFID_CTRL_MAX_SECTIONS];",
        "    frfid_real u_min, u_max;     /* output clamp, N m */",
        "    int integrator;              /* section with its pole at z = 1, -1 none */",
        "    frfid_real bi;               /* b0 + b1 of that section (compensated sum) */",
        "    frfid_real aw_sign;          /* sign of the DC gain after it (anti-wind-up) */",
        "} frfid_ctrl_coeffs;",
        "",
        "typedef struct {",
        "    const frfid_ctrl_coeffs *c;",
        "    frfid_real z1[FRFID_CTRL_MAX_SECTIONS], z2[FRFID_CTRL_MAX_SECTIONS];",
        "    frfid_real e;                /* compensation of the integrator's sum */",
        "} frfid_ctrl;",
        "",
    ]
    for c in controllers:
        h.append(f"extern const frfid_ctrl_coeffs frfid_ctrl_{c.name};")
    h += [
        "extern const frfid_ctrl_coeffs *const frfid_ctrl_joints[FRFID_CTRL_N_JOINTS];",
        "",
        "/* Bind a state to its coefficients and zero it. */",
        "void frfid_ctrl_init(frfid_ctrl *st, const frfid_ctrl_coeffs *c);",
        "/* Zero the state (the controller at rest). */",
        "void frfid_ctrl_reset(frfid_ctrl *st);",
        "/* One sample: error x (rad) in, clamped command u (N m) out. */",
        "frfid_real frfid_ctrl_step(frfid_ctrl *st, frfid_real x);",
        "",
        f"#endif /* {guard} */",
        "",
    ]
    s = [
        "/* frfid controllers (generated by frfid export; see docs/EXPORT.md). */",
        f'#include "{header_name}"',
        "",
    ]
    for c in controllers:
        k = integrator_section(c.sos)
        sign = antiwindup_sign(c.sos, k)
        rows, bi = _coeff_table(c.sos, float32)
        s.append(f"/* {c.name}: {c.comment} */")
        s.append(f"const frfid_ctrl_coeffs frfid_ctrl_{c.name} = {{")
        s.append(f'    "{c.name}", {_num(c.rate_hz, float32)}, {c.sos.shape[0]},')
        s.append("    {")
        for row in rows:
            vals = ", ".join(_num(v, float32) for v in row)
            s.append(f"        {{{vals}}},")
        s.append("    },")
        lim = _limit(c.u_limit, float32)
        s.append(f"    -{lim}, {lim}, {k}, {_num(bi, float32)}, {_num(sign, float32)}")
        s.append("};")
        s.append("")
    s.append("const frfid_ctrl_coeffs *const frfid_ctrl_joints[FRFID_CTRL_N_JOINTS] = {")
    s.append("    " + ", ".join(f"&frfid_ctrl_{c.name}" for c in controllers))
    s.append("};")
    s += [
        "",
        "void frfid_ctrl_reset(frfid_ctrl *st)",
        "{",
        "    int i;",
        "    for (i = 0; i < FRFID_CTRL_MAX_SECTIONS; ++i) {",
        "        st->z1[i] = 0;",
        "        st->z2[i] = 0;",
        "    }",
        "    st->e = 0;",
        "}",
        "",
        "void frfid_ctrl_init(frfid_ctrl *st, const frfid_ctrl_coeffs *c)",
        "{",
        "    st->c = c;",
        "    frfid_ctrl_reset(st);",
        "}",
        "",
        "frfid_real frfid_ctrl_step(frfid_ctrl *st, frfid_real x)",
        "{",
        "    const frfid_ctrl_coeffs *c = st->c;",
        "    frfid_real n1[FRFID_CTRL_MAX_SECTIONS], n2[FRFID_CTRL_MAX_SECTIONS];",
        "    frfid_real w = x, v, u, ne = st->e;",
        "    int i;",
        "    for (i = 0; i < c->n_sections; ++i) {",
        "        const frfid_biquad *q = &c->s[i];",
        "        frfid_real y = q->b0 * w + st->z1[i];",
        "        if (i == c->integrator) {",
        "            /* z1 + (b0 + b1) w, compensated (Kahan) */",
        "            frfid_real t = c->bi * w - st->e;",
        "            n1[i] = st->z1[i] + t;",
        "            ne = (n1[i] - st->z1[i]) - t;",
        "            n2[i] = 0;",
        "        } else {",
        "            n1[i] = q->b1 * w - q->a1 * y + st->z2[i];",
        "            n2[i] = q->b2 * w - q->a2 * y;",
        "        }",
        "        w = y;",
        "    }",
        "    v = w;",
        "    u = v < c->u_min ? c->u_min : (v > c->u_max ? c->u_max : v);",
        "    if (c->integrator >= 0) {",
        "        /* conditional integration: no further wind-up into the clamp */",
        "        int k = c->integrator;",
        "        frfid_real d = n1[k] - st->z1[k];",
        "        if ((v > c->u_max && c->aw_sign * d > 0)",
        "            || (v < c->u_min && c->aw_sign * d < 0)) {",
        "            n1[k] = st->z1[k];",
        "            n2[k] = st->z2[k];",
        "            ne = st->e;",
        "        }",
        "    }",
        "    for (i = 0; i < c->n_sections; ++i) {",
        "        st->z1[i] = n1[i];",
        "        st->z2[i] = n2[i];",
        "    }",
        "    st->e = ne;",
        "    return u;",
        "}",
        "",
    ]
    return "\n".join(h), "\n".join(s)
