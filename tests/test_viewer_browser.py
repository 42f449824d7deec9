"""Replay viewer in headless Chromium (playwright + Debian's /usr/bin/chromium).

Checks that the live page renders the car (pixel count of the chassis blue in the WebGL canvas),
that moving the GUI slider in the browser moves the car, that a ghost appears with a second run,
and that an exported replay plays from a plain static HTTP server (and from file://).
Screenshots go to test-artifacts/ at the repository root.
"""

from __future__ import annotations

import threading
import time
from functools import partial
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest

CHROMIUM = "/usr/bin/chromium"
pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="needs Chromium at /usr/bin/chromium"),
]
playwright_sync = pytest.importorskip("playwright.sync_api")

from test_viewer import circle_run  # noqa: E402  (synthetic circle-with-roll runs)

from viewer.app import ReplayApp  # noqa: E402
from viewer.export import export_viser  # noqa: E402

ARTIFACTS = Path(__file__).resolve().parents[1] / "test-artifacts"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
VIEWPORT = {"width": 1280, "height": 800}
# An 8 m circle at 6 m/s (centre (0, 8)) seen from a fixed camera, so the car is large on screen.
CIRCLE = {"radius": 8.0, "speed": 6.0}
CAMERA = ((1.0, -9.0, 12.0), (1.0, 6.0, 0.0))

# Count chassis-blue pixels of the largest canvas (the first <canvas> is 0x0), left of the GUI
# panel, outside the toast (top left) and the axes gizmo (bottom left).  Returns [n, cx, cy].
PIXELS_JS = """() => {
  const cs = [...document.querySelectorAll('canvas')];
  if (!cs.length) return [0, -1, -1];
  const c = cs.reduce((a, b) => (b.width * b.height > a.width * a.height ? b : a));
  const W = c.width, H = c.height;
  if (!W || !H) return [0, -1, -1];
  const o = document.createElement('canvas'); o.width = W; o.height = H;
  const g = o.getContext('2d'); g.drawImage(c, 0, 0);
  const d = g.getImageData(0, 0, W, H).data;
  let n = 0, sx = 0, sy = 0;
  const xmax = Math.floor(W * 0.68);
  for (let y = 0; y < H; y++) for (let x = 0; x < xmax; x++) {
    if ((y < 170 && x < 340) || (y > H - 90 && x < 90)) continue;
    const i = (y * W + x) * 4, r = d[i], gg = d[i + 1], b = d[i + 2];
    if (b > 110 && b - r > 70 && b - gg > 40) { n++; sx += x; sy += y; }
  }
  return [n, n ? sx / n : -1, n ? sy / n : -1];
}"""

DIFF_JS = """(prev) => {
  const cs = [...document.querySelectorAll('canvas')];
  const c = cs.reduce((a, b) => (b.width * b.height > a.width * a.height ? b : a));
  const o = document.createElement('canvas'); o.width = c.width; o.height = c.height;
  const g = o.getContext('2d'); g.drawImage(c, 0, 0);
  const d = g.getImageData(0, 0, c.width, c.height).data;
  if (prev === null) { window.__snap = d; return 0; }
  const p = window.__snap; let n = 0;
  const W = c.width, xmax = Math.floor(W * 0.68);
  for (let i = 0; i < d.length; i += 4) {
    const x = (i / 4) % W, y = Math.floor(i / 4 / W);
    if (x >= xmax || (y < 170 && x < 340)) continue;
    if (Math.abs(d[i] - p[i]) + Math.abs(d[i + 1] - p[i + 1]) + Math.abs(d[i + 2] - p[i + 2]) > 30) n++;
  }
  return n;
}"""


def wait_until(fn, timeout=15.0, interval=0.1, what="condition"):
    t0 = time.monotonic()
    while True:
        v = fn()
        if v:
            return v
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"timed out after {timeout}s waiting for {what}")
        time.sleep(interval)


@pytest.fixture(scope="module")
def browser():
    ARTIFACTS.mkdir(exist_ok=True)
    with playwright_sync.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        yield b
        b.close()


@pytest.fixture
def page(browser):
    ctx = browser.new_context(viewport=VIEWPORT)
    pg = ctx.new_page()
    yield pg
    ctx.close()


