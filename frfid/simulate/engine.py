"""The closed-loop bilateral teleoperation simulator (report Fig. 3.1).

Seven parts, all at the control rate (default 1 kHz) except the plants, which are
integrated with ode3 (Bogacki-Shampine) substeps between samples, torques held:

1. operator: PID on the master joint angles toward the desired angles (master inverse
   kinematics of the scenario's Bezier pose trajectory) plus PID on the master force
   toward the desired force, the latter through the master constraint Jacobian;
2. master controller: tau_mc = tau_imc + tau_fm, internal model control
   (comp L(s)/H_fit(s) on the encoder angles) and a PI(D) force controller on
   F_s - F_m through J_c,m^T;
3. master robot and 4. master virtual environment (:mod:`frfid.simulate.plant`,
   :mod:`frfid.simulate.environment`);
5. slave controller: master pose (forward kinematics of the master encoder angles) ->
   slave inverse kinematics (orientation from the master) -> the tuned position
   controllers; in holonomic contact their torques are projected by JSOM
   P = I - J_c^T (J_c J_c^T)^-1 J_c; plus a PI(D) force controller on F_m - F_s through
   J_c,s^T;
6. slave robot and 7. slave virtual environment.

For the flat surface the normal row of a robot's Jacobian J^T [0, F, 0] and the
constraint Jacobian J_c^T F are the same vector, so both environments map forces with
J_c = dy/dq.

Sampling: at t_k the controllers read the encoder angles (true angles quantised to the
encoder step plus white sensor noise) and the forces both virtual environments computed
at t_k (with the torques of the previous period); their torques act during
[t_k, t_k+1). Controller torques saturate at the actuator limits; the operator's do not.

The sample loop is one numba-compiled function (:func:`_kernel`); ``use_numba=False``
runs the same Python code uncompiled (and ``FRFID_NO_NUMBA=1`` makes every helper plain
Python too), with the same numbers.

Kernel data (``_kernel(k_start, k_stop, epoch, settings, master, slave, ctrl, signals,
state, out, channel, scratch)``; NamedTuples of arrays, which numba takes as single
arguments)::

    settings  LoopSettings     dt (s), substeps, env_mode, env (ENV_* layout of plant.py)
    master    PlantArrays      the master robot (plant.py): A, B, C, ..., kinematics
    slave     PlantArrays      the slave robot
    ctrl      ControllerArrays filter bank b, a, z (rows F_OP_POS, F_IMC, F_S_POS) and the
                               force PIDs pid (rows P_OPERATOR, P_MASTER, P_SLAVE; columns
                               PID_*) with their state pid_state
    signals   Signals          inputs indexed by sample k: operator joint set points,
                               desired force, sensor noise of each robot
    state     LoopState        carried from call to call: plant states, step records
                               (RS_* layout), st (ST_* layout), diag (D_* layout)
    out       Outputs          the recorded samples (written at index k)
    channel   ChannelArrays    the communication channel: schedules, the sent packets,
                               the energy state (CH_* layout)
    scratch   Scratch          the working arrays, zeroed for each call (the kernel is
                               compiled without reference counts and allocates nothing)

Communication points (where a channel with delay, loss or passivity control goes)::

    M2S  master -> slave: ``m2s_sent`` = [x, y, phi, F_m] (M2S_* layout): the pose of
         the master's measured joint angles and the master's force, as the master side
         sends them at t_k; the slave controller reads only ``m2s_recv``.
    S2M  slave -> master: ``s2m_sent`` = [F_s] (S2M_* layout): the slave's force; the
         master controller reads only ``s2m_recv``.

Between "sent" and "received" the kernel calls :func:`_channel`: every sent packet is
kept in a history (``ChannelArrays``) with the sender's channel input energy, and the
receiver reads the packet the schedule of :mod:`frfid.simulate.channel` names for
sample k (constant delay, jitter, loss, sample-and-hold); with the scenario's default
ideal channel that is the packet sent at k, so the numbers are those of the ideal link.
The passivity observer (always) and controller (``[channel] passivity = "tdpa"``, in
its delayed two-port form) act on the torques the received data produce
(:func:`_passivity`).
"""

from __future__ import annotations

import math
import pickle
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from frfid.errors import FrfidError
from frfid.jitcache import maybe_jit
from frfid.kinematics import kinematics_for
from frfid.kinematics.common import UnreachablePoseError
from frfid.robots import Robot
from frfid.simulate.channel import (
    PASSIVITY_NONE,
    PASSIVITY_TDPA,
    PASSIVITY_WAVE,
    ChannelParams,
    receive_schedule,
)
from frfid.simulate.controllers import FilterBank, Models, filter_step, imc_tf
from frfid.simulate.packed import (
    R_DIAG,
    R_FIXED,
    R_Q,
    R_RS,
    R_STATE_OK,
    R_U,
    RD_PENETRATION,
    RD_RATE,
    RD_STARTS,
    RD_VIOLATION,
    STATE_LIMIT,
    STD_ORDERS,
    _pack,
    record_size,
    robot_period,
    robot_period_std,
)
from frfid.simulate.plant import (
    ENV_ALPHA,
    ENV_BETA,
    ENV_DAMPING,
    ENV_HOLONOMIC,
    ENV_IMPEDANCE,
    ENV_LAYER,
    ENV_MASS,
    ENV_SIZE,
    ENV_STIFFNESS,
    ENV_SURFACE_Y,
    RS_DRIFT,
    RS_SIZE,
    RS_THROUGHPUT,
    RS_Y,
    PlantArrays,
    companion_form,
    contact_height_cached,
    inverse_cached,
    plant_arrays,
    pose_cached,
    rest_state,
)
from frfid.simulate.record import SimResult
from frfid.simulate.scenario import ENVIRONMENTS, Scenario, scenario_trajectory

__all__ = [
    "ControllerArrays",
    "LoopSettings",
    "LoopState",
    "Outputs",
    "SimResult",
    "Signals",
    "run_scenario",
]

# kernel status codes
OK = 0
DIVERGED_MASTER = 1
DIVERGED_SLAVE = 2
UNREACHABLE = 3

# a contact force beyond this counts as diverged (the scenario's forces are tens of N)
MAX_FORCE_N = 1e5
# a plant state entry beyond this counts as diverged (checked by packed.robot_period)
MAX_STATE = STATE_LIMIT
# energy-balance drift (fraction of the energy moved) above which the integration is
# flagged as too coarse: ode3 at the default 0.5 ms step stays near 1e-5 on the report
# scenario; 1e-3 means the step is ~5x too long for the plant's fastest modes
ENERGY_DRIFT_LIMIT = 1e-3
# kernel epochs (one simulated second each) per kernel call: progress and Ctrl-C every ~8 s
# simulated (a few tens of ms)
CALL_EPOCHS = 8



# --- kernel data --------------------------------------------------------------------------

# filter bank rows
F_OP_POS = 0  # 0..2 operator position PIDs
F_IMC = 3  # 3..5 master internal model controllers
F_S_POS = 6  # 6..8 slave position controllers
# force PID rows of ControllerArrays.pid / pid_state
P_OPERATOR = 0
P_MASTER = 1
P_SLAVE = 2
# columns of ControllerArrays.pid
PID_KP, PID_KI, PID_KD, PID_TF, PID_FEEDFORWARD = 0, 1, 2, 3, 4
# LoopState.st
ST_F_M = 0  # master normal force at t_k, N
ST_F_S = 1  # slave normal force at t_k, N
ST_TOUCH_M = 2  # master touching flag (0/1)
ST_TOUCH_S = 3  # slave touching flag
ST_QREF = 4  # 4..6 slave joint set point (continuous branch), rad
ST_SIZE = 7
# LoopState.diag (integration-step level, see run_scenario's diagnostics)
D_VIOLATION_M = 0  # max |c| while the holonomic constraint holds, m
D_VIOLATION_S = 1
D_PENETRATION_M = 2  # max penetration -c, m
D_PENETRATION_S = 3
D_STARTS_M = 4  # contact starts
D_STARTS_S = 5
D_RATE_M = 6  # max |cdot| while the constraint holds, m/s
D_RATE_S = 7
D_SIZE = 8
# communication points
M2S_X, M2S_Y, M2S_PHI, M2S_F = 0, 1, 2, 3  # m, m, rad, N
M2S_U = 4  # wave variable u_m, sqrt(W) (0 unless passivity = "wave")
M2S_SIZE = 5
S2M_F = 0  # N
S2M_V = 1  # wave variable v_s, sqrt(W)
S2M_SIZE = 2
# channel energy state (ChannelArrays.energy), J; previous encoder angles, rad
CH_IN_M, CH_OUT_M, CH_IN_S, CH_OUT_S, CH_DISS_M, CH_DISS_S = 0, 1, 2, 3, 4, 5
CH_QPREV_M, CH_QPREV_S = 6, 9  # 3 each
# wave channel (passivity = "wave"): port energies, J; the master's previous normal
# position (m) and filtered normal velocity (m/s); the slave's normal set point (m); the
# index of the last packet used each way (-1: none)
CH_WAVE_IN, CH_WAVE_OUT = 12, 13
CH_WAVE_YPREV, CH_WAVE_XDOT, CH_WAVE_YSET = 14, 15, 16
CH_WAVE_USED_M2S, CH_WAVE_USED_S2M = 17, 18
CH_SIZE = 19
# ChannelArrays.wave: impedance b (N s/m), velocity filter coefficient, drift gain (1/s)
WV_B, WV_FILTER, WV_DRIFT = 0, 1, 2
WV_SIZE = 3


