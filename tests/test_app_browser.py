"""``eapopt app`` in a real browser: headless Chromium driven by Playwright's Python API.

The server is started as a person starts it (``eapopt app --no-browser --port N``); the page is
loaded, the slider moved with the keyboard, the plots checked to change, and every number shown
compared with :func:`eapopt.compare` and :func:`eapopt.tune` for that point; the Tune button and
the downloads are used; a bad problem file and a bad model file must show the command line's
one-line error on the page.  No request may leave the machine.

Skipped without panel, playwright or ``/usr/bin/chromium`` unless ``EAPOPT_REQUIRE_BROWSER=1``
(CI).  ``EAPOPT_APP_SCREENSHOT=PATH`` also saves the page's screenshot there.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.browser

CHROMIUM = os.environ.get("EAPOPT_CHROMIUM", "/usr/bin/chromium")
VARY = "noise-gain=12,20,45"
TIMEOUT_MS = 120_000


def _missing() -> str | None:
    import importlib.util

    for mod in ("panel", "playwright"):
        if importlib.util.find_spec(mod) is None:
            return f"{mod} is not installed (pip install -e '.[app-test]')"
    if not (Path(CHROMIUM).is_file() or shutil.which(CHROMIUM)):
        return f"no chromium at {CHROMIUM} (apt-get install -y chromium)"
    return None


def _require() -> None:
    why = _missing()
    if why:
        if os.environ.get("EAPOPT_REQUIRE_BROWSER") == "1":
            pytest.fail(f"EAPOPT_REQUIRE_BROWSER=1 but {why}")
        pytest.skip(why)


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    _require()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    log = tmp_path_factory.mktemp("app") / "server.log"
    with open(log, "w") as fh:
        proc = subprocess.Popen([sys.executable, "-m", "eapopt.cli", "app", "--no-browser", "--port", str(port),
                                 "--vary", VARY], stdout=fh, stderr=subprocess.STDOUT)
    try:
        deadline = time.time() + 300
        while "serving" not in log.read_text():
            if proc.poll() is not None or time.time() > deadline:
                pytest.fail(f"eapopt app did not start: {log.read_text()}")
            time.sleep(0.5)
        yield f"http://localhost:{port}/"
    finally:
        proc.terminate()
        proc.wait(timeout=30)


@pytest.fixture(scope="module")
def browser():
    _require()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        yield b
        b.close()


def _open(browser, url):
    page = browser.new_page(viewport={"width": 1700, "height": 1250}, accept_downloads=True)
    outside = []
    page.on("request", lambda r: outside.append(r.url) if not r.url.startswith(
        ("http://localhost", "http://127.0.0.1", "ws://localhost", "ws://127.0.0.1", "data:", "blob:")) else None)
    page.goto(url)
    page.wait_for_selector("#eapopt-numbers", timeout=TIMEOUT_MS)
    return page, outside


def _numbers(page) -> dict[str, str]:
    cells = page.locator("#eapopt-numbers td")
    return {cells.nth(i).get_attribute("data-key"): cells.nth(i).inner_text() for i in range(cells.count())}


def _data(page, name: str, column: str) -> list[float]:
    return page.evaluate(f"() => Array.from(Bokeh.documents[0].get_model_by_name('{name}').data['{column}'])")


def _expected(design, problem, limit):
    """The page's numbers for ``design``, from ea.compare and the verification, formatted as the CLI does."""
    import eapopt as ea
    from eapopt._util.formatting import fmt
    from eapopt.tuning.constraints import verify_design
    from eapopt.tuning.tuning_problem import make_tuning_problem

    row = ea.compare([design], problem=problem).rows[0]
    tp = make_tuning_problem(problem, constraints={"noise_gain_max": limit}).real()
    pv = verify_design(tp, design)[0][0]
    return {"PM": f"{fmt(row['phase_margin_deg'])} deg @ {fmt(row['crossover_hz'])} Hz",
            "GM": f"{fmt(row['gain_margin_db'])} dB", "Ms": fmt(row["ms"]),
            "settling 2% (step-0.8mm)": f"{fmt(row['settling_time_s'])} s",
            "overshoot (step-0.8mm)": f"{fmt(row['overshoot_pct'])} %",
            "noise gain max|KS|": f"{fmt(pv.noise_gain)} V/mm"}


def _cli_error(args) -> str:
    out = subprocess.run([sys.executable, "-m", "eapopt.cli", *args], capture_output=True, text=True, timeout=300)
    assert out.returncode == 2, out.stderr
    return out.stderr.strip()


