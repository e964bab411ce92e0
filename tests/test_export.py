"""frfid export: SOS/C/MATLAB/JSON/CSV files of the tuned controllers, C compiled and run.

The C code is compiled with the system ``cc`` (C99, -Werror, without -lm: the step needs
no libm) and driven with 1e5 random samples through a small driver; its output is
compared with ``scipy.signal.sosfilt`` on the same sections (no clamp reached) and with
the Python reference of the same anti-wind-up law (clamp active).
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.io
import scipy.signal
from cli_errors import assert_user_error as _user_error
from tune_synthetic import make_file
from typer.testing import CliRunner

import frfid.tune.export as export_mod
from frfid.errors import FrfidError
from frfid.robots import load_robot
from frfid.tune.ccode import (
    antiwindup_sign,
    effective_sos,
    integrator_section,
    step_reference,
)
from frfid.tune.design import DesignSpec
from frfid.tune.evaluate import tune_joint
from frfid.tune.export import export, prepare_export, render, write_all_or_none
from frfid.tune.sos import discretize_chain
from frfid.tune.store import read_joint_plants, read_tunes, write_tunes
from frfid_cli.app import app

runner = CliRunner()
CC = shutil.which("cc")
N_SAMPLES = 100_000

DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include "frfid_ctrl.h"
/* usage: drv JOINT_INDEX IN.bin OUT.bin N: doubles in, doubles out */
int main(int argc, char **argv)
{
    frfid_ctrl st;
    long i, n;
    FILE *fi, *fo;
    if (argc != 5) return 2;
    n = atol(argv[4]);
    fi = fopen(argv[2], "rb");
    fo = fopen(argv[3], "wb");
    if (!fi || !fo) return 3;
    frfid_ctrl_init(&st, frfid_ctrl_joints[atoi(argv[1])]);
    for (i = 0; i < n; ++i) {
        double x, u;
        if (fread(&x, sizeof x, 1, fi) != 1) return 4;
        u = (double)frfid_ctrl_step(&st, (frfid_real)x);
        fwrite(&u, sizeof u, 1, fo);
    }
    fclose(fi);
    fclose(fo);
    return 0;
}
"""


@pytest.fixture(scope="module")
def tuned(tmp_path_factory) -> Path:
    path = make_file(tmp_path_factory.mktemp("exp") / "slave.h5")
    write_tunes(path, [tune_joint(p, DesignSpec(4.0)) for p in read_joint_plants(path)])
    return path


def _compile(tmp: Path, files: dict[str, bytes]) -> Path:
    for name, data in files.items():
        (tmp / name).write_bytes(data)
    (tmp / "driver.c").write_text(DRIVER)
    exe = tmp / "drv"
    subprocess.run([CC, "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-O2",
                    "-o", str(exe), str(tmp / "driver.c"), str(tmp / "frfid_ctrl.c")],
                   check=True, capture_output=True, text=True)
    return exe


def _run_c(exe: Path, joint_index: int, x: np.ndarray) -> np.ndarray:
    tmp = exe.parent
    x.astype("<f8").tofile(tmp / "in.bin")
    subprocess.run([str(exe), str(joint_index), str(tmp / "in.bin"), str(tmp / "out.bin"),
                    str(x.size)], check=True)
    return np.fromfile(tmp / "out.bin", dtype="<f8")


def _max_rel(got: np.ndarray, want: np.ndarray) -> float:
    return float(np.max(np.abs(got - want)) / np.max(np.abs(want)))


needs_cc = pytest.mark.skipif(CC is None and not os.environ.get("CI"),
                              reason="no C compiler (cc)")


@needs_cc
@pytest.mark.parametrize("float32", [False, True])
def test_c_matches_sosfilt_without_the_clamp(tuned, tmp_path, float32):
    js = prepare_export(tuned, u_limit_nm=1e30)
    src = render(js, "c", float32=float32)
    assert b"math.h" not in src["frfid_ctrl.c"] + src["frfid_ctrl.h"]
    assert b"malloc" not in src["frfid_ctrl.c"]
    exe = _compile(tmp_path, src)
    x = np.random.default_rng(1).standard_normal(N_SAMPLES) * 1e-3  # rad of error
    for i, j in enumerate(js):
        # the same sections as the C code holds them (float32: its rounded coefficients)
        want = scipy.signal.sosfilt(effective_sos(j.discrete.sos, float32), x)
        got = _run_c(exe, i, x)
        tol = 1e-5 if float32 else 1e-12
        assert _max_rel(got, want) <= tol, (j.name, _max_rel(got, want))