class LoopSettings(NamedTuple):
    """Scalars and environment parameters of one run.

    Attributes
    ----------
    dt : float
        Control period, s.
    substeps : int
        ode3 steps per control period.
    env_mode : int
        ``ENV_IMPEDANCE`` or ``ENV_HOLONOMIC``.
    env : ndarray, shape (7,)
        Environment parameters, layout ``plant.ENV_*``.
    """

    dt: float
    substeps: int
    env_mode: int
    env: np.ndarray


class ControllerArrays(NamedTuple):
    """The discrete controllers: the SISO filter bank and the three force PIDs.

    Attributes
    ----------
    b, a : ndarray, shape (9, L)
        Filter coefficients (rows ``F_*``), see :func:`frfid.simulate.controllers.filter_step`.
    z : ndarray, shape (9, L - 1)
        Filter states (in/out).
    pid : ndarray, shape (3, 5)
        Rows ``P_*``: kp, ki, kd, tf (s), feedforward (columns ``PID_*``).
    pid_state : ndarray, shape (3, 3)
        Per row: integral, previous error, derivative (in/out).
    """

    b: np.ndarray
    a: np.ndarray
    z: np.ndarray
    pid: np.ndarray
    pid_state: np.ndarray


class Signals(NamedTuple):
    """The run's inputs, indexed by sample k.

    Attributes
    ----------
    q_operator : ndarray, shape (N, 3)
        Operator's master joint set points, rad.
    force_desired : ndarray, shape (N,)
        Operator's desired force, N.
    noise_master, noise_slave : ndarray, shape (N, 3)
        Sensor noise added to each robot's encoder angles, rad.
    force_on : ndarray, shape (N,)
        1.0 where the operator's force PID may act (while touching), else 0.0
        (:func:`_operator_force_gate`).
    """

    q_operator: np.ndarray
    force_desired: np.ndarray
    noise_master: np.ndarray
    noise_slave: np.ndarray
    force_on: np.ndarray


class LoopState(NamedTuple):
    """What the kernel carries from one call to the next (all in/out).

    Attributes
    ----------
    x_master, x_slave : ndarray, shape (3, nx)
        Plant states.
    rs_master, rs_slave : ndarray, shape (6,)
        Step records, layout ``plant.RS_*``.
    st : ndarray, shape (7,)
        Layout ``ST_*``: forces, touching flags, slave set point.
    diag : ndarray, shape (8,)
        Layout ``D_*``: integration-step diagnostics.
    """

    x_master: np.ndarray
    x_slave: np.ndarray
    rs_master: np.ndarray
    rs_slave: np.ndarray
    st: np.ndarray
    diag: np.ndarray


class ChannelArrays(NamedTuple):
    """The communication channel of one run (:mod:`frfid.simulate.channel`).

    Attributes
    ----------
    mode : int
        ``PASSIVITY_NONE``, ``PASSIVITY_TDPA`` or ``PASSIVITY_WAVE``.
    recv_m2s, recv_s2m : ndarray of int64, shape (N,)
        Per receive sample the index of the packet in use (-1: none yet).
    hist_m2s : ndarray, shape (P, M2S_SIZE + 1)
        Sent master packets, last column the master's channel input energy (J): packet k
        in row ``k & mask``.
    hist_s2m : ndarray, shape (P, S2M_SIZE + 1)
        Sent slave packets, last column the slave's channel input energy (J), the same way.
    init_m2s, init_s2m : ndarray
        What a receiver holds before the first packet arrives.
    energy : ndarray, shape (CH_SIZE,)
        Layout ``CH_*`` (in/out).
    max_damping : float
        Bound of the passivity controller's damping, N m s/rad.
    wave : ndarray, shape (WV_SIZE,)
        The wave channel's parameters, layout ``WV_*``.
    mask : int
        Row of packet k in the histories: ``k & mask``. -1 keeps every packet (P = N: the
        wave channel's energy balance reads them after the run); otherwise P is a power of
        two above the schedules' longest lag (a receiver never reads a packet older than
        that) and the histories are rings (P = 1 for the ideal link), which spares the run
        the first touch of ~3.5 MB of pages.
    """

    mode: int
    recv_m2s: np.ndarray
    recv_s2m: np.ndarray
    hist_m2s: np.ndarray
    hist_s2m: np.ndarray
    init_m2s: np.ndarray
    init_s2m: np.ndarray
    energy: np.ndarray
    max_damping: float
    wave: np.ndarray
    mask: int


# rows of Scratch.vec
V_QM, V_QS, V_ZERO, V_JCM, V_JCS, V_TAU_O, V_TAU_M, V_TAU_S, V_TAU_P, V_E_S, V_U_M = range(11)
V_VM, V_VS, V_TAU_FB, V_TAU_FS = 11, 12, 13, 14
V_SIZE = 15


class Scratch(NamedTuple):
    """The kernel's working arrays, zeroed at each epoch's start (the kernel allocates
    nothing; :func:`_fresh_start`).

    Attributes
    ----------
    robots : ndarray, shape (2, record_size(max nx))
        Each robot's record (master, slave; :mod:`frfid.simulate.packed`): parameters,
        state, ode3 stages, step record and diagnostics, packed at the start of a call.
    vec : ndarray, shape (V_SIZE, 3)
        The loop's 3-vectors (rows ``V_*``): encoder angles, J_c, torques, velocities.
    m2s, s2m : ndarray, shape (2, M2S_SIZE) and (2, S2M_SIZE)
        The packets at the communication points: row 0 sent, row 1 received.
    trig : ndarray, shape (5, 3, 3)
        The sin/cos reference caches (:func:`frfid.simulate.plant.pose_cached`) of the
        kinematics of the measured angles (master, slave), of the recorded true angles
        (master, slave) and of the slave's inverse kinematics (the received phi).
    """

    robots: np.ndarray
    vec: np.ndarray
    m2s: np.ndarray
    s2m: np.ndarray
    trig: np.ndarray


def kernel_orders(nx_master: int, nx_slave: int) -> bool | None:
    """The kernel's ``orders`` argument: ``None`` when both state orders are in
    :data:`frfid.simulate.packed.STD_ORDERS` (the kernel compiled with the two
    order-specific robot periods only), else ``True`` (with the generic one)."""
    return None if nx_master in STD_ORDERS and nx_slave in STD_ORDERS else True


def _scratch(nx_master: int, nx_slave: int) -> Scratch:
    return Scratch(np.zeros((2, record_size(max(nx_master, nx_slave)))), np.zeros((V_SIZE, 3)),
                   np.zeros((2, M2S_SIZE)), np.zeros((2, S2M_SIZE)), np.zeros((5, 3, 3)))


class Outputs(NamedTuple):
    """The recorded samples: the :class:`SimResult` fields the kernel writes (same names,
    shapes and units; a NamedTuple, which numba takes, where SimResult is a dataclass)."""

    master_q: np.ndarray
    slave_q: np.ndarray
    master_pose: np.ndarray
    slave_pose: np.ndarray
    master_force: np.ndarray
    slave_force: np.ndarray
    master_torque: np.ndarray
    slave_torque: np.ndarray
    operator_torque: np.ndarray
    contact: np.ndarray


# --- the kernel ---------------------------------------------------------------------------

# The loop's own arithmetic, like the plants' (frfid.simulate.packed), with fused
# multiply-adds (maybe_jit(contract=True)): one rounding where the uncompiled path has two.
_filter_step = maybe_jit(getattr(filter_step, "py_func", filter_step), inline=True,
                         contract=True)



@maybe_jit(inline=True, contract=True)
def _measure(rec, quant, noise, k, out):
    """Encoder angles: the true angles (the record's q = C x, :mod:`frfid.simulate.packed`)
    quantised, plus the sensor noise of sample k."""
    for i in range(3):
        q = rec[R_Q + i]
        if quant[i] > 0.0:
            q = math.floor(q / quant[i] + 0.5) * quant[i]
        out[i] = q + noise[k, i]


