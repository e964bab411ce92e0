"""The simulator kernel compiled for the state orders a run needs (#15 item 3).

The robots' state orders are 4 (the built-in master's true plant) and 2 (the slave's, and
every fitted model): the kernel for them (``engine._kernel``'s ``orders`` None) calls the
order-specific robot periods (``packed.robot_period_4`` / ``_2``) and not the generic
copy, which is compiled only for a run with another order (``orders`` True). Both give
the numbers of the generic period, bit for bit; the precompile part's argument types are
the kernel's (no second signature).
"""

from __future__ import annotations

import numpy as np
import pytest

from frfid import precompile
from frfid.robots import load_robot
from frfid.simulate import engine, load_scenario, models_from_robots, packed, run_scenario
from frfid.simulate.engine import _prepare_run, kernel_orders
from frfid.simulate.plant import ENV_HOLONOMIC, companion_form

MASTER, SLAVE = load_robot("master"), load_robot("slave")
MODELS = models_from_robots(MASTER, SLAVE)
REPORT = load_scenario("report")
FIELDS = (
    "master_q",
    "slave_q",
    "master_pose",
    "slave_pose",
    "master_force",
    "slave_force",
    "master_torque",
    "slave_torque",
    "operator_torque",
    "contact",
)
SECONDS = 9.5  # through the first contact (~7.6 s) of both robots
NUMBA = hasattr(engine._kernel, "py_func")


def test_the_standard_orders_are_those_of_the_built_in_robots_and_fitted_models():
    assert kernel_orders(4, 2) is None and kernel_orders(2, 2) is None
    assert kernel_orders(2, 4) is None and kernel_orders(4, 4) is None
    assert kernel_orders(3, 2) is True and kernel_orders(4, 6) is True
    run = _prepare_run(REPORT, MASTER, SLAVE, MODELS, "impedance", "true", 1000.0, 0, 0.01)
    assert (run.state.x_master.shape[1], run.state.x_slave.shape[1]) == (4, 2)
    fitted = _prepare_run(REPORT, MASTER, SLAVE, MODELS, "impedance", "fitted", 1000.0, 0, 0.01)
    assert (fitted.state.x_master.shape[1], fitted.state.x_slave.shape[1]) == (2, 2)


@pytest.mark.parametrize("env", ["impedance", "holonomic"])
def test_the_order_specific_periods_are_the_generic_one_bit_for_bit(env):
    """A run's torques replayed through robot_period (generic, the orders as literals)
    and robot_period_4 / _2 on copies of the same record: the same record every period."""
    r = run_scenario(REPORT, MASTER, SLAVE, MODELS, env, duration_s=SECONDS)
    run = _prepare_run(REPORT, MASTER, SLAVE, MODELS, env, "true", 1000.0, 0, SECONDS)
    st = run.settings
    h, holonomic = st.dt / st.substeps, st.env_mode == ENV_HOLONOMIC
    for pa, x, rs, u, period in (
        (
            run.master,
            run.state.x_master,
            run.state.rs_master,
            r.master_torque + r.operator_torque,
            packed.robot_period_4,
        ),
        (run.slave, run.state.x_slave, run.state.rs_slave, r.slave_torque, packed.robot_period_2),
    ):
        nx = x.shape[1]
        generic = np.zeros(packed.record_size(nx))
        packed.pack_robot(generic, pa, x, rs, st.env, bool(companion_form(pa.A, pa.B)))
        special = generic.copy()
        a_g = a_s = 0
        touched = 0
        for k in range(len(u)):
            generic[packed.R_U : packed.R_U + 3] = u[k]
            special[packed.R_U : packed.R_U + 3] = u[k]
            a_g, f_g = packed.robot_period(
                generic, h, st.substeps, pa.kin_model, st.env_mode, holonomic, a_g, nx
            )
            a_s, f_s = period(special, h, st.substeps, pa.kin_model, st.env_mode, holonomic, a_s)
            assert a_g == a_s and np.float64(f_g).tobytes() == np.float64(f_s).tobytes()
            assert generic.tobytes() == special.tobytes(), (nx, k)
            touched += a_g
        assert touched > 0  # through contact


@pytest.mark.skipif(not NUMBA, reason="numba disabled: one Python kernel")
def test_the_kernel_for_the_standard_orders_is_the_generic_kernel_bit_for_bit(monkeypatch):
    """The report scenario in both environments through contact: the kernel compiled for
    orders 2 and 4 against the one with the generic robot period (what every order other
    than 2 and 4 runs, and what every run compiled before), every output and diagnostic."""
    for env in ("impedance", "holonomic"):
        std = run_scenario(REPORT, MASTER, SLAVE, MODELS, env, duration_s=SECONDS)
        with monkeypatch.context() as m:
            m.setattr(engine, "kernel_orders", lambda nxm, nxs: True)
            gen = run_scenario(REPORT, MASTER, SLAVE, MODELS, env, duration_s=SECONDS)
        assert std.contact.any()
        for f in FIELDS:
            assert getattr(std, f).tobytes() == getattr(gen, f).tobytes(), (env, f)
        for key, value in std.diagnostics.items():
            if key not in ("jit_load_s", "wall_time_s", "realtime_factor"):
                assert repr(value) == repr(gen.diagnostics[key]), (env, key)
    kinds = {str(sig[-1]) for sig in engine._kernel.signatures}
    assert kinds == {"none", "bool"}, kinds  # one kernel per kind, no other variant


@pytest.mark.skipif(not NUMBA, reason="numba disabled")
def test_the_precompiled_part_has_the_kernels_argument_types():
    """precompile.compile_part compiles robot_period_4 for exactly the types the kernel
    calls it with: a run afterwards adds no signature (else the child's compile would be
    wasted and the kernel would compile the period again)."""
    precompile.compile_part("period4")
    before = list(packed.robot_period_4.signatures)
    assert len(before) == 1
    run_scenario(REPORT, MASTER, SLAVE, MODELS, "holonomic", duration_s=0.05)
    assert packed.robot_period_4.signatures == before
    # robot_period_2 is compiled in this process only with the kernel: 0 when the kernel
    # came from numba's cache (saved by another test process), never a second variant
    assert len(packed.robot_period_2.signatures) <= 1
