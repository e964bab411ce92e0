"""The simulated robots: joint dynamics in state space, kinematics of the contact point, ode3.

Robot equations (report eq. 3.1) with the environment force mapped by J_c^T::

    q = diag(H_i(s)) (M u - f_c(qdot) + M J_c(q)^T F)

(the joint torque M u - f_c(qdot) as :func:`frfid.physics.joint_torque`, the rig's, with
the friction :func:`frfid.physics.friction_torque` evaluated once per state)
``H_i`` per joint from the robot file (``plant="true"``: K/(s(tau s+1)) times the flexible
mode, coupling M, Coulomb friction f_c = coulomb tanh(qdot / v_f)) or from the fitted
models (``plant="fitted"``: the fitted second-order models, M = I, no friction, as the report
simulated). Each H_i is realised in state space (x_i' = A_i x_i + B_i w_i, q_i = C_i x_i).
Every H_i here has relative degree two (C_i B_i = 0), so

    qdot_i = C_i A_i x_i,      qddot_i = C_i A_i^2 x_i + (C_i A_i B_i) w_i,

i.e. the joint accelerations are affine in the inputs: qddot = a(x) + G w with G diagonal.
That gives the environment its exact algebra (see :mod:`frfid.simulate.environment`):
the vertical acceleration of the end effector is yddot = J_c qddot + dJ_c qdot, and a
normal force F changes it by s F with s = J_c G M J_c^T (the inverse apparent mass along
the normal, m/s^2 per N).

Integration: fixed-step Bogacki-Shampine (third order, Simulink's ode3, as the report
used), ``substeps`` steps per control period with the controller torques held (ZOH).
The contact set (holonomic) is decided at the start of each step.

The scalar kernels are plain ``math`` code compiled by numba (see
:func:`frfid.jitcache.maybe_jit`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import scipy.signal

from frfid.errors import FrfidError
from frfid.jitcache import maybe_jit
from frfid.kinematics import parallel3 as _parallel3
from frfid.kinematics import serial3r as _serial3r
from frfid.physics import friction_torque
from frfid.robots import Robot
from frfid.simulate.environment import holonomic_multiplier, impedance_force_solved

__all__ = [
    "ENV_HOLONOMIC",
    "ENV_IMPEDANCE",
    "KIN_PARALLEL3",
    "KIN_SERIAL3R",
    "PlantArrays",
    "companion_form",
    "contact_height",
    "contact_height_cached",
    "inverse_cached",
    "inverse_scalar",
    "joint_state_space",
    "plant_arrays",
    "pose_cached",
    "pose_scalar",
    "rest_state",
    "robot_rates",
    "rk3_step",
]

KIN_SERIAL3R = 0
KIN_PARALLEL3 = 1
ENV_IMPEDANCE = 0
ENV_HOLONOMIC = 1
NO_SATURATION = 1e300

# layout of the environment parameter array ``env`` (shape (7,))
ENV_SURFACE_Y = 0  # y_e, m
ENV_STIFFNESS = 1  # K_e, N/m
ENV_DAMPING = 2  # B_e, N s/m
ENV_MASS = 3  # M_e, kg
ENV_ALPHA = 4  # Baumgarte alpha, 1/s
ENV_BETA = 5  # Baumgarte beta, 1/s
ENV_LAYER = 6  # boundary layer delta, m
ENV_SIZE = 7

# layout of a robot's step record ``rs`` (shape (4,) or (6,), see :func:`rk3_step`)
RS_VALID = 0  # 1: the derivative in k1 is valid for the state
RS_FORCE = 1  # normal force of that derivative, N
RS_Y = 2  # end-effector height at the state, m
RS_YDOT = 3  # its vertical velocity, m/s
RS_DRIFT = 4  # accumulated energy-balance drift, J
RS_THROUGHPUT = 5  # accumulated energy throughput, J
RS_SIZE = 6

# rows of a robot's scratch ``work`` beyond the 7 every evaluation uses (optional: the
# engine's; see :func:`rk3_step`)
W_FLAGS = 7  # (companion form, last step of the period, state part cached) as 1.0 / 0.0
W_CACHE = 8  # the cached state part's dJ_c qdot (m/s^2) and s (m/s^2 per N)
W_COMPANION, W_LAST, W_CACHED = 0, 1, 2
W_SIZE = 9


class PlantArrays(NamedTuple):
    """One robot's simulation arrays (all joints padded to the same state order nx).

    A NamedTuple so that the numba kernels take it as one argument.

    Attributes
    ----------
    A : ndarray, shape (3, nx, nx)
    B, C, CA, CA2 : ndarray, shape (3, nx)
        Per-joint input, output and the rows C A, C A^2.
    CAB : ndarray, shape (3,)
        G, rad/s^2 per N m.
    coupling : ndarray, shape (3, 3)
        M (dimensionless).
    coulomb : ndarray, shape (3,)
        Coulomb friction, N m.
    friction_velocity : float
        v_f of tanh(qdot / v_f), rad/s.
    saturation : ndarray, shape (3,)
        Actuator limit on |controller torque|, N m.
    quantisation : ndarray, shape (3,)
        Encoder step, rad (0: none).
    noise_std : ndarray, shape (3,)
        Sensor noise, rad.
    kin_model : int
        ``KIN_SERIAL3R`` or ``KIN_PARALLEL3``.
    kin_params : ndarray, shape (5,)
        serial3r: l1, l2, l3, x0, y0; parallel3: l1, l2, x0, y0, 0 (m).
    elbow : int
        Elbow branch of the inverse kinematics (+1 / -1).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    CA: np.ndarray
    CA2: np.ndarray
    CAB: np.ndarray
    coupling: np.ndarray
    coulomb: np.ndarray
    friction_velocity: float
    saturation: np.ndarray
    quantisation: np.ndarray
    noise_std: np.ndarray
    kin_model: int
    kin_params: np.ndarray
    elbow: int