def _app(runs):
    app = ReplayApp(runs, port=0, autoplay=False, camera="free")
    app.server.initial_camera.position, app.server.initial_camera.look_at = CAMERA
    return app


def _close_toast(page):
    try:
        page.locator(".mantine-Notification-closeButton").first.click(timeout=2000)
    except Exception:
        pass


def _car(page, min_pixels=150, timeout=20.0):
    return wait_until(lambda: (lambda r: r if r[0] >= min_pixels else None)(page.evaluate(PIXELS_JS)),
                      timeout=timeout, what="car pixels in the canvas")


def test_live_page_renders_car_and_slider_moves_it(page):
    app = _app([circle_run("circle", **CIRCLE)])
    try:
        page.goto(f"http://127.0.0.1:{app.port}/?fixedDpr=1")
        page.get_by_text("Vehicle replay").wait_for(timeout=20000)
        _close_toast(page)
        n0, x0, y0 = _car(page)
        page.screenshot(path=str(ARTIFACTS / "viewer_live_frame0.png"))
        # drive the slider from the browser, as a user would
        box = page.locator("label", has_text="Frame").locator("xpath=ancestor::div[2]").locator("input").last
        box.fill("150")
        wait_until(lambda: app.frame == 150, timeout=10, what="server-side frame 150")
        n1, x1, y1 = wait_until(
            lambda: (lambda r: r if r[0] > 100 and abs(r[1] - x0) + abs(r[2] - y0) > 40 else None)(
                page.evaluate(PIXELS_JS)), timeout=10, what="the car to move on screen")
        page.screenshot(path=str(ARTIFACTS / "viewer_live_frame150.png"))
        assert x1 > x0 + 40  # the circle starts heading +x: the car moves right on screen
        # the readout follows the playhead
        assert app.r_time.value == pytest.approx(1.5)
    finally:
        app.stop()


def test_ghost_appears_with_second_run(page):
    app = _app([circle_run("fast", **CIRCLE), circle_run("slow", pace=0.8, **CIRCLE)])
    try:
        app.show_frame(250)  # fast car 25 m along the circle, the ghost 20 m
        page.goto(f"http://127.0.0.1:{app.port}/?fixedDpr=1")
        page.get_by_text("Vehicle replay").wait_for(timeout=20000)
        _close_toast(page)
        _car(page)
        time.sleep(0.5)
        page.screenshot(path=str(ARTIFACTS / "viewer_ghost.png"))
        page.evaluate(DIFF_JS, None)  # snapshot with the ghost
        app.scene.ghost.frame.visible = False
        changed = wait_until(lambda: page.evaluate(DIFF_JS, 1) > 150, timeout=10,
                             what="the ghost to disappear when hidden")
        assert changed
        assert app.r_delta.value == pytest.approx(2.5 - 2.5 / 0.8, abs=0.02)
    finally:
        app.stop()


def test_exported_replay_plays_from_static_server(page, tmp_path):
    out = export_viser([circle_run("circle", **CIRCLE)], tmp_path / "site", fps=20, html=True, camera=CAMERA)
    httpd = ThreadingHTTPServer(("127.0.0.1", 0),
                                partial(SimpleHTTPRequestHandler, directory=str(out["viser"].parent)))
    httpd.RequestHandlerClass.log_message = lambda *a, **k: None
    th = threading.Thread(target=httpd.serve_forever, daemon=True)
    th.start()
    try:
        port = httpd.server_address[1]
        page.goto(f"http://127.0.0.1:{port}/index.html?playbackPath=replay.viser&fixedDpr=1")
        _close_toast(page)
        n0, x0, y0 = _car(page)
        page.screenshot(path=str(ARTIFACTS / "viewer_export_static.png"))
        # it plays by itself: the car moves with no Python server behind it
        wait_until(lambda: (lambda r: r[0] > 100 and abs(r[1] - x0) + abs(r[2] - y0) > 30)(
            page.evaluate(PIXELS_JS)), timeout=10, what="the exported replay to play")
        # the self-contained page, from the same static server and from file://
        page.goto(f"http://127.0.0.1:{port}/replay.html?fixedDpr=1")
        _car(page)
        page.goto(out["html"].as_uri() + "?fixedDpr=1")
        _car(page)
        page.screenshot(path=str(ARTIFACTS / "viewer_export_file.png"))
    finally:
        httpd.shutdown()
        httpd.server_close()