@needs_cc
def test_c_clamp_and_antiwindup_match_the_python_law(tuned, tmp_path):
    js = prepare_export(tuned)  # clamp from the robot file
    slave = load_robot("slave")
    assert [j.u_limit_nm for j in js] == [jt.saturation_nm for jt in slave.joints]
    exe = _compile(tmp_path, render(js, "c"))
    rng = np.random.default_rng(2)
    # a slow square wave of error that drives the output into the clamp, plus noise
    for i, j in enumerate(js):
        # 1e5 samples on joint 1, 2e4 on the others (the Python reference is a slow loop)
        t = np.arange(N_SAMPLES if i == 0 else 20_000) / 1000.0
        amp = j.u_limit_nm / abs(j.chain.freqresp([0.5])[0])
        x = amp * (np.sign(np.sin(2 * np.pi * 0.5 * t)) + 0.005 * rng.standard_normal(t.size))
        got = _run_c(exe, i, x)
        want = step_reference(j.discrete.sos, x, j.u_limit_nm)
        assert _max_rel(got, want) <= 1e-12
        assert np.max(np.abs(got)) <= j.u_limit_nm
        clamped = np.mean(np.abs(got) == j.u_limit_nm)
        assert 0.1 < clamped < 0.9, clamped
        # the law matters: a bare clamp of the linear output winds up and differs
        bare = np.clip(scipy.signal.sosfilt(j.discrete.sos, x), -j.u_limit_nm, j.u_limit_nm)
        assert _max_rel(bare, want) > 0.1


def test_python_law_freezes_only_the_integrator_when_saturating():
    # integrator section then a gain-only section of negative sign
    sos = np.array([[1.0, 1.0, 0.0, 1.0, -1.0, 0.0], [-2.0, 0.0, 0.0, 1.0, 0.0, 0.0]])
    assert integrator_section(sos) == 0 and antiwindup_sign(sos, 0) == -1.0
    u = step_reference(sos, np.ones(6), u_limit=5.0)
    # unclamped: y_int = 1, 3, 5, 7 ...; v = -2 y_int -> -2, -6 (clamped: -5, frozen) ...
    assert u.tolist() == [-2.0, -5.0, -5.0, -5.0, -5.0, -5.0]
    back = step_reference(sos, np.r_[np.ones(3), -np.ones(3)], u_limit=5.0)
    # the integral stayed at 2 while clamped, so with -1 inputs the output leaves the
    # clamp at once (-2, then 2) and is clamped again, frozen, on the other side
    assert back.tolist() == [-2.0, -5.0, -5.0, -2.0, 2.0, 5.0]


def test_matlab_file(tuned, tmp_path):
    js, written = export(tuned, tmp_path / "m", "matlab")
    assert [p.name for p in written] == ["frfid_ctrl.mat"]
    m = scipy.io.loadmat(written[0], squeeze_me=True, struct_as_record=False)
    tunes = read_tunes(tuned)
    for j in js:
        s = m[j.name]
        t = tunes[j.name]
        np.testing.assert_array_equal(np.atleast_2d(s.sos), j.discrete.sos)
        np.testing.assert_array_equal(s.num, t["num"])
        np.testing.assert_array_equal(s.den, t["den"])
        assert s.Ts == 1e-3 and s.rate_hz == 1000.0 and s.method == "tustin"
        assert s.prewarp_hz == pytest.approx(t["crossover_hz"])
        assert s.margins.phase_margin_deg == pytest.approx(t["phase_margin_deg"])
        lower = t["gain_margins"]["lower_db"]
        assert s.margins.gain_margin_lower_db == pytest.approx(np.nan if lower is None else lower,
                                                             nan_ok=True)
        assert s.margins.peak_sensitivity_db == pytest.approx(t["peak_sensitivity_db"])
        assert s.margins.modulus_margin == pytest.approx(t["modulus_margin"])
        assert s.u_limit_nm == j.u_limit_nm
        # num_d/den_d: the sections expanded (MATLAB tf(num_d, den_d, Ts))
        z = np.exp(2j * np.pi * np.array([0.5, 4.0, 40.0]) * 1e-3)
        poly = np.polyval(s.num_d, z) / np.polyval(s.den_d, z)
        assert np.allclose(poly, j.discrete.freqresp([0.5, 4.0, 40.0]), rtol=1e-9)


