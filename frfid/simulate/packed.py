"""One robot's plant as ONE flat float64 record: the simulator's control period in one call.

:func:`frfid.simulate.plant.rk3_step` takes a robot as 23 arrays and scalars. A numba
call passes every array as its unpacked fields (~150 words on the stack per call, 9 % of
the simulator's samples were those pushes), and inside it every array is its own base
pointer, so the compiler keeps ~20 data pointers and strides live, cannot tell the
arrays apart (it reloads every parameter after every store) and spills.

Here a robot is one record ``R`` (1-D float64, :func:`record_size`): the parameters, the
held torques, the environment, the state, the ode3 stages, the scratch, the step record
and the robot's diagnostics at fixed offsets. With the state order ``nx`` a compile-time
constant (2 and 4, frfid's joint models; any other order runs the same code with runtime
offsets) every access is base + constant, so the compiler's alias analysis separates
them, and the whole control period of a robot (all its substeps) is one call
(:func:`robot_period`) passing one array and a few scalars.

The operations are those of :func:`frfid.simulate.plant.rk3_step` with the engine's
flags (companion form, the last step's end derivative skipped, its state part kept,
the energy balance), in the same order: the simulator's outputs are bit-identical
(tests/test_packed.py checks the period against rk3_step's steps).

Layout (offsets into ``R``): the fixed block ``R_*`` (:data:`R_FIXED` entries), then the
``nx``-dependent arrays, each C-ordered: x (3, nx), k1, k2, k3, the stage state xt,
A (3, nx, nx), B, C, CA, CA2 (3, nx each) (:func:`offsets`).
"""

from __future__ import annotations

import math

import numpy as np

from frfid.jitcache import maybe_jit
from frfid.kinematics import parallel3 as _parallel3
from frfid.kinematics import serial3r as _serial3r
from frfid.physics import TANH_SATURATES
from frfid.simulate import environment as _environment
from frfid.simulate.plant import (
    ENV_ALPHA,
    ENV_BETA,
    ENV_DAMPING,
    ENV_IMPEDANCE,
    ENV_LAYER,
    ENV_MASS,
    ENV_SIZE,
    ENV_STIFFNESS,
    ENV_SURFACE_Y,
    KIN_SERIAL3R,
    RS_DRIFT,
    RS_FORCE,
    RS_SIZE,
    RS_THROUGHPUT,
    RS_VALID,
    RS_Y,
    RS_YDOT,
    TRIG_TAYLOR_MAX_RAD,
    PlantArrays,
)

__all__ = [
    "EXP_MIN",
    "RD_PENETRATION",
    "RD_RATE",
    "RD_STARTS",
    "RD_VIOLATION",
    "R_DIAG",
    "R_ENV",
    "R_FIXED",
    "R_Q",
    "R_RS",
    "R_STATE_OK",
    "R_TRIG",
    "R_U",
    "STATE_LIMIT",
    "exp_nonpositive",
    "friction",
    "offsets",
    "pack_robot",
    "record_size",
    "robot_period",
    "robot_period_2",
    "robot_period_4",
    "robot_period_std",
    "STD_ORDERS",
]

# the scalar helpers, compiled here with fused multiply-adds like this module's code
_serial_angles = maybe_jit(_serial3r.trig_angles, inline=True, contract=True)
_serial_height = maybe_jit(_serial3r.height_scalar, inline=True, contract=True)
_parallel_height = maybe_jit(_parallel3.height_scalar, inline=True, contract=True)