@maybe_jit(inline=True, contract=True)
def _true_angles(x, C, rec):
    """q = C x into the record's R_Q (what a control period leaves there, the same
    operations: packed._state_part)."""
    n, nx = x.shape
    for i in range(n):
        q = 0.0
        for j in range(nx):
            q += C[i, j] * x[i, j]
        rec[R_Q + i] = q


@maybe_jit(inline=True, contract=True)
def _shift_near(a, ref):
    return a + 2.0 * math.pi * math.floor((ref - a) / (2.0 * math.pi) + 0.5)


@maybe_jit(inline=True, contract=True)
def _unilateral_project(jc, nn, v):
    """JSOM P v = v - J_c^T (J_c J_c^T)^-1 J_c v, applied only when J_c v < 0.

    J_c v < 0 is the part of v that moves or pushes the end effector into the surface;
    the part that lifts it off is kept, so the slave can follow the master away.
    """
    proj = (jc[0] * v[0] + jc[1] * v[1] + jc[2] * v[2]) / nn
    if proj < 0.0:
        for i in range(3):
            v[i] -= jc[i] * proj


@maybe_jit(inline=True, contract=True)
def _force_pid(gains, state, row, e, enabled, dt):
    """Discrete PID (trapezoidal integral, Tustin filtered derivative) with gating.

    gains[row] = kp, ki, kd, tf, feedforward; state[row] = integral, previous error,
    derivative. Disabled: output 0 and the state reset (no wind-up while it cannot act).
    """
    if not enabled:
        state[row, 0] = 0.0
        state[row, 1] = e
        state[row, 2] = 0.0
        return 0.0
    kp = gains[row, PID_KP]
    ki = gains[row, PID_KI]
    kd = gains[row, PID_KD]
    tf = gains[row, PID_TF]
    state[row, 0] += 0.5 * ki * dt * (e + state[row, 1])
    state[row, 2] = ((2.0 * tf - dt) * state[row, 2] + 2.0 * kd * (e - state[row, 1])) / (
        2.0 * tf + dt
    )
    state[row, 1] = e
    return kp * e + state[row, 0] + state[row, 2]


@maybe_jit(inline=True, contract=True)
def _channel(k, sent, energy_in, hist, recv, init, received, mask):
    """Send packet k (with the sender's input energy) into row ``k & mask`` of the
    history and receive the scheduled one.

    Returns the channel input energy of the other side as received, J.
    """
    n = sent.shape[0]
    row = k & mask
    for i in range(n):
        hist[row, i] = sent[i]
    hist[row, n] = energy_in
    j = recv[k]
    if j < 0:
        for i in range(n):
            received[i] = init[i]
        return init[n]
    row = j & mask
    for i in range(n):
        received[i] = hist[row, i]
    return hist[row, n]


@maybe_jit(inline=True, contract=True)
def _velocity(q, energy, at, k, v, dt):
    """Backward-difference joint velocity of the encoder angles (0 at k = 0), rad/s."""
    for i in range(3):
        v[i] = (q[i] - energy[at + i]) / dt if k > 0 else 0.0
        energy[at + i] = q[i]


@maybe_jit(inline=True, contract=True)
def _passivity(tau, v, dt, budget, energy, i_out, i_diss, max_damping, control):
    """Time-domain passivity observer and controller at one port of the channel.

    The port power P = tau . v (tau the torque the received data produce, v the joint
    velocity): P > 0 adds to the port's output energy ``energy[i_out]``, P < 0 to its
    input energy ``energy[i_out - 1]``. With ``control``, when the output would exceed
    ``budget`` (the energy available to this port, J) by the excess -W, the damping
    -alpha v is added with Hannaford & Ryu's alpha = -W / (dt |v|^2), bounded by
    ``max_damping``. The dissipated energy is accumulated in ``energy[i_diss]``.
    """
    p = tau[0] * v[0] + tau[1] * v[1] + tau[2] * v[2]
    if control and p > 0.0:
        w = budget - (energy[i_out] + p * dt)
        vv = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
        if w < 0.0 and vv > 0.0:
            alpha = min(-w / (dt * vv), max_damping)
            for i in range(3):
                tau[i] -= alpha * v[i]
            energy[i_diss] += alpha * vv * dt
            p = tau[0] * v[0] + tau[1] * v[1] + tau[2] * v[2]
    if p > 0.0:
        energy[i_out] += p * dt
    else:
        energy[i_out - 1] -= p * dt


@maybe_jit(inline=True, contract=True)
def _wave_fresh(recv, k, energy, at):
    """True when the packet scheduled at receive sample k was not used before.

    A wave receiver uses each packet once: a held (repeated) or missing packet reads as
    the zero wave, which carries no energy, so loss and jitter cannot make the wave
    channel active (a repeated wave could).
    """
    j = recv[k]
    if j < 0 or j == energy[at]:
        return False
    energy[at] = j
    return True


@maybe_jit(inline=True, contract=True)
def _wave_master(k, y, v_rx, wave, energy, dt):
    """The master side of the wave channel (Niemeyer & Slotine) on the normal direction.

    The master's velocity into the surface xdot = -dy/dt (backward difference of its
    measured normal position ``y`` (m), first-order low-pass) and the received wave
    ``v_rx`` give the channel's force on the master F = b xdot - sqrt(2b) v (N) and the
    wave sent, u = sqrt(2b) xdot - v; the port power F xdot = (u^2 - v^2) / 2 (W) is
    added to ``energy[CH_WAVE_IN]``. Returns (-sqrt(2b) v, b xdot, u): the master applies
    F as the set point -sqrt(2b) v of its force loop (the report's architecture: the
    slave's force, delayed) and the wave damping b xdot as a force of its own.
    """
    b = wave[WV_B]
    sb = math.sqrt(2.0 * b)
    raw = -(y - energy[CH_WAVE_YPREV]) / dt if k > 0 else 0.0
    energy[CH_WAVE_YPREV] = y
    xd = energy[CH_WAVE_XDOT] + wave[WV_FILTER] * (raw - energy[CH_WAVE_XDOT])
    energy[CH_WAVE_XDOT] = xd
    f = b * xd - sb * v_rx
    energy[CH_WAVE_IN] += f * xd * dt
    return -sb * v_rx, b * xd, sb * xd - v_rx


@maybe_jit(inline=True, contract=True)
def _wave_slave(u_rx, f_s, y_rx, wave, energy, dt):
    """The slave side of the wave channel, impedance-matched: returns its normal set point, m.

    From the received wave ``u_rx`` and the slave's contact force ``f_s`` (N): the
    commanded velocity into the surface xdot_d = (sqrt(2b) u - F_s) / (2b) (m/s), the
    port force F_s + b xdot_d of the matching damper b in parallel with the slave (so
    that the returned wave v_s = -F_s / sqrt(2b) carries no reflection of u), whose
    power (u^2 - v_s^2) / 2 is added to ``energy[CH_WAVE_OUT]``; the set point integrates
    -xdot_d, plus the drift correction gain * (y_rx - set point) toward the master's
    received normal position ``y_rx`` (m).
    """
    b = wave[WV_B]
    xd = (math.sqrt(2.0 * b) * u_rx - f_s) / (2.0 * b)
    energy[CH_WAVE_OUT] += (f_s + b * xd) * xd * dt
    y = energy[CH_WAVE_YSET]
    y += -xd * dt + wave[WV_DRIFT] * dt * (y_rx - y)
    energy[CH_WAVE_YSET] = y
    return y


@maybe_jit(inline=True, contract=True)
def _slave_set_point(model, p, elbow, m2s, st, trig):
    """Slave joint set point from the received master pose (slave IK of kinematics
    ``model``, parameters ``p``, sin/cos cache ``trig``, the branch nearest the previous
    set point) into st[ST_QREF:]; False when unreachable."""
    r0, r1, r2, ok = inverse_cached(model, p, elbow, m2s[M2S_X], m2s[M2S_Y], m2s[M2S_PHI],
                                    trig)
    if not ok:
        return False
    st[ST_QREF] = _shift_near(r0, st[ST_QREF])
    st[ST_QREF + 1] = _shift_near(r1, st[ST_QREF + 1])
    st[ST_QREF + 2] = _shift_near(r2, st[ST_QREF + 2])
    return True


@maybe_jit(inline=True, contract=True)
def _diag_to_records(diag, rec_m, rec_s):
    """The integration-step diagnostics so far (D_* layout) into both robots' records."""
    for side, rec in ((0, rec_m), (1, rec_s)):
        rec[R_DIAG + RD_VIOLATION] = diag[D_VIOLATION_M + side]
        rec[R_DIAG + RD_PENETRATION] = diag[D_PENETRATION_M + side]
        rec[R_DIAG + RD_STARTS] = diag[D_STARTS_M + side]
        rec[R_DIAG + RD_RATE] = diag[D_RATE_M + side]