def test_json_csv_and_sos_text_carry_the_same_numbers(tuned, tmp_path):
    js, _ = export(tuned, tmp_path / "j", "json")
    doc = json.loads((tmp_path / "j" / "frfid_ctrl.json").read_text())
    assert doc["format"] == "frfid-export 1" and doc["layout"] == "scipy"
    export(tuned, tmp_path / "c", "csv", layout="cmsis")
    export(tuned, tmp_path / "s", "sos")
    with open(tmp_path / "c" / "frfid_ctrl_sos.csv") as fh:
        rows = list(csv.DictReader(fh))
    for j, rec in zip(js, doc["joints"], strict=True):
        sos = j.discrete.sos
        assert np.array_equal(np.array(rec["sos"]), sos)
        assert rec["rate_hz"] == 1000.0 and rec["Ts"] == 1e-3
        cm = np.array([[float(r[k]) for k in ("b0", "b1", "b2", "minus_a1", "minus_a2")]
                       for r in rows if r["joint"] == j.name])
        assert np.array_equal(cm, np.column_stack([sos[:, :3], -sos[:, 4], -sos[:, 5]]))
        txt = np.loadtxt(tmp_path / "s" / f"{j.name}.sos", ndmin=2)
        assert np.array_equal(txt, sos)
    with open(tmp_path / "c" / "frfid_ctrl_tf.csv") as fh:
        tf_rows = list(csv.reader(fh))[1:]
    num = np.array([float(v) for v in tf_rows[0][3:]])
    assert tf_rows[0][:2] == ["joint1", "num_d"]
    assert np.array_equal(num, js[0].num_den_d()[0])


def test_defaults_rate_and_prewarp_from_tune_and_float32(tuned, tmp_path):
    tunes = read_tunes(tuned)
    js = prepare_export(tuned)
    for j in js:
        assert j.discrete.rate_hz == 1000.0 and j.discrete.method == "tustin"
        assert j.discrete.prewarp_hz == tunes[j.name]["crossover_hz"]
        # /tune's sections are prewarped at the requested 4 Hz, the export at the achieved
        # crossover (4 Hz to ~1e-9)
        np.testing.assert_allclose(j.discrete.sos, tunes[j.name]["sos"], rtol=1e-8, atol=1e-12)
    js2, _ = export(tuned, tmp_path / "f", "json", joints=[2], rate_hz=2000.0,
                    method="zoh", float32=True)
    rec = json.loads((tmp_path / "f" / "frfid_ctrl.json").read_text())["joints"]
    assert [r["name"] for r in rec] == ["joint2"] and rec[0]["method"] == "zoh"
    sos = np.array(rec[0]["sos"])
    assert np.array_equal(sos, sos.astype(np.float32).astype(float))
    ref = discretize_chain(js[1].chain, 2000.0, "zoh").sos
    assert np.allclose(sos, ref, rtol=1e-6, atol=1e-7)


def test_cli_export_writes_the_c_files(tuned, tmp_path):
    res = runner.invoke(app, ["export", str(tuned), "--format", "c", "--out",
                              str(tmp_path / "c"), "--json"])
    assert res.exit_code == 0, res.stderr
    out = json.loads(res.stdout)
    assert sorted(Path(p).name for p in out["written"]) == ["frfid_ctrl.c", "frfid_ctrl.h"]
    assert [j["joint"] for j in out["joints"]] == ["joint1", "joint2", "joint3"]
    res = runner.invoke(app, ["export", str(tuned), "--format", "sos", "--joint", "3",
                              "--out", str(tmp_path / "s")])
    assert res.exit_code == 0 and "wrote" in res.stdout
    assert sorted(os.listdir(tmp_path / "s")) == ["joint3.sos"]


