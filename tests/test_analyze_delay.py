"""Delay study (frfid.analyze.delay): the bisection against a known threshold, the
stability test against the zero-delay simulator, and the CLI."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest
from cli_errors import assert_user_error
from typer.testing import CliRunner

from frfid.analyze.delay import delay_run, largest_stable_delay
from frfid.errors import FrfidError
from frfid.robots import load_robot
from frfid.simulate import load_scenario, models_from_robots, run_scenario
from frfid_cli.app import app

MASTER, SLAVE = load_robot("master"), load_robot("slave")
MODELS = models_from_robots(MASTER, SLAVE)
REPORT = load_scenario("report")


def _fake_run(threshold_s):
    """A 'simulation' that bounces (two contacts on the touch) beyond a round trip."""
    def run(scenario, env):
        n = 200
        t = np.arange(n) * 0.01
        bounce = 2 * scenario.channel.delay_s > threshold_s
        contact = np.zeros(n, np.int8)
        contact[50:150] = 3
        if bounce:
            contact[80:90] = 0
        z = np.zeros((n, 3))
        return SimpleNamespace(
            environment=env, t=t, master_pose=z, slave_pose=z, pose_desired=z,
            master_force=np.zeros(n), slave_force=np.zeros(n), force_desired=np.zeros(n),
            contact=contact, events={"touch": [0.5], "release": [1.5]},
            diagnostics={"channel_energy_j": {}})
    return run


@pytest.mark.parametrize("threshold", [0.123, 0.61])
def test_bisection_finds_a_known_threshold(threshold):
    lo, hi, runs = largest_stable_delay(REPORT, MASTER, SLAVE, MODELS, "impedance", hi_s=1.0,
                                        tol_s=0.002, run=_fake_run(threshold))
    assert lo <= threshold < hi and hi - lo <= 0.002
    assert runs[0].round_trip_s == 0.0 and runs[0].stable


def test_unstable_without_delay_is_an_error():
    with pytest.raises(FrfidError, match="not stable without delay"):
        largest_stable_delay(REPORT, MASTER, SLAVE, MODELS, "impedance",
                             run=_fake_run(-1.0))


def test_zero_delay_run_is_the_ideal_simulator():
    r = delay_run(REPORT, MASTER, SLAVE, MODELS, "holonomic", 0.0)
    ideal = run_scenario(REPORT, MASTER, SLAVE, MODELS, "holonomic")
    e = np.hypot(*(ideal.master_pose[:, :2] - ideal.slave_pose[:, :2]).T).max()
    assert r.stable and r.max_position_error_m == pytest.approx(e, rel=1e-12)


DELAY_PARAMS = """format_version = 1
[delay]
scenario = "report"
environments = ["holonomic"]
max_round_trip_s = 0.4
tolerance_s = 0.1
passivity = ["tdpa", "wave"]
passivity_round_trip_s = 0.7
grid_round_trip_s = [0.2]
"""


def test_cli_delay_json(tmp_path):
    params = tmp_path / "p.toml"
    params.write_text(DELAY_PARAMS)
    out = tmp_path / "a.h5"
    r = CliRunner().invoke(app, ["analyze", "delay", "--models", "robots", "--params",
                                 str(params), "--out", str(out), "--json", "--workers", "1"])
    assert r.exit_code == 0, r.output
    rep = json.loads(r.stdout)
    plain = rep["plain"]["holonomic"]
    assert 0.0 < plain["stable_round_trip_s"] < plain["unstable_round_trip_s"] <= 0.4
    # docs/SIMULATE.md's default (5 ms) bisection, 197 ms stable and 200 ms not, lies in
    # this coarse (100 ms) bracket
    assert plain["stable_round_trip_s"] <= 0.197 < 0.1996 <= plain["unstable_round_trip_s"]
    assert plain["largest_stable"]["round_trip_s"] == plain["stable_round_trip_s"]
    assert plain["largest_stable"]["stable"]
    for control in ("tdpa", "wave"):
        run = rep["passivity"][control]["holonomic"]
        assert run["round_trip_s"] == 0.7 and run["passivity"] == control
    assert rep["passivity"]["wave"]["holonomic"]["channel_energy_j"]["wave_in"] > 0
    for control in ("tdpa", "wave"):
        (run,) = rep["grid"][control]["holonomic"]
        assert run["round_trip_s"] == 0.2 and run["passivity"] == control
    assert rep["zero_delay"]["holonomic"]["stable"]
    assert out.is_file()
    png = tmp_path / "analyze_plots" / "delay.png"
    assert rep["files"]["figure"] == str(png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_delay_bad_params_exit_2(tmp_path):
    params = tmp_path / "p.toml"
    grid = DELAY_PARAMS.replace("[0.2]", "[0.2, 1.5]")
    params.write_text(grid)
    r = CliRunner().invoke(app, ["analyze", "delay", "--models", "robots", "--params",
                                 str(params), "--out", str(tmp_path / "a.h5")])
    assert_user_error(r, "p.toml", "delay.grid_round_trip_s", "at most 1 s")
    for bad in ('"none"', '["tdpa", "tdpa"]', '[]', '["wave", "magic"]'):
        params.write_text(DELAY_PARAMS.replace('["tdpa", "wave"]', bad))
        r = CliRunner().invoke(app, ["analyze", "delay", "--models", "robots", "--params",
                                     str(params), "--out", str(tmp_path / "a.h5")])
        assert_user_error(r, "p.toml", "delay.passivity", "tdpa, wave")
        assert not (tmp_path / "a.h5").exists()


@pytest.mark.parametrize(("params", "scenario", "fragments"), [
    ({"passivity_round_trip_s": "-0.1"}, None,
     ("p.toml", "delay.passivity_round_trip_s", "-0.1")),
    ({"grid_round_trip_s": "[0.2, -0.2]"}, None, ("p.toml", "delay.grid_round_trip_s")),
    ({}, "loss = 1.0", ("bad.toml", "channel.loss", "a probability in [0, 1)")),
    ({}, "delay_s = -0.05", ("bad.toml", "channel.delay_s")),
    ({}, 'architecture = "position-position"\npassivity = "tdpa"',
     ("bad.toml", "channel.architecture", "position-force", "'tdpa'")),
])
def test_cli_delay_bad_input_is_one_line_before_any_run(tmp_path, monkeypatch, params,
                                                        scenario, fragments):
    """Issue 16 item 6 through ``frfid analyze delay``: a negative round trip in the
    settings, and a scenario whose [channel] has a loss probability outside [0, 1), a
    negative delay or passivity control on another architecture: one line, exit 2,
    before any simulation, no results file."""
    from test_channel_engine import _report_text

    import frfid.analyze.workflow as workflow

    def boom(*a, **k):
        raise AssertionError("the study ran before its inputs were checked")

    monkeypatch.setattr(workflow, "_delay_tasks_run", boom)
    text = DELAY_PARAMS
    for key, value in params.items():
        text = "\n".join(f"{key} = {value}" if line.startswith(key + " ") else line
                         for line in text.splitlines())
    if scenario is not None:
        (tmp_path / "bad.toml").write_text(_report_text(f"\n[channel]\n{scenario}\n"))
        text = text.replace('scenario = "report"', f'scenario = "{tmp_path / "bad.toml"}"')
    (tmp_path / "p.toml").write_text(text)
    r = CliRunner().invoke(app, ["analyze", "delay", "--models", "robots", "--params",
                                 str(tmp_path / "p.toml"), "--out", str(tmp_path / "a.h5")])
    assert_user_error(r, *fragments)
    assert not (tmp_path / "a.h5").exists()


def test_delay_table_rows():
    from rich.console import Console
    from rich.table import Table

    from frfid_cli.analyze import _delay_row

    table = Table()
    for _ in range(7):
        table.add_column()
    run = {"round_trip_s": 0.7, "stable": False,
           "reason": "contact not held (contacts per touch {'master': [3, 3]})",
           "max_position_error_m": 0.0118, "max_force_error_n": 8.1,
           "max_force_error_outside_n": None}
    _delay_row(table, "impedance", "tdpa", run, None)
    _delay_row(table, "impedance", "wave", run | {"stable": True}, None)
    console = Console(width=200, record=True)
    console.print(table)
    text = console.export_text()
    assert "700 ms" in text and "NOT stable: contact not held" in text
    assert "11.8 mm" in text and "8.1 N" in text and "wave" in text and " stable" in text


def test_delay_grid_table(monkeypatch):
    from rich.console import Console

    import frfid_cli.analyze as cli_analyze

    console = Console(width=200, record=True)
    monkeypatch.setattr(cli_analyze, "console", console)
    ok = {"stable": True, "max_position_error_m": 0.0144}
    rep = {"settings": {"grid_round_trip_s": [0.2, 0.4]},
           "grid": {"wave": {"impedance": [ok, ok | {"stable": False}]}}}
    cli_analyze._print_delay_grid(rep)
    text = console.export_text()
    assert "200 ms" in text and "400 ms" in text and "14.4 mm" in text and "NOT" in text


@pytest.mark.parametrize("env", ["holonomic", "impedance"])
def test_tdpa_keeps_the_scenario_stable_at_700_ms(env):
    plain = delay_run(REPORT, MASTER, SLAVE, MODELS, env, 0.7, "none")
    tdpa = delay_run(REPORT, MASTER, SLAVE, MODELS, env, 0.7, "tdpa")
    assert not plain.stable and "contact not held" in plain.reason
    assert tdpa.stable, tdpa.reason
    e = tdpa.channel_energy_j
    assert e["generated"] < 0 < e["master_dissipated"]  # the controller made it dissipative
    assert plain.channel_energy_j["generated"] > 0  # without it the channel creates energy