# exp(x) for the friction's tanh, inline (a libm call in the middle of the rates makes the
# compiler spill every live xmm register around it; libm's exp was ~9 % of the run):
# x = (128 k + j) ln2/128 + r, |r| <= ln2/256, exp(x) = 2^k 2^(j/128) e^r with both powers
# from tables and e^r from its Taylor polynomial of degree 5 (truncation < r^6/720 =
# 5.4e-19). Written by hand (numba has no inline exp); tests/test_packed.py checks it
# against math.exp.
EXP_MIN = -2.0 * TANH_SATURATES - 1.0  # the friction's range of x: [-39.2, 0]
_EXP_TABLE = np.array([2.0 ** (j / 128.0) for j in range(128)])
_EXP_POW2 = np.array([2.0 ** -k for k in range(64)])  # 2^k for k = 0, -1, ..., -63
_EXP_SCALE = 128.0 / math.log(2.0)
_LN2_128_HI = 6.93147180369123816490e-01 / 128.0  # fdlibm's split of ln 2 (hi: 32 bits)
_LN2_128_LO = 1.90821492927058770002e-10 / 128.0


@maybe_jit(inline=True, contract=True)
def exp_nonpositive(x):
    """exp(x) for EXP_MIN <= x <= 0, within 3 ulp (relative 7e-16) of math.exp."""
    n = int(math.floor(x * _EXP_SCALE + 0.5))
    r = (x - n * _LN2_128_HI) - n * _LN2_128_LO
    j = n & 127
    p = 1.0 + r * (1.0 + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0)))))
    # -(n >> 7) is in [0, 57] here; the mask (no change to it) shows the compiler that the
    # index is not negative (no wraparound test)
    return _EXP_POW2[(-(n >> 7)) & 63] * _EXP_TABLE[j] * p


@maybe_jit(inline=True, contract=True)
def friction(coulomb, inv_vf, qdot):
    """physics.friction_torque with 1 / v_f (rad/s)^-1 and :func:`exp_nonpositive`:
    coulomb tanh(qdot / v_f), N m (0 without friction), odd and within [-coulomb,
    coulomb]."""
    if coulomb > 0.0:
        z = qdot * inv_vf
        az = abs(z)
        if az <= TANH_SATURATES:  # one test on the usual path (NaN fails it)
            t = exp_nonpositive(-2.0 * az)
            th = (1.0 - t) / (1.0 + t)
            return coulomb * th if z >= 0.0 else -coulomb * th
        if z != z:  # a NaN speed (a diverged state): NaN, as tanh; never a table index
            return z
        return coulomb if z > 0.0 else -coulomb
    return 0.0

_impedance_force = maybe_jit(getattr(_environment.impedance_force_solved, "py_func",
                                     _environment.impedance_force_solved),
                             inline=True, contract=True)
_holonomic_multiplier = maybe_jit(getattr(_environment.holonomic_multiplier, "py_func",
                                          _environment.holonomic_multiplier),
                                  inline=True, contract=True)

N = 3  # joints
R_CAB = 0  # G_i = C_i A_i B_i (3), rad/s^2 per N m
R_M = 3  # coupling M (3 x 3, C order)
R_COUL = 12  # Coulomb levels (3), N m
R_VF = 15  # 1 / friction velocity, s/rad
R_KIN = 16  # kinematic parameters (5), plant.PlantArrays.kin_params
R_U = 21  # torques held over the period (3), N m (written by the caller)
R_ENV = 24  # environment (ENV_SIZE entries), layout plant.ENV_*
# scratch: q (3), qdot (3), J_c (3), M J_c (3) of the last evaluation (after a period: q =
# C x of the end state, the engine's recorded and measured angles)
R_Q = R_ENV + ENV_SIZE
R_QD = R_Q + 3
R_JC = R_Q + 6
R_MJ = R_Q + 9
R_TRIG = R_Q + 12  # sin/cos cache (3 x 3): angles, sines, cosines
R_COMPANION = R_TRIG + 9  # 1.0: (A, B) in plant.companion_form
R_CACHED = R_COMPANION + 1  # 1.0: the state part of the end evaluation is in k1 and below
R_DJQD = R_CACHED + 1  # its dJ_c qdot, m/s^2
R_SINV = R_DJQD + 1  # its s = J_c G M J_c^T, m/s^2 per N
R_RS = R_SINV + 1  # the step record (RS_SIZE), layout plant.RS_*
R_DIAG = R_RS + RS_SIZE  # this robot's step diagnostics (RD_*)
RD_VIOLATION, RD_PENETRATION, RD_STARTS, RD_RATE = 0, 1, 2, 3
R_GINV = R_DIAG + 4  # 1 / G_i (3), N m s^2/rad: the energy's inertias
R_MU = R_GINV + 3  # M u (3), N m: the coupled torques, constant over the period
R_STATE_OK = R_MU + 3  # 1.0: every state entry finite and below STATE_LIMIT after the period
R_FIXED = R_STATE_OK + 1
# a plant state entry beyond this counts as diverged (engine.MAX_STATE)
STATE_LIMIT = 1e12