@maybe_jit(inline=True, contract=True)
def _unpack_state(rec, x):
    """The record's state into x (3, nx)."""
    n, nx = x.shape
    for i in range(n):
        for j in range(nx):
            x[i, j] = rec[R_FIXED + i * nx + j]


@maybe_jit(inline=True, contract=True)
def _records_to_state(rec_m, rec_s, xm, xs, rsm, rss, diag):
    """What the next call (or epoch) needs from the records: the states, the step records
    and the diagnostics."""
    _unpack_state(rec_m, xm)
    _unpack_state(rec_s, xs)
    for i in range(RS_SIZE):
        rsm[i] = rec_m[R_RS + i]
        rss[i] = rec_s[R_RS + i]
    for side, rec in ((0, rec_m), (1, rec_s)):
        diag[D_VIOLATION_M + side] = rec[R_DIAG + RD_VIOLATION]
        diag[D_PENETRATION_M + side] = rec[R_DIAG + RD_PENETRATION]
        diag[D_STARTS_M + side] = rec[R_DIAG + RD_STARTS]
        diag[D_RATE_M + side] = rec[R_DIAG + RD_RATE]


@maybe_jit(inline=True, contract=True)
def _fresh_start(scratch, master, slave, xm, xs, rsm, rss, diag, env):
    """What every ``epoch`` of samples starts from: the scratch zeroed, both robots'
    records packed from the state carried (the sin/cos caches invalid)."""
    for a in (scratch.robots, scratch.vec, scratch.m2s, scratch.s2m):
        for i in range(a.shape[0]):
            for j in range(a.shape[1]):
                a[i, j] = 0.0
    trig = scratch.trig
    for i in range(trig.shape[0]):
        for j in range(trig.shape[1]):
            for r in range(trig.shape[2]):
                trig[i, j, r] = 0.0
        trig[i, 0] = 1e9
    rec_m = scratch.robots[0]
    rec_s = scratch.robots[1]
    _pack(rec_m, master.A, master.B, master.C, master.CA, master.CA2, master.CAB,
          master.coupling, master.coulomb, master.friction_velocity, master.kin_params, xm,
          rsm, env, 1.0 if companion_form(master.A, master.B) else 0.0)
    _pack(rec_s, slave.A, slave.B, slave.C, slave.CA, slave.CA2, slave.CAB,
          slave.coupling, slave.coulomb, slave.friction_velocity, slave.kin_params, xs,
          rss, env, 1.0 if companion_form(slave.A, slave.B) else 0.0)
    _diag_to_records(diag, rec_m, rec_s)
    # the angles of the state (a period leaves them in the records: the loop reads them)
    _true_angles(xm, master.C, rec_m)
    _true_angles(xs, slave.C, rec_s)