def test_slider_moves_the_design_and_every_number_matches_the_library(browser, server):
    import eapopt as ea

    page, outside = _open(browser, server)
    first = _numbers(page)
    y0 = _data(page, "response-y-0", "y")
    mag0 = _data(page, "bode", "mag")
    assert len(y0) > 100 and len(mag0) > 100
    slider = page.locator(".noUi-handle").first
    slider.focus()
    page.keyboard.press("ArrowLeft")
    deadline = time.time() + 60
    while _numbers(page) == first and time.time() < deadline:
        time.sleep(0.3)
    now = _numbers(page)
    assert now != first, "moving the slider changed no number"
    assert _data(page, "response-y-0", "y") != y0, "the step response did not change"
    assert _data(page, "bode", "mag") != mag0, "the Bode plot did not change"
    label = page.locator("#eapopt-design b").inner_text()
    limit = float(label.rsplit("=", 1)[1])
    assert limit == 12.0  # the page opens on the fastest point (20: the lowest limit at 1.552 s); one step left

    prob = ea.load_problem("paper")
    curve = ea.tradeoff(prob, VARY)
    pt = curve.point_at(limit)
    from eapopt.loop.pid import design_from_dict

    design = design_from_dict(pt.design_file)
    for k, v in _expected(design, prob, limit).items():
        assert now[k] == v, (k, now[k], v)
    gains = page.locator("#eapopt-gains").inner_text()
    assert f"Kp = {design.Kp:.6g}" in gains and f"Ki = {design.Ki:.6g}" in gains
    assert page.locator("#eapopt-checks li[data-ok=no]").count() == 0
    assert "verified" in page.locator("#eapopt-verdict").inner_text()
    assert not outside, f"requests left the machine: {outside}"
    shot = os.environ.get("EAPOPT_APP_SCREENSHOT")
    if shot:
        page.screenshot(path=shot, full_page=True)
    page.close()


def test_tune_button_runs_the_verified_tune_and_the_downloads_are_its_files(browser, server, tmp_path):
    import eapopt as ea
    from eapopt.report.c_export import export_c

    page, _ = _open(browser, server)
    page.locator(".noUi-handle").first.focus()
    page.keyboard.press("ArrowLeft")
    page.wait_for_selector("#eapopt-design b:has-text('= 12')", timeout=TIMEOUT_MS)
    page.get_by_role("button", name="Run verified tune at this limit").click()
    page.wait_for_selector("#eapopt-log:has-text('eapopt tune --constraint noise_gain_max=12')", timeout=TIMEOUT_MS)
    page.wait_for_selector("#eapopt-design b:has-text('(Tune)')", timeout=TIMEOUT_MS)
    prob = ea.load_problem("paper")
    res = ea.tune(prob, constraints={"noise_gain_max": 12.0})
    shown = _numbers(page)
    for k, v in _expected(res.design, prob, 12.0).items():
        assert shown[k] == v, (k, shown[k], v)
    assert "tuned (Tune) at noise_gain_max = 12" in page.locator("#eapopt-design b").inner_text()

    with page.expect_download() as dl:
        page.get_by_role("button", name="Download design JSON").click()
    path = tmp_path / "design.json"
    dl.value.save_as(path)
    got = json.loads(path.read_text())
    want = res.design_record()
    assert got["kind"] == "eapopt.design" and got["verified"] is True
    for k in ("Kp", "Ki", "Kd", "Ka", "Ts", "u_min", "u_max"):
        assert got[k] == want[k], k
    assert got["metrics"]["step-0.8mm"]["settling_time_s"] == want["metrics"]["step-0.8mm"]["settling_time_s"]
    assert ea.load_design(path).Kp == res.design.Kp
    with page.expect_download() as dl:
        page.get_by_role("button", name="Download C source").click()
    c_path = tmp_path / "eapopt_pid.c"
    dl.value.save_as(c_path)
    assert c_path.read_text() == export_c(ea.load_design(path), units=("V", "mm")).source
    page.close()


@pytest.mark.parametrize("which", ["problem", "model"])
def test_a_bad_file_shows_the_cli_error_on_the_page(browser, server, tmp_path, which):
    page, _ = _open(browser, server)
    bad = tmp_path / ("bad.toml" if which == "problem" else "bad.json")
    bad.write_text("name = [\n" if which == "problem" else "{\"kind\": \"eapopt.model\"")
    want = _cli_error(["tune", f"--{which}", str(bad)])
    assert want.startswith("eapopt: error: ") and "\n" not in want
    box = page.locator(f".eapopt-{which} input")
    box.fill(str(bad))
    box.press("Enter")
    page.get_by_role("button", name="Load", exact=True).click()
    page.wait_for_selector("#eapopt-error", timeout=TIMEOUT_MS)
    assert page.locator("#eapopt-error").inner_text().strip() == want
    assert page.locator("#eapopt-numbers").count() == 1  # the last curve stays
    page.close()
