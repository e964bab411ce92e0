"""The closed-loop bilateral teleoperation simulator (report Fig. 3.1, SPEC section 5).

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
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from frfid.errors import FrfidError
from frfid.kinematics import kinematics_for
from frfid.kinematics import parallel3 as _parallel3
from frfid.kinematics import serial3r as _serial3r
from frfid.kinematics.common import UnreachablePoseError
from frfid.robots import Robot
from frfid.simulate.controllers import FilterBank, Models, filter_step, imc_tf
from frfid.simulate.environment import maybe_jit
from frfid.simulate.plant import (
    ENV_HOLONOMIC,
    ENV_IMPEDANCE,
    KIN_SERIAL3R,
    PlantArrays,
    contact_height,
    plant_arrays,
    pose_scalar,
    rest_state,
    rk3_step,
)
from frfid.simulate.scenario import ENVIRONMENTS, Scenario, scenario_trajectory

__all__ = ["SimResult", "run_scenario"]

# filter bank layout
F_OP_POS = 0  # 0..2
F_IMC = 3  # 3..5
F_S_POS = 6  # 6..8
# force PID rows
P_OPERATOR = 0
P_MASTER = 1
P_SLAVE = 2

# kernel status codes
OK = 0
DIVERGED_MASTER = 1
DIVERGED_SLAVE = 2
UNREACHABLE = 3

# a contact force beyond this counts as diverged (the scenario's forces are tens of N)
MAX_FORCE_N = 1e5
# energy-balance drift (fraction of the energy moved) above which the integration is
# flagged as too coarse: ode3 at the default 0.5 ms step stays near 1e-5 on the report
# scenario; 1e-3 means the step is ~5x too long for the plant's fastest modes
ENERGY_DRIFT_LIMIT = 1e-3

_serial_ik = maybe_jit(_serial3r.inverse_scalar)
_parallel_ik = maybe_jit(_parallel3.inverse_scalar)


@dataclass
class SimResult:
    """One simulated run (N samples at the control rate).

    Attributes
    ----------
    environment : str
        "impedance" or "holonomic".
    t : ndarray, shape (N,)
        s.
    master_q, slave_q : ndarray, shape (N, 3)
        True joint angles, rad.
    master_pose, slave_pose : ndarray, shape (N, 3)
        [x m, y m, phi rad] from the true angles.
    master_force, slave_force : ndarray, shape (N,)
        Normal contact forces, N, positive pushing into the surface.
    pose_desired : ndarray, shape (N, 3)
        The operator's desired master pose.
    force_desired : ndarray, shape (N,)
        The operator's desired force, N.
    master_torque, slave_torque : ndarray, shape (N, 3)
        Controller torques applied during [t_k, t_k+1) (after saturation), N m.
    operator_torque : ndarray, shape (N, 3)
        N m.
    contact : ndarray, shape (N,), int8
        Bit 0 master in contact, bit 1 slave in contact.
    diagnostics : dict
        See :func:`run_scenario`.
    events : dict
        Commanded ``{"touch": [...], "release": [...]}`` times, s.
    """

    environment: str
    t: np.ndarray
    master_q: np.ndarray
    slave_q: np.ndarray
    master_pose: np.ndarray
    slave_pose: np.ndarray
    master_force: np.ndarray
    slave_force: np.ndarray
    pose_desired: np.ndarray
    force_desired: np.ndarray
    master_torque: np.ndarray
    slave_torque: np.ndarray
    operator_torque: np.ndarray
    contact: np.ndarray
    diagnostics: dict[str, Any] = field(default_factory=dict)
    events: dict[str, list[float]] = field(default_factory=dict)


# --- the kernel ---------------------------------------------------------------------------


@maybe_jit
def _measure(x, C, quant, noise, k, out):
    n, nx = x.shape
    for i in range(n):
        q = 0.0
        for j in range(nx):
            q += C[i, j] * x[i, j]
        if quant[i] > 0.0:
            q = math.floor(q / quant[i] + 0.5) * quant[i]
        out[i] = q + noise[k, i]


@maybe_jit
def _true_angles(x, C, out, k):
    n, nx = x.shape
    for i in range(n):
        q = 0.0
        for j in range(nx):
            q += C[i, j] * x[i, j]
        out[k, i] = q


@maybe_jit
def _shift_near(a, ref):
    return a + 2.0 * math.pi * math.floor((ref - a) / (2.0 * math.pi) + 0.5)


@maybe_jit
def _finite_small(x, limit):
    n, nx = x.shape
    for i in range(n):
        for j in range(nx):
            v = x[i, j]
            if not (abs(v) < limit):
                return False
    return True


@maybe_jit
def _unilateral_project(jc, nn, v):
    """JSOM P v = v - J_c^T (J_c J_c^T)^-1 J_c v, applied only when J_c v < 0.

    J_c v < 0 is the part of v that moves or pushes the end effector into the surface;
    the part that lifts it off is kept, so the slave can follow the master away.
    """
    proj = (jc[0] * v[0] + jc[1] * v[1] + jc[2] * v[2]) / nn
    if proj < 0.0:
        for i in range(3):
            v[i] -= jc[i] * proj


@maybe_jit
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
    kp = gains[row, 0]
    ki = gains[row, 1]
    kd = gains[row, 2]
    tf = gains[row, 3]
    state[row, 0] += 0.5 * ki * dt * (e + state[row, 1])
    state[row, 2] = ((2.0 * tf - dt) * state[row, 2] + 2.0 * kd * (e - state[row, 1])) / (
        2.0 * tf + dt
    )
    state[row, 1] = e
    return kp * e + state[row, 0] + state[row, 2]


@maybe_jit
def _kernel(
    k_start, k_stop, substeps, dt, env_mode, env,
    mA, mB, mC, mCA, mCA2, mCAB, mM, mcoul, mvf, mmodel, mp, msat, mquant, mnoise,
    sA, sB, sC, sCA, sCA2, sCAB, sM, scoul, svf, smodel, sp, ssat, squant, snoise, selbow,
    fb, fa, fz, fpid, fstate,
    q_op, force_d,
    xm, xs, rsm, rss, st, diag,
    out_qm, out_qs, out_pm, out_ps, out_fm, out_fs, out_tm, out_ts, out_to, out_contact,
):
    """Run samples k_start..k_stop-1; state in xm, xs (plants), fz (filters), st, diag.

    st: [F_m, F_s, touching_m, touching_s, qref0, qref1, qref2]; diag: [max |c| while the
    constraint holds master, slave (m), max penetration master, slave (m), contact starts
    master, slave (integration-step level), max |cdot| while the constraint holds master,
    slave (m/s)].
    Returns (status, k, value).
    """
    nxm = xm.shape[1]
    nxs = xs.shape[1]
    k1m = np.zeros((3, nxm))
    k2m = np.zeros((3, nxm))
    k3m = np.zeros((3, nxm))
    xtm = np.zeros((3, nxm))
    k1s = np.zeros((3, nxs))
    k2s = np.zeros((3, nxs))
    k3s = np.zeros((3, nxs))
    xts = np.zeros((3, nxs))
    work_m = np.zeros((7, 3))  # robot scratch incl. its sin/cos cache
    work_s = np.zeros((7, 3))
    work_m[4] = 1e9  # no valid reference angle yet
    work_s[4] = 1e9
    qm = np.zeros(3)
    qs = np.zeros(3)
    zero3 = np.zeros(3)
    jcm = np.zeros(3)
    jcs = np.zeros(3)
    tau_o = np.zeros(3)
    tau_m = np.zeros(3)
    tau_s = np.zeros(3)
    tau_p = np.zeros(3)
    e_s = np.zeros(3)
    u_m = np.zeros(3)
    h = dt / substeps
    for k in range(k_start, k_stop):
        fm = st[0]
        fs = st[1]
        am = int(st[2])
        as_ = int(st[3])
        # record the true state at t_k
        _true_angles(xm, mC, out_qm, k)
        _true_angles(xs, sC, out_qs, k)
        out_pm[k, 0], out_pm[k, 1], out_pm[k, 2] = pose_scalar(
            mmodel, mp, out_qm[k, 0], out_qm[k, 1], out_qm[k, 2])
        out_ps[k, 0], out_ps[k, 1], out_ps[k, 2] = pose_scalar(
            smodel, sp, out_qs[k, 0], out_qs[k, 1], out_qs[k, 2])
        out_fm[k] = fm
        out_fs[k] = fs
        out_contact[k] = (1 if am != 0 else 0) + (2 if as_ != 0 else 0)
        # sensors
        _measure(xm, mC, mquant, mnoise, k, qm)
        _measure(xs, sC, squant, snoise, k, qs)
        contact_height(mmodel, mp, qm, zero3, jcm)
        contact_height(smodel, sp, qs, zero3, jcs)
        # 1. operator (force PID engaged while touching with a desired force)
        fd = force_d[k]
        f_o = fpid[P_OPERATOR, 4] * fd + _force_pid(
            fpid, fstate, P_OPERATOR, fd - fm, am != 0 and fd > 0.0, dt
        )
        for i in range(3):
            tau_o[i] = filter_step(fb, fa, fz, F_OP_POS + i, q_op[k, i] - qm[i]) - jcm[i] * f_o
        # 2. master controller
        f_mf = fpid[P_MASTER, 4] * fs + _force_pid(fpid, fstate, P_MASTER, fs - fm, True, dt)
        for i in range(3):
            t = filter_step(fb, fa, fz, F_IMC + i, qm[i]) - jcm[i] * f_mf
            tau_m[i] = min(max(t, -msat[i]), msat[i])
        # 5. slave controller: master pose -> slave set point
        px, py, pphi = pose_scalar(mmodel, mp, qm[0], qm[1], qm[2])
        if smodel == KIN_SERIAL3R:
            r0, r1, r2, ok = _serial_ik(px - sp[3], py - sp[4], pphi, sp[0], sp[1], sp[2], selbow)
        else:
            r0, r1, r2, ok = _parallel_ik(px, py, pphi, sp[0], sp[1], sp[2], sp[3], selbow)
        if not ok:
            return UNREACHABLE, k, 0.0
        st[4] = _shift_near(r0, st[4])
        st[5] = _shift_near(r1, st[5])
        st[6] = _shift_near(r2, st[6])
        for i in range(3):
            e_s[i] = st[4 + i] - qs[i]
        jsom = env_mode == ENV_HOLONOMIC and as_ != 0
        nn = jcs[0] * jcs[0] + jcs[1] * jcs[1] + jcs[2] * jcs[2]
        if jsom and nn > 0.0:
            # JSOM on the error too (anti-wind-up): the integrators never store a push
            # into the surface, which would hold the slave down when the master lifts
            _unilateral_project(jcs, nn, e_s)
        for i in range(3):
            tau_p[i] = filter_step(fb, fa, fz, F_S_POS + i, e_s[i])
        if jsom and nn > 0.0:
            _unilateral_project(jcs, nn, tau_p)
        f_sf = fpid[P_SLAVE, 4] * fm + _force_pid(fpid, fstate, P_SLAVE, fm - fs, True, dt)
        for i in range(3):
            t = tau_p[i] - jcs[i] * f_sf
            tau_s[i] = min(max(t, -ssat[i]), ssat[i])
            u_m[i] = tau_o[i] + tau_m[i]
            out_tm[k, i] = tau_m[i]
            out_ts[k, i] = tau_s[i]
            out_to[k, i] = tau_o[i]
        # 3./4./6./7. plants and environments over [t_k, t_k+1)
        rsm[0] = 0.0  # new torques: the stored derivative is stale
        rss[0] = 0.0
        fm_end = 0.0
        fs_end = 0.0
        for _ in range(substeps):
            fm, am_new, cm, cdm, fm_end = rk3_step(
                xm, u_m, h, mA, mB, mC, mCA, mCA2, mCAB, mM, mcoul, mvf, mmodel, mp,
                env_mode, am, env, k1m, k2m, k3m, xtm, work_m, rsm,
            )
            fs, as_new, cs, cds, fs_end = rk3_step(
                xs, tau_s, h, sA, sB, sC, sCA, sCA2, sCAB, sM, scoul, svf, smodel, sp,
                env_mode, as_, env, k1s, k2s, k3s, xts, work_s, rss,
            )
            if am_new != 0 and am == 0:
                diag[4] += 1.0
            if as_new != 0 and as_ == 0:
                diag[5] += 1.0
            am = am_new
            as_ = as_new
            # constraint violation: |c| while the constraint holds (touching and pressing)
            if env_mode == ENV_HOLONOMIC and am != 0 and fm > 0.0:
                diag[0] = max(diag[0], abs(cm))
                diag[6] = max(diag[6], abs(cdm))
            if env_mode == ENV_HOLONOMIC and as_ != 0 and fs > 0.0:
                diag[1] = max(diag[1], abs(cs))
                diag[7] = max(diag[7], abs(cds))
            diag[2] = max(diag[2], -cm)
            diag[3] = max(diag[3], -cs)
        if not _finite_small(xm, 1e12) or not (abs(fm_end) < MAX_FORCE_N):
            return DIVERGED_MASTER, k, fm_end
        if not _finite_small(xs, 1e12) or not (abs(fs_end) < MAX_FORCE_N):
            return DIVERGED_SLAVE, k, fs_end
        st[0] = fm_end if fm_end > 0.0 else 0.0
        st[1] = fs_end if fs_end > 0.0 else 0.0
        st[2] = am
        st[3] = as_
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
    for i, (num, den) in enumerate(models.slave_controllers):
        bank.add(f"slave position {i + 1}", num, den, dt)
    b, a, z = bank.arrays()
    for i in range(3):
        z[F_IMC + i] = _filter_steady_state(b[F_IMC + i], a[F_IMC + i], q0_master[i])
    return bank, b, a, z


def _plant_args(pa: PlantArrays) -> tuple:
    return (
        pa.A, pa.B, pa.C, pa.CA, pa.CA2, pa.CAB, pa.coupling, pa.coulomb,
        float(pa.friction_velocity), int(pa.kin_model), pa.kin_params, pa.saturation,
        pa.quantisation,
    )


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
        ``diagnostics`` holds ``max_constraint_violation_m`` (master, slave: max |c| while
        the holonomic constraint holds, i.e. touching with a positive multiplier),
        ``penetration_m`` (master, slave), ``contact_starts``
        (master, slave, counted at the integration steps), ``contacts_per_touch``,
        ``max_constraint_rate_m_s`` (max |cdot| while the constraint holds),
        ``energy_drift_j``, ``energy_throughput_j`` and ``energy_drift_relative``
        (master, slave: the integrator's energy balance error, see
        :func:`frfid.simulate.plant.rk3_step`), ``energy_drift_ok`` (relative drift
        <= ``ENERGY_DRIFT_LIMIT``),
        ``boundary_layer_m``, ``within_boundary_layer``,
        ``wall_time_s``, ``realtime_factor``, ``rate_hz``, ``substeps``, ``plant``,
        ``models``, ``seed``, ``numba``.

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
    if environment not in ENVIRONMENTS:
        raise FrfidError(f"--environment {environment}: expected one of {', '.join(ENVIRONMENTS)}")
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise FrfidError(f"--rate {rate_hz}: expected a positive number of Hz")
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
    t = traj.t[:n]
    pose_d = traj.pose[:n]
    force_d = traj.force[:n]
    q_op = q_op_all[:n]

    pm = plant_arrays(master, models.master_fit, plant)
    ps = plant_arrays(slave, models.slave_fit, plant)
    xm = np.stack([rest_state(pm.A[i], pm.C[i], q_op[0, i]) for i in range(3)])
    xs = np.stack([rest_state(ps.A[i], ps.C[i], qs0[i]) for i in range(3)])
    rng = np.random.default_rng(seed)
    noise_m = rng.standard_normal((n, 3)) * pm.noise_std
    noise_s = rng.standard_normal((n, 3)) * ps.noise_std
    _, fb, fa, fz = _build_filters(scenario, environment, models, dt, q_op[0])
    g = scenario.gains[environment]
    env = np.array([
        scenario.surface_y_m,
        scenario.impedance.stiffness_n_per_m,
        scenario.impedance.damping_n_s_per_m,
        scenario.impedance.mass_kg,
        scenario.holonomic.alpha_per_s,
        scenario.holonomic.beta_per_s,
        scenario.holonomic.boundary_layer_m,
    ])
    fpid = np.array([
        [p.kp[0], p.ki[0], p.kd[0], p.derivative_filter_s, p.feedforward]
        for p in (g.operator_force, g.master_force, g.slave_force)
    ])
    fstate = np.zeros((3, 3))
    env_mode = ENV_HOLONOMIC if environment == "holonomic" else ENV_IMPEDANCE
    st = np.array([0.0, 0.0, 0.0, 0.0, qs0[0], qs0[1], qs0[2]])
    # per robot: stored derivative valid, its force, height and vertical rate at the state
    # ... and the energy drift and throughput accumulators, J (see plant.rk3_step)
    rsm = np.array([0.0, 0.0, kin_m.forward(q_op[0])[1], 0.0, 0.0, 0.0])
    rss = np.array([0.0, 0.0, kin_s.forward(qs0)[1], 0.0, 0.0, 0.0])
    diag = np.zeros(8)
    out_qm = np.zeros((n, 3))
    out_qs = np.zeros((n, 3))
    out_pm = np.zeros((n, 3))
    out_ps = np.zeros((n, 3))
    out_fm = np.zeros(n)
    out_fs = np.zeros(n)
    out_tm = np.zeros((n, 3))
    out_ts = np.zeros((n, 3))
    out_to = np.zeros((n, 3))
    out_contact = np.zeros(n, np.int8)
    kernel = _kernel if use_numba else getattr(_kernel, "py_func", _kernel)
    margs = _plant_args(pm) + (noise_m,)
    sargs = _plant_args(ps) + (noise_s, int(ps.elbow))
    chunk = max(1, int(rate_hz))  # one simulated second per call: progress and Ctrl-C
    args = (
        int(scenario.substeps), dt, env_mode, env, *margs, *sargs,
        fb, fa, fz, fpid, fstate, q_op, force_d, xm, xs, rsm, rss, st, diag,
        out_qm, out_qs, out_pm, out_ps, out_fm, out_fs, out_tm, out_ts, out_to, out_contact,
    )
    # The first call in a process compiles (or loads from the cache) the numba kernel; a
    # zero-sample call does that up front so that wall_time_s measures the simulation.
    compile0 = time.perf_counter()
    kernel(0, 0, *args)
    compile_s = time.perf_counter() - compile0
    wall0 = time.perf_counter()
    k = 0
    while k < n:
        k_stop = min(n, k + chunk)
        status, k_fail, value = kernel(k, k_stop, *args)
        if status != OK:
            _raise_failure(status, int(k_fail), float(value), t, environment, out_qm, out_qs,
                           kin_m, q_op)
        k = k_stop
        if progress is not None:
            progress(k / n)
    wall = time.perf_counter() - wall0

    master_pose = out_pm
    slave_pose = out_ps
    bl = scenario.holonomic.boundary_layer_m
    diagnostics: dict[str, Any] = {
        "max_constraint_violation_m": [float(diag[0]), float(diag[1])],
        "penetration_m": [max(0.0, float(diag[2])), max(0.0, float(diag[3]))],
        "contact_starts": [int(diag[4]), int(diag[5])],
        "contacts_per_touch": _contacts_per_touch(t, out_contact, traj.events),
        "max_constraint_rate_m_s": [float(diag[6]), float(diag[7])],
        "energy_drift_j": [float(rsm[4]), float(rss[4])],
        "energy_throughput_j": [float(rsm[5]), float(rss[5])],
        "energy_drift_relative": [_ratio(rsm[4], rsm[5]), _ratio(rss[4], rss[5])],
        "energy_drift_ok": bool(max(_ratio(rsm[4], rsm[5]), _ratio(rss[4], rss[5]))
                                <= ENERGY_DRIFT_LIMIT),
        "boundary_layer_m": bl,
        "within_boundary_layer": bool(environment != "holonomic" or max(diag[0], diag[1]) <= bl),
        "wall_time_s": wall,
        "jit_load_s": compile_s,
        "realtime_factor": float(t[-1] / wall) if wall > 0 else float("inf"),
        "rate_hz": float(rate_hz),
        "substeps": int(scenario.substeps),
        "integrator": "Bogacki-Shampine (ode3), fixed step",
        "plant": plant,
        "models": models.source,
        "seed": int(seed),
        "numba": bool(use_numba and hasattr(_kernel, "py_func")),
    }
    return SimResult(
        environment=environment, t=t.copy(), master_q=out_qm, slave_q=out_qs,
        master_pose=master_pose, slave_pose=slave_pose, master_force=out_fm,
        slave_force=out_fs, pose_desired=pose_d.copy(), force_desired=force_d.copy(),
        master_torque=out_tm, slave_torque=out_ts, operator_torque=out_to,
        contact=out_contact, diagnostics=diagnostics,
        events={k_: [v for v in vals if v <= t[-1]] for k_, vals in traj.events.items()},
    )


def _ratio(drift: float, throughput: float) -> float:
    return float(abs(drift) / throughput) if throughput > 0 else 0.0


def _contacts_per_touch(t: np.ndarray, contact: np.ndarray, events: dict) -> list[list[int]]:
    """Rising edges of each robot's contact flag per commanded touch (master, slave).

    Touch i owns the interval from 1 s before its commanded time to 1 s before the next
    touch (or the end).
    """
    touches = [e for e in events.get("touch", []) if e <= t[-1]]
    out = []
    for bit in (1, 2):
        flag = (contact & bit) != 0
        starts = t[1:][flag[1:] & ~flag[:-1]]
        if flag[0]:
            starts = np.concatenate([[t[0]], starts])
        counts = []
        for i, tt in enumerate(touches):
            lo = tt - 1.0
            hi = touches[i + 1] - 1.0 if i + 1 < len(touches) else np.inf
            counts.append(int(np.count_nonzero((starts >= lo) & (starts < hi))))
        out.append(counts)
    return out


def _raise_failure(status, k, value, t, environment, out_qm, out_qs, kin_m, q_op) -> None:
    tk = float(t[min(k, t.size - 1)])
    if status == UNREACHABLE:
        pose = kin_m.forward(out_qm[k])
        raise FrfidError(
            f"{environment}: slave set point unreachable at t = {tk:.4f} s: the master pose "
            f"(x={pose[0]:.4g} m, y={pose[1]:.4g} m, phi={pose[2]:.4g} rad) is outside the "
            "slave's workspace"
        )
    what = "master" if status == DIVERGED_MASTER else "slave"
    detail = f" (contact force {value:.3g} N)" if value else " (state not finite or beyond 1e12)"
    raise FrfidError(
        f"{environment}: simulation diverged at t = {tk:.4f} s: the {what} robot{detail}; "
        "check the gains in the scenario file"
    )
