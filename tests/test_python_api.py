"""Issue 8 item 6: the Python API on the FRF object gives exactly the CLI's numbers.

The CLI runs on a copy of the measured slave file; the library is called on
``read_frf`` of the same file. Exact equality (same code path, same arrays), not a
tolerance: the issue was a 7 % difference in K from a hold delay only the CLI removed.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import frfid
from frfid.errors import FrfidError
from frfid.fileformat import read_frf
from frfid.fit import fit_frf
from frfid.frf import FRF
from frfid.tune import DesignSpec, design_controller, design_on_frf, margins_from_frf
from frfid.tune.store import read_tunes
from frfid_cli.app import app


def _run(*args: object):
    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def measured(slave_h5: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return Path(shutil.copy(slave_h5, tmp_path_factory.mktemp("api") / "slave.h5"))


def test_fit_frf_on_the_frf_object_equals_frfid_fit(measured: Path) -> None:
    frf = read_frf(measured)  # read before the CLI adds /fit
    res = _run("fit", measured, "--json")
    assert res.exit_code == 0, res.output
    cli = {f["element"]: f for f in json.loads(res.stdout)["fits"]}
    for k in range(3):
        r = fit_frf(frf, element=(k, k))
        c = cli[f"joint{k + 1}"]
        assert r.known_delay_s == c["known_delay_s"] == 0.5 / frf.fs_hz
        for name in ("K", "tau"):
            assert r.params[name]["value"] == c["params"][name]["value"]
        assert r.quality.chi2 == c["chi2"]
    # The arrays alone carry no hold delay: the discrepancy, now explicit.
    plain = fit_frf(frf.freq_hz, frf.H[0, 0], frf.H_std[0, 0], frf.coherence[0, 0])
    assert plain.known_delay_s == 0.0
    assert plain.value("K") != cli["joint1"]["params"]["K"]["value"]


def test_design_and_margins_on_the_frf_object_equal_frfid_tune(
    slave_h5: Path, tmp_path: Path
) -> None:
    path = Path(shutil.copy(slave_h5, tmp_path / "s.h5"))  # no /fit: tune --on frf alone
    res = _run("tune", path, "--joint", 1, "--on", "frf", "--json")
    assert res.exit_code == 0, res.output
    frf1 = read_frf(path).element(0, 0)
    d = design_controller(frf1, 4.0)
    t = read_tunes(path)["joint1"]
    assert d.params.as_dict() == pytest.approx(t["params"], rel=1e-12)
    assert design_on_frf(frf1, DesignSpec(4.0)).params.as_dict() == d.params.as_dict()
    m = margins_from_frf(frf1, t["controller"])
    cli = t["margins"]["frf"]
    assert m.phase_margin_deg == pytest.approx(cli["phase_margin_deg"], abs=1e-9)
    assert m.crossovers_hz == pytest.approx(cli["crossovers_hz"], rel=1e-9)
    assert m.peak_sensitivity_db == pytest.approx(cli["peak_sensitivity_db"], abs=1e-9)
    assert m.stable is True


def test_a_crossover_only_on_low_coherence_lines_is_an_error() -> None:
    f = np.linspace(1, 1000, 1000)
    s = 2j * np.pi * f
    h = 1 / (s * (0.1 * s + 1))
    coh = np.where(f <= 200, 0.99, 0.05)  # excited up to 200 Hz, noise above
    rng = np.random.default_rng(0)
    h = np.where(f <= 200, h, 1e3 * (rng.standard_normal(f.size) + 1j))  # noise, |H| >> 1
    frf = FRF(f, h[None, None], coherence=coh[None, None])
    import control

    C = control.tf([1e-3], [1.0])  # |L| << 1 on the excited lines: no crossover there
    with pytest.raises(FrfidError, match="coherence < 0.8"):
        margins_from_frf(frf, C)


def test_top_level_exports() -> None:
    for name in ("read_frf", "fit_frf", "fit_file", "design_controller", "tune_joint",
                 "margins_from_frf", "margins_from_model", "run_scenario", "FRF"):
        assert name in frfid.__all__
        assert callable(getattr(frfid, name))
    assert frfid.fit_frf is fit_frf and frfid.read_frf is read_frf
    assert (Path(frfid.__file__).parent / "py.typed").is_file()