def test_file_without_tune_is_a_one_line_error(tmp_path):
    path = make_file(tmp_path / "s.h5")
    res = runner.invoke(app, ["export", str(path), "--format", "c", "--out", str(tmp_path / "o")])
    _user_error(res, "/tune: missing")
    assert not (tmp_path / "o").exists()


def test_too_low_a_rate_is_refused_and_nothing_written(tuned, tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "frfid_ctrl.h").write_text("old")
    res = runner.invoke(app, ["export", str(tuned), "--format", "c", "--out", str(out),
                              "--rate", "30"])
    _user_error(res, "--rate 30 Hz: below 2 x the controller's highest pole/zero frequency")
    assert os.listdir(out) == ["frfid_ctrl.h"] and (out / "frfid_ctrl.h").read_text() == "old"


@pytest.mark.parametrize("kind", ["file", "no_parent"])
def test_unwritable_folder(tuned, tmp_path, kind):
    blocker = tmp_path / "blocker"
    blocker.write_text("x")
    out = blocker if kind == "file" else tmp_path / "missing" / "deeper"
    res = runner.invoke(app, ["export", str(tuned), "--format", "json", "--out", str(out)])
    _user_error(res, f"--out {out}")
    assert blocker.read_text() == "x" and not (tmp_path / "missing").exists()


def test_failure_midway_leaves_the_folder_as_it_was(tuned, tmp_path, monkeypatch):
    out = tmp_path / "o"
    out.mkdir()
    (out / "frfid_ctrl.c").write_text("old c")
    real = os.replace
    calls = {"n": 0}

    def flaky(src, dst):
        calls["n"] += 1
        if calls["n"] == 3:  # after the first file is in place
            raise OSError(28, "No space left on device")
        return real(src, dst)

    monkeypatch.setattr(export_mod.os, "replace", flaky)
    js = prepare_export(tuned)
    with pytest.raises(FrfidError, match="No space left on device.*nothing was changed"):
        write_all_or_none(out, render(js, "c"))
    assert sorted(os.listdir(out)) == ["frfid_ctrl.c"]
    assert (out / "frfid_ctrl.c").read_text() == "old c"


def test_bad_options(tuned, tmp_path):
    with pytest.raises(FrfidError, match="layout cmsis: applies to"):
        export(tuned, tmp_path, "c", layout="cmsis")
    with pytest.raises(FrfidError, match="prewarp_hz: applies to `method` tustin only"):
        prepare_export(tuned, method="matched", prewarp_hz=4.0)
    with pytest.raises(FrfidError, match="joint 5: .* has /tune for 1, 2, 3 only"):
        prepare_export(tuned, joints=[5])
    res = runner.invoke(app, ["export", str(tuned), "--format", "pdf", "--out", str(tmp_path)])
    assert res.exit_code == 2


def test_tune_group_without_chain_or_params(tuned, tmp_path):
    path = tmp_path / "old.h5"
    shutil.copy(tuned, path)
    with h5py.File(path, "r+") as f:
        for k in ("chain", "params"):
            del f["tune/joint1"].attrs[k]
    with pytest.raises(FrfidError, match=r"/tune/joint1: no controller chain"):
        prepare_export(path)


def test_show_prints_the_sections(tuned, tmp_path):
    path = tmp_path / "show.h5"
    shutil.copy(tuned, path)
    with h5py.File(path, "r+") as f:
        f["experiment"].attrs["duration_s"] = 64 / 4000.0  # what frfid measure writes
    res = runner.invoke(app, ["show", str(path)])
    assert res.exit_code == 0, res.stderr
    sos = read_tunes(path)["joint2"]["sos"]
    lines = res.stdout.splitlines()
    i = next(n for n, line in enumerate(lines) if line.startswith("/tune/joint2/sos:"))
    assert "Tustin at 1000 Hz prewarped at 4 Hz" in lines[i]
    got = np.array([[float(v) for v in line.split()] for line in lines[i + 1:i + 1 + len(sos)]])
    np.testing.assert_allclose(got, sos, rtol=1e-9)


