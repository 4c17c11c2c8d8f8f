"""The explorer page in a real browser: headless Chromium driven over the DevTools protocol (CDP).

A ~40-line CDP client over `websockets` (a viser dependency) replaces Playwright, which would download its own
browser. The browser really loads viser's client, sends its camera message, and its clicks go through React and
Mantine like a user's. The policy is a freshly initialised UniversalActor checkpoint (see test_explorer_app.py); the
run folder's eval/front.json is hand-written for the test.
"""

from __future__ import annotations

import base64
import itertools
import json
import shutil
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from browser_setup import cannot_install_reason, find_browser
from websockets.sync.client import connect

from apps.explorer.app import AppConfig, ExplorerApp
from apps.explorer.runs import load_runs
from apps.explorer.untrained import write_untrained_run

ARTIFACTS = Path(__file__).resolve().parents[1] / "test-artifacts"
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--no-first-run")


class Browser:
    """One headless Chromium with a fresh profile, and a CDP session on its page."""

    def __init__(self, url: str, width: int = 900, height: int = 640) -> None:
        exe = find_browser()
        if exe is None:
            reason = cannot_install_reason()
            if reason is not None:  # only where installing is impossible; `make test` said so in its first line
                pytest.skip(f"chromium not found and it cannot be installed here ({reason})")
            pytest.fail("chromium not found although apt-get could install it: `make test` installs it "
                        "(tests/browser_setup.py)")
        self.profile = tempfile.mkdtemp(prefix="explorer-cdp-")
        self.proc = subprocess.Popen([exe, *CHROMIUM_FLAGS, f"--user-data-dir={self.profile}",
                                      "--remote-debugging-port=0", f"--window-size={width},{height}", url],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        port_file = Path(self.profile) / "DevToolsActivePort"  # Chromium writes the port it picked here
        deadline = time.time() + 30
        while not (port_file.is_file() and len(port_file.read_text().split()) >= 2):
            if time.time() > deadline or self.proc.poll() is not None:
                self.close()
                raise RuntimeError("chromium did not open its DevTools port")
            time.sleep(0.05)
        port = int(port_file.read_text().split()[0])
        while True:
            targets = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10))
            pages = [t for t in targets if t["type"] == "page"]
            if pages:
                break
            time.sleep(0.05)
        self.ws = connect(pages[0]["webSocketDebuggerUrl"], max_size=64 * 2 ** 20)
        self._ids = itertools.count(1)

    def call(self, method: str, **params):
        i = next(self._ids)
        self.ws.send(json.dumps({"id": i, "method": method, "params": params}))
        while True:  # skip events until our answer arrives
            message = json.loads(self.ws.recv(timeout=90))  # software WebGL on a loaded CPU is slow
            if message.get("id") == i:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message["result"]

    def js(self, expression: str):
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in result:
            raise RuntimeError(f"javascript failed: {result['exceptionDetails']}")
        return result["result"].get("value")

    def click(self, x: float, y: float) -> None:
        for kind in ("mousePressed", "mouseReleased"):
            self.call("Input.dispatchMouseEvent", type=kind, x=x, y=y, button="left", clickCount=1)

    def screenshot(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"]))

    def wait_for(self, expression: str, timeout: float = 45.0):
        deadline = time.time() + timeout
        while time.time() < deadline:
            try:
                value = self.js(expression)
            except RuntimeError:  # the page is still loading (no document.body yet)
                value = None
            if value:
                return value
            time.sleep(0.1)
        raise AssertionError(f"timed out waiting for {expression!r}")

    def close(self) -> None:
        try:
            self.ws.close()
        except Exception:
            pass
        if self.proc.poll() is None:
            self.proc.kill()  # a browser that vanishes without goodbye is the harder case for the server
            self.proc.wait(10)
        shutil.rmtree(self.profile, ignore_errors=True)


# Page helpers (JavaScript): find elements by the labels a user reads.
FIND_SLIDER = """(label) => {
  for (const root of document.querySelectorAll('.mantine-Slider-root')) {
    let p = root;
    for (let i = 0; i < 8 && p; i++, p = p.parentElement) {
      if (p.innerText && p.innerText.trim().startsWith(label) && p.querySelector('input')) {
        root.scrollIntoView({block: 'center'});
        const r = root.querySelector('.mantine-Slider-track').getBoundingClientRect();
        return {left: r.left, width: r.width, y: r.top + r.height / 2, input: p.querySelector('input').value};
      }
    }
  }
  return null;
}"""
FIND_BUTTON = """(text) => {
  const b = Array.from(document.querySelectorAll('button')).find(b => b.innerText.trim() === text);
  if (!b) return null;
  b.scrollIntoView({block: 'center'});
  const r = b.getBoundingClientRect();
  return {x: r.left + r.width / 2, y: r.top + r.height / 2};
}"""
FIND_SELECT = """(label) => {
  for (const inp of document.querySelectorAll('.mantine-Select-input')) {
    let p = inp;
    for (let i = 0; i < 6 && p; i++, p = p.parentElement) {
      if (p.innerText && p.innerText.trim().startsWith(label)) {
        inp.scrollIntoView({block: 'center'});
        const r = inp.getBoundingClientRect();
        return {x: r.left + r.width / 2, y: r.top + r.height / 2, value: inp.value};
      }
    }
  }
  return null;
}"""
FIND_OPTION = """(prefix) => {
  const o = Array.from(document.querySelectorAll('[role=option]')).find(
      o => o.innerText.trim().startsWith(prefix) && o.getBoundingClientRect().width > 0);
  if (!o) return null;
  o.scrollIntoView({block: 'center'});
  const r = o.getBoundingClientRect();
  return {x: r.left + r.width / 2, y: r.top + r.height / 2};
}"""
SIDE_VIEW_SRC = """(() => {
  const img = Array.from(document.querySelectorAll('img')).find(
      i => i.src.startsWith('blob:') && i.naturalWidth === 640 && i.naturalHeight === 480);
  return img ? img.src : null;
})()"""


def _slider(browser: Browser, label: str):
    return browser.js(f"({FIND_SLIDER})({json.dumps(label)})")


def _settled(browser: Browser, expression: str, timeout: float = 45.0):
    """An element's position once it has stopped moving (two reads 0.3 s apart agree): while the page fills in,
    panels above it grow and a click at a stale position would hit something else."""
    deadline = time.time() + timeout
    last = browser.wait_for(expression, timeout)
    while time.time() < deadline:
        time.sleep(0.3)
        now = browser.wait_for(expression, timeout)
        if now == last:
            return now
        last = now
    return last


def _click_button(browser: Browser, text: str, done, attempts: int = 3) -> bool:
    """Click the button labelled `text` until `done()` holds: a page still loading can move it between the
    position query and the click (a user would just click again)."""
    for _ in range(attempts):
        where = _settled(browser, f"({FIND_BUTTON})({json.dumps(text)})")
        browser.click(where["x"], where["y"])
        if _wait(done, 10.0):
            return True
    return False


def _wait(predicate, timeout: float = 15.0) -> bool:
    deadline = time.time() + timeout
    while time.time() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return False


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    run_dir = write_untrained_run(tmp_path_factory.mktemp("browser") / "untrained", output_gain=20.0)
    (run_dir / "eval").mkdir()
    points = [{"preference": [1 - t, t], "objectives": [0.8 - 0.5 * t * t, 0.3 + 0.5 * t], "costs": [0.1, 0.0, 0.0],
               "feasible": True, "on_front": True} for t in np.linspace(0, 1, 5)]
    (run_dir / "eval" / "front.json").write_text(json.dumps({
        "task": "quadruped", "objective_names": ["velocity_tracking", "energy_efficiency"],
        "constraint_names": ["foot_contact", "balance", "height"], "thresholds": [0.4, 0.025, 0.025],
        "objective_bounds": {"min": [0, 0], "max": [1, 1]}, "points": points, "metrics": {"hypervolume": 0.42}}))
    config = AppConfig(port=0, lanes=1, render_hz=5.0, scene_hz=10.0, plot_hz=2.0)
    app = ExplorerApp(load_runs([str(run_dir)]), config).start()
    yield app
    app.stop()


@pytest.fixture(scope="module")
def browser(app):
    browser = Browser(app.url)
    yield browser
    browser.close()


def test_moving_the_trade_off_slider_changes_preference_action_and_frame(app, browser):
    label = "Trade-off"
    browser.wait_for(f"({FIND_SLIDER})({json.dumps(label)}) !== null", timeout=40)
    assert _wait(lambda: app.frame_version >= 2 and len(app.server.get_clients()) == 1, 30)
    browser.wait_for(f"{SIDE_VIEW_SRC} !== null")
    w_before = app.sim.preferences[0].copy()
    np.testing.assert_allclose(w_before, [0.5, 0.5])
    obs = app.sim.obs[0].copy()
    action_before = app.sim.action_for(obs, w_before)
    frame_before, version_before = app.last_frame.copy(), app.frame_version
    src_before = browser.js(SIDE_VIEW_SRC)

    track = _settled(browser, f"({FIND_SLIDER})({json.dumps(label)})")
    browser.click(track["left"] + 0.8 * track["width"], track["y"])

    assert _wait(lambda: abs(app.sim.preferences[0][1] - 0.8) < 0.03), app.sim.preferences[0]
    w_after = app.sim.preferences[0].copy()
    assert w_after.sum() == pytest.approx(1.0)
    # The page shows the resulting w, and the slider's number box agrees with the server.
    browser.wait_for(f"document.body.innerText.includes('w = ({w_after[0]:.2f}, {w_after[1]:.2f})')")
    assert float(_slider(browser, label)["input"]) == pytest.approx(w_after[1], abs=0.011)
    # Same observation, new preference: the policy acts differently.
    assert np.abs(app.sim.action_for(obs, w_after) - action_before).max() > 1e-3
    # New frames keep reaching the image panel in the browser.
    assert _wait(lambda: app.frame_version >= version_before + 2)
    assert np.abs(app.last_frame.astype(int) - frame_before.astype(int)).max() > 0
    browser.wait_for(f"{SIDE_VIEW_SRC} !== {json.dumps(src_before)}")
    # The front panel marks the point nearest to the new w.
    assert "5 evaluated preferences" in browser.js("document.body.innerText")
    browser.screenshot(ARTIFACTS / "explorer_after_slider.png")


def test_two_browsers_share_the_session_and_one_leaving_breaks_nothing(app, browser):
    browser.wait_for(f"({FIND_SLIDER})('Trade-off') !== null", timeout=40)
    app._set_w(np.array([0.3, 0.7]))
    second = Browser(app.url)
    try:
        second.wait_for("document.body.innerText.includes('w = (0.30, 0.70)')", timeout=40)
        assert _wait(lambda: len(app.server.get_clients()) == 2, 20)
        second.wait_for(f"{SIDE_VIEW_SRC} !== null")  # fully built: buttons stop moving
        # A preset clicked in the second browser...
        assert _click_button(second, "corner 0", lambda: np.allclose(app.sim.preferences[0], [1.0, 0.0]))
        browser.wait_for("document.body.innerText.includes('w = (1.00, 0.00)')")  # ...shows in the first,
    finally:
        second.close()
    assert _wait(lambda: len(app.server.get_clients()) == 1, 20)
    t0 = app.sim.sim_time
    assert _wait(lambda: app.sim.sim_time > t0 + 0.5)  # the loop goes on
    assert app.loop_error is None
    # ...and the remaining browser still drives the session.
    assert _click_button(browser, "centre", lambda: np.allclose(app.sim.preferences[0], [0.5, 0.5]))


def test_choosing_a_front_point_moves_the_sliders(app, browser):
    browser.wait_for(f"({FIND_SELECT})('Go to front point') !== null", timeout=40)
    target = app.run.front.points[3].preference  # (0.25, 0.75) in this run's hand-made front
    for _ in range(3):  # open the menu, pick point 3 (retry if the page moved under the pointer)
        where = _settled(browser, f"({FIND_SELECT})('Go to front point')")
        browser.click(where["x"], where["y"])
        try:
            option = browser.wait_for(f"({FIND_OPTION})('3:')", timeout=8)
        except AssertionError:
            continue
        browser.click(option["x"], option["y"])
        if _wait(lambda: np.allclose(app.sim.preferences[0], target), 8):
            break
    np.testing.assert_allclose(app.sim.preferences[0], target)
    browser.wait_for("document.body.innerText.includes('w = (0.25, 0.75)')")
    assert float(_slider(browser, "Trade-off")["input"]) == pytest.approx(0.75)
    browser.screenshot(ARTIFACTS / "explorer_front_pick.png")


READOUT_BOX = """(() => {
  const e = document.querySelector('.cmorl-readout');
  if (!e || !e.innerText.includes('achieved')) return null;
  for (let p = e.parentElement; p; p = p.parentElement) { if (p.scrollTop) p.scrollTop = 0; }  // the panel's top
  const r = e.getBoundingClientRect();
  const cell = k => e.querySelector(`[data-key="${k}"]`).innerText;
  return {top: r.top, bottom: r.bottom, fold: window.innerHeight, text: e.innerText,
          values: [cell('commanded-0'), cell('achieved-0'), cell('achieved-1'), cell('achieved-2'), cell('power')]};
})()"""
OBJECTIVE_PLOT = """(() => {
  const plot = Array.from(document.querySelectorAll('.uplot')).find(u => u.innerText.includes('Objectives per step'));
  if (!plot) return null;
  plot.scrollIntoView({block: 'center'});
  const r = plot.querySelector('.u-over').getBoundingClientRect();
  return {x: r.left + 0.7 * r.width, y: r.top + 0.5 * r.height};
})()"""
TIME_LEGEND = """(() => {
  const plot = Array.from(document.querySelectorAll('.uplot')).find(u => u.innerText.includes('Objectives per step'));
  const value = plot.querySelector('.u-legend .u-series .u-value');
  return value ? value.innerText : null;
})()"""


def test_readout_sits_above_the_fold_and_shows_the_servers_numbers(app, browser):
    browser.wait_for(f"{READOUT_BOX} !== null", timeout=40)
    app._set_paused(True)  # frozen history: the page must then show exactly the server's readout
    try:
        time.sleep(2.0 / app.config.plot_hz)  # the paused state's readout reaches the page
        server = app.readout()
        expected = [f"{server.commanded[0]:+.2f}", *(f"{v:+.2f}" for v in server.achieved),
                    f"{server.power_w:.0f} W"]
        wanted = json.dumps(json.dumps(expected, separators=(",", ":")))  # as JSON.stringify writes it
        box = browser.wait_for(f"(() => {{ const b = {READOUT_BOX}; return b && JSON.stringify(b.values) === "
                               f"{wanted} ? b : null; }})()", timeout=20)
        assert 0 <= box["top"] < box["bottom"] <= box["fold"], box  # visible without scrolling
        assert float(box["values"][0]) == pytest.approx(float(app.gui_vx.value))  # commanded = the slider
        assert "mechanical power" in box["text"] and "commanded" in box["text"]
        browser.screenshot(ARTIFACTS / "explorer_readout.png")
    finally:
        app._set_paused(False)


def test_live_plots_read_seconds_not_dates(app, browser):
    where = _settled(browser, OBJECTIVE_PLOT)
    browser.call("Input.dispatchMouseEvent", type="mouseMoved", x=where["x"], y=where["y"])
    shown = browser.wait_for(f"(() => {{ const v = {TIME_LEGEND}; return v && v !== '--' ? v : null; }})()")
    seconds = float(shown)  # a date ("1/1/70 12:01am") would not parse
    history = [r.sim_time for r in list(app.sim.history)]
    assert 0.0 <= seconds <= app.sim.sim_time + 1.0 and (not history or seconds >= history[0] - 5.0)