@maybe_jit(refcounts=False, contract=True)
def _kernel(k_start, k_stop, epoch, settings, master, slave, ctrl, signals, state, out,
            channel, scratch, orders):
    """Run samples k_start..k_stop-1 (the groups: see the module docstring).

    Every ``epoch`` samples from k_start the working arrays start afresh
    (:func:`_fresh_start`): the numbers depend on the epoch (the sin/cos caches and the
    records restart at its boundaries), never on how the samples are split into calls
    when each call starts at a multiple of it.

    Compiled without reference counts (see :func:`frfid.jitcache.maybe_jit`): it
    allocates nothing, its working arrays are ``scratch`` (:class:`Scratch`).

    Returns
    -------
    status : int
        ``OK``, ``DIVERGED_MASTER``, ``DIVERGED_SLAVE`` or ``UNREACHABLE``.
    k : int
        The failing sample (or k_stop).
    value : float
        The diverging force, N (0 if the state diverged).
    """
    dt, substeps, env_mode, env = settings.dt, settings.substeps, settings.env_mode, settings.env
    holonomic = env_mode == ENV_HOLONOMIC
    mmodel, mp, msat, mquant = master.kin_model, master.kin_params, master.saturation, \
        master.quantisation
    smodel, sp, ssat, squant = slave.kin_model, slave.kin_params, slave.saturation, \
        slave.quantisation
    selbow = slave.elbow
    fb, fa, fz, fpid, fstate = ctrl.b, ctrl.a, ctrl.z, ctrl.pid, ctrl.pid_state
    q_op, force_d, force_on = signals.q_operator, signals.force_desired, signals.force_on
    mnoise, snoise = signals.noise_master, signals.noise_slave
    xm, xs, rsm, rss = state.x_master, state.x_slave, state.rs_master, state.rs_slave
    st, diag = state.st, state.diag
    out_qm, out_qs, out_pm, out_ps = out.master_q, out.slave_q, out.master_pose, out.slave_pose
    out_fm, out_fs, out_contact = out.master_force, out.slave_force, out.contact
    out_tm, out_ts, out_to = out.master_torque, out.slave_torque, out.operator_torque
    ch_mode, ch_e, ch_damp, ch_wave = channel.mode, channel.energy, channel.max_damping, \
        channel.wave
    recv_m2s, recv_s2m = channel.recv_m2s, channel.recv_s2m
    hist_m2s, hist_s2m, ch_mask = channel.hist_m2s, channel.hist_s2m, channel.mask
    init_m2s, init_s2m = channel.init_m2s, channel.init_s2m
    pc_on = ch_mode == PASSIVITY_TDPA
    wave_on = ch_mode == PASSIVITY_WAVE
    vec = scratch.vec
    # each robot as one record (packed.py): its period is one call of robot_period
    rec_m = scratch.robots[0]
    rec_s = scratch.robots[1]
    nxm = xm.shape[1]
    nxs = xs.shape[1]
    trig = scratch.trig
    trig_qm, trig_qs, trig_xm, trig_xs, trig_ik = trig[0], trig[1], trig[2], trig[3], trig[4]
    qm, qs, zero3, jcm, jcs = vec[V_QM], vec[V_QS], vec[V_ZERO], vec[V_JCM], vec[V_JCS]
    tau_o, tau_m, tau_s, tau_p = vec[V_TAU_O], vec[V_TAU_M], vec[V_TAU_S], vec[V_TAU_P]
    e_s, u_m, vm, vs = vec[V_E_S], vec[V_U_M], vec[V_VM], vec[V_VS]
    tau_fb, tau_fs = vec[V_TAU_FB], vec[V_TAU_FS]
    m2s_sent, m2s_recv = scratch.m2s[0], scratch.m2s[1]
    s2m_sent, s2m_recv = scratch.s2m[0], scratch.s2m[1]
    h = dt / substeps
    k_epoch = k_start  # the next fresh start (one site: the loop body is compiled once)
    for k in range(k_start, k_stop):
        if k == k_epoch:
            if k != k_start:
                _records_to_state(rec_m, rec_s, xm, xs, rsm, rss, diag)
            _fresh_start(scratch, master, slave, xm, xs, rsm, rss, diag, env)
            k_epoch += epoch
        fm = st[ST_F_M]
        fs = st[ST_F_S]
        am = int(st[ST_TOUCH_M])
        as_ = int(st[ST_TOUCH_S])
        # record the true state at t_k (its angles C x: the records', packed.R_Q)
        for i in range(3):
            out_qm[k, i] = rec_m[R_Q + i]
            out_qs[k, i] = rec_s[R_Q + i]
        out_pm[k, 0], out_pm[k, 1], out_pm[k, 2] = pose_cached(
            mmodel, mp, out_qm[k, 0], out_qm[k, 1], out_qm[k, 2], trig_xm)
        out_ps[k, 0], out_ps[k, 1], out_ps[k, 2] = pose_cached(
            smodel, sp, out_qs[k, 0], out_qs[k, 1], out_qs[k, 2], trig_xs)
        out_fm[k] = fm
        out_fs[k] = fs
        out_contact[k] = (1 if am != 0 else 0) + (2 if as_ != 0 else 0)
        # sensors
        _measure(rec_m, mquant, mnoise, k, qm)
        _measure(rec_s, squant, snoise, k, qs)
        contact_height_cached(mmodel, mp, qm, zero3, jcm, trig_qm)
        contact_height_cached(smodel, sp, qs, zero3, jcs, trig_qs)
        # communication points: M2S (master -> slave) and S2M (slave -> master)
        m2s_sent[M2S_X], m2s_sent[M2S_Y], m2s_sent[M2S_PHI] = pose_cached(
            mmodel, mp, qm[0], qm[1], qm[2], trig_qm)
        m2s_sent[M2S_F] = fm
        s2m_sent[S2M_F] = fs
        if wave_on:
            s2m_sent[S2M_V] = -fs / math.sqrt(2.0 * ch_wave[WV_B])
        e_in_s_rx = _channel(k, s2m_sent, ch_e[CH_IN_S], hist_s2m, recv_s2m, init_s2m,
                             s2m_recv, ch_mask)
        f_wave_damp = 0.0
        if wave_on:
            v_rx = s2m_recv[S2M_V] if _wave_fresh(recv_s2m, k, ch_e, CH_WAVE_USED_S2M) else 0.0
            s2m_recv[S2M_F], f_wave_damp, m2s_sent[M2S_U] = _wave_master(
                k, m2s_sent[M2S_Y], v_rx, ch_wave, ch_e, dt)
        e_in_m_rx = _channel(k, m2s_sent, ch_e[CH_IN_M], hist_m2s, recv_m2s, init_m2s,
                             m2s_recv, ch_mask)
        if wave_on:
            u_rx = m2s_recv[M2S_U] if _wave_fresh(recv_m2s, k, ch_e, CH_WAVE_USED_M2S) else 0.0
            m2s_recv[M2S_Y] = _wave_slave(u_rx, fs, m2s_recv[M2S_Y], ch_wave, ch_e, dt)
        _velocity(qm, ch_e, CH_QPREV_M, k, vm, dt)
        _velocity(qs, ch_e, CH_QPREV_S, k, vs, dt)
        # 1. operator (force PID engaged while touching in its force phase: from F_d > 0
        # to the commanded release, see _operator_force_gate)
        fd = force_d[k]
        f_o = fpid[P_OPERATOR, PID_FEEDFORWARD] * fd + _force_pid(
            fpid, fstate, P_OPERATOR, fd - fm, am != 0 and force_on[k] != 0.0, dt
        )
        for i in range(3):
            tau_o[i] = _filter_step(fb, fa, fz, F_OP_POS + i, q_op[k, i] - qm[i]) - jcm[i] * f_o
        # 2. master controller (the slave's force as received)
        fs_rx = s2m_recv[S2M_F]
        f_mf = fpid[P_MASTER, PID_FEEDFORWARD] * fs_rx + _force_pid(
            fpid, fstate, P_MASTER, fs_rx - fm, True, dt)
        for i in range(3):
            tau_fb[i] = jcm[i] * (f_wave_damp - f_mf)
        # the master's port: its budget is what the slave has put in, as received
        _passivity(tau_fb, vm, dt, e_in_s_rx, ch_e, CH_OUT_M, CH_DISS_M, ch_damp, pc_on)
        for i in range(3):
            t = _filter_step(fb, fa, fz, F_IMC + i, qm[i]) + tau_fb[i]
            tau_m[i] = min(max(t, -msat[i]), msat[i])
        # 5. slave controller (the master's pose and force as received)
        if not _slave_set_point(smodel, sp, selbow, m2s_recv, st, trig_ik):
            _records_to_state(rec_m, rec_s, xm, xs, rsm, rss, diag)
            return UNREACHABLE, k, 0.0
        for i in range(3):
            e_s[i] = st[ST_QREF + i] - qs[i]
        jsom = holonomic and as_ != 0
        nn = jcs[0] * jcs[0] + jcs[1] * jcs[1] + jcs[2] * jcs[2]
        if jsom and nn > 0.0:
            # JSOM on the error too (anti-wind-up): the integrators never store a push
            # into the surface, which would hold the slave down when the master lifts
            _unilateral_project(jcs, nn, e_s)
        for i in range(3):
            tau_p[i] = _filter_step(fb, fa, fz, F_S_POS + i, e_s[i])
        if jsom and nn > 0.0:
            _unilateral_project(jcs, nn, tau_p)
        fm_rx = m2s_recv[M2S_F]
        f_sf = fpid[P_SLAVE, PID_FEEDFORWARD] * fm_rx + _force_pid(
            fpid, fstate, P_SLAVE, fm_rx - fs, True, dt)
        for i in range(3):
            tau_fs[i] = -jcs[i] * f_sf
        _passivity(tau_fs, vs, dt, e_in_m_rx, ch_e, CH_OUT_S, CH_DISS_S, ch_damp, pc_on)
        for i in range(3):
            t = tau_p[i] + tau_fs[i]
            tau_s[i] = min(max(t, -ssat[i]), ssat[i])
            u_m[i] = tau_o[i] + tau_m[i]
            out_tm[k, i] = tau_m[i]
            out_ts[k, i] = tau_s[i]
            out_to[k, i] = tau_o[i]
        # 3./4./6./7. plants and environments over [t_k, t_k+1) (substeps, torques held)
        for i in range(3):
            rec_m[R_U + i] = u_m[i]
            rec_s[R_U + i] = tau_s[i]
        if orders is None:  # numba compiles one branch, by the argument's type
            am, fm_end = robot_period_std(rec_m, h, substeps, mmodel, env_mode, holonomic, am,
                                          nxm)
            as_, fs_end = robot_period_std(rec_s, h, substeps, smodel, env_mode, holonomic,
                                           as_, nxs)
        else:
            am, fm_end = robot_period(rec_m, h, substeps, mmodel, env_mode, holonomic, am, nxm)
            as_, fs_end = robot_period(rec_s, h, substeps, smodel, env_mode, holonomic, as_,
                                       nxs)
        # the states stay in the records (unpacked into xm, xs by _records_to_state)
        if rec_m[R_STATE_OK] == 0.0 or not (abs(fm_end) < MAX_FORCE_N):
            _records_to_state(rec_m, rec_s, xm, xs, rsm, rss, diag)
            return DIVERGED_MASTER, k, fm_end
        if rec_s[R_STATE_OK] == 0.0 or not (abs(fs_end) < MAX_FORCE_N):
            _records_to_state(rec_m, rec_s, xm, xs, rsm, rss, diag)
            return DIVERGED_SLAVE, k, fs_end
        st[ST_F_M] = fm_end if fm_end > 0.0 else 0.0
        st[ST_F_S] = fs_end if fs_end > 0.0 else 0.0
        st[ST_TOUCH_M] = am
        st[ST_TOUCH_S] = as_
    if k_stop > k_start:
        _records_to_state(rec_m, rec_s, xm, xs, rsm, rss, diag)
    return OK, k_stop, 0.0



# --- the driver ---------------------------------------------------------------------------


def _filter_steady_state(b: np.ndarray, a: np.ndarray, x0: float) -> np.ndarray:
    """DF2T state of a filter that has seen the constant input x0 forever."""
    L = b.size
    gain = b.sum() / a.sum()
    y = gain * x0
    z = np.zeros(L - 1)
    z[L - 2] = b[L - 1] * x0 - a[L - 1] * y
    for k in range(L - 3, -1, -1):
        z[k] = b[k + 1] * x0 - a[k + 1] * y + z[k + 1]
    return z


def _operator_angles(kin_m, pose: np.ndarray, t: np.ndarray) -> np.ndarray:
    try:
        q = kin_m.inverse(pose[:1])
        return kin_m.inverse(pose, q_near=np.broadcast_to(q, pose.shape))
    except UnreachablePoseError as exc:
        idx = exc.index[0] if exc.index else 0
        raise FrfidError(
            f"operator trajectory at t = {t[min(idx, t.size - 1)]:.3f} s: {exc}"
        ) from None


def _check_slave_reach(kin_s, pose: np.ndarray, t: np.ndarray) -> np.ndarray:
    try:
        return kin_s.inverse(pose)
    except UnreachablePoseError as exc:
        idx = exc.index[0] if exc.index else 0
        raise FrfidError(
            f"slave set point at t = {t[min(idx, t.size - 1)]:.3f} s (the desired master "
            f"pose): {exc}"
        ) from None


_TRAJECTORY_CACHE: dict = {}


def _prepare_trajectory(key, scenario, rate_hz, kin_m, kin_s):
    """Desired trajectory, operator joint angles and the slave's start angles, cached.

    Both environments of a scenario share them; the key holds every scenario field they
    depend on (the arrays returned are shared: never written to).
    """
    full_key = (key, rate_hz, kin_m, kin_s)
    hit = _TRAJECTORY_CACHE.get(full_key)
    if hit is not None:
        return hit
    traj = scenario_trajectory(scenario, rate_hz)
    q_op = np.ascontiguousarray(_operator_angles(kin_m, traj.pose, traj.t))
    qs0 = _check_slave_reach(kin_s, traj.pose, traj.t)[0]
    for a in (traj.t, traj.pose, traj.force, q_op):
        a.setflags(write=False)
    if len(_TRAJECTORY_CACHE) > 8:
        _TRAJECTORY_CACHE.clear()
    _TRAJECTORY_CACHE[full_key] = (traj, q_op, qs0)
    return traj, q_op, qs0


