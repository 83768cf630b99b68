"""Screenshot of `hybrid-sched view` in headless chromium, offline, with every request recorded (docs/view.png).

``python benchmarks/conflict-suites/view_screenshot.py SOLUTION INSTANCE OUT.png [--time T] [--html FILE]``
writes the page (``hybrid-sched view``), opens it from its file:// URL in Debian's chromium through
Playwright with the browser context offline and every request routed (anything but file:// aborted),
plays it for a second, pauses, times 50 redraws of the map, sets the clock to T (default: a third of the
horizon) and writes a full-page screenshot. It prints what the page requested (only its own file when it works offline),
the page size and any page error, and exits 1 when anything else was requested or went wrong.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--no-first-run", "--disable-sync"]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("solution")
    p.add_argument("instance")
    p.add_argument("out")
    p.add_argument("--time", type=float, help="clock of the screenshot (default a third of the horizon)")
    p.add_argument("--html", help="keep the page here (default: a temporary file)")
    p.add_argument("--width", type=int, default=1280)
    args = p.parse_args()
    from playwright.sync_api import sync_playwright

    html = Path(args.html) if args.html else Path(tempfile.mkdtemp()) / "view.html"
    subprocess.run(["hybrid-sched", "view", args.solution, "--instance", args.instance, "--output", str(html)],
                   check=True)
    requests: list[str] = []
    errors: list[str] = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path="/usr/bin/chromium", args=ARGS)
        context = browser.new_context(offline=True, viewport={"width": args.width, "height": 900})
        page = context.new_page()

        def route(r):
            requests.append(r.request.url)
            r.continue_() if r.request.url.startswith("file://") else r.abort()

        page.route("**/*", route)
        page.on("pageerror", lambda exc: errors.append(str(exc)))
        page.on("console", lambda msg: errors.append(msg.text) if msg.type == "error" else None)
        page.goto(html.as_uri())
        page.wait_for_selector("body[data-ready='1']", timeout=30_000)
        page.click("#play")
        page.wait_for_timeout(1000)
        page.click("#play")
        played = page.evaluate("hsView.time()")
        horizon = page.evaluate("hsView.horizon")
        # drawing cost: the mean time of 50 redraws of the map at spread-out times (a frame's work)
        ms_per_frame = page.evaluate("""(() => { const h = hsView.horizon, t0 = performance.now();
            for (let i = 0; i < 50; i++) hsView.setTime(h * i / 50);
            return (performance.now() - t0) / 50; })()""")
        t = args.time if args.time is not None else horizon / 3
        page.evaluate(f"hsView.setTime({t})")
        page.screenshot(path=args.out, full_page=True)
        context.close()
        browser.close()
    report = {"page": str(html), "page_bytes": html.stat().st_size, "requests": requests, "errors": errors,
              "played_to": played, "horizon": horizon, "ms_per_frame": round(ms_per_frame, 2),
              "screenshot_time": t, "screenshot": args.out, "offline_context": True}
    print(json.dumps(report, indent=1))
    return 0 if requests == [html.as_uri()] and not errors and played > 0 else 1


if __name__ == "__main__":
    sys.exit(main())
