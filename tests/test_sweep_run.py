"""frfid sweep in one process: rows against python-control, failures, resume, refusals."""

from __future__ import annotations

import math
from pathlib import Path

import control
import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from sweep_setup import comparable, copy_inputs, write_sweep
from typer.testing import CliRunner

from frfid.errors import FrfidError
from frfid.sweep import run_sweep
from frfid.sweep.table import read_table
from frfid.tune import design_controller
from frfid_cli.app import app

runner = CliRunner()


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory, master_h5: Path, slave_h5: Path) -> dict:
    folder = tmp_path_factory.mktemp("sweep")
    master, slave = copy_inputs(master_h5, slave_h5, folder)
    # 400 Hz is above what the fit supports: those runs fail in the design, recorded
    spec = write_sweep(folder / "small.toml", master, slave, bandwidths="[3.0, 5.0, 400.0]")
    out = folder / "small.parquet"
    report = run_sweep(spec, workers=1, out=out, plot_dir=folder / "plots")
    return {"folder": folder, "master": master, "slave": slave, "spec": spec, "out": out,
            "report": report, "table": pd.read_parquet(out)}


def test_every_run_is_a_row_with_margins_that_python_control_confirms(setup: dict) -> None:
    df = setup["table"]
    assert setup["report"]["ran"] == 6 and list(df["run_id"]) == list(range(6))
    df = df[df["design.bandwidth_hz"] < 100]
    assert list(df["status"]) == ["ok"] * 4 and df["stable"].all()
    assert list(df["design.bandwidth_hz"]) == [3.0, 3.0, 5.0, 5.0]
    assert list(df["plant.draw"]) == [0, 1, 0, 1]
    nominal = df[df["plant.draw"] == 0].iloc[0]
    for _, row in df.iterrows():
        bw = row["design.bandwidth_hz"]
        for k in (1, 2, 3):
            K0, tau0 = nominal[f"plant.joint{k}.K"], nominal[f"plant.joint{k}.tau_s"]
            K, tau = row[f"plant.joint{k}.K"], row[f"plant.joint{k}.tau_s"]
            # the controller designed on the nominal fit, the loop closed on the draw,
            # margins from python-control (a second method)
            C = design_controller(control.tf([K0], [tau0, 1.0, 0.0]), bw).controller
            gm, pm, sm, wpc, wgc, wms = control.stability_margins(
                control.tf([K], [tau, 1.0, 0.0]) * C)
            assert row[f"joint{k}.phase_margin_deg"] == pytest.approx(pm, abs=1e-4)
            assert row[f"joint{k}.crossover_hz"] == pytest.approx(wgc / (2 * np.pi), rel=1e-5)
            if row["plant.draw"] == 0:  # the design itself: crossover at bw, 45 deg
                assert row[f"joint{k}.crossover_hz"] == pytest.approx(bw, rel=1e-6)
                assert row[f"joint{k}.phase_margin_deg"] == pytest.approx(45.0, abs=1e-6)
    drawn = df[df["plant.draw"] == 1]
    assert (drawn["plant.joint1.K"] != nominal["plant.joint1.K"]).all()
    # the draw is the same plant whatever the design (paired comparison)
    assert drawn["plant.joint1.K"].nunique() == 1
    assert df["impedance.max_position_error_m"].gt(0).all()


def test_table_metadata_holds_the_sweep_file_and_versions(setup: dict) -> None:
    _, meta = read_table(setup["out"])
    assert meta["sweep_file"] == setup["spec"].read_text()
    assert meta["sweep_id"] == setup["report"]["sweep"]["id"]
    assert {"frfid", "numpy", "pyarrow"} <= set(meta["versions"])


def test_resume_runs_only_the_missing_rows(setup: dict, tmp_path: Path) -> None:
    table = pq.read_table(setup["out"])
    partial = tmp_path / "partial.parquet"
    keep = table.filter(table.column("run_id").to_numpy() % 2 == 0)
    pq.write_table(keep.replace_schema_metadata(table.schema.metadata), partial)
    report = run_sweep(setup["spec"], workers=1, out=partial)
    assert (report["resumed"], report["ran"]) == (3, 3)
    pd.testing.assert_frame_equal(comparable(pd.read_parquet(partial)),
                                  comparable(setup["table"]))


def test_a_table_of_another_sweep_is_refused_and_kept(setup: dict) -> None:
    other = write_sweep(setup["folder"] / "other.toml", setup["master"], setup["slave"],
                        bandwidths="[4.0]", name="other")
    before = setup["out"].read_bytes()
    with pytest.raises(FrfidError, match="holds the sweep .* refusing to resume"):
        run_sweep(other, workers=1, out=setup["out"])
    result = runner.invoke(app, ["sweep", str(other), "--out", str(setup["out"]),
                                 "--workers", "1"])
    assert result.exit_code == 2
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("frfid: error: --out ")
    assert setup["out"].read_bytes() == before


def test_a_parquet_file_not_from_frfid_is_not_replaced(setup: dict, tmp_path: Path) -> None:
    foreign = tmp_path / "foreign.parquet"
    pd.DataFrame({"a": [1, 2]}).to_parquet(foreign)
    before = foreign.read_bytes()
    with pytest.raises(FrfidError, match="not written by frfid sweep"):
        run_sweep(setup["spec"], workers=1, out=foreign)
    assert foreign.read_bytes() == before