@maybe_jit(inline=True, contract=True)
def offsets(nx):
    """Offsets of x, k1, k2, k3, xt, A, B, C, CA, CA2 in a record of state order nx."""
    s = N * nx
    x = R_FIXED
    a = x + 5 * s
    b = a + s * nx
    return x, x + s, x + 2 * s, x + 3 * s, x + 4 * s, a, b, b + s, b + 2 * s, b + 3 * s


def record_size(nx: int) -> int:
    """Length of a robot record of state order ``nx`` (:func:`offsets`: the fixed block,
    five (3, nx) state arrays, A and four (3, nx) parameter arrays)."""
    return R_FIXED + 9 * N * nx + N * nx * nx


def pack_robot(R: np.ndarray, pa: PlantArrays, x: np.ndarray, rs: np.ndarray,
               env: np.ndarray, companion: bool) -> None:
    """Fill a record (zeroed, length >= :func:`record_size`) from one robot's arrays.

    The kernel packs with the same function, compiled.
    """
    pack = getattr(_pack, "py_func", _pack)
    pack(R, pa.A, pa.B, pa.C, pa.CA, pa.CA2, pa.CAB, pa.coupling, pa.coulomb,
         pa.friction_velocity, pa.kin_params, x, rs, env, 1.0 if companion else 0.0)


@maybe_jit(inline=True, contract=True)
def _pack(R, A, B, C, CA, CA2, CAB, M, coul, vf, p, x, rs, env, companion):
    """Parameters, state x (3, nx), step record rs and environment env into R; the
    stages, flags, scratch and diagnostics are left as they are (zero for a fresh
    record); the sin/cos cache starts invalid."""
    nx = x.shape[1]
    ox, _, _, _, _, oa, ob, oc, oca, oca2 = offsets(nx)
    for i in range(N):
        R[R_CAB + i] = CAB[i]
        R[R_GINV + i] = 1.0 / CAB[i]
        R[R_COUL + i] = coul[i]
        R[R_TRIG + i] = 1e9
        for k in range(N):
            R[R_M + N * i + k] = M[i, k]
        for r in range(nx):
            R[ox + i * nx + r] = x[i, r]
            R[ob + i * nx + r] = B[i, r]
            R[oc + i * nx + r] = C[i, r]
            R[oca + i * nx + r] = CA[i, r]
            R[oca2 + i * nx + r] = CA2[i, r]
            for j in range(nx):
                R[oa + (i * nx + r) * nx + j] = A[i, r, j]
    R[R_VF] = 1.0 / vf
    for i in range(5):
        R[R_KIN + i] = p[i]
    for i in range(ENV_SIZE):
        R[R_ENV + i] = env[i]
    for i in range(RS_SIZE):
        R[R_RS + i] = rs[i]
    R[R_COMPANION] = companion