def joint_state_space(num, den, where: str = "joint") -> tuple[np.ndarray, ...]:
    """State-space realisation (A, B, C) of a strictly proper H(s) of relative degree >= 2.

    Parameters
    ----------
    num, den : array_like
        Descending powers of s; H from N m to rad.
    where : str
        Names the model in error messages.

    Returns
    -------
    A : ndarray, shape (n, n)
    B, C : ndarray, shape (n,)

    Examples
    --------
    >>> A, B, C = joint_state_space([2.0], [0.1, 1.0, 0.0])
    >>> float(C @ A @ B)  # high-frequency gain K / tau
    20.0
    """
    num = np.trim_zeros(np.atleast_1d(np.asarray(num, dtype=float)), "f")
    den = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=float)), "f")
    if num.size == 0 or den.size == 0 or not np.all(np.isfinite(num)) or not np.all(
        np.isfinite(den)
    ):
        raise FrfidError(f"{where}: expected a finite, nonzero transfer function")
    if den.size - num.size < 2:
        raise FrfidError(
            f"{where}: the model needs relative degree >= 2 (torque to angle, like "
            f"K/(s(tau s+1))), got numerator order {num.size - 1}, denominator order {den.size - 1}"
        )
    A, B, C, _ = scipy.signal.tf2ss(num, den)
    return A, B[:, 0], C[0]


def rest_state(A: np.ndarray, C: np.ndarray, q0: float) -> np.ndarray:
    """State at rest with output q0: A x = 0 and C x = q0 (needs a pole at s = 0)."""
    _, sv, vh = np.linalg.svd(A)
    v = vh[-1]
    if sv[-1] > 1e-9 * max(sv[0], 1.0) or abs(C @ v) < 1e-12:
        raise FrfidError(
            "joint model: expected an integrator (a pole at s = 0) to hold a rest angle"
        )
    return v * (q0 / (C @ v))


def _kin_params(robot: Robot) -> tuple[int, np.ndarray]:
    kin = robot.kinematics
    p = np.zeros(5)
    if kin.model == "serial3r":
        p[:3] = kin.link_lengths_m
        p[3:5] = kin.offset_m
        return KIN_SERIAL3R, p
    p[:2] = kin.link_lengths_m
    p[2:4] = kin.offset_m
    return KIN_PARALLEL3, p