@needs_cc
@pytest.mark.parametrize("method", ["tustin", "zoh", "matched"])
def test_c_second_order_sections_of_a_notched_chain(tmp_path, method):
    from frfid.tune.ccode import CController, c_sources
    from frfid.tune.chain import (
        Chain,
        ComplexPoles,
        Gain,
        Integrator,
        LeadLag,
        LowPass2,
        Notch,
    )

    chain = Chain((Gain(40.0), LeadLag(1.5, 10.0), Integrator(0.8),
                   Notch.from_depth_width(23.0, 20.0, 6.0), Notch(34.0, 0.03, 0.2),
                   LowPass2(60.0, 0.5), ComplexPoles(120.0, 0.7)))
    d = discretize_chain(chain, 1000.0, method, 4.0 if method == "tustin" else None)
    assert sum(1 for r in d.sos if r[5] != 0) >= 4  # second-order sections present
    h, c = c_sources([CController("notched", d.sos, float("inf"), 1000.0)])
    exe = _compile(tmp_path, {"frfid_ctrl.h": h.encode(), "frfid_ctrl.c": c.encode()})
    x = np.random.default_rng(3).standard_normal(N_SAMPLES) * 1e-3
    got = _run_c(exe, 0, x)
    assert _max_rel(got, scipy.signal.sosfilt(d.sos, x)) <= 1e-12


def test_a_given_limit_is_labelled_by_what_it_is_not_by_a_flag(tuned):
    js = prepare_export(tuned, u_limit_nm=2.5)
    assert all(j.u_limit_nm == 2.5 and j.limit_source == export_mod.LIMIT_GIVEN for j in js)
    files = render(js, "json")
    text = b"".join(files.values()).decode()
    assert export_mod.LIMIT_GIVEN in text and "--limit" not in text
    assert prepare_export(tuned)[0].limit_source == "robot slave joints[].saturation_nm"


def test_exported_and_shown_margins_are_the_tuned_loop_margins(tmp_path):
    """frfid export's margins and frfid show's are TuneRecord.loop_margins: the tuned
    loop's own LoopMargins (independent: from tune_joint, before any file), NaN (export)
    and None (show) where the group stores none."""
    from frfid.fileformat import read_json_attr, write_json_attr
    from frfid.tune.store import describe_tunes

    path = make_file(tmp_path / "s.h5")
    results = {r.plant.name: r for r in (tune_joint(p, DesignSpec(4.0))
                                         for p in read_joint_plants(path))}
    write_tunes(path, list(results.values()))
    with h5py.File(path, "r+") as f:  # joint2: no crossover, no lower gain margin stored
        g = f["tune/joint2"]
        g.attrs["crossover_hz"] = np.nan
        gm = read_json_attr(g, "gain_margins")
        write_json_attr(g, "gain_margins", {**gm, "lower_db": None})
    exported = {j.name: j.margins for j in prepare_export(path)}
    shown = describe_tunes(path)
    for name, r in results.items():
        m = r.margins
        want = {"crossover_hz": r.summary()["crossover_hz"],
                "phase_margin_deg": m.phase_margin_deg,
                "gain_margin_upper_db": m.gain_margin_upper_db,
                "gain_margin_lower_db": m.gain_margin_lower_db,
                "peak_sensitivity_db": m.peak_sensitivity_db,
                "modulus_margin": m.modulus_margin}
        if name == "joint2":
            want.update(crossover_hz=None, gain_margin_lower_db=None)
        assert set(exported[name]) == set(want), name
        for key, v in want.items():
            if v is None:
                assert np.isnan(exported[name][key]) and shown[name][key] is None, (name, key)
            else:
                assert exported[name][key] == pytest.approx(v, rel=1e-12), (name, key)
                assert shown[name][key] == pytest.approx(v, rel=1e-12), (name, key)
    assert results["joint1"].margins.gain_margin_upper_db is not None  # a finite value checked