# The run's set-up that depends on the robots, models and scenario only (plant arrays,
# filter coefficients, sensor noise): the two environments of a scenario and every
# repeated run share it. Keyed by the pickled inputs (equal bytes: equal values, so a hit
# is never wrong; a miss only costs the computation); the values are read, never written,
# by the kernel (what it writes, the filter states, is copied per run).
_SETUP_CACHE: dict = {}
_SETUP_CACHE_SIZE = 16


def _setup_cached(key: tuple, make: Callable[[], Any]) -> Any:
    full_key = pickle.dumps(key, protocol=pickle.HIGHEST_PROTOCOL)
    hit = _SETUP_CACHE.get(full_key)
    if hit is None:
        hit = make()
        if len(_SETUP_CACHE) >= _SETUP_CACHE_SIZE:
            _SETUP_CACHE.clear()
        _SETUP_CACHE[full_key] = hit
    return hit


def _plant_arrays_cached(robot: Robot, fit, kind: str) -> PlantArrays:  # noqa: ANN001
    """:func:`frfid.simulate.plant.plant_arrays`, shared by runs with the same inputs
    (``fit`` matters only to the fitted plant)."""
    return _setup_cached(("plant", robot, kind, fit if kind == "fitted" else None),
                         lambda: plant_arrays(robot, fit, kind))