def plant_arrays(robot: Robot, fit=None, kind: str = "true") -> PlantArrays:
    """Simulation arrays of one robot.

    Parameters
    ----------
    robot : Robot
        Kinematics and (for ``kind="true"``) the true dynamics and imperfections.
    fit : list of (num, den), optional
        Per joint fitted models (descending powers of s); needed for ``kind="fitted"``.
    kind : {"true", "fitted"}
        ``"true"``: the robot file's linear part (flexible mode, coupling), Coulomb
        friction, actuator saturation, encoder quantisation and sensor noise.
        ``"fitted"``: the fitted models, decoupled, without friction, saturation,
        quantisation or noise (an ideal rig, as the report's simulation).

    Returns
    -------
    PlantArrays
    """
    if kind not in ("true", "fitted"):
        raise FrfidError(f"plant {kind}: expected 'true' or 'fitted'", parameter="plant")
    n = robot.n_joints
    if kind == "true":
        tfs = [j.linear_tf() for j in robot.joints]
        models = [(np.asarray(h.num[0][0], float), np.asarray(h.den[0][0], float)) for h in tfs]
    else:
        if fit is None or len(fit) != n:
            raise FrfidError(f"{robot.name}: plant 'fitted' needs {n} fitted joint models")
        models = [(np.asarray(a, float), np.asarray(b, float)) for a, b in fit]
    realised = [
        joint_state_space(num, den, f"{robot.name} joint {i + 1} ({kind} model)")
        for i, (num, den) in enumerate(models)
    ]
    nx = max(r[0].shape[0] for r in realised)
    A = np.zeros((n, nx, nx))
    B = np.zeros((n, nx))
    C = np.zeros((n, nx))
    for i, (Ai, Bi, Ci) in enumerate(realised):
        m = Ai.shape[0]
        A[i, :m, :m], B[i, :m], C[i, :m] = Ai, Bi, Ci
    CA = np.einsum("ij,ijk->ik", C, A)
    CA2 = np.einsum("ij,ijk->ik", CA, A)
    CAB = np.einsum("ij,ij->i", CA, B)
    if np.any(CAB <= 0):
        raise FrfidError(f"{robot.name}: a joint model has a non-positive high-frequency gain")
    model, p = _kin_params(robot)
    true = kind == "true"
    c = np.ascontiguousarray  # one array layout for every robot: one compiled kernel
    return PlantArrays(
        A=A, B=B, C=C, CA=c(CA), CA2=c(CA2), CAB=c(CAB),
        coupling=c(np.array(robot.coupling, float)) if true else np.eye(n),
        coulomb=np.array([j.coulomb_nm for j in robot.joints]) if true else np.zeros(n),
        friction_velocity=float(robot.friction_velocity_rad_s),
        saturation=(
            np.array([j.saturation_nm for j in robot.joints]) if true else np.full(n, NO_SATURATION)
        ),
        quantisation=np.array([j.quantisation_rad for j in robot.joints]) if true else np.zeros(n),
        noise_std=np.array([j.noise_std_rad for j in robot.joints]) if true else np.zeros(n),
        kin_model=int(model),
        kin_params=p,
        elbow=int(robot.kinematics.elbow),
    )


# --- scalar kernels (numba) -----------------------------------------------------------------


# The kinematics are frfid.kinematics' scalar core, compiled here; a robot is given to the
# kernels as (model, p): KIN_SERIAL3R with p = l1, l2, l3, x0, y0 or KIN_PARALLEL3 with
# p = l1, l2, x0, y0, 0 (m).
_serial_fk = maybe_jit(_serial3r.forward_scalar, inline=True)
_serial_ik = maybe_jit(_serial3r.inverse_scalar, inline=True)
_serial_angles = maybe_jit(_serial3r.trig_angles, inline=True)
_serial_height = maybe_jit(_serial3r.height_scalar, inline=True)
_serial_fk_trig = maybe_jit(_serial3r.forward_trig, inline=True)
_parallel_fk = maybe_jit(_parallel3.forward_scalar, inline=True)
_parallel_ik = maybe_jit(_parallel3.inverse_scalar, inline=True)
_parallel_height = maybe_jit(_parallel3.height_scalar, inline=True)
_parallel_fk_trig = maybe_jit(_parallel3.forward_trig, inline=True)
_serial_ik_trig = maybe_jit(_serial3r.inverse_trig, inline=True, contract=True)
_parallel_ik_trig = maybe_jit(_parallel3.inverse_trig, inline=True, contract=True)
_friction_torque = maybe_jit(friction_torque, inline=True)


@maybe_jit
def pose_scalar(model: int, p: np.ndarray, q0: float, q1: float, q2: float):
    """Forward kinematics (x m, y m, phi rad) of joint angles (rad)."""
    if model == KIN_SERIAL3R:
        return _serial_fk(q0, q1, q2, p[0], p[1], p[2], p[3], p[4])
    return _parallel_fk(q0, q1, q2, p[0], p[1], p[2], p[3])


@maybe_jit(inline=True)
def inverse_scalar(model: int, p: np.ndarray, elbow: int, x: float, y: float, phi: float):
    """Inverse kinematics of a pose (m, m, rad): (t1, t2, t3 rad, ok), not wrapped."""
    if model == KIN_SERIAL3R:
        return _serial_ik(x, y, phi, p[0], p[1], p[2], p[3], p[4], elbow)
    return _parallel_ik(x, y, phi, p[0], p[1], p[2], p[3], elbow)


@maybe_jit(inline=True, contract=True)
def inverse_cached(model: int, p: np.ndarray, elbow: int, x: float, y: float, phi: float,
                   trig: np.ndarray):
    """:func:`inverse_scalar` for the simulator's loop (the kinematics' ``inverse_trig``:
    one atan2, no sin/cos of the elbow; sin/cos of phi from the reference cache ``trig``
    (3, 3), column 0): (t1, t2, t3 rad, ok), the same angles to round-off, possibly 2 pi
    apart (the engine takes the branch nearest its previous set point)."""
    if model == KIN_SERIAL3R:
        sphi, cphi = _sincos(phi, trig, 0)
        return _serial_ik_trig(x, y, sphi, cphi, phi, p[0], p[1], p[2], p[3], p[4], elbow)
    return _parallel_ik_trig(x, y, phi, p[0], p[1], p[2], p[3], elbow)