@maybe_jit(inline=True, contract=True)
def _sincos(a, R, j):
    """plant._sincos on the record's cache (angle R[R_TRIG + j], sine, cosine); the
    Taylor coefficients multiplied, not divided (a division is ~4x a multiplication's
    latency; the products differ from the quotients by round-off)."""
    d = a - R[R_TRIG + j]
    if abs(d) < TRIG_TAYLOR_MAX_RAD:
        d2 = d * d
        sd = d * (1.0 - d2 * (1.0 / 6.0) * (1.0 - d2 * (1.0 / 20.0)))
        cd = 1.0 - d2 * 0.5 * (1.0 - d2 * (1.0 / 12.0))
        return (R[R_TRIG + 3 + j] * cd + R[R_TRIG + 6 + j] * sd,
                R[R_TRIG + 6 + j] * cd - R[R_TRIG + 3 + j] * sd)
    sa = math.sin(a)
    ca = math.cos(a)
    R[R_TRIG + j] = a
    R[R_TRIG + 3 + j] = sa
    R[R_TRIG + 6 + j] = ca
    return sa, ca


@maybe_jit(inline=True, contract=True)
def _height(R, model):
    """plant.contact_height_cached on the record: y (m), ydot (m/s), dJ_c qdot (m/s^2)
    of q, qdot at R_Q, R_QD; J_c into R_JC."""
    qd0 = R[R_QD]
    qd1 = R[R_QD + 1]
    qd2 = R[R_QD + 2]
    if model == KIN_SERIAL3R:
        a1, a2, a3 = _serial_angles(R[R_Q], R[R_Q + 1], R[R_Q + 2])
        sn1, cs1 = _sincos(a1, R, 0)
        sn2, cs2 = _sincos(a2, R, 1)
        sn3, cs3 = _sincos(a3, R, 2)
        y, R[R_JC], R[R_JC + 1], R[R_JC + 2], ydot, djqd = _serial_height(
            sn1, cs1, sn2, cs2, sn3, cs3, qd0, qd1, qd2, R[R_KIN], R[R_KIN + 1], R[R_KIN + 2],
            R[R_KIN + 4])
        return y, ydot, djqd
    sn2, cs2 = _sincos(R[R_Q + 1], R, 1)
    sn3, cs3 = _sincos(R[R_Q + 2], R, 2)
    y, R[R_JC], R[R_JC + 1], R[R_JC + 2], ydot, djqd = _parallel_height(
        0.0, 1.0, sn2, cs2, sn3, cs3, qd0, qd1, qd2, R[R_KIN], R[R_KIN + 1], R[R_KIN + 3])
    return y, ydot, djqd


@maybe_jit(inline=True, contract=True)
def _state_part(R, src, dst, model, nx):
    """plant._rates_state: the evaluation's state part at the state R[src:] into the
    record (q, qdot, J_c, M J_c; the friction and C A^2 x into columns 0 and 1 of the
    derivative at R[dst:]). Returns y, ydot, dJ_c qdot and s."""
    _, _, _, _, _, _, _, oc, oca, oca2 = offsets(nx)
    for i in range(N):
        sq = 0.0
        sv = 0.0
        for j in range(nx):
            sq += R[oc + i * nx + j] * R[src + i * nx + j]
            sv += R[oca + i * nx + j] * R[src + i * nx + j]
        R[R_Q + i] = sq
        R[R_QD + i] = sv
    y, ydot, djqd = _height(R, model)
    s_inv = 0.0
    for i in range(N):
        mji = 0.0
        for k in range(N):
            mji += R[R_M + N * i + k] * R[R_JC + k]
        R[R_MJ + i] = mji
        a = 0.0
        for j in range(nx):
            a += R[oca2 + i * nx + j] * R[src + i * nx + j]
        s_inv += R[R_JC + i] * R[R_CAB + i] * mji
        R[dst + i * nx] = friction(R[R_COUL + i], R[R_VF], R[R_QD + i])
        R[dst + i * nx + 1] = a
    return y, ydot, djqd, s_inv


