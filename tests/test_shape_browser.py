"""``frfid shape`` end to end in headless Chromium (Playwright against /usr/bin/chromium).

The test writes a small synthetic master file (the robot's true FRF, 800 lines, 2 %
noise), starts ``python -m frfid shape FILE --port P --no-browser`` in a subprocess,
changes the lead's zero frequency and adds a notch through the page, reads the margins
shown and compares them with frfid.tune computed directly on the same chain, types a
non-physical value (refused, the server goes on), saves and checks /tune in the file.
Screenshots are kept in the test's temporary folder (printed at the end).

Skips only when Chromium is absent and the environment variable CI is not set.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from tune_synthetic import make_file

pytest.importorskip("panel")

from frfid.shape.io import joint_plant, load_shape_plants  # noqa: E402
from frfid.tune import DesignSpec, tune_joint  # noqa: E402
from frfid.tune.chain import LeadLag, Notch  # noqa: E402
from frfid.tune.margins import (  # noqa: E402
    count_integrators,
    margins_from_frf,
    margins_from_model,
    model_grid,
)
from frfid.tune.store import read_tunes  # noqa: E402

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
START_TIMEOUT_S = 180
STEP_TIMEOUT_MS = 90_000

if not Path(CHROMIUM).exists():
    if os.environ.get("CI"):
        pytest.fail(f"{CHROMIUM} is missing in CI (the browser tests need it)",
                    pytrace=False)
    pytest.skip(f"{CHROMIUM} not installed", allow_module_level=True)
sync_api = pytest.importorskip("playwright.sync_api")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    folder = tmp_path_factory.mktemp("shape_browser")
    path = make_file(folder / "master.h5", robot="master", noise=0.02, seed=4)
    port = _free_port()
    log = open(folder / "server.log", "w")  # noqa: SIM115 - closed below
    proc = subprocess.Popen(
        [sys.executable, "-m", "frfid", "shape", str(path), "--port", str(port),
         "--no-browser"], stdout=log, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            if proc.poll() is not None:
                pytest.fail(f"frfid shape exited: {(folder / 'server.log').read_text()}")
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.5)
        else:
            pytest.fail(f"frfid shape did not listen within {START_TIMEOUT_S} s")
        yield path, f"http://127.0.0.1:{port}/", folder
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=20)
        log.close()


def _wait_text(page, selector: str, fragment: str) -> str:
    page.wait_for_function(
        """([sel, frag]) => {
            const find = (root) => {
                const el = root.querySelector(sel);
                if (el) return el;
                for (const h of root.querySelectorAll('*')) {
                    if (h.shadowRoot) { const r = find(h.shadowRoot); if (r) return r; }
                }
                return null;
            };
            const el = find(document);
            return el && el.textContent.includes(frag);
        }""", arg=[selector, fragment], timeout=STEP_TIMEOUT_MS)
    return page.locator(selector).inner_text()


def _type(page, css_class: str, value: str) -> None:
    box = page.locator(f".{css_class} input").first
    box.wait_for(timeout=STEP_TIMEOUT_MS)
    box.fill(value)
    box.press("Enter")


def _shown(page, key: str, src: str) -> float:
    return float(page.locator(f"#m-{key}-{src}").inner_text())


def test_shape_page_end_to_end(served):
    path, url, folder = served
    plant = load_shape_plants(path)[0]
    start = tune_joint(joint_plant(plant), DesignSpec(4.0, 45.0), "model",
                       notch="auto").design.chain
    with sync_api.sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(
            str(folder / "profile"), executable_path=CHROMIUM, args=ARGS, headless=True,
            viewport={"width": 1400, "height": 1250})
        try:
            page = ctx.new_page()
            page.set_default_timeout(STEP_TIMEOUT_MS)
            page.goto(url, timeout=START_TIMEOUT_S * 1000)
            page.locator("#m-pm-frf").wait_for(timeout=START_TIMEOUT_S * 1000)
            assert "automatic design with notches" in page.locator("#frfid-origin").inner_text()
            page.screenshot(path=str(folder / "01-start.png"), full_page=True)

            # The lead's zero frequency, typed into its box.
            options = page.locator(".frfid-elements select option").all_inner_texts()
            lead = next(o for o in options if "lead_lag" in o)
            page.locator(".frfid-elements select").select_option(label=lead)
            _type(page, "frfid-field-f_zero_hz", "1.5")
            _wait_text(page, "#frfid-last", "f_zero_hz")
            # A notch, added and placed at 45 Hz.
            page.locator(".frfid-kind select").select_option("notch")
            page.locator(".frfid-add button").click()
            _wait_text(page, "#frfid-last", "added notch")
            _type(page, "frfid-field-f_hz", "45")
            # "added notch  f_hz=..." already holds "f_hz": wait for the edit itself
            _wait_text(page, "#frfid-last", "-> 45")
            page.screenshot(path=str(folder / "02-shaped.png"), full_page=True)

            expected = start.replace(1, LeadLag(1.5, start[1].f_pole_hz))
            expected = expected.insert(len(expected), Notch(45.0, 0.05, 0.5))
            g = plant.good
            ctf = expected.tf()
            L = plant.h[g] * expected.freqresp(plant.freq_hz[g])
            mf = margins_from_frf(plant.freq_hz[g], L,
                                  plant.n_integrators + count_integrators(ctf))
            loop = plant.model * ctf
            w = model_grid(loop)
            mm = margins_from_model(loop, w[w <= np.pi * 1000.0])
            for key, src, ref in (
                ("pm", "frf", mf.phase_margin_deg), ("pm", "model", mm.phase_margin_deg),
                ("gm_up", "frf", mf.gain_margin_upper_db),
                ("gm_up", "model", mm.gain_margin_upper_db),
                ("ms", "frf", mf.peak_sensitivity_db), ("fc", "frf", mf.crossover_hz),
            ):
                assert _shown(page, key, src) == pytest.approx(ref, abs=0.006), (key, src)
            assert "changed:" in page.locator("#frfid-changed").inner_text()

            # A non-physical value is refused with a message; the server goes on.
            _type(page, "frfid-field-zeta_p", "0")
            _wait_text(page, "#frfid-msg", "refused")
            assert "zeta_p" in page.locator("#frfid-msg").inner_text()
            sync_api.expect(page.locator(".frfid-field-zeta_p input").first).to_have_value(
                "0.5", timeout=STEP_TIMEOUT_MS)  # the box shows the kept value again
            page.screenshot(path=str(folder / "03-refused.png"), full_page=True)

            # A tap on the open-loop Bode magnitude moves the selected element (the notch);
            # undo puts it back.
            box = page.locator(".frfid-bode-mag").first.bounding_box()
            page.mouse.click(box["x"] + 0.45 * box["width"], box["y"] + 0.5 * box["height"])
            _wait_text(page, "#frfid-last", "on the Bode plot")
            page.locator(".frfid-undo button").click()
            _wait_text(page, "#frfid-last", "undo")

            page.locator(".frfid-save button").click()
            _wait_text(page, "#frfid-msg", "saved")
            page.screenshot(path=str(folder / "04-saved.png"), full_page=True)
        finally:
            ctx.close()
    t = read_tunes(path)["joint1"]
    assert t["origin"] == "shaped" and not bool(t["confirmed_unstable"])
    got = t["chain"]
    assert got.kinds() == expected.kinds()
    for a, b in zip(got, expected, strict=True):
        assert np.allclose(list(a.to_dict().values())[1:], list(b.to_dict().values())[1:],
                           rtol=1e-12)
    num, den = expected.num_den()
    assert np.allclose(t["num"], num) and np.allclose(t["den"], den)
    assert t["phase_margin_deg"] == pytest.approx(mm.phase_margin_deg, abs=1e-6)
    keep = os.environ.get("FRFID_SHAPE_SHOTS")
    if keep:  # e.g. FRFID_SHAPE_SHOTS=docs to refresh the screenshot in docs/SHAPE.md
        shutil.copy(folder / "02-shaped.png", Path(keep) / "shape.png")
    print(f"screenshots in {folder}")