@maybe_jit(inline=True)
def _height(model, p, sn1, cs1, sn2, cs2, sn3, cs3, qd, jc):
    """Height y (m), ydot (m/s), dJ_c qdot (m/s^2) from the sines and cosines of the
    model's trig angles; J_c into ``jc``."""
    if model == KIN_SERIAL3R:
        y, jc[0], jc[1], jc[2], ydot, djqd = _serial_height(
            sn1, cs1, sn2, cs2, sn3, cs3, qd[0], qd[1], qd[2], p[0], p[1], p[2], p[4])
    else:
        y, jc[0], jc[1], jc[2], ydot, djqd = _parallel_height(
            sn1, cs1, sn2, cs2, sn3, cs3, qd[0], qd[1], qd[2], p[0], p[1], p[3])
    return y, ydot, djqd


@maybe_jit(inline=True)
def contact_height(model: int, p: np.ndarray, q: np.ndarray, qd: np.ndarray, jc: np.ndarray):
    """Height y (m), ydot (m/s) and dJ_c qdot (m/s^2) of the end effector; J_c into ``jc``.

    ``q``, ``qd``: joint angles (rad) and rates (rad/s), shape (3,); ``jc`` (3,) receives
    dy/dq in m/rad.
    """
    if model == KIN_SERIAL3R:
        a1, a2, a3 = _serial_angles(q[0], q[1], q[2])
        return _height(model, p, math.sin(a1), math.cos(a1), math.sin(a2), math.cos(a2),
                       math.sin(a3), math.cos(a3), qd, jc)
    # parallel3: the base angle t1 does not move the height
    return _height(model, p, 0.0, 1.0, math.sin(q[1]), math.cos(q[1]), math.sin(q[2]),
                   math.cos(q[2]), qd, jc)


# Below this angle change (rad) sin/cos are updated by the angle-addition formula with
# Taylor series of sin and cos of the change: truncation < d^6/720 = 1.4e-21, far below
# double rounding, at a few flops instead of a libm call (the plants call this 4x per step).
TRIG_TAYLOR_MAX_RAD = 1e-3


@maybe_jit(inline=True)
def _sincos(a: float, trig: np.ndarray, j: int):
    """(sin a, cos a) from the reference in trig[:, j] = (angle, sin, cos), refreshed when
    a has moved more than TRIG_TAYLOR_MAX_RAD from it."""
    d = a - trig[0, j]
    if abs(d) < TRIG_TAYLOR_MAX_RAD:
        d2 = d * d
        sd = d * (1.0 - d2 / 6.0 * (1.0 - d2 / 20.0))
        cd = 1.0 - d2 / 2.0 * (1.0 - d2 / 12.0)
        return trig[1, j] * cd + trig[2, j] * sd, trig[2, j] * cd - trig[1, j] * sd
    sa = math.sin(a)
    ca = math.cos(a)
    trig[0, j] = a
    trig[1, j] = sa
    trig[2, j] = ca
    return sa, ca


@maybe_jit(inline=True)
def contact_height_cached(model, p, q, qd, jc, trig):
    """:func:`contact_height` with sin/cos from the reference cache ``trig`` (3, 3)."""
    if model == KIN_SERIAL3R:
        a1, a2, a3 = _serial_angles(q[0], q[1], q[2])
        sn1, cs1 = _sincos(a1, trig, 0)
        sn2, cs2 = _sincos(a2, trig, 1)
        sn3, cs3 = _sincos(a3, trig, 2)
        return _height(model, p, sn1, cs1, sn2, cs2, sn3, cs3, qd, jc)
    sn2, cs2 = _sincos(q[1], trig, 1)
    sn3, cs3 = _sincos(q[2], trig, 2)
    return _height(model, p, 0.0, 1.0, sn2, cs2, sn3, cs3, qd, jc)



@maybe_jit(inline=True)
def pose_cached(model, p, q0, q1, q2, trig):
    """:func:`pose_scalar` with sin/cos from the reference cache ``trig`` (3, 3), as
    :func:`contact_height_cached` (the same cache for the same angles: the sines and
    cosines are computed once)."""
    if model == KIN_SERIAL3R:
        a1, a2, a3 = _serial_angles(q0, q1, q2)
        sn1, cs1 = _sincos(a1, trig, 0)
        sn2, cs2 = _sincos(a2, trig, 1)
        sn3, cs3 = _sincos(a3, trig, 2)
        return _serial_fk_trig(sn1, cs1, sn2, cs2, sn3, cs3, a3, p[0], p[1], p[2], p[3], p[4])
    sn2, cs2 = _sincos(q1, trig, 1)
    sn3, cs3 = _sincos(q2, trig, 2)
    return _parallel_fk_trig(sn2, cs2, sn3, cs3, q0, p[0], p[1], p[2], p[3])

