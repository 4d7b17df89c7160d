"""How long the lab takes from a slider move and *Run* to the results on the screen.

Starts ``ems lab`` on a free port, drives it in headless Chromium (Playwright; the system's
Chromium, or ``EMS_CHROMIUM``), and for each case moves a slider, presses Run and measures
the wall time until the run's KPIs are on the page, and until its figures are drawn (the
solve, the figures, the transfer and the browser's drawing: the median and the slowest).
The kernels are warmed first (one run of each case), so the figures are those a student
sees after the first minute. Issue 15's target: an ECMS or thermostat run on the NEDC on
screen within about a second on a 2-core machine.

    python benchmarks/lab_latency.py [--repeat 5] [--vehicle prius] [--cycle NEDC]
"""
from __future__ import annotations

import argparse
import shutil
import socket
import statistics
import subprocess
import sys
import time
import urllib.request

CASES = (  # (label, strategy, slider key or None, untick "auto", slider steps per move)
    ("thermostat, soc_on slider", "thermostat", "soc_on", True, 2),
    ("ECMS at a given factor, factor slider", "ecms", "equivalence_factor", True, 2),
    ("ECMS tuned (auto), control-points slider", "ecms", "control_points", False, 1),
    ("DP 401 x 101, SOC-points slider", "dp", "soc_points", False, 1),
)


#: every figure of the results tab drawn with run ``arg``'s traces (plotly.js sets _fullData when it has drawn)
DRAWN = """(run) => ['fig-screens', 'fig-points', 'fig-energy'].every(id => {
    const g = document.querySelector('#' + id + ' .js-plotly-plot');
    return g && g._fullData && g._fullData.some(t => String(t.name).startsWith(run) || String(t.y).includes(run));
})"""


def _key(key: str, kind: str) -> str:
    return f"[id*='\"key\":\"{key}\"'][id*='\"type\":\"{kind}\"']"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--vehicle", default="prius")
    ap.add_argument("--cycle", default="NEDC")
    args = ap.parse_args(argv)
    import os

    from playwright.sync_api import sync_playwright
    exe = os.environ.get("EMS_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        print("no Chromium found: apt-get install chromium, or set EMS_CHROMIUM", file=sys.stderr)
        return 2
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = subprocess.Popen([sys.executable, "-m", "ems.cli", "lab", "--port", str(port), "--no-browser"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}/"
    try:
        for _ in range(300):
            try:
                urllib.request.urlopen(url, timeout=2).read()
                break
            except OSError:
                time.sleep(0.2)
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=exe, args=["--no-sandbox", "--disable-gpu",
                                                                   "--disable-background-networking"])
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            page.goto(url)
            page.wait_for_selector("#run")
            page.check(f'#vehicle input[value="{args.vehicle}"]')
            page.click("#cycle")
            page.get_by_role("option", name=args.cycle, exact=True).click()
            runs = 0
            print(f"lab latency, {args.vehicle} on {args.cycle}: slider move + Run -> KPIs on the page "
                  f"(median of {args.repeat}, after one warm-up run each)")
            print(f"{'case':44s} {'KPIs [s]':>9s} {'figures [s]':>11s} {'max [s]':>8s} {'solve [s]':>9s}")
            for label, strategy, key, untick, steps in CASES:
                page.check(f'#strategy input[value="{strategy}"]')
                page.wait_for_selector(_key(key, "set-slider") + ' [role="slider"]')
                if untick and page.locator(_key(key, "set-auto") + " input").count():
                    page.locator(_key(key, "set-auto") + " input").first.uncheck()
                thumb = page.locator(_key(key, "set-slider") + ' [role="slider"]')
                times, figs, solves = [], [], []
                for i in range(args.repeat + 1):
                    thumb.focus()
                    for _ in range(steps):
                        thumb.press("ArrowRight" if i % 2 == 0 else "ArrowLeft")
                    runs += 1
                    t0 = time.perf_counter()
                    page.click("#run")
                    page.wait_for_function(f"document.querySelector('#run-title').innerText.includes('#{runs} ')",
                                           timeout=300_000)
                    dt = time.perf_counter() - t0
                    page.wait_for_function(DRAWN, arg=f"#{runs} ", timeout=60_000)
                    drawn = time.perf_counter() - t0
                    status = page.inner_text("#status")
                    if i:
                        times.append(dt)
                        figs.append(drawn)
                        solves.append(float(status.rsplit(" in ", 1)[1].split()[0]))
                print(f"{label:44s} {statistics.median(times):9.3f} {statistics.median(figs):11.3f} "
                      f"{max(figs):8.3f} {statistics.median(solves):9.3f}")
            browser.close()
    finally:
        server.terminate()
        server.wait(timeout=10)
    return 0


if __name__ == "__main__":
    sys.exit(main())