@maybe_jit(inline=True, contract=True)
def _torque_part(R, src, dst, env_mode, active, y, ydot, djqd, s_inv, nx, derivative):
    """plant._rates_torque on the record: the normal force (N); with ``derivative`` the
    state derivative at R[src:] into R[dst:]."""
    _, _, _, _, _, oa, ob, _, _, _ = offsets(nx)
    yddot_free = djqd
    for i in range(N):
        mu = R[R_MU + i] - R[dst + i * nx]
        yddot_free += R[R_JC + i] * (R[dst + i * nx + 1] + R[R_CAB + i] * mu)
        if derivative:
            R[dst + i * nx] = mu
    F = 0.0
    if env_mode == ENV_IMPEDANCE:
        F = _impedance_force(y, ydot, yddot_free, s_inv, R[R_ENV + ENV_SURFACE_Y],
                                   R[R_ENV + ENV_STIFFNESS], R[R_ENV + ENV_DAMPING],
                                   R[R_ENV + ENV_MASS])
    elif active != 0:
        F = _holonomic_multiplier(y - R[R_ENV + ENV_SURFACE_Y], ydot, yddot_free, s_inv,
                                 R[R_ENV + ENV_ALPHA], R[R_ENV + ENV_BETA])
        if F < 0.0:
            F = 0.0
    if not derivative:
        return F
    companion = R[R_COMPANION] != 0.0
    for i in range(N):
        w = R[dst + i * nx] + F * R[R_MJ + i]
        if companion:
            acc = R[ob + i * nx] * w
            for j in range(nx):
                acc += R[oa + i * nx * nx + j] * R[src + i * nx + j]
            R[dst + i * nx] = acc
            for r in range(1, nx):
                R[dst + i * nx + r] = R[src + i * nx + r - 1]
        else:
            for r in range(nx):
                acc = R[ob + i * nx + r] * w
                for j in range(nx):
                    acc += R[oa + (i * nx + r) * nx + j] * R[src + i * nx + j]
                R[dst + i * nx + r] = acc
    return F


@maybe_jit(inline=True, contract=True)
def _rates(R, src, dst, model, env_mode, active, nx):
    """plant._rates on the record: (F, y, ydot); the derivative at R[src:] into R[dst:]."""
    y, ydot, djqd, s_inv = _state_part(R, src, dst, model, nx)
    F = _torque_part(R, src, dst, env_mode, active, y, ydot, djqd, s_inv, nx, True)
    return F, y, ydot


@maybe_jit(inline=True, contract=True)
def _energy_balance(R, h, nx):
    """plant._energy_stages, the update x += h (2/9 k1 + 1/3 k2 + 4/9 k3) and
    plant._energy with the drift and throughput sums, as rk3_step (times 1/G_i where
    rk3_step divides by G_i: the energy diagnostics differ by round-off)."""
    ox, o1, o2, o3, _, _, _, _, oca, _ = offsets(nx)
    v0 = 0.0
    p1 = 0.0
    p2 = 0.0
    p3 = 0.0
    for i in range(N):
        qd1 = 0.0
        qd2 = 0.0
        qd3 = 0.0
        a1 = 0.0
        a2 = 0.0
        a3 = 0.0
        for j in range(nx):
            c = R[oca + i * nx + j]
            xj = R[ox + i * nx + j]
            qd1 += c * xj
            qd2 += c * (xj + 0.5 * h * R[o1 + i * nx + j])
            qd3 += c * (xj + 0.75 * h * R[o2 + i * nx + j])
            a1 += c * R[o1 + i * nx + j]
            a2 += c * R[o2 + i * nx + j]
            a3 += c * R[o3 + i * nx + j]
        g = R[R_GINV + i]
        v0 += 0.5 * qd1 * qd1 * g
        p1 += qd1 * a1 * g
        p2 += qd2 * a2 * g
        p3 += qd3 * a3 * g
    for i in range(N):
        for j in range(nx):
            at = i * nx + j
            R[ox + at] += h * (2.0 / 9.0 * R[o1 + at] + 1.0 / 3.0 * R[o2 + at]
                               + 4.0 / 9.0 * R[o3 + at])
    v1 = 0.0
    for i in range(N):
        qd = 0.0
        for j in range(nx):
            qd += R[oca + i * nx + j] * R[ox + i * nx + j]
        v1 += 0.5 * qd * qd * R[R_GINV + i]
    R[R_RS + RS_DRIFT] += (v1 - v0) - h * (2.0 / 9.0 * p1 + 1.0 / 3.0 * p2 + 4.0 / 9.0 * p3)
    R[R_RS + RS_THROUGHPUT] += h * (2.0 / 9.0 * abs(p1) + 1.0 / 3.0 * abs(p2)
                                    + 4.0 / 9.0 * abs(p3))