# The state orders of frfid's joint models: 2 (rigid joint) and 4 (one flexible mode).
# robot_rates and rk3_step run their bodies with these as constants, which the compiler
# unrolls (the simulator ~10 % faster than with loops over runtime sizes; the same operations,
# so the same numbers); any other order runs the same body with runtime sizes.
#
# An evaluation is split in two: the part that depends on the state alone (q, qdot, J_c,
# the friction, C A^2 x: _rates_state) and the part that depends on the torques
# (_rates_torque). A step whose end derivative is not needed (the last step before the
# torques change, see W_FLAGS) evaluates only the first part and the end force, and the
# next step's first derivative reuses it: the same operations in the same order, so the
# same numbers, at one state evaluation less per robot and control period.


@maybe_jit(inline=True)
def _rates_state(x, C, CA, CA2, CAB, M, coul, vf, model, p, dx, work, n, nx):
    """The state part of :func:`robot_rates`: q, qdot into ``work[0:2]``, J_c and M J_c
    into ``work[2:4]``, the friction into ``dx[:, 0]`` and C A^2 x into ``dx[:, 1]``
    (nx >= 2). Returns y (m), ydot (m/s), dJ_c qdot (m/s^2) and s = J_c G M J_c^T."""
    q = work[0]
    qd = work[1]
    jc = work[2]
    mj = work[3]
    for i in range(n):
        sq = 0.0
        sv = 0.0
        for j in range(nx):
            sq += C[i, j] * x[i, j]
            sv += CA[i, j] * x[i, j]
        q[i] = sq
        qd[i] = sv
    y, ydot, djqd = contact_height_cached(model, p, q, qd, jc, work[4:7])
    s_inv = 0.0
    for i in range(n):
        mji = 0.0
        for k in range(n):
            mji += M[i, k] * jc[k]
        mj[i] = mji
        a = 0.0
        for j in range(nx):
            a += CA2[i, j] * x[i, j]
        s_inv += jc[i] * CAB[i] * mji
        dx[i, 0] = _friction_torque(coul, vf, qd[i], i)
        dx[i, 1] = a
    return y, ydot, djqd, s_inv


@maybe_jit(inline=True)
def _rates_torque(x, u, A, B, CAB, M, env_mode, active, env, dx, work, y, ydot, djqd, s_inv,
                  n, nx, derivative, companion):
    """The torque part of :func:`robot_rates` after :func:`_rates_state` (its results in
    ``dx``, ``work`` and the arguments y, ydot, djqd, s_inv). Returns the normal force F
    (N); with ``derivative``, the state derivative into ``dx`` (else ``dx`` is kept).
    ``companion``: rows 1.. of every A_i are the shift x_r' = x_(r-1) and B_i = e_0
    (scipy's tf2ss form), computed as such (the same values as the full products)."""
    jc = work[2]
    mj = work[3]
    # w = M u - friction + F M J_c^T ; qddot_free = a + G (M u - friction)
    yddot_free = djqd
    for i in range(n):
        mu = 0.0
        for k in range(n):
            mu += M[i, k] * u[k]
        mu = mu - dx[i, 0]
        yddot_free += jc[i] * (dx[i, 1] + CAB[i] * mu)
        if derivative:
            dx[i, 0] = mu
    F = 0.0
    if env_mode == ENV_IMPEDANCE:
        F = impedance_force_solved(y, ydot, yddot_free, s_inv, env[ENV_SURFACE_Y],
                                   env[ENV_STIFFNESS], env[ENV_DAMPING], env[ENV_MASS])
    elif active != 0:
        F = holonomic_multiplier(y - env[ENV_SURFACE_Y], ydot, yddot_free, s_inv,
                                 env[ENV_ALPHA], env[ENV_BETA])
        if F < 0.0:
            F = 0.0
    if not derivative:
        return F
    for i in range(n):
        w = dx[i, 0] + F * mj[i]  # dx[i, 0] holds M u - friction until overwritten here
        if companion:
            acc = B[i, 0] * w
            for j in range(nx):
                acc += A[i, 0, j] * x[i, j]
            dx[i, 0] = acc
            for r in range(1, nx):
                dx[i, r] = x[i, r - 1]
        else:
            for r in range(nx):
                acc = B[i, r] * w
                for j in range(nx):
                    acc += A[i, r, j] * x[i, j]
                dx[i, r] = acc
    return F


