"""Z-width: the virtual walls (K, B) a sampled haptic device renders stably.

A joint of a robot renders a virtual wall at the control rate 1/T: at t_k it reads its
encoder angle q_k (true angle quantised to the encoder step), and applies, held over
[t_k, t_k+1) (zero-order hold), the torque

    tau_k = -(K q_k + B (q_k - q_{k-1}) / T)        (backward-difference velocity)

saturated at the actuator limit; the wall is at q = 0 and rendered bilaterally (a virtual
spring-damper about the wall position: the linear system Colgate & Schenkel analysed). The
joint is the robot file's true torque-to-angle model (second-order part K_j/(s(tau s+1))
and flexible mode, physical inertia J = tau/K_j and damping b = 1/K_j) with its Coulomb
friction ``coulomb tanh(qdot / v_f)``; the other joints are not involved (one joint, one
wall; the input coupling's diagonal is 1).

Stability is decided by simulation: released at rest from a penetration q0, the wall is
stable when the oscillation decays: the run is cut into 8 windows and the slope of the
log peak-to-peak range of q over windows 2..8 (the growth rate) is negative, or the joint
has come to rest (last range within 10 encoder counts: held by friction, or a
few-count quantisation cycle); a run that diverges or saturates the actuator in its last
window is unstable. The boundary K_max(B) is
found by geometric bisection in K for every B of a grid. It is drawn against Colgate &
Schenkel's passivity bound (1997): the sampled wall is passive if b > K T / 2 + |B|, i.e.
K < K_passive(B) = 2 (b - |B|) / T; passivity is sufficient for stability, so the
simulated boundary should lie at or above that line.

For a pure mass (no friction, no flexible mode, no quantisation) the closed loop is
linear and time-invariant at the samples; :func:`discrete_boundary` gives its exact
boundary from the eigenvalues of the sampled loop (an independent check of the
simulation).

The simulation is hand-written: the linear part of the joint is advanced with its exact
zero-order-hold discretisation (scipy ``expm``) over substeps of <= ``max_substep_s``,
and the friction torque is evaluated at the start of each substep and held across it
(its time constant J v_f / coulomb is >= 2.5 ms for the master, 5x the default 0.5 ms
substep). The sample loop is one numba-compiled function over all (K, B) pairs of a
bisection step.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg
import scipy.optimize

from frfid.errors import FrfidError
from frfid.jitcache import maybe_jit
from frfid.robots import Robot
from frfid.simulate.plant import joint_state_space, rest_state

__all__ = [
    "WallJoint",
    "ZWidthResult",
    "ZWidthSettings",
    "discrete_boundary",
    "passivity_stiffness",
    "wall_joint",
    "wall_stable",
    "zwidth",
    "zwidth_brackets",
    "zwidth_figure",
    "zwidth_result",
]


@dataclass(frozen=True)
class WallJoint:
    """One joint as a haptic device.

    Attributes
    ----------
    name : str
    num, den : ndarray
        Torque (N m) to angle (rad) transfer function, descending powers of s.
    inertia : float
        J, kg m^2 (the rigid part: tau / K_j).
    damping : float
        Physical viscous damping b, N m s/rad (1 / K_j).
    coulomb_nm : float
        Coulomb friction torque, N m (0: none).
    friction_velocity_rad_s : float
        v_f of tanh(qdot / v_f), rad/s.
    quantum_rad : float
        Encoder step, rad (0: none).
    saturation_nm : float
        Actuator limit, N m (inf: none).
    """

    name: str
    num: np.ndarray
    den: np.ndarray
    inertia: float
    damping: float
    coulomb_nm: float = 0.0
    friction_velocity_rad_s: float = 1e-3
    quantum_rad: float = 0.0
    saturation_nm: float = math.inf


@dataclass(frozen=True)
class ZWidthSettings:
    """How the boundary is searched (see ``data/analyze/default.toml``, table ``[zwidth]``).

    Attributes
    ----------
    rate_hz : float
        Control (rendering) rate 1/T, Hz.
    damping_grid : tuple of float
        Virtual damping values B, N m s/rad.
    k_min, k_max : float
        Stiffness search range, N m/rad (k_min must be stable for some B).
    rel_tol : float
        Bisection stops when k_hi / k_lo - 1 < rel_tol.
    duration_s : float
        Length of each stability run, s.
    initial_penetration_rad : float
        q0, rad.
    max_substep_s : float
        Longest plant substep, s.
    """

    rate_hz: float = 1000.0
    damping_grid: tuple[float, ...] = (0.0, 0.02, 0.05, 0.08)
    k_min: float = 1.0
    k_max: float = 1e5
    rel_tol: float = 2e-3
    duration_s: float = 1.0
    initial_penetration_rad: float = 0.01
    max_substep_s: float = 5e-4


@dataclass
class ZWidthResult:
    """The stable-wall boundary of one joint at one rate.

    Attributes
    ----------
    joint : str
    rate_hz : float
    damping : ndarray, shape (nb,)
        B grid, N m s/rad.
    k_boundary : ndarray, shape (nb,)
        Largest stable K per B, N m/rad (the bisection's stable end); NaN where even
        ``k_min`` is unstable; ``k_max`` where all of the range was stable
        (``censored`` True).
    k_unstable : ndarray, shape (nb,)
        The bisection's unstable end, N m/rad.
    censored : ndarray of bool, shape (nb,)
    k_passive : ndarray, shape (nb,)
        Colgate's bound 2 (b - |B|) / T, N m/rad (<= 0: no passive wall at that B).
    physical_damping : float
        b, N m s/rad.
    settings : dict
    """

    joint: str
    rate_hz: float
    damping: np.ndarray
    k_boundary: np.ndarray
    k_unstable: np.ndarray
    censored: np.ndarray
    k_passive: np.ndarray
    physical_damping: float
    settings: dict[str, Any] = field(default_factory=dict)

    def ratio(self) -> np.ndarray:
        """K_boundary / K_passive where the passive bound is positive, else NaN."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.k_passive > 0, self.k_boundary / self.k_passive, np.nan)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (lists, NaN as None)."""
        def clean(a: np.ndarray) -> list:
            return [None if not np.isfinite(v) else float(v) for v in np.asarray(a, float)]

        return {
            "joint": self.joint, "rate_hz": self.rate_hz,
            "damping_n_m_s_per_rad": clean(self.damping),
            "k_boundary_n_m_per_rad": clean(self.k_boundary),
            "k_unstable_n_m_per_rad": clean(self.k_unstable),
            "censored": [bool(c) for c in self.censored],
            "k_passive_n_m_per_rad": clean(self.k_passive),
            "ratio_to_passive": clean(self.ratio()),
            "physical_damping_n_m_s_per_rad": self.physical_damping,
        }


def wall_joint(robot: Robot, index: int, flex: bool = True, friction: bool = True,
               quantisation: bool = True, saturation: bool = True) -> WallJoint:
    """Joint ``index`` (0-based) of a robot as a :class:`WallJoint`.

    Parameters
    ----------
    robot : Robot
    index : int
    flex, friction, quantisation, saturation : bool
        Keep the flexible mode, Coulomb friction, encoder quantisation, actuator limit.
    """
    if not 0 <= index < robot.n_joints:
        raise FrfidError(f"joint {index + 1}: expected 1..{robot.n_joints}", parameter="joint")
    j = robot.joints[index]
    if flex:
        num, den = (np.asarray(p, float) for p in j.linear_num_den())
    else:
        num, den = np.array([j.gain]), np.array([j.tau_s, 1.0, 0.0])
    return WallJoint(
        name=j.name, num=num, den=den, inertia=j.inertia, damping=j.damping,
        coulomb_nm=j.coulomb_nm if friction else 0.0,
        friction_velocity_rad_s=robot.friction_velocity_rad_s,
        quantum_rad=2 * math.pi / j.encoder_counts_per_rev if quantisation else 0.0,
        saturation_nm=j.saturation_nm if saturation else math.inf,
    )


def passivity_stiffness(physical_damping: float, damping: np.ndarray, rate_hz: float
                        ) -> np.ndarray:
    """Colgate & Schenkel's bound K_passive = 2 (b - |B|) / T, N m/rad.

    Examples
    --------
    >>> passivity_stiffness(0.1, np.array([0.0, 0.05]), 1000.0).tolist()
    [200.0, 100.0]
    """
    return 2.0 * (physical_damping - np.abs(np.asarray(damping, float))) * rate_hz


class _Sampled:
    """The joint's ZOH-discretised linear part over one substep, and its output rows."""

    def __init__(self, joint: WallJoint, rate_hz: float, max_substep_s: float) -> None:
        A, B, C = joint_state_space(joint.num, joint.den, f"joint {joint.name}")
        self.n = A.shape[0]
        self.substeps = max(1, math.ceil((1.0 / rate_hz) / max_substep_s - 1e-9))
        h = 1.0 / rate_hz / self.substeps
        # exact ZOH of x' = A x + B u over h: expm of the augmented matrix
        aug = np.zeros((self.n + 1, self.n + 1))
        aug[: self.n, : self.n] = A * h
        aug[: self.n, self.n] = B * h
        e = scipy.linalg.expm(aug)
        self.Ad_T = np.ascontiguousarray(e[: self.n, : self.n].T)
        self.Bd = e[: self.n, self.n].copy()
        self.C = C
        self.CA = C @ A
        self.x0 = rest_state(A, C, 1.0)


def wall_stable(joint: WallJoint, K: np.ndarray, B: np.ndarray, rate_hz: float,
                duration_s: float = 1.0, q0_rad: float = 0.01,
                max_substep_s: float = 5e-4) -> np.ndarray:
    """Simulate walls (K_i, B_i) and say which are stable.

    Parameters
    ----------
    joint : WallJoint
    K, B : ndarray, shape (n,)
        Virtual stiffness, N m/rad, and damping, N m s/rad.
    rate_hz : float
        Rendering rate, Hz.
    duration_s : float
        Simulated time, s.
    q0_rad : float
        Initial penetration (released at rest), rad.
    max_substep_s : float
        Longest plant substep, s.

    Returns
    -------
    ndarray of bool, shape (n,)
        True where the oscillation decays (module docstring).
    """
    K = np.ascontiguousarray(K, float)
    B = np.ascontiguousarray(B, float)
    sd = _Sampled(joint, rate_hz, max_substep_s)
    n_samples = max(4 * _WINDOWS, int(round(duration_s * rate_hz)))
    ranges = np.zeros((_WINDOWS, K.size))
    flags = np.zeros((2, K.size))  # saturated in the last window, diverged
    _wall_kernel(sd.Ad_T, sd.Bd, sd.C, sd.CA, sd.substeps, sd.x0 * (-q0_rad), K, B,
                 1.0 / rate_hz, joint.quantum_rad, joint.coulomb_nm,
                 joint.friction_velocity_rad_s, joint.saturation_nm, q0_rad, n_samples,
                 ranges, flags)
    ok = (flags[0] == 0.0) & (flags[1] == 0.0)
    return ok & _decays(ranges, 10.0 * joint.quantum_rad + 1e-9 * q0_rad)


@maybe_jit
def _wall_kernel(Ad_T, Bd, C, CA, substeps, x0, K, B, T, quant, coul, vf, sat, q0,
                 n_samples, ranges, flags):
    """The sample loop of :func:`wall_stable` for every (K_i, B_i) (numba-compiled)."""
    n = x0.size
    n_win = ranges.shape[0]
    win = n_samples // n_win
    x = np.empty(n)
    xn = np.empty(n)
    for i in range(K.size):
        for j in range(n):
            x[j] = x0[j]
        q_prev = -q0
        if quant > 0.0:
            q_prev = math.floor(q_prev / quant + 0.5) * quant
        hi = -1e300
        lo = 1e300
        for k in range(n_samples):
            q_true = 0.0
            for j in range(n):
                q_true += C[j] * x[j]
            if not abs(q_true) < 1e3 * q0:
                flags[1, i] = 1.0
                break
            w = min(k // win, n_win - 1)
            hi = max(hi, q_true)
            lo = min(lo, q_true)
            if k == n_samples - 1 or (k + 1) // win != k // win:
                ranges[w, i] = hi - lo
                hi = -1e300
                lo = 1e300
            q = q_true
            if quant > 0.0:
                q = math.floor(q_true / quant + 0.5) * quant
            tau = -(K[i] * q + B[i] * (q - q_prev) / T)
            if abs(tau) >= sat:
                tau = sat if tau > 0 else -sat
                if w == n_win - 1:
                    flags[0, i] = 1.0
            q_prev = q
            for _ in range(substeps):
                u = tau
                if coul > 0.0:
                    v = 0.0
                    for j in range(n):
                        v += CA[j] * x[j]
                    u -= coul * math.tanh(v / vf)
                for r in range(n):
                    acc = Bd[r] * u
                    for j in range(n):
                        acc += x[j] * Ad_T[j, r]
                    xn[r] = acc
                for j in range(n):
                    x[j] = xn[j]


# stability runs are cut into this many windows; the growth rate is the slope of the log
# peak-to-peak range over windows 2..n (the first holds the release transient)
_WINDOWS = 8


def _decays(ranges: np.ndarray, small: float) -> np.ndarray:
    """Per column: at rest (last range <= small) or a negative slope of log(range)."""
    late = ranges[-1]
    y = np.log(np.maximum(ranges[1:], 1e-300))
    t = np.arange(y.shape[0], dtype=float)
    t -= t.mean()
    slope = (t @ (y - y.mean(axis=0))) / (t @ t)
    return (late <= small) | (slope < 0.0)


def zwidth(joint: WallJoint, settings: ZWidthSettings,
           progress: Callable[[float], None] | None = None) -> ZWidthResult:
    """Boundary of the stable (K, B) walls by bisection in K for every B of the grid.

    Parameters
    ----------
    joint : WallJoint
    settings : ZWidthSettings
    progress : callable, optional
        ``progress(fraction)``.

    Returns
    -------
    ZWidthResult

    Raises
    ------
    FrfidError
        No B of the grid has a stable wall at ``k_min`` (no stable point in the grid).
    """
    B = np.asarray(settings.damping_grid, float)
    return zwidth_result(joint, settings, zwidth_brackets(joint, settings, B, progress))


def zwidth_brackets(joint: WallJoint, settings: ZWidthSettings, damping: np.ndarray,
                    progress: Callable[[float], None] | None = None) -> np.ndarray:
    """The bisection in K for each B of ``damping`` (each B's bisection is independent).

    Parameters
    ----------
    joint : WallJoint
    settings : ZWidthSettings
        Its ``damping_grid`` is not used: ``damping`` (a part of it, for a worker) is.
    damping : ndarray, shape (n,)
        Virtual damping B, N m s/rad.
    progress : callable, optional

    Returns
    -------
    ndarray, shape (4, n)
        Rows: the largest stable K (NaN where ``k_min`` is unstable), the smallest
        unstable K (NaN where ``k_max`` is stable), N m/rad; ``k_min`` stable,
        ``k_max`` stable (0 or 1). The same per B whatever the other B's of the call
        (the kernel runs each (K, B) pair on its own): a grid split across workers gives
        the serial numbers.
    """
    s = settings
    B = np.asarray(damping, float)

    def stable(K: np.ndarray, Bv: np.ndarray) -> np.ndarray:
        return wall_stable(joint, K, Bv, s.rate_hz, s.duration_s, s.initial_penetration_rad,
                           s.max_substep_s)

    ends = stable(np.concatenate([np.full(B.size, s.k_min), np.full(B.size, s.k_max)]),
                  np.concatenate([B, B]))
    lo_ok, hi_ok = ends[: B.size], ends[B.size:]
    lo = np.where(lo_ok, s.k_min, np.nan)
    hi = np.where(hi_ok, np.nan, s.k_max)
    active = lo_ok & ~hi_ok
    # geometric bisection halves log(k_hi / k_lo) per step
    n_iter = math.ceil(math.log2(math.log(s.k_max / s.k_min) / math.log1p(s.rel_tol))) + 1
    for it in range(n_iter):
        idx = np.flatnonzero(active & (hi / lo - 1 >= s.rel_tol))
        if idx.size == 0:
            break
        mid = np.sqrt(lo[idx] * hi[idx])
        ok = stable(mid, B[idx])
        lo[idx[ok]] = mid[ok]
        hi[idx[~ok]] = mid[~ok]
        if progress is not None:
            progress((it + 1) / n_iter)
    if progress is not None:
        progress(1.0)
    return np.vstack([lo, hi, lo_ok, hi_ok])


def zwidth_result(joint: WallJoint, settings: ZWidthSettings,
                  brackets: np.ndarray) -> ZWidthResult:
    """The :class:`ZWidthResult` of :func:`zwidth_brackets` over the whole damping grid.

    Raises
    ------
    FrfidError
        No B of the grid has a stable wall at ``k_min`` (no stable point in the grid).
    """
    s = settings
    B = np.asarray(s.damping_grid, float)
    lo, hi = brackets[0], brackets[1]
    lo_ok, hi_ok = brackets[2].astype(bool), brackets[3].astype(bool)
    if not lo_ok.any():
        raise FrfidError(
            f"zwidth: joint {joint.name} at {s.rate_hz:g} Hz: no stable wall in the grid "
            f"(K = {s.k_min:g} N m/rad is unstable for every B in {list(s.damping_grid)}); "
            "lower zwidth.k_min or change zwidth.damping_grid"
        )
    k_boundary = np.where(hi_ok, s.k_max, lo)
    return ZWidthResult(
        joint=joint.name, rate_hz=s.rate_hz, damping=B, k_boundary=k_boundary,
        k_unstable=hi, censored=hi_ok & lo_ok,
        k_passive=passivity_stiffness(joint.damping, B, s.rate_hz),
        physical_damping=joint.damping,
        settings={"duration_s": s.duration_s, "k_min": s.k_min, "k_max": s.k_max,
                  "rel_tol": s.rel_tol, "initial_penetration_rad": s.initial_penetration_rad,
                  "max_substep_s": s.max_substep_s, "coulomb_nm": joint.coulomb_nm,
                  "quantum_rad": joint.quantum_rad, "saturation_nm": joint.saturation_nm,
                  "flexible_mode": bool(joint.den.size > 3)},
    )


def discrete_boundary(inertia: float, physical_damping: float, B: float, rate_hz: float,
                      k_hi: float = 1e7) -> float:
    """Exact stiffness limit of the sampled wall on a mass-damper J s^2 + b s.

    The loop (ZOH plant sampled at T, tau_k = -(K q_k + B (q_k - q_{k-1})/T)) is linear
    at the samples; its state is (plant state, q_{k-1}). The boundary is the smallest
    K > 0 at which the closed-loop spectral radius reaches 1 (scipy ``brentq``).

    Parameters
    ----------
    inertia : float
        J, kg m^2.
    physical_damping : float
        b, N m s/rad (>= 0).
    B : float
        Virtual damping, N m s/rad.
    rate_hz : float
        1/T, Hz.
    k_hi : float
        Upper end of the search, N m/rad.

    Returns
    -------
    float
        K_max, N m/rad; NaN if no K > 0 is stable.

    Examples
    --------
    >>> round(discrete_boundary(0.005, 0.0, 0.05, 1000.0), 1)  # close to 2 B / T = 100
    99.0
    """
    T = 1.0 / rate_hz
    A = np.array([[0.0, 1.0], [0.0, -physical_damping / inertia]])
    Bc = np.array([0.0, 1.0 / inertia])
    aug = np.zeros((3, 3))
    aug[:2, :2] = A * T
    aug[:2, 2] = Bc * T
    e = scipy.linalg.expm(aug)
    Ad, Bd = e[:2, :2], e[:2, 2]

    def radius(K: float) -> float:
        # x_{k+1} = Ad x_k + Bd tau_k, tau_k = -(K + B/T) q_k + (B/T) q_{k-1}
        M = np.zeros((3, 3))
        M[:2, :2] = Ad
        M[:2, 0] -= Bd * (K + B / T)
        M[:2, 2] = Bd * (B / T)
        M[2, 0] = 1.0
        return float(np.max(np.abs(np.linalg.eigvals(M)))) - 1.0

    ks = np.geomspace(1e-6, k_hi, 400)
    r = np.array([radius(k) for k in ks])
    stable = np.flatnonzero(r < 0)
    if stable.size == 0:
        return float("nan")
    first = stable[0]
    after = np.flatnonzero(r[first:] >= 0)
    if after.size == 0:
        return float(k_hi)
    j = first + after[0]
    return float(scipy.optimize.brentq(radius, ks[j - 1], ks[j], xtol=1e-10, rtol=1e-12))


def zwidth_figure(results: list[ZWidthResult], title: str = "") -> Any:
    """Plot the boundaries against Colgate's line, one panel per joint.

    Parameters
    ----------
    results : list of ZWidthResult
        Any joints and rates.
    title : str

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.figure import Figure

    joints = list(dict.fromkeys(r.joint for r in results))
    fig = Figure(figsize=(4.2 * len(joints), 3.8), layout="constrained")
    axes = fig.subplots(1, len(joints), squeeze=False)[0]
    colours = {}
    for ax, name in zip(axes, joints, strict=True):
        for r in (r for r in results if r.joint == name):
            c = colours.setdefault(r.rate_hz, f"C{len(colours)}")
            ax.semilogy(r.damping, r.k_boundary, "o-", color=c,
                        label=f"simulated, {r.rate_hz:g} Hz")
            if r.censored.any():
                ax.semilogy(r.damping[r.censored], r.k_boundary[r.censored], "^", color=c)
            bb = np.linspace(0.0, r.physical_damping, 50)
            ax.semilogy(bb[:-1], passivity_stiffness(r.physical_damping, bb, r.rate_hz)[:-1],
                        "--", color=c, label=f"passive (Colgate), {r.rate_hz:g} Hz")
        ax.set_xlabel("virtual damping B (N m s/rad)")
        ax.set_ylabel("largest stable K (N m/rad)")
        ax.set_title(f"joint {name}")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7)
    if title:
        fig.suptitle(title)
    return fig
