"""The lab in a real browser: ``ems lab`` on a free local port, driven by Playwright in
headless Chromium (the system's, e.g. Debian's ``chromium`` package; ``EMS_CHROMIUM`` names
another executable). Picks a vehicle, a cycle and a strategy, moves a slider, runs, and
checks that the KPIs and a figure change; a bad upload and an impossible parameter get the
CLI's message in the page and the lab keeps working. Saves a screenshot.

Skipped, saying why, where Playwright or a Chromium cannot be found (``.ci/run`` installs
both, so CI runs it).
"""
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.request

import pytest

import models

pytestmark = pytest.mark.slow  # a server, a browser and several whole-cycle runs


def _chromium():
    for c in (os.environ.get("EMS_CHROMIUM"), "chromium", "chromium-browser", "google-chrome"):
        if c and shutil.which(c):
            return shutil.which(c)
    return None


@pytest.fixture(scope="module")
def lab_url(tmp_path_factory):
    port = None
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    log = tmp_path_factory.mktemp("lab") / "server.log"
    with open(log, "w") as out:
        proc = subprocess.Popen([sys.executable, "-m", "ems.cli", "lab", "--port", str(port), "--no-browser"],
                                stdout=out, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}/"
    try:
        t0 = time.perf_counter()
        while True:
            try:
                urllib.request.urlopen(url, timeout=2).read()
                break
            except OSError:
                assert proc.poll() is None, f"the lab stopped:\n{log.read_text()}"
                assert time.perf_counter() - t0 < 60, f"the lab did not answer in 60 s:\n{log.read_text()}"
                time.sleep(0.2)
        yield url
    finally:
        proc.terminate()
        proc.wait(timeout=10)


@pytest.fixture(scope="module")
def page(lab_url):
    sync_api = pytest.importorskip("playwright.sync_api", reason="Playwright is not installed (pip install playwright)")
    exe = _chromium()
    if exe is None:
        pytest.skip("no Chromium found (apt-get install chromium, or set EMS_CHROMIUM to a Chromium executable)")
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=exe, args=["--no-sandbox", "--disable-gpu", "--disable-quic",
                                                               "--disable-background-networking",
                                                               "--disable-component-update", "--disable-sync"])
        pg = browser.new_page(viewport={"width": 1400, "height": 1000})
        pg.errors = []
        pg.on("pageerror", lambda e: pg.errors.append(str(e)))
        pg.goto(lab_url)
        pg.wait_for_selector("#run")
        yield pg
        browser.close()


def _by_key(key, kind):
    """The CSS selector of the lab's control ``{"type": kind, "key": key}`` (Dash writes the
    id as JSON)."""
    return f"[id*='\"key\":\"{key}\"'][id*='\"type\":\"{kind}\"']"


def _run(page, timeout_ms=180_000):
    """Press Run and wait until the run is on the screen; returns the KPI texts."""
    n = page.locator("#compare-runs input").count() + 1  # runs are numbered in the order they start
    page.click("#run")
    page.wait_for_function(f"document.querySelector('#status').innerText.includes('#{n} ')", timeout=timeout_ms)
    page.wait_for_function(f"document.querySelector('#run-title').innerText.includes('#{n} ')", timeout=10_000)
    # the figures come in a callback of their own, after the KPIs: wait until the run's SOC is drawn
    page.wait_for_function("""(run) => {
        const g = document.querySelector('#fig-screens .js-plotly-plot');
        return g && g._fullData && g._fullData.some(t => t.yaxis === 'y2' && String(t.name).startsWith(run));
    }""", arg=f"#{n} ", timeout=30_000)
    return page.inner_text("#kpis")


def _soc_trace(page):
    # the SOC panel's trace as the browser drew it (plotly.js holds it as a typed array)
    return page.evaluate("Array.from(document.querySelector('#fig-screens .js-plotly-plot')._fullData"
                         ".find(t => t.yaxis === 'y2').y)")


def _kpi(text, name):
    lines = text.splitlines()
    return float(lines[lines.index(name) + 1])


def test_pick_move_a_slider_run_and_see_the_results_change(page, tmp_path):
    page.check('#vehicle input[value="parallel_hev"]')
    page.click("#cycle")
    page.get_by_role("option", name="UDDS", exact=True).click()
    page.check('#strategy input[value="ecms"]')
    page.wait_for_selector(_by_key("equivalence_factor", "set-auto") + " input")
    page.locator(_by_key("equivalence_factor", "set-auto") + " input").first.uncheck()
    first = _run(page)
    s1 = _soc_trace(page)
    assert "parallel_hev" in page.inner_text("#run-title") and "UDDS" in page.inner_text("#run-title")
    assert _kpi(first, "equivalence_factor") == pytest.approx(2.5)

    # move the equivalence-factor slider by keyboard: 10 steps of 0.05 to the right
    thumb = page.locator(_by_key("equivalence_factor", "set-slider") + ' [role="slider"]')
    thumb.focus()
    for _ in range(10):
        thumb.press("ArrowRight")
    second = _run(page)
    s2 = _soc_trace(page)
    assert _kpi(second, "equivalence_factor") == pytest.approx(3.0)
    # electric energy dearer: the engine charges more, the battery ends fuller
    assert _kpi(second, "final SOC [-]") > _kpi(first, "final SOC [-]")
    assert _kpi(second, "fuel [L/100km]") != _kpi(first, "fuel [L/100km]")
    assert len(s1) == len(s2) and s1 != s2
    page.screenshot(path=str(tmp_path / "lab-results.png"), full_page=True)
    print(f"screenshot: {tmp_path / 'lab-results.png'}")

    page.click("#tab-button-compare")
    page.wait_for_function("document.querySelector('#compare-table').innerText.includes('#2 ')")
    assert "#1 ecms" in page.inner_text("#compare-table")
    assert not page.errors, page.errors


def test_bad_input_gets_the_cli_message_and_the_lab_goes_on(page, tmp_path):
    page.set_input_files("#cycle-upload input[type=file]",
                         files=[{"name": "bad.csv", "mimeType": "text/csv", "buffer": b"no drive cycle here\n1,2\n"}])
    page.wait_for_function("document.querySelector('#cycle-msg').innerText.length > 0")
    msg = page.inner_text("#cycle-msg")
    assert "bad.csv" in msg and "missing required column" in msg, msg

    page.click("#tab-button-vehicle")
    mass = page.locator(_by_key("mass_kg", "param"))
    mass.fill("-5")
    mass.press("Enter")
    page.wait_for_function("document.querySelector('#vehicle-msg').innerText.length > 0")
    with pytest.raises(ValueError) as cli:
        models.load_vehicle(page.locator('#vehicle input:checked').get_attribute("value"),
                            overrides={"chassis.mass_kg": -5.0})
    assert page.inner_text("#vehicle-msg").strip() == str(cli.value)
    page.click("#run")
    page.wait_for_function("document.querySelector('#run-msg').innerText.length > 0")
    assert "chassis.mass_kg" in page.inner_text("#run-msg")

    # the lab goes on: a good mass, a thermostat run
    mass.fill("1400")
    mass.press("Enter")
    page.wait_for_function("document.querySelector('#vehicle-msg').innerText.length == 0")
    page.check('#strategy input[value="thermostat"]')
    kpis = _run(page)
    assert "fuel [L/100km]" in kpis and "1400" in page.inner_text("#overrides")
    page.screenshot(path=str(tmp_path / "lab-vehicle.png"), full_page=True)
    assert not page.errors, page.errors