@maybe_jit(inline=True)
def _rates(x, u, A, B, C, CA, CA2, CAB, M, coul, vf, model, p, env_mode, active, env, dx, work,
           n, nx):
    """:func:`robot_rates` for x of shape (n, nx)."""
    y, ydot, djqd, s_inv = _rates_state(x, C, CA, CA2, CAB, M, coul, vf, model, p, dx, work,
                                        n, nx)
    companion = work.shape[0] > W_FLAGS and work[W_FLAGS, W_COMPANION] != 0.0
    F = _rates_torque(x, u, A, B, CAB, M, env_mode, active, env, dx, work, y, ydot, djqd,
                      s_inv, n, nx, True, companion)
    return F, y, ydot


@maybe_jit
def companion_form(A, B):
    """Whether every joint's (A_i, B_i) is in scipy's tf2ss form: rows 1.. of A_i the
    shift (exactly 1 below the diagonal, 0 elsewhere) and B_i = (b, 0, ..., 0)."""
    n, nx, _ = A.shape
    for i in range(n):
        for r in range(1, nx):
            if B[i, r] != 0.0:
                return False
            for j in range(nx):
                if A[i, r, j] != (1.0 if j == r - 1 else 0.0):
                    return False
    return True


@maybe_jit(refcounts=False)
def robot_rates(
    x, u, A, B, C, CA, CA2, CAB, M, coul, vf, model, p, env_mode, active, env, dx, work
):
    """State derivative of one robot under held torques u and the environment force.

    Parameters
    ----------
    x : ndarray, shape (3, nx)
        State.
    u : ndarray, shape (3,)
        Applied joint torques (controller + operator), N m.
    A, B, C, CA, CA2, CAB, M, coul, vf, model, p
        The robot's :class:`PlantArrays` fields A, B, C, CA, CA2, CAB, coupling,
        coulomb, friction_velocity, kin_model, kin_params (separate arrays: the kernel
        unpacks the NamedTuple once per call, as every extraction costs a reference
        count).
    env_mode : int
        ``ENV_IMPEDANCE`` or ``ENV_HOLONOMIC``.
    active : int
        Holonomic contact active (1) or not (0); ignored for impedance.
    env : ndarray, shape (7,)
        Layout ``ENV_*``: y_e m, K_e N/m, B_e N s/m, M_e kg, alpha 1/s, beta 1/s,
        boundary layer m.
    dx : ndarray, shape (3, nx)
        Receives the derivative.
    work : ndarray, shape (7, 3) or (W_SIZE, 3)
        Scratch: q, qdot, J_c, M J_c; rows 4-6 the sin/cos reference cache (angle, sin,
        cos) of the contact-height kinematics; optionally row ``W_FLAGS`` (see
        :func:`rk3_step`), whose ``W_COMPANION`` entry says (A, B) is in
        :func:`companion_form`.

    Returns
    -------
    F : float
        Normal force, N (>= 0; holonomic: the multiplier where it pushes).
    y, ydot : float
        Height m and vertical velocity m/s.
    """
    n, nx = x.shape
    if n == 3 and nx == 2:
        return _rates(x, u, A, B, C, CA, CA2, CAB, M, coul, vf, model, p, env_mode, active, env,
                      dx, work, 3, 2)
    if n == 3 and nx == 4:
        return _rates(x, u, A, B, C, CA, CA2, CAB, M, coul, vf, model, p, env_mode, active, env,
                      dx, work, 3, 4)
    return _rates(x, u, A, B, C, CA, CA2, CAB, M, coul, vf, model, p, env_mode, active, env, dx,
                  work, n, nx)


@maybe_jit(inline=True)
def _energy(x, CA, CAB, n, nx):
    """V(x) = sum_i qdot_i^2 / (2 G_i), J: :func:`_energy_stages`'s first value alone
    (the same operations, so the same bits), for the state at the end of a step."""
    v = 0.0
    for i in range(n):
        qd = 0.0
        for j in range(nx):
            qd += CA[i, j] * x[i, j]
        v += 0.5 * qd * qd / CAB[i]
    return v


@maybe_jit(inline=True)
def _energy_stages(x, k1, k2, k3, h, CA, CAB, n, nx):
    """V(x) and dV/dt at the three Bogacki-Shampine stages (see :func:`rk3_step`), J, W.

    Stage states x, x + h/2 k1, x + 3h/4 k2 with derivatives k1, k2, k3.
    """
    v0 = 0.0
    p1 = 0.0
    p2 = 0.0
    p3 = 0.0
    for i in range(n):
        qd1 = 0.0
        qd2 = 0.0
        qd3 = 0.0
        a1 = 0.0
        a2 = 0.0
        a3 = 0.0
        for j in range(nx):
            c = CA[i, j]
            qd1 += c * x[i, j]
            qd2 += c * (x[i, j] + 0.5 * h * k1[i, j])
            qd3 += c * (x[i, j] + 0.75 * h * k2[i, j])
            a1 += c * k1[i, j]
            a2 += c * k2[i, j]
            a3 += c * k3[i, j]
        v0 += 0.5 * qd1 * qd1 / CAB[i]
        p1 += qd1 * a1 / CAB[i]
        p2 += qd2 * a2 / CAB[i]
        p3 += qd3 * a3 / CAB[i]
    return v0, p1, p2, p3


