"""The ``frfid shape`` page driven in-process through its widgets (no browser, no server).

Setting a Panel widget's value from Python runs the same watchers a browser edit runs,
so these tests cover the page's callbacks; tests/test_shape_browser.py drives the real
page in Chromium. The truths: frfid.tune's automatic design (``tune_joint(notch="auto")``)
and its margins, and the file written.
"""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest
from tune_synthetic import make_file
from typer.testing import CliRunner

pytest.importorskip("panel")

from frfid.shape.io import joint_plant, load_shape_plants  # noqa: E402
from frfid.shape.page import ShapeApp  # noqa: E402
from frfid.tune import DesignSpec, tune_joint  # noqa: E402
from frfid.tune.chain import Notch  # noqa: E402
from frfid.tune.store import read_tunes  # noqa: E402
from frfid_cli.app import app as cli_app  # noqa: E402


@pytest.fixture(scope="module")
def master_file(tmp_path_factory):
    path = make_file(tmp_path_factory.mktemp("page") / "master.h5", robot="master",
                     noise=0.02, seed=2)
    # /tune holds the plain four-element design: the page starts from it.
    res = CliRunner().invoke(cli_app, ["tune", str(path)])
    assert res.exit_code == 0, res.stderr
    return path


def _select(app: ShapeApp, index: int) -> None:
    app.w_elements.value = app.w_elements.options[index]
    assert app.selected == index


def _field(app: ShapeApp, name: str):
    for row in app.editor.objects[1:]:
        box = row.objects[0]
        if box.label == name:
            return box
    raise AssertionError(f"no field {name} in the editor")


def _type(app: ShapeApp, index: int, element) -> None:
    """Type every parameter of ``element`` into element ``index``'s value boxes."""
    _select(app, index)
    for f in fields(element):
        _field(app, f.name).value = float(getattr(element, f.name))


def _row(app: ShapeApp, key: str) -> dict:
    return next(r for r in app.view.rows if r["key"] == key)


def test_hand_notch_gives_the_automatic_designs_margins(master_file):
    """Done-when: shaping by hand in the page with the automatic design's elements gives
    its margins (to 0.1 deg / 0.1 dB) on the built-in master."""
    app = ShapeApp(master_file, joint=2)
    assert app.origins[1].startswith("/tune/joint2")
    assert app.chain.kinds() == ("gain", "lead_lag", "integrator", "low_pass1")
    plant = load_shape_plants(master_file)[1]
    auto = tune_joint(joint_plant(plant), DesignSpec(4.0, 45.0), "model", notch="auto")
    target = auto.design.chain
    assert target.kinds()[-1] == "notch"
    for i, e in enumerate(target.elements[:4]):
        _type(app, i, e)
    app.w_kind.value = "notch"
    app.w_add.clicks += 1
    assert app.chain.kinds()[-1] == "notch"
    _type(app, 4, target[4])
    assert app.chain == target
    for key, ours, ref in (
        ("pm", auto.margins_frf.phase_margin_deg, auto.margins_model.phase_margin_deg),
        ("gm_up", auto.margins_frf.gain_margin_upper_db, auto.margins_model.gain_margin_upper_db),
        ("ms", auto.margins_frf.peak_sensitivity_db, auto.margins_model.peak_sensitivity_db),
    ):
        row = _row(app, key)
        assert row["frf_value"] == pytest.approx(ours, abs=0.1), key
        assert row["model_value"] == pytest.approx(ref, abs=0.1), key
    assert _row(app, "fc")["model_value"] == pytest.approx(4.0, abs=1e-3)
    assert app.view.stable


def test_non_physical_values_are_refused_and_the_page_goes_on(master_file):
    app = ShapeApp(master_file, joint=1)
    before = app.chain
    _select(app, 1)  # lead_lag
    _field(app, "f_zero_hz").value = -2.0
    assert app.chain == before and "refused" in app.msg.object
    assert "positive frequency" in app.msg.object
    assert _field(app, "f_zero_hz").value == before[1].f_zero_hz  # box reset
    app.w_kind.value = "notch"
    app.w_add.clicks += 1
    n = len(app.chain) - 1
    for name, bad in (("zeta_p", 0.0), ("zeta_z", -0.1), ("f_hz", 0.0)):
        _field(app, name).value = bad
        assert "refused" in app.msg.object, name
        assert isinstance(app.chain[n], Notch) and getattr(app.chain[n], name) > 0
    _field(app, "zeta_p").value = 0.4  # still alive: a good value goes through
    assert app.chain[n].zeta_p == 0.4 and "zeta_p" in app.msg.object


def test_undo_reorder_remove_and_tap(master_file):
    app = ShapeApp(master_file, joint=1)
    start = app.chain
    _select(app, 1)
    app._on_tap(type("Tap", (), {"x": 3.0})())
    lead = app.chain[1]
    assert np.sqrt(lead.f_zero_hz * lead.f_pole_hz) == pytest.approx(3.0)
    assert lead.f_pole_hz / lead.f_zero_hz == pytest.approx(start[1].f_pole_hz
                                                              / start[1].f_zero_hz)
    app.w_down.clicks += 1
    assert app.chain.kinds()[2] == "lead_lag" and app.selected == 2
    app.w_remove.clicks += 1
    assert "lead_lag" not in app.chain.kinds()
    for _ in range(3):
        app.w_undo.clicks += 1
    assert app.chain == start
    app.w_undo.clicks += 1
    assert "nothing to undo" in app.msg.object


def test_save_needs_confirmation_when_unstable(master_file, tmp_path):
    path = tmp_path / "m.h5"
    path.write_bytes(master_file.read_bytes())
    app = ShapeApp(path, joint=3)
    _select(app, 0)
    _field(app, "k").value = app.chain[0].k * 40
    assert app.view.stable is False
    app.w_save.clicks += 1
    assert "not saved" in app.msg.object
    assert read_tunes(path)["joint3"]["origin"] == "designed"
    app.w_confirm.value = True
    app.w_save.clicks += 1
    t = read_tunes(path)["joint3"]
    assert t["origin"] == "shaped" and bool(t["confirmed_unstable"]) is True
    assert t["chain"] == app.chain
    assert t["stable_model"] == "false"
    num, den = app.chain.num_den()
    assert np.allclose(t["num"], num) and np.allclose(t["den"], den)
    # The other joints' groups are kept.
    assert read_tunes(path)["joint1"]["origin"] == "designed"


def test_joint_selector_keeps_each_joints_chain(master_file):
    app = ShapeApp(master_file, joint=1)
    _select(app, 0)
    _field(app, "k").value = 1.5
    app.w_joint.value = "joint2"
    assert app.plant.name == "joint2" and app.chain[0].k != 1.5
    app.w_joint.value = "joint1"
    assert app.chain[0].k == 1.5


def test_drag_on_the_bode_plot_moves_the_element(master_file):
    """A PointDrawTool drag changes the marker source in the browser; the server's
    on_change callback moves that element (here the change is made from Python)."""
    app = ShapeApp(master_file, joint=1)
    data = dict(app.src_marks.data)
    i = app._mark_index.index(3)  # the low-pass's marker
    xs = list(data["x"])
    xs[i] = 33.0
    app.src_marks.data = {**data, "x": xs}
    assert app.selected == 3 and app.chain[3].f_hz == pytest.approx(33.0)
    assert "-&gt; 33 Hz on the Bode plot" in app.msg.object


def test_notebook_object(master_file):
    import panel as pn

    from frfid import shape

    obj = shape.app(master_file, joint=2)
    assert isinstance(obj, pn.viewable.Viewable)