@maybe_jit(inline=True, contract=True)
def _step(R, h, model, env_mode, active, last, nx):
    """plant.rk3_step on the record (the engine's flags; ``last``: the torques change
    after this step). Returns F, touching, c, cdot, F_end as rk3_step."""
    ox, o1, o2, o3, ot, _, _, _, _, _ = offsets(nx)
    c = R[R_RS + RS_Y] - R[R_ENV + ENV_SURFACE_Y]
    cdot = R[R_RS + RS_YDOT]
    touching = active
    if active == 0 and c <= 0.0:
        touching = 1
    elif active != 0 and c > R[R_ENV + ENV_LAYER]:
        touching = 0
    F = 0.0
    if R[R_RS + RS_VALID] == 0.0 or touching != active:
        if R[R_CACHED] != 0.0:
            # the state part of the last step's end, kept in k1 and the record (same state)
            y, ydot, djqd, s_inv = R[R_RS + RS_Y], R[R_RS + RS_YDOT], R[R_DJQD], R[R_SINV]
        else:
            y, ydot, djqd, s_inv = _state_part(R, ox, o1, model, nx)
        # one torque part for both (_rates is the state part and then this): one inlined
        # copy less per state order to compile, the same operations
        F = _torque_part(R, ox, o1, env_mode, touching, y, ydot, djqd, s_inv, nx, True)
    else:
        F = R[R_RS + RS_FORCE]
    R[R_CACHED] = 0.0  # the stages overwrite the scratch
    for at in range(N * nx):
        R[ot + at] = R[ox + at] + 0.5 * h * R[o1 + at]
    _rates(R, ot, o2, model, env_mode, touching, nx)
    for at in range(N * nx):
        R[ot + at] = R[ox + at] + 0.75 * h * R[o2 + at]
    _rates(R, ot, o3, model, env_mode, touching, nx)
    _energy_balance(R, h, nx)
    # the end evaluation (one state part and one torque part for both cases: fewer
    # inlined copies to compile, the same operations); with ``last`` the torques change
    # after this step: its end derivative is not needed, only the end force, height and
    # rate, and the state part stays for the next step
    y_end, ydot_end, djqd, s_inv = _state_part(R, ox, o1, model, nx)
    F_end = _torque_part(R, ox, o1, env_mode, touching, y_end, ydot_end, djqd, s_inv, nx,
                         not last)
    if last:
        R[R_DJQD] = djqd
        R[R_SINV] = s_inv
        R[R_CACHED] = 1.0
        R[R_RS + RS_VALID] = 0.0
    else:
        R[R_RS + RS_VALID] = 1.0
    R[R_RS + RS_FORCE] = F_end
    R[R_RS + RS_Y] = y_end
    R[R_RS + RS_YDOT] = ydot_end
    return (F if F > 0.0 else 0.0), touching, c, cdot, (F_end if F_end > 0.0 else 0.0)