@maybe_jit(inline=True)
def _rk3(x, u, h, A, B, C, CA, CA2, CAB, M, coul, vf, model, p, env_mode, active, env, k1, k2,
         k3, xt, work, rs, n, nx):
    """:func:`rk3_step` for x of shape (n, nx).

    The full evaluations (the start derivative when it is not reused, the two inner
    stages, the end derivative) run in one loop with one inlined :func:`_rates`: a call
    of the compiled :func:`robot_rates` passes each of its 13 arrays as unpacked fields
    (~120 words on the stack), which cost a sixth of the simulator's time at 12 calls
    per sample, and inlining it four times quadruples the compile."""
    c = rs[RS_Y] - env[ENV_SURFACE_Y]
    cdot = rs[RS_YDOT]
    touching = active
    if active == 0 and c <= 0.0:
        touching = 1
    elif active != 0 and c > env[ENV_LAYER]:
        touching = 0
    flags = work.shape[0] >= W_SIZE
    companion = flags and work[W_FLAGS, W_COMPANION] != 0.0
    last = flags and work[W_FLAGS, W_LAST] != 0.0
    track_energy = rs.shape[0] >= RS_SIZE
    stage = 1  # 0: the start derivative into k1, 1 and 2: k2 and k3, 3: the end one into k1
    F = 0.0
    if rs[RS_VALID] == 0.0 or touching != active:
        if flags and work[W_FLAGS, W_CACHED] != 0.0:
            # the state part of the last step's end, kept in k1 and work (same state)
            F = _rates_torque(x, u, A, B, CAB, M, env_mode, touching, env, k1, work, rs[RS_Y],
                              rs[RS_YDOT], work[W_CACHE, 0], work[W_CACHE, 1], n, nx, True,
                              companion)
        else:
            stage = 0
    else:
        F = rs[RS_FORCE]
    F_end = 0.0
    y_end = 0.0
    ydot_end = 0.0
    v0 = p1 = p2 = p3 = 0.0
    while stage < 4:
        src = xt
        dst = k1
        if stage == 0:
            src = x
        elif stage == 1:
            if flags:
                work[W_FLAGS, W_CACHED] = 0.0  # the stages overwrite work
            for i in range(n):
                for j in range(nx):
                    xt[i, j] = x[i, j] + 0.5 * h * k1[i, j]
            dst = k2
        elif stage == 2:
            for i in range(n):
                for j in range(nx):
                    xt[i, j] = x[i, j] + 0.75 * h * k2[i, j]
            dst = k3
        else:
            if track_energy:
                v0, p1, p2, p3 = _energy_stages(x, k1, k2, k3, h, CA, CAB, n, nx)
            for i in range(n):
                for j in range(nx):
                    x[i, j] += h * (2.0 / 9.0 * k1[i, j] + 1.0 / 3.0 * k2[i, j]
                                    + 4.0 / 9.0 * k3[i, j])
            if track_energy:
                v1 = _energy(x, CA, CAB, n, nx)
                rs[RS_DRIFT] += (v1 - v0) - h * (2.0 / 9.0 * p1 + 1.0 / 3.0 * p2 + 4.0 / 9.0 * p3)
                rs[RS_THROUGHPUT] += h * (2.0 / 9.0 * abs(p1) + 1.0 / 3.0 * abs(p2)
                                          + 4.0 / 9.0 * abs(p3))
            if last:
                break
            src = x
        f_s, y_s, ydot_s = _rates(src, u, A, B, C, CA, CA2, CAB, M, coul, vf, model, p, env_mode,
                                  touching, env, dst, work, n, nx)
        if stage == 0:
            F = f_s
        elif stage == 3:
            F_end = f_s
            y_end = y_s
            ydot_end = ydot_s
        stage += 1
    if last:
        # the torques change after this step: its end derivative is not needed, only the
        # end force, height and rate; the state part stays for the next step
        y_end, ydot_end, djqd, s_inv = _rates_state(x, C, CA, CA2, CAB, M, coul, vf, model, p,
                                                    k1, work, n, nx)
        F_end = _rates_torque(x, u, A, B, CAB, M, env_mode, touching, env, k1, work, y_end,
                              ydot_end, djqd, s_inv, n, nx, False, companion)
        work[W_CACHE, 0] = djqd
        work[W_CACHE, 1] = s_inv
        work[W_FLAGS, W_CACHED] = 1.0
        rs[RS_VALID] = 0.0
    else:
        rs[RS_VALID] = 1.0
    rs[RS_FORCE] = F_end
    rs[RS_Y] = y_end
    rs[RS_YDOT] = ydot_end
    return (F if F > 0.0 else 0.0), touching, c, cdot, (F_end if F_end > 0.0 else 0.0)


