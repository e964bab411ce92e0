"""Z-width (frfid.analyze.zwidth): the simulated stable-wall boundary against two truths.

* A pure mass (no friction, quantisation, flexible mode): the sampled loop is linear, so
  its exact boundary is where the roots of its characteristic polynomial, written here by
  hand from the ZOH-sampled double integrator, reach the unit circle.
* The master's rigid joints with their friction, quantisation and actuator limit:
  Colgate & Schenkel's passivity bound K < 2 (b - |B|) / T is sufficient for stability,
  so the simulated boundary must be at or above it.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from typer.testing import CliRunner

from frfid.analyze.params import load_params, zwidth_params
from frfid.analyze.zwidth import (
    WallJoint,
    ZWidthSettings,
    discrete_boundary,
    passivity_stiffness,
    wall_joint,
    zwidth,
)
from frfid.errors import FrfidError
from frfid.robots import load_robot
from frfid_cli.app import app

J_MASS = 0.005  # kg m^2, the master base joint's inertia
RATE = 1000.0


def _char_poly_radius(K: float, B: float, J: float, T: float) -> float:
    """Largest root of z (z-1)^2 + T^2/(2J) (z+1) ((K + B/T) z - B/T) (pure mass, ZOH)."""
    g = T * T / (2 * J)
    poly = np.polyadd(np.polymul([1.0, 0.0], [1.0, -2.0, 1.0]),
                      g * np.polymul([1.0, 1.0], [K + B / T, -B / T]))
    return float(np.max(np.abs(np.roots(poly))))


@pytest.mark.parametrize("B", [0.01, 0.05, 0.1])
def test_discrete_boundary_is_where_the_characteristic_roots_leave_the_unit_circle(B):
    K = discrete_boundary(J_MASS, 0.0, B, RATE)
    assert _char_poly_radius(0.99 * K, B, J_MASS, 1 / RATE) < 1.0
    assert _char_poly_radius(1.01 * K, B, J_MASS, 1 / RATE) > 1.0


def test_pure_mass_simulated_boundary_matches_the_sampled_loop_eigenvalues():
    mass = WallJoint("mass", np.array([1.0]), np.array([J_MASS, 0.0, 0.0]), J_MASS, 0.0)
    grid = (0.01, 0.05, 0.1)
    res = zwidth(mass, ZWidthSettings(rate_hz=RATE, damping_grid=grid, k_min=1.0,
                                      k_max=1e4, rel_tol=1e-3))
    exact = np.array([discrete_boundary(J_MASS, 0.0, b, RATE) for b in grid])
    np.testing.assert_allclose(res.k_boundary, exact, rtol=0.01)
    # and a pure mass with no virtual damping is never stable (B = 0: no stable point)
    with pytest.raises(FrfidError, match="no stable wall"):
        zwidth(mass, ZWidthSettings(rate_hz=RATE, damping_grid=(0.0,), k_min=1.0, k_max=1e3))


def test_master_rigid_joints_are_stable_at_or_above_colgates_passivity_line():
    master = load_robot("master")
    grid = (0.0, 0.04, 0.08)
    for i in range(3):
        wall = wall_joint(master, i, flex=False)
        assert wall.coulomb_nm > 0 and wall.quantum_rad > 0
        res = zwidth(wall, ZWidthSettings(rate_hz=RATE, damping_grid=grid, rel_tol=5e-3))
        passive = passivity_stiffness(wall.damping, np.array(grid), RATE)
        assert np.all(res.k_boundary >= passive), (wall.name, res.k_boundary, passive)
        assert not res.censored.any()


def test_stable_region_scales_with_the_sample_period():
    wall = wall_joint(load_robot("master"), 0, flex=False)
    s = ZWidthSettings(damping_grid=(0.0,), rel_tol=5e-3)
    k = {rate: zwidth(wall, replace(s, rate_hz=rate)).k_boundary[0]
         for rate in (250.0, 1000.0, 4000.0)}
    # Colgate: K_max(B = 0) = 2 b / T, proportional to the rate; friction adds a little
    for rate, kb in k.items():
        assert 2 * wall.damping * rate <= kb <= 1.3 * 2 * wall.damping * rate


def test_zwidth_params_every_key_validated(tmp_path):
    doc, source = load_params()
    p = zwidth_params(doc, source)
    assert p.settings.rate_hz == 1000.0 and p.compare_rates_hz == (250.0, 4000.0)
    bad = dict(doc, zwidth=dict(doc["zwidth"], k_mni_n_m_per_rad=1.0))
    with pytest.raises(FrfidError, match="zwidth.k_mni_n_m_per_rad: unknown key"):
        zwidth_params(bad, "x.toml")
    bad = dict(doc, zwidth=dict(doc["zwidth"], damping_grid_n_m_s_per_rad=[-0.1]))
    with pytest.raises(FrfidError, match="damping_grid_n_m_s_per_rad"):
        zwidth_params(bad, "x.toml")
    bad = dict(doc, zwidth=dict(doc["zwidth"], friction="yes"))
    with pytest.raises(FrfidError, match="zwidth.friction: expected true or false"):
        zwidth_params(bad, "x.toml")


SMALL = """format_version = 1
[zwidth]
rate_hz = 1000.0
compare_rates_hz = [4000.0]
damping_grid_n_m_s_per_rad = [0.0, 0.05]
k_min_n_m_per_rad = {k_min}
k_max_n_m_per_rad = 1e5
rel_tol = 1e-2
duration_s = 1.0
initial_penetration_rad = 0.01
max_substep_s = 5e-4
"""


def test_cli_zwidth_json_file_and_figure(tmp_path):
    params = tmp_path / "p.toml"
    params.write_text(SMALL.format(k_min=1.0))
    out = tmp_path / "a.h5"
    r = CliRunner().invoke(app, ["analyze", "zwidth", "--joint", "1", "--params", str(params),
                                 "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    rep = json.loads(r.stdout)
    assert [x["rate_hz"] for x in rep["results"]] == [1000.0, 4000.0]
    assert rep["min_ratio_to_passive"]["1000"] >= 1.0
    assert out.is_file() and (tmp_path / "analyze_plots" / "zwidth_master.png").is_file()
    import h5py

    with h5py.File(out) as f:
        np.testing.assert_allclose(f["zwidth/master/rate_1000hz/joint1/k_boundary"][()],
                                   rep["results"][0]["k_boundary_n_m_per_rad"])
    # the CLI's numbers are the library's: zwidth() on the same joint and settings
    p = zwidth_params(*load_params(params))
    wall = wall_joint(load_robot("master"), 0, flex=p.flexible_mode, friction=p.friction,
                      quantisation=p.quantisation, saturation=p.saturation)
    lib = [zwidth(wall, replace(p.settings, rate_hz=rate)).to_dict() for rate in (1e3, 4e3)]
    assert rep["results"] == json.loads(json.dumps(lib))


def test_cli_zwidth_no_stable_point_is_one_line_exit_2(tmp_path):
    params = tmp_path / "p.toml"
    params.write_text(SMALL.format(k_min=5e4))
    r = CliRunner().invoke(app, ["analyze", "zwidth", "--joint", "1", "--params", str(params),
                                 "--out", str(tmp_path / "a.h5"), "--no-plot"])
    assert r.exit_code == 2
    assert "no stable wall in the grid" in r.output and "Traceback" not in r.output
    assert not (tmp_path / "a.h5").exists()
