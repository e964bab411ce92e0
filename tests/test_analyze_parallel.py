"""The analyses on the sweep's executors (frfid.analyze.parallel): the same numbers.

``frfid analyze delay`` and ``zwidth`` split their independent simulations (one task per
bisection, per single run, per part of the damping grid) across worker processes. The
truth is the serial computation: ``workers=1`` (the tasks run one after the other in this
process) and, for zwidth, :func:`zwidth` called directly (one vectorised bisection).
Equality is exact (each task runs the serial code on the same inputs).
"""

from __future__ import annotations

import json

import h5py
import numpy as np
from cli_errors import assert_user_error
from typer.testing import CliRunner

from frfid.analyze.parallel import zwidth_chunks
from frfid.analyze.params import load_params, zwidth_params
from frfid.analyze.workflow import run_delay, run_zwidth
from frfid.analyze.zwidth import wall_joint, zwidth
from frfid.describe import strict_json
from frfid.robots import load_robot
from frfid_cli.app import app

DELAY = """format_version = 1
[delay]
scenario = "report"
environments = ["holonomic"]
max_round_trip_s = 0.4
tolerance_s = 0.1
passivity = ["wave"]
passivity_round_trip_s = 0.7
grid_round_trip_s = [0.3]
"""

ZWIDTH = """format_version = 1
[zwidth]
rate_hz = 1000.0
compare_rates_hz = [1000.0]
damping_grid_n_m_s_per_rad = [0.0, 0.05, 0.1]
k_min_n_m_per_rad = 1.0
k_max_n_m_per_rad = 1e5
rel_tol = 1e-2
duration_s = 1.0
initial_penetration_rad = 0.01
max_substep_s = 5e-4
"""


def _h5(path, group):
    out = {}
    with h5py.File(path) as f:
        f[group].visititems(lambda name, obj: out.__setitem__(name, obj[()])
                            if isinstance(obj, h5py.Dataset) else None)
        out["attrs"] = {k: str(v) for k, v in f[group].attrs.items()}
    return out


def _same_h5(a, b):
    assert a.keys() == b.keys()
    for k in a:
        if k == "attrs":
            assert a[k] == b[k]
        else:
            np.testing.assert_array_equal(a[k], b[k], strict=True)


def test_delay_on_two_workers_is_the_serial_study_bit_for_bit(tmp_path):
    params = tmp_path / "p.toml"
    params.write_text(DELAY)
    serial = run_delay(params, models="robots", out=tmp_path / "w1.h5", plots=False,
                       workers=1)
    r = CliRunner().invoke(app, ["analyze", "delay", "--models", "robots", "--params",
                                 str(params), "--out", str(tmp_path / "w2.h5"), "--no-plot",
                                 "--workers", "2", "--json"])
    assert r.exit_code == 0, r.output
    reps = {1: serial, 2: json.loads(r.stdout)}
    for rep in reps.values():
        rep.pop("files")
    # every float, bit for bit (JSON's shortest repr round-trips a double exactly)
    assert strict_json(reps[1]) == reps[2]
    _same_h5(_h5(tmp_path / "w1.h5", "delay"), _h5(tmp_path / "w2.h5", "delay"))
    # and the tasks are the bisection and the runs: each row where the study puts it
    plain = reps[2]["plain"]["holonomic"]
    assert [r["round_trip_s"] for r in plain["runs"]][:2] == [0.0, 0.4]
    assert plain["largest_stable"]["round_trip_s"] == plain["stable_round_trip_s"] > 0
    assert reps[2]["passivity"]["wave"]["holonomic"]["round_trip_s"] == 0.7
    assert [r["round_trip_s"] for r in reps[2]["grid"]["wave"]["holonomic"]] == [0.3]


def _direct_zwidth(params, joint):
    p = zwidth_params(*load_params(params))
    wall = wall_joint(load_robot("master"), joint - 1, flex=p.flexible_mode,
                      friction=p.friction, quantisation=p.quantisation, saturation=p.saturation)
    return zwidth(wall, p.settings).to_dict()


def test_zwidth_grid_split_across_workers_is_the_vectorised_bisection(tmp_path, monkeypatch):
    """The default worker count, with a pool start taken as free and 2 CPUs: the probe
    task runs here, the other parts of the grid on 2 workers; the same numbers as one
    vectorised bisection."""
    import frfid.analyze.parallel as parallel
    import frfid.sweep.execute

    params = tmp_path / "p.toml"
    params.write_text(ZWIDTH)
    assert zwidth_chunks(3, 1, 2) == 3  # with 2 workers each B is a task of its own
    monkeypatch.setattr(frfid.sweep.execute, "default_workers", lambda: 2)
    monkeypatch.setattr(parallel, "POOL_START_S", 0.0)
    said = []
    rep = run_zwidth("master", params, joints=[2], out=tmp_path / "z.h5", plots=False,
                     message=said.append)
    assert any("the other 2 tasks" in s and "starting 2 workers" in s for s in said), said
    assert any("on process-pool" in s for s in said), said
    assert json.dumps(rep["results"]) == json.dumps([_direct_zwidth(params, 2)])
    assert rep["min_ratio_to_passive"]["1000"] >= 1.0  # Colgate's line (sufficient)


def test_default_workers_run_a_short_study_here(tmp_path, monkeypatch):
    """Tasks whose estimated serial time is below what a pool start costs run in this
    process (the default zwidth study: ~3 s of simulation against ~7 s to start 2
    workers, docs/ANALYZE.md); the numbers are the serial ones."""
    import frfid.sweep.execute

    params = tmp_path / "p.toml"
    params.write_text(ZWIDTH)
    monkeypatch.setattr(frfid.sweep.execute, "default_workers", lambda: 2)
    said = []
    rep = run_zwidth("master", params, joints=[1], out=tmp_path / "z.h5", plots=False,
                     message=said.append)
    assert any("no pool" in s for s in said) and not any("process-pool" in s for s in said)
    assert json.dumps(rep["results"]) == json.dumps([_direct_zwidth(params, 1)])


def test_bad_workers_is_one_line_exit_2(tmp_path):
    params = tmp_path / "p.toml"
    params.write_text(ZWIDTH)
    r = CliRunner().invoke(app, ["analyze", "zwidth", "--params", str(params), "--workers",
                                 "0", "--out", str(tmp_path / "z.h5"), "--no-plot"])
    assert_user_error(r, "--workers 0", "positive")
    assert not (tmp_path / "z.h5").exists()