@maybe_jit(refcounts=False)
def rk3_step(
    x, u, h, A, B, C, CA, CA2, CAB, M, coul, vf, model, p, env_mode, active, env,
    k1, k2, k3, xt, work, rs,
):
    """One Bogacki-Shampine (ode3) step of length h (s) for one robot, in place on x.

    Touching (decided at the start of the step, both models): the robot starts touching
    when it reaches the surface (c <= 0) and stops when it leaves the boundary layer
    (c > delta, ``env[6]``), so resting on the surface at zero force is one contact, not
    a flicker. Holonomic: while touching, the multiplier is applied where it pushes
    (lambda > 0) and is zero where it would pull, so the surface never holds the robot.
    Impedance: the force is the model's (zero above the surface) whatever the flag.

    First same as last: the derivative at the new state (the method's fourth stage) is
    left in ``k1`` for the next step, which reuses it unless the torques changed (the
    caller sets ``rs[0] = 0``) or the touching state changes.

    Energy balance (when ``rs`` has 6 entries): the joint energy
    V(x) = sum_i qdot_i^2 / (2 G_i) (G_i = C_i A_i B_i, so 1/G_i is the joint's
    high-frequency inertia, kg m^2; for a fitted K/(s(tau s+1)) it is tau/K and V is the
    kinetic energy) obeys dV/dt = sum_i qdot_i qddot_i / G_i = (power of the torques, the
    friction and the environment) - (power absorbed by the joint model: the viscous
    damping qdot^2/K for a rigid joint). ``rs[4]`` accumulates the drift
    (V(x_end) - V(x_start)) - h (2/9 V'_1 + 1/3 V'_2 + 4/9 V'_3), the change of V minus
    the power balance integrated with the method's own stages (zero for the exact
    solution; O(h^3) over a run); ``rs[5]`` accumulates h sum b_i |V'_i| (J), the energy
    throughput it is to be compared with.

    Parameters
    ----------
    x : ndarray, shape (3, nx)
        State, advanced in place.
    u : ndarray, shape (3,)
        Joint torques held over the step, N m.
    h : float
        Step, s.
    A, B, C, CA, CA2, CAB, M, coul, vf, model, p
        The robot, as :func:`robot_rates`.
    env_mode, active, env
        As :func:`robot_rates` (``active``: the touching state before the step).
    k1, k2, k3, xt : ndarray, shape (3, nx)
        Stage scratch; ``k1`` carries the derivative at the state between calls.
    work : ndarray, shape (7, 3) or (W_SIZE, 3)
        Scratch of :func:`robot_rates` (rows 4-6 its sin/cos cache; start with
        ``work[4] = 1e9``). With W_SIZE rows (the engine's), row ``W_FLAGS`` holds
        flags (1.0 / 0.0): ``W_COMPANION`` (set by the caller) (A, B) is in
        :func:`companion_form`; ``W_LAST`` (set by the caller) the torques change after
        this step, so its end derivative is not computed (``rs[0]`` is left 0) and the
        state part of the end evaluation is kept (``W_CACHED``, set here; row
        ``W_CACHE`` and ``k1``) for the next step's first derivative. Start with row
        ``W_FLAGS`` zero but for ``W_COMPANION``.
    rs : ndarray, shape (4,) or (6,)
        In/out, layout ``RS_*``: k1 valid (1/0), force in k1 (N), height y (m) and
        ydot (m/s) at x; optionally the energy drift and throughput (J, accumulated).

    Returns
    -------
    F : float
        Normal force at the start of the step, N (>= 0).
    touching : int
        The touching state used for the step.
    c, cdot : float
        Constraint y - y_e (m) and its rate (m/s) at the start of the step.
    F_end : float
        Normal force at the end of the step (torques held), N (>= 0).
    """
    n, nx = x.shape
    if n == 3 and nx == 2:
        return _rk3(x, u, h, A, B, C, CA, CA2, CAB, M, coul, vf, model, p, env_mode, active, env,
                    k1, k2, k3, xt, work, rs, 3, 2)
    if n == 3 and nx == 4:
        return _rk3(x, u, h, A, B, C, CA, CA2, CAB, M, coul, vf, model, p, env_mode, active, env,
                    k1, k2, k3, xt, work, rs, 3, 4)
    return _rk3(x, u, h, A, B, C, CA, CA2, CAB, M, coul, vf, model, p, env_mode, active, env, k1,
                k2, k3, xt, work, rs, n, nx)