@maybe_jit(inline=True, contract=True)
def _period(R, h, substeps, model, env_mode, holonomic, active, nx):
    """``substeps`` steps of length h under the held torques R[R_U:], with the engine's
    per-step diagnostics (engine._track_contact) in R[R_DIAG:]."""
    R[R_RS + RS_VALID] = 0.0  # new torques: the stored derivative is stale
    for i in range(N):  # M u, the torques' part of every evaluation of the period
        mu = 0.0
        for k in range(N):
            mu += R[R_M + N * i + k] * R[R_U + k]
        R[R_MU + i] = mu
    F_end = 0.0
    for step in range(substeps):
        F, touching, c, cdot, F_end = _step(R, h, model, env_mode, active,
                                            step == substeps - 1, nx)
        if touching != 0 and active == 0:
            R[R_DIAG + RD_STARTS] += 1.0
        if holonomic and touching != 0 and F > 0.0:
            R[R_DIAG + RD_VIOLATION] = max(R[R_DIAG + RD_VIOLATION], abs(c))
            R[R_DIAG + RD_RATE] = max(R[R_DIAG + RD_RATE], abs(cdot))
        R[R_DIAG + RD_PENETRATION] = max(R[R_DIAG + RD_PENETRATION], -c)
        active = touching
    # the divergence check of the state (the engine's, here where the state order is a
    # constant and the loop unrolled): NaN fails it too
    ox = offsets(nx)[0]
    ok = 1.0
    for at in range(N * nx):
        if not (abs(R[ox + at]) < STATE_LIMIT):
            ok = 0.0
    R[R_STATE_OK] = ok
    return active, F_end


@maybe_jit(refcounts=False, contract=True)
def robot_period(R, h, substeps, model, env_mode, holonomic, active, nx):
    """One robot over one control period: ``substeps`` ode3 steps of length h (s).

    Parameters
    ----------
    R : ndarray, shape (>= record_size(nx),)
        The robot's record (:func:`pack_robot`), the torques at ``R[R_U:R_U + 3]`` (N m);
        state, stages, step record and diagnostics advanced in place; after the period
        ``R[R_Q:R_Q + 3]`` holds the joint angles C x of the end state (rad) and
        ``R[R_STATE_OK]`` 1.0 when every state entry is finite and below
        :data:`STATE_LIMIT` in magnitude, else 0.0.
    h : float
        Step, s.
    substeps : int
        Steps in the period (the last one does not evaluate its end derivative).
    model : int
        ``plant.KIN_SERIAL3R`` or ``plant.KIN_PARALLEL3``.
    env_mode : int
        ``plant.ENV_IMPEDANCE`` or ``plant.ENV_HOLONOMIC``.
    holonomic : bool
        Whether the constraint diagnostics are tracked (the holonomic environment).
    active : int
        Touching state before the period (0 / 1).
    nx : int
        State order of the record.

    Returns
    -------
    active : int
        Touching state after the period.
    F_end : float
        Normal force at the end of the period (torques held), N (>= 0).
    """
    if nx == 4:
        return _period(R, h, substeps, model, env_mode, holonomic, active, 4)
    if nx == 2:
        return _period(R, h, substeps, model, env_mode, holonomic, active, 2)
    return _period(R, h, substeps, model, env_mode, holonomic, active, nx)


# The state orders of frfid's joint models (the built-in robots' true plants: master 4,
# slave 2; a fitted model: 2) each as their own top-level kernel: the simulator kernel
# compiled for these orders (engine._kernel's ``orders`` None) calls only these two, so
# the generic copy of robot_period (any other order) is compiled only for a run that
# needs it, and the two compile apart (in two processes at once: frfid.precompile).
@maybe_jit(refcounts=False, contract=True)
def robot_period_4(R, h, substeps, model, env_mode, holonomic, active):
    """:func:`robot_period` for state order 4."""
    return _period(R, h, substeps, model, env_mode, holonomic, active, 4)


@maybe_jit(refcounts=False, contract=True)
def robot_period_2(R, h, substeps, model, env_mode, holonomic, active):
    """:func:`robot_period` for state order 2."""
    return _period(R, h, substeps, model, env_mode, holonomic, active, 2)


@maybe_jit(inline=True)
def robot_period_std(R, h, substeps, model, env_mode, holonomic, active, nx):
    """:func:`robot_period` for state order 4 or 2 (any other order: 2's code, wrong):
    the kernel for frfid's joint models (:data:`STD_ORDERS`)."""
    if nx == 4:
        return robot_period_4(R, h, substeps, model, env_mode, holonomic, active)
    return robot_period_2(R, h, substeps, model, env_mode, holonomic, active)


STD_ORDERS = (2, 4)  # the state orders robot_period_std runs