def _sensor_noise(seed: int, n: int, std_master: np.ndarray,
                  std_slave: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each robot's sensor noise (n, 3), rad: master drawn first from the seeded stream."""
    def make() -> tuple[np.ndarray, np.ndarray]:
        rng = np.random.default_rng(seed)
        return rng.standard_normal((n, 3)) * std_master, rng.standard_normal((n, 3)) * std_slave

    return _setup_cached(("noise", int(seed), int(n), std_master, std_slave), make)


def _operator_force_gate(t: np.ndarray, force: np.ndarray,
                         events: dict[str, list[float]]) -> np.ndarray:
    """Where the operator's force PID may act: F_d > 0, and from the last F_d > 0 before
    each commanded release to that release (the "pause on surface": the hand keeps its
    light contact, holding F_m at F_d = 0, instead of letting go when F_d reaches 0).

    Returns
    -------
    ndarray, shape (N,)
        1.0 or 0.0 per sample of ``t`` (s).

    Examples
    --------
    >>> t = np.arange(6.0)
    >>> _operator_force_gate(t, np.array([0, 1, 1, 0, 0, 0.0]), {"release": [4.0]})
    array([0., 1., 1., 1., 0., 0.])
    """
    gate = force > 0.0
    for t_release in events.get("release", []):
        end = int(np.searchsorted(t, t_release - 1e-9))
        pressed = np.flatnonzero(gate[:end])
        if pressed.size:
            gate[pressed[-1]:end] = True
    return gate.astype(float)


def _stored_controllers(models: Models, dt: float) -> list | None:
    """The stored discrete slave controllers when they were made for this rate, else None
    (then the continuous ones are discretised, Tustin prewarped as ``frfid tune`` does)."""
    rate = models.controller_rate_hz
    if models.slave_controllers_d is None or rate is None or abs(rate * dt - 1.0) > 1e-9:
        return None
    if len(models.slave_controllers_d) != len(models.slave_controllers):
        raise FrfidError("models: expected one discrete controller per slave controller")
    return models.slave_controllers_d


def _slave_controller_source(models: Models, rate_hz: float) -> str:
    """Which slave position controllers a run at ``rate_hz`` executes (for reports)."""
    if _stored_controllers(models, 1.0 / rate_hz) is not None:
        return f"stored discrete controllers (num_d, den_d) at {rate_hz:g} Hz"
    pw = f", prewarped at {models.prewarp_hz:g} Hz" if models.prewarp_hz else ""
    return f"Tustin of the continuous controllers at {rate_hz:g} Hz{pw}"


def _build_filters(scenario: Scenario, environment: str, models: Models, dt: float,
                   q0_master: np.ndarray) -> tuple[FilterBank, np.ndarray, np.ndarray, np.ndarray]:
    g = scenario.gains[environment]
    bank = FilterBank()
    for i in range(3):
        bank.add_pid(f"operator position {i + 1}", g.operator_position, i, dt)
    if len(models.master_fit) != 3 or len(models.slave_controllers) != 3:
        raise FrfidError("models: expected 3 master fits and 3 slave controllers")
    for i, (num, den) in enumerate(models.master_fit):
        inum, iden = imc_tf(num, den, scenario.internal_model)
        bank.add(f"internal model {i + 1}", inum, iden, dt)
    stored = _stored_controllers(models, dt)
    for i, (num, den) in enumerate(models.slave_controllers):
        if stored is not None:
            bank.add_discrete(f"slave position {i + 1}", *stored[i])
        else:
            bank.add(f"slave position {i + 1}", num, den, dt, prewarp_hz=models.prewarp_hz)
    b, a, z = bank.arrays()
    for i in range(3):
        z[F_IMC + i] = _filter_steady_state(b[F_IMC + i], a[F_IMC + i], q0_master[i])
    return bank, b, a, z


@dataclass
class _Run:
    """Everything one run needs: the kernel's argument groups and what the result keeps."""

    settings: LoopSettings
    master: PlantArrays
    slave: PlantArrays
    ctrl: ControllerArrays
    signals: Signals
    state: LoopState
    out: Outputs
    channel: ChannelArrays
    channel_params: ChannelParams
    t: np.ndarray
    pose_desired: np.ndarray
    events: dict
    kin_master: Any
    result_arrays: tuple = ()


def _check_options(environment: str, rate_hz: float) -> None:
    if environment not in ENVIRONMENTS:
        raise FrfidError(f"environment {environment}: expected one of {', '.join(ENVIRONMENTS)}",
                         parameter="environment")
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise FrfidError(f"rate_hz {rate_hz}: expected a positive number of Hz",
                         parameter="rate_hz")


def _environment_settings(scenario: Scenario, environment: str, dt: float) -> LoopSettings:
    env = np.zeros(ENV_SIZE)
    env[ENV_SURFACE_Y] = scenario.surface_y_m
    env[ENV_STIFFNESS] = scenario.impedance.stiffness_n_per_m
    env[ENV_DAMPING] = scenario.impedance.damping_n_s_per_m
    env[ENV_MASS] = scenario.impedance.mass_kg
    env[ENV_ALPHA] = scenario.holonomic.alpha_per_s
    env[ENV_BETA] = scenario.holonomic.beta_per_s
    env[ENV_LAYER] = scenario.holonomic.boundary_layer_m
    mode = ENV_HOLONOMIC if environment == "holonomic" else ENV_IMPEDANCE
    return LoopSettings(dt=float(dt), substeps=int(scenario.substeps), env_mode=mode, env=env)


def _controller_arrays(scenario: Scenario, environment: str, models: Models, dt: float,
                       q0_master: np.ndarray) -> ControllerArrays:
    key = ("filters", scenario.gains[environment], scenario.internal_model, models, dt,
           q0_master)
    _, b, a, z0 = _setup_cached(
        key, lambda: _build_filters(scenario, environment, models, dt, q0_master))
    z = z0.copy()  # the kernel's filter states (in/out)
    g = scenario.gains[environment]
    pid = np.array([
        [p.kp[0], p.ki[0], p.kd[0], p.derivative_filter_s, p.feedforward]
        for p in (g.operator_force, g.master_force, g.slave_force)
    ])
    return ControllerArrays(b=b, a=a, z=z, pid=pid, pid_state=np.zeros((3, 3)))


def _initial_state(pm: PlantArrays, ps: PlantArrays, q0_master: np.ndarray,
                   q0_slave: np.ndarray, kin_m, kin_s) -> LoopState:  # noqa: ANN001
    """Both robots at rest at their start angles, not touching, no stored derivative."""
    st = np.zeros(ST_SIZE)
    st[ST_QREF:ST_QREF + 3] = q0_slave

    def record(kin, q0) -> np.ndarray:  # noqa: ANN001
        rs = np.zeros(RS_SIZE)
        rs[RS_Y] = kin.forward(q0)[1]
        return rs

    return LoopState(
        x_master=np.stack([rest_state(pm.A[i], pm.C[i], q0_master[i]) for i in range(3)]),
        x_slave=np.stack([rest_state(ps.A[i], ps.C[i], q0_slave[i]) for i in range(3)]),
        rs_master=record(kin_m, q0_master),
        rs_slave=record(kin_s, q0_slave),
        st=st,
        diag=np.zeros(D_SIZE),
    )


# columns of the run's output block (_outputs): the kernel's float outputs, then the
# result's copies of t (1), the desired pose (3) and force (1)
_OUT_COLUMNS = (3, 3, 3, 3, 1, 1, 3, 3, 3)
_RESULT_COLUMNS = (1, 3, 1)


def _outputs(n: int) -> tuple[Outputs, tuple[np.ndarray, ...]]:
    """The kernel's outputs (zeros) and the views the result copies t, the desired pose
    and force into (:func:`run_scenario`), all in ONE allocation of ~10 MB for the report
    run: numpy asks the kernel for huge pages for an allocation that large (madvise, 4 MiB
    and up), so the run's first touch of its outputs faults 2 MB pages instead of 4 KB
    ones (~2.5x less time here: ~3 us a 4 KB fault on this VM); separate arrays are each
    below numpy's threshold. A field keeps the whole block alive."""
    block = np.zeros(n * sum(_OUT_COLUMNS + _RESULT_COLUMNS))
    views = []
    at = 0
    for w in _OUT_COLUMNS + _RESULT_COLUMNS:
        v = block[at * n:(at + w) * n]
        views.append(v.reshape(n, w) if w > 1 else v)
        at += w
    k = len(_OUT_COLUMNS)
    return Outputs(*views[:k], np.zeros(n, np.int8)), tuple(views[k:])


def _channel_arrays(params: ChannelParams, n: int, rate_hz: float,
                    master_pose0: np.ndarray) -> ChannelArrays:
    """The channel's schedules (seeded: master -> slave drawn first) and empty histories."""
    rng = np.random.default_rng(params.seed)
    schedule = [receive_schedule(n, rate_hz, params.delay_s, params.jitter_s, params.loss, rng)
                for _ in range(2)]
    init_m2s = np.zeros(M2S_SIZE + 1)
    init_m2s[M2S_X:M2S_PHI + 1] = master_pose0
    energy = np.zeros(CH_SIZE)
    energy[CH_WAVE_YPREV] = energy[CH_WAVE_YSET] = master_pose0[M2S_Y]
    energy[CH_WAVE_USED_M2S] = energy[CH_WAVE_USED_S2M] = -1.0
    wave = np.zeros(WV_SIZE)
    wave[WV_B] = params.wave_impedance
    wave[WV_FILTER] = 1.0 - math.exp(-2.0 * math.pi * params.wave_velocity_filter_hz / rate_hz)
    wave[WV_DRIFT] = params.wave_drift_gain
    mode = {"tdpa": PASSIVITY_TDPA, "wave": PASSIVITY_WAVE}.get(params.passivity,
                                                                PASSIVITY_NONE)
    rows, mask = _history_rows(schedule, n, mode == PASSIVITY_WAVE)
    return ChannelArrays(
        mode=mode, recv_m2s=schedule[0], recv_s2m=schedule[1],
        hist_m2s=np.zeros((rows, M2S_SIZE + 1)), hist_s2m=np.zeros((rows, S2M_SIZE + 1)),
        init_m2s=init_m2s, init_s2m=np.zeros(S2M_SIZE + 1), energy=energy,
        max_damping=float(params.max_damping), wave=wave, mask=mask,
    )


def _history_rows(schedules: list[np.ndarray], n: int, keep_all: bool) -> tuple[int, int]:
    """Rows of the channel's packet histories and the row mask (:class:`ChannelArrays`).

    ``keep_all``: every packet (n rows, mask -1). Else the smallest power of two P above
    the longest lag k - recv[k] of either schedule (a packet is never read after it),
    mask P - 1: packet k and the packet it reads share a row only when they are the same.

    Examples
    --------
    >>> recv = np.array([-1, -1, 0, 1, 2, 3])  # a delay of two samples
    >>> _history_rows([recv, np.arange(6)], 6, False), _history_rows([recv], 6, True)
    ((4, 3), (6, -1))
    """
    if keep_all or n == 0:
        return max(n, 1), -1
    lag = max(int(np.max(np.arange(n) - np.where(r >= 0, r, np.arange(n)))) for r in schedules)
    rows = 1 << int(lag).bit_length()  # > lag
    return rows, rows - 1


def _prepare_run(scenario: Scenario, master: Robot, slave: Robot, models: Models,
                 environment: str, plant: str, rate_hz: float, seed: int,
                 duration_s: float | None) -> _Run:
    """Trajectory, robots, noise, controllers and the initial state of one run."""
    dt = 1.0 / rate_hz
    kin_m = kinematics_for(master)
    kin_s = kinematics_for(slave)
    traj, q_op_all, qs0 = _prepare_trajectory(
        (scenario.start, scenario.segments, scenario.cycles, scenario.settle_s),
        scenario, float(rate_hz), kin_m, kin_s,
    )
    n = traj.t.size
    if duration_s is not None:
        n = min(n, int(round(duration_s * rate_hz)) + 1)
    q_op = q_op_all[:n]
    pm = _plant_arrays_cached(master, models.master_fit, plant)
    ps = _plant_arrays_cached(slave, models.slave_fit, plant)
    noise_m, noise_s = _sensor_noise(seed, n, pm.noise_std, ps.noise_std)
    out, result_arrays = _outputs(n)
    return _Run(
        settings=_environment_settings(scenario, environment, dt),
        master=pm,
        slave=ps,
        ctrl=_controller_arrays(scenario, environment, models, dt, q_op[0]),
        signals=Signals(q_operator=q_op, force_desired=traj.force[:n], noise_master=noise_m,
                        noise_slave=noise_s,
                        force_on=_operator_force_gate(traj.t, traj.force, traj.events)[:n]),
        state=_initial_state(pm, ps, q_op[0], qs0, kin_m, kin_s),
        out=out,
        result_arrays=result_arrays,
        channel=_channel_arrays(scenario.channel, n, rate_hz, kin_m.forward(q_op[0])),
        channel_params=scenario.channel,
        t=traj.t[:n],
        pose_desired=traj.pose[:n],
        events=traj.events,
        kin_master=kin_m,
    )


def _run_chunks(run: _Run, kernel: Callable, chunk: int, environment: str,
                progress: Callable[[float], None] | None) -> tuple[float, float]:
    """Run the kernel over the whole record in epochs of ``chunk`` samples (the kernel's
    ``epoch``), ``CALL_EPOCHS`` of them a call (progress, Ctrl-C).

    Returns the kernel's load/compile time and the simulation's wall time, s.
    """
    args = (run.settings, run.master, run.slave, run.ctrl, run.signals, run.state, run.out,
            run.channel)
    n = run.t.size
    nx = (run.state.x_master.shape[1], run.state.x_slave.shape[1])
    # The first call in a process compiles (or loads from the cache) the numba kernel; a
    # zero-sample call does that up front so that the wall time measures the simulation.
    scratch = _scratch(*nx)
    compile0 = time.perf_counter()
    orders = kernel_orders(*nx)
    kernel(0, 0, chunk, *args, scratch, orders)
    compile_s = time.perf_counter() - compile0
    wall0 = time.perf_counter()
    # several epochs a call: a call costs ~35 us of dispatch (numba reads the types of its
    # ~40 arrays), and progress every CALL_EPOCHS simulated epochs is often enough
    step = chunk * CALL_EPOCHS
    k = 0
    while k < n:
        k_stop = min(n, k + step)
        status, k_fail, value = kernel(k, k_stop, chunk, *args, scratch, orders)
        if status != OK:
            _raise_failure(status, int(k_fail), float(value), run, environment)
        k = k_stop
        if progress is not None:
            progress(k / n)
    return compile_s, time.perf_counter() - wall0


def _diagnostics(run: _Run, plant: str, models: Models, rate_hz: float, seed: int,
                 numba: bool, compile_s: float, wall: float) -> dict[str, Any]:
    """The engine's own figures: integration-step quantities, energy balance, timing.

    The transparency metrics (contacts per touch, penetration within the boundary layer,
    ...) are :func:`frfid.simulate.metrics.compute_metrics`'s alone.
    """
    diag, rsm, rss = run.state.diag, run.state.rs_master, run.state.rs_slave
    drift = [_ratio(rsm[RS_DRIFT], rsm[RS_THROUGHPUT]), _ratio(rss[RS_DRIFT], rss[RS_THROUGHPUT])]
    return {
        "max_constraint_violation_m": [float(diag[D_VIOLATION_M]), float(diag[D_VIOLATION_S])],
        "step_penetration_m": [max(0.0, float(diag[D_PENETRATION_M])),
                               max(0.0, float(diag[D_PENETRATION_S]))],
        "contact_starts": [int(diag[D_STARTS_M]), int(diag[D_STARTS_S])],
        "max_constraint_rate_m_s": [float(diag[D_RATE_M]), float(diag[D_RATE_S])],
        "energy_drift_j": [float(rsm[RS_DRIFT]), float(rss[RS_DRIFT])],
        "energy_throughput_j": [float(rsm[RS_THROUGHPUT]), float(rss[RS_THROUGHPUT])],
        "energy_drift_relative": drift,
        "energy_drift_ok": bool(max(drift) <= ENERGY_DRIFT_LIMIT),
        "wall_time_s": wall,
        "jit_load_s": compile_s,
        "realtime_factor": float(run.t[-1] / wall) if wall > 0 else float("inf"),
        "rate_hz": float(rate_hz),
        "substeps": int(run.settings.substeps),
        "integrator": "Bogacki-Shampine (ode3), fixed step",
        "plant": plant,
        "models": models.source,
        "slave_controllers": _slave_controller_source(models, rate_hz),
        "seed": int(seed),
        "numba": numba,
        "channel": {"delay_s": run.channel_params.delay_s,
                    "jitter_s": run.channel_params.jitter_s, "loss": run.channel_params.loss,
                    "seed": run.channel_params.seed,
                    "architecture": run.channel_params.architecture,
                    "passivity": run.channel_params.passivity,
                    "max_damping_n_m_s_per_rad": run.channel_params.max_damping,
                    "wave_impedance_n_s_per_m": run.channel_params.wave_impedance,
                    "wave_velocity_filter_hz": run.channel_params.wave_velocity_filter_hz,
                    "wave_drift_gain_per_s": run.channel_params.wave_drift_gain},
        "channel_energy_j": _channel_energy(run.channel, run.settings.dt),
    }


def run_scenario(
    scenario: Scenario,
    master: Robot,
    slave: Robot,
    models: Models,
    environment: str,
    plant: str = "true",
    rate_hz: float = 1000.0,
    seed: int = 0,
    progress: Callable[[float], None] | None = None,
    use_numba: bool = True,
    duration_s: float | None = None,
) -> SimResult:
    """Simulate the bilateral teleoperation scenario in one virtual environment.

    Parameters
    ----------
    scenario : Scenario
        From :func:`frfid.simulate.load_scenario`.
    master, slave : Robot
        The robots (kinematics; dynamics and imperfections for ``plant="true"``).
    models : Models
        Fitted models (the master's feed the internal model controller; both are the
        plants for ``plant="fitted"``) and the slave's tuned position controllers.
    environment : {"impedance", "holonomic"}
    plant : {"true", "fitted"}
        Simulated robots: the robot files' true dynamics with friction, saturation,
        quantisation and noise, or the ideal fitted models.
    rate_hz : float
        Control rate, Hz.
    seed : int
        Seed of the sensor noise.
    progress : callable, optional
        Called with the fraction done (0..1).
    use_numba : bool
        False runs the sample loop as plain Python (slow; same numbers); the helpers it
        calls stay compiled unless the environment variable ``FRFID_NO_NUMBA=1`` is set.
    duration_s : float, optional
        Simulate only the first ``duration_s`` seconds (tests).

    Returns
    -------
    SimResult
        ``diagnostics`` holds the engine's integration-step figures (master, slave):
        ``max_constraint_violation_m`` (max |c| while the holonomic constraint holds,
        i.e. touching with a positive multiplier), ``max_constraint_rate_m_s`` (max
        |cdot| then), ``step_penetration_m`` (max penetration over the integration
        steps), ``contact_starts`` (counted at the integration steps),
        ``energy_drift_j``, ``energy_throughput_j`` and ``energy_drift_relative`` (the
        integrator's energy balance error, see :func:`frfid.simulate.plant.rk3_step`),
        ``energy_drift_ok`` (relative drift <= ``ENERGY_DRIFT_LIMIT``); and
        ``wall_time_s``, ``jit_load_s``, ``realtime_factor``, ``rate_hz``,
        ``substeps``, ``integrator``, ``plant``, ``models``, ``seed``, ``numba``. The
        transparency metrics of the recorded samples (contacts per touch, penetration,
        boundary layer) are :func:`frfid.simulate.metrics.compute_metrics`'s.

    Raises
    ------
    FrfidError
        Unknown environment or plant; an operator trajectory or slave set point out of
        reach (naming the trajectory time); a diverging simulation (naming the time and
        what diverged).

    Examples
    --------
    >>> from frfid.robots import load_robot
    >>> from frfid.simulate import load_scenario, models_from_robots
    >>> m, s = load_robot("master"), load_robot("slave")
    >>> res = run_scenario(load_scenario(), m, s, models_from_robots(m, s), "impedance",
    ...                    duration_s=0.1)
    >>> res.master_q.shape
    (101, 3)
    """
    _check_options(environment, rate_hz)
    run = _prepare_run(scenario, master, slave, models, environment, plant, rate_hz, seed,
                       duration_s)
    kernel = _kernel if use_numba else getattr(_kernel, "py_func", _kernel)
    chunk = max(1, int(rate_hz))  # one simulated second per call
    compile_s, wall = _run_chunks(run, kernel, chunk, environment, progress)
    numba = bool(use_numba and hasattr(_kernel, "py_func"))
    diagnostics = _diagnostics(run, plant, models, rate_hz, seed, numba, compile_s, wall)
    t_end = run.t[-1]
    t, pose_desired, force_desired = run.result_arrays  # copies (the cached arrays are shared)
    t[:] = run.t
    pose_desired[:] = run.pose_desired
    force_desired[:] = run.signals.force_desired
    return SimResult(
        environment=environment, t=t, **run.out._asdict(),
        pose_desired=pose_desired, force_desired=force_desired,
        diagnostics=diagnostics,
        events={k_: [v for v in vals if v <= t_end] for k_, vals in run.events.items()},
    )


def _unused_wave_energy(wave: np.ndarray, recv: np.ndarray, dt: float) -> tuple[float, float]:
    """Energy of the waves sent but never used, J: (in flight at the end, lost).

    ``wave`` (n,) the sent wave per packet, sqrt(W); ``recv`` the receive schedule. A
    packet is used once, at the first sample it is the newest arrived one; packets newer
    than the last one arrived are in flight (or, with loss, will never arrive).
    """
    energy = 0.5 * dt * wave ** 2
    newest = int(recv[-1])
    used = np.zeros(wave.size, bool)
    used[np.unique(recv[recv >= 0])] = True
    return float(energy[newest + 1:].sum()), float(energy[:newest + 1][~used[:newest + 1]].sum())


def _channel_energy(channel: ChannelArrays, dt: float) -> dict[str, float]:
    """The channel ports' energy balance, J (see :func:`_passivity`).

    With the wave channel also its port energies (``wave_in`` at the master,
    ``wave_out`` at the slave), the energy of the waves in flight at the end
    (``wave_stored``) and of the waves lost (``wave_lost``): by the scattering
    transformation wave_in - wave_out = wave_stored + wave_lost >= 0 exactly.
    """
    e = channel.energy
    out = {}
    if channel.mode == PASSIVITY_WAVE:
        u_flight, u_lost = _unused_wave_energy(channel.hist_m2s[:, M2S_U], channel.recv_m2s, dt)
        v_flight, v_lost = _unused_wave_energy(channel.hist_s2m[:, S2M_V], channel.recv_s2m, dt)
        out = {"wave_in": float(e[CH_WAVE_IN]), "wave_out": float(e[CH_WAVE_OUT]),
               "wave_stored": u_flight + v_flight, "wave_lost": u_lost + v_lost}
    return out | {
        "master_in": float(e[CH_IN_M]), "master_out": float(e[CH_OUT_M]),
        "slave_in": float(e[CH_IN_S]), "slave_out": float(e[CH_OUT_S]),
        "master_dissipated": float(e[CH_DISS_M]), "slave_dissipated": float(e[CH_DISS_S]),
        # energy the channel and the controllers behind it generated (> 0: active)
        "generated": float(e[CH_OUT_M] + e[CH_OUT_S] - e[CH_IN_M] - e[CH_IN_S]),
    }


def _ratio(drift: float, throughput: float) -> float:
    return float(abs(drift) / throughput) if throughput > 0 else 0.0


def _raise_failure(status: int, k: int, value: float, run: _Run, environment: str) -> None:
    t = run.t
    tk = float(t[min(k, t.size - 1)])
    if status == UNREACHABLE:
        pose = run.kin_master.forward(run.out.master_q[k])
        raise FrfidError(
            f"{environment}: slave set point unreachable at t = {tk:.4f} s: the master pose "
            f"(x={pose[0]:.4g} m, y={pose[1]:.4g} m, phi={pose[2]:.4g} rad) is outside the "
            "slave's workspace"
        )
    what = "master" if status == DIVERGED_MASTER else "slave"
    detail = (f" (contact force {value:.3g} N)" if value
              else f" (state not finite or beyond {MAX_STATE:g})")
    raise FrfidError(
        f"{environment}: simulation diverged at t = {tk:.4f} s: the {what} robot{detail}; "
        "check the gains in the scenario file"
    )
