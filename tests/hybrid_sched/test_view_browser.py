"""`hybrid-sched view` in a real headless browser: play, pause, scrub, highlights, and no network at all.

Debian's chromium (``/usr/bin/chromium``, or ``$HS_CHROMIUM``) driven by Playwright (the ``test`` extra;
no ``playwright install``: the browser is the system's). Marked ``browser``: deselected by default (the
README says so), run by ``.ci/run`` with ``python -m pytest -m browser``. When selected and chromium is
missing, it fails and says how to install it; it never skips.

``HS_VIEW_SCREENSHOT=FILE`` also writes the screenshot of the crafted page to FILE.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from hybrid_sched.cli import main

pytestmark = pytest.mark.browser

CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--no-first-run", "--disable-sync"]


def chromium_path() -> str:
    """The system chromium, or a failure that says how to get it (never a skip)."""
    path = os.environ.get("HS_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
    if not Path(path).is_file():
        pytest.fail(f"chromium not found ({path}): the browser test needs Debian's chromium "
                    "(apt-get install -y chromium), or HS_CHROMIUM=/path/to/chromium")
    return path


@pytest.fixture
def page(crafted_conflict, tmp_path):
    """The crafted solution's page (tests/hybrid_sched/conftest.py) open in headless chromium, offline, with
    every request recorded and everything but the page's own file:// URL aborted."""
    from playwright.sync_api import sync_playwright

    html = tmp_path / "view.html"
    assert main(["view", str(crafted_conflict.solution_path), "--instance", str(crafted_conflict.instance_path),
                 "--output", str(html)]) == 0
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium_path(), args=CHROMIUM_ARGS)
        context = browser.new_context(offline=True, viewport={"width": 1280, "height": 900})
        pg = context.new_page()
        requests: list[str] = []
        errors: list[str] = []

        def route(r):
            requests.append(r.request.url)
            if r.request.url.startswith("file://"):
                r.continue_()
            else:
                r.abort()

        pg.route("**/*", route)
        pg.on("pageerror", lambda exc: errors.append(str(exc)))
        pg.on("console", lambda msg: errors.append(msg.text) if msg.type == "error" else None)
        pg.goto(html.as_uri())
        pg.wait_for_selector("body[data-ready='1']", timeout=10_000)
        pg.requests, pg.errors, pg.html = requests, errors, html
        yield pg
        context.close()
        browser.close()


def _state(pg) -> dict:
    return pg.evaluate("({t: hsView.time(), playing: hsView.playing(), pos: hsView.positions(), "
                       "clock: document.getElementById('clock').textContent, active: hsView.activeConflicts()})")


def _pixel(pg, x: float, y: float) -> list[int]:
    """The map canvas' colour at CSS pixel (x, y)."""
    return pg.evaluate(f"""(() => {{
        const c = document.getElementById('map'), r = window.devicePixelRatio || 1;
        return Array.from(c.getContext('2d').getImageData(Math.round({x} * r), Math.round({y} * r), 1, 1).data);
    }})()""")


def _red_near_ring(pg, i: int) -> bool:
    """Some pixel on conflict i's ring (4 points of its circle) is pure red."""
    cx, cy, r = pg.evaluate(f"hsView.conflictPixel({i})")
    for dx, dy in ((r, 0), (-r, 0), (0, r), (0, -r)):
        for e in (-1, 0, 1):
            red, green, blue, _a = _pixel(pg, cx + dx + (e if dy else 0), cy + dy + (e if dx else 0))
            if red > 200 and green < 60 and blue < 60:
                return True
    return False


def test_play_pause_scrub_highlights_offline(page, tmp_path):
    """Play (at a chosen speed) moves the AGVs and the clock, pause holds them, the slider jumps, a conflict is
    ringed in red while it happens (not before), the late task is listed, and the page requested nothing but
    itself."""
    pg = page
    s0 = _state(pg)
    assert s0["t"] == 0 and not s0["playing"] and s0["clock"].startswith("t = 0.00")
    # play at 4x (the whole 6 s plan in 7.5 s)
    assert "0.2 s of plan per second" in pg.locator("#speedinfo").inner_text()
    pg.select_option("#speed", "4")
    assert "0.8 s of plan per second" in pg.locator("#speedinfo").inner_text()
    pg.click("#play")
    for _ in range(100):  # polled from here: the page's CSP forbids the eval that wait_for_function uses
        if pg.evaluate("hsView.time()") > 0.3:
            break
        pg.wait_for_timeout(50)
    pg.click("#play")  # pause
    s1 = _state(pg)
    assert not s1["playing"] and s1["t"] > 0 and s1["clock"] != s0["clock"]
    assert s1["pos"] != s0["pos"]  # the AGVs moved (all four leave their start at time 0)
    pg.wait_for_timeout(300)
    assert _state(pg)["t"] == s1["t"]  # paused: the clock holds
    # scrub: a click at 3/4 of the slider sets the time near 3/4 of the horizon
    box = pg.locator("#slider").bounding_box()
    pg.mouse.click(box["x"] + 0.75 * box["width"], box["y"] + box["height"] / 2)
    horizon = pg.evaluate("hsView.horizon")
    s2 = _state(pg)
    assert abs(s2["t"] / horizon - 0.75) < 0.05 and s2["pos"] != s1["pos"]
    # conflicts: listed with both AGVs and the place; ringed in red on the map while they happen
    items = pg.locator("#conflicts li").all_inner_texts()
    assert len(items) == 2 and pg.locator("#nconf").inner_text() == "2"
    node_item = next(k for k, text in enumerate(items) if text.startswith("node"))
    assert "r2c2" in items[node_item] and "agv0" in items[node_item] and "agv1" in items[node_item]
    pg.evaluate("hsView.setTime(2.2)")  # before the node conflict (window [3, 4]); after the head-on (0, 1)
    assert node_item not in _state(pg)["active"] and not _red_near_ring(pg, node_item)
    pg.locator("#conflicts li").nth(node_item).click()  # jumps to the conflict
    s3 = _state(pg)
    assert s3["t"] == pytest.approx(3.0) and node_item in s3["active"] and _red_near_ring(pg, node_item)
    assert "active" in (pg.locator("#conflicts li").nth(node_item).get_attribute("class") or "")
    # the late task
    late = pg.locator("#late li").all_inner_texts()
    assert len(late) == 1 and late[0].startswith("t1 (agv1)") and "due 4" in late[0]
    # a screenshot of the whole page
    shot = tmp_path / "view.png"
    pg.screenshot(path=str(shot), full_page=True)
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and shot.stat().st_size > 20_000
    if os.environ.get("HS_VIEW_SCREENSHOT"):
        shutil.copyfile(shot, os.environ["HS_VIEW_SCREENSHOT"])
    # offline: the page's own file was the only request, and nothing failed to load or run
    assert pg.requests == [pg.html.as_uri()], pg.requests
    assert pg.errors == []