def test_failed_runs_are_recorded_and_the_sweep_goes_on(setup: dict) -> None:
    df, report = setup["table"], setup["report"]
    ok = df[df["design.bandwidth_hz"] < 100]
    bad = df[df["design.bandwidth_hz"] == 400.0]
    assert (ok["status"] == "ok").all() and (bad["status"] == "design_failed").all()
    assert bad["reason"].str.len().gt(10).all() and not bad["stable"].any()
    assert bad["impedance.max_position_error_m"].isna().all()
    assert report["status"] == {"ok": 4, "design_failed": 2}
    assert report["worst"][0]["status"] == "design_failed"
    assert math.isnan(report["worst"][0]["min_phase_margin_deg"])
    names = sorted(Path(p).name for p in report["files"]["plots"])
    assert names == ["sweep_map.png", "sweep_margins.png", "sweep_worst.csv"]
    worst = pd.read_csv(setup["folder"] / "plots" / "sweep_worst.csv")
    assert list(worst["status"][:2]) == ["design_failed"] * 2


def test_an_interrupted_sweep_keeps_its_finished_rows_and_says_so(setup: dict) -> None:
    """SIGINT in the middle of `frfid sweep`: exit 130, one line that says the finished
    runs are in the table (not the generic "no file was changed"), and the table holds
    them, in run order, readable as this sweep's for a resume."""
    import signal
    import subprocess
    import sys
    import time

    folder = setup["folder"]
    spec = write_sweep(folder / "long.toml", setup["master"], setup["slave"],
                       bandwidths="[3.0, 4.0, 5.0, 6.0]", name="long")
    # 1600 runs (~0.025 s each since stop 25's simulator, ~40 s in all): the table's first
    # write (5 s into the runs) must come long before the last run, or the SIGINT finds
    # every run finished (160 runs did, at ~4 s)
    spec.write_text(spec.read_text().replace("hi = 1 }", "hi = 399 }"))
    out = folder / "long.parquet"
    proc = subprocess.Popen([sys.executable, "-m", "frfid", "sweep", str(spec), "--workers",
                             "1", "--out", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300
    while not out.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)  # the table is first written 5 s into the runs
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    last = err.strip().splitlines()[-1]
    assert last == ("frfid: interrupted (SIGINT); the runs finished so far are in the "
                    "sweep's table; run the same command again to resume"), err
    assert "Traceback" not in err
    df = pd.read_parquet(out)
    assert 0 < len(df) < 1600
    assert list(df["run_id"]) == list(range(len(df))) and (df["status"] == "ok").all()
    _, meta = read_table(out)
    assert meta["sweep_file"] == spec.read_text()


def test_a_truncated_table_is_refused_and_kept(setup: dict, tmp_path: Path) -> None:
    cut = tmp_path / "cut.parquet"
    cut.write_bytes(setup["out"].read_bytes()[:-100])
    before = cut.read_bytes()
    result = runner.invoke(app, ["sweep", str(setup["spec"]), "--out", str(cut),
                                 "--workers", "1"])
    assert result.exit_code == 2
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and "not a readable Parquet table" in lines[0], result.output
    assert cut.read_bytes() == before


def test_a_full_disk_leaves_the_table_and_no_temp(setup: dict, tmp_path: Path) -> None:
    """RLIMIT_FSIZE below the table's size in a child process: the rewrite fails with one
    line naming the table, the table on disk is the old one and no temporary is left."""
    import resource
    import subprocess
    import sys

    table = tmp_path / "full.parquet"
    table.write_bytes(setup["out"].read_bytes())
    before = table.read_bytes()
    code = ("import sys, pyarrow.parquet as pq\n"
            "from frfid.errors import FrfidError\n"
            "from frfid.sweep.table import write_table\n"
            "t = pq.read_table(sys.argv[1])\n"
            "try:\n"
            "    write_table(__import__('pathlib').Path(sys.argv[1]), t, t.schema,"
            " t.schema.metadata)\n"
            "except FrfidError as e:\n"
            "    print(e); raise SystemExit(2)\n")
    limit = len(before) // 2
    proc = subprocess.run([sys.executable, "-c", code, str(table)], capture_output=True,
                          text=True, timeout=120,
                          preexec_fn=lambda: resource.setrlimit(resource.RLIMIT_FSIZE,
                                                                (limit, limit)))
    assert proc.returncode == 2, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 1 and str(table) in lines[0], proc.stdout
    assert table.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["full.parquet"]


def test_two_sweeps_on_one_table_the_second_is_refused(setup: dict, tmp_path: Path) -> None:
    """While one frfid sweep holds a table, another on the same table stops at once
    (it would resume from the same rows and the last rewrite would drop the other's
    runs); the table is unchanged and the lock is gone afterwards."""
    from frfid.sweep.table import table_lock

    table = tmp_path / "busy.parquet"
    table.write_bytes(setup["out"].read_bytes())
    before = table.read_bytes()
    with table_lock(table):
        with pytest.raises(FrfidError, match="another frfid sweep is writing this table"):
            run_sweep(setup["spec"], workers=1, out=table)
        result = runner.invoke(app, ["sweep", str(setup["spec"]), "--out", str(table),
                                     "--workers", "1"])
        assert result.exit_code == 2
        lines = [line for line in result.output.splitlines() if line.strip()]
        assert len(lines) == 1 and lines[0].startswith("frfid: error: --out "), result.output
    assert table.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["busy.parquet"]
    report = run_sweep(setup["spec"], workers=1, out=table)  # free again: resumes
    assert (report["resumed"], report["ran"]) == (6, 0)
