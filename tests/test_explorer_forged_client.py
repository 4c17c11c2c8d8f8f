"""The explorer against a forged client: a real websocket to the real viser server, speaking viser's protocol as its
browser client does (msgpack messages, subprotocol viser-v<version>; viser/client/src: `GuiUpdateMessage` with
`updates: {value}` from Generated.tsx / Button.tsx, a `ViewerCameraMessage` first so the server counts the client as
connected), but with any Origin header and any value a browser would never send.
"""

from __future__ import annotations

import asyncio
import threading
import time
from pathlib import Path

import msgspec
import numpy as np
import pytest
import viser
import websockets.exceptions
import websockets.sync.client
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from viser import _messages

from apps.explorer.app import AppConfig, ExplorerApp
from apps.explorer.guard import origin_allowed, value_problem
from apps.explorer.runs import load_runs
from apps.explorer.untrained import write_untrained_run

CAMERA = {"type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0], "position": [1.0, -1.6, 0.7], "fov": 1.0,
          "near": 0.01, "far": 100.0, "image_height": 480, "image_width": 640, "look_at": [0.0, 0.0, 0.15],
          "up_direction": [0.0, 0.0, 1.0]}


class ForgedClient:
    """A websocket to the explorer with a chosen Origin (None: no header); a thread drains what the server sends."""

    def __init__(self, port: int, origin: str | None) -> None:
        self.ws = websockets.sync.client.connect(f"ws://127.0.0.1:{port}", origin=origin, proxy=None,
                                                 subprotocols=[f"viser-v{viser.__version__}"], max_size=None,
                                                 open_timeout=10, compression=None)
        self.close_code: int | None = None
        self._reader = threading.Thread(target=self._drain, daemon=True)
        self._reader.start()

    def _drain(self) -> None:
        try:
            while True:
                self.ws.recv()
        except websockets.exceptions.ConnectionClosed as exc:
            self.close_code = exc.rcvd.code if exc.rcvd is not None else None

    def send(self, message: dict) -> None:
        """Send one message; a refused connection may already be closed (then nothing went out)."""
        try:
            self.ws.send(msgspec.msgpack.encode(message))
        except websockets.exceptions.ConnectionClosed:
            pass

    def update(self, handle, updates: dict) -> None:
        self.send({"type": "GuiUpdateMessage", "uuid": handle._impl.uuid, "updates": updates})

    def closed(self, timeout: float = 10.0) -> bool:
        self._reader.join(timeout)
        return not self._reader.is_alive()

    def close(self) -> None:
        self.ws.close()


def _wait(predicate, timeout=15.0) -> bool:
    deadline = time.time() + timeout
    while time.time() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return False


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("forged")


@pytest.fixture(scope="module")
def app(root):
    runs = load_runs([str(write_untrained_run(root / "run;$(x) one", output_gain=20.0)),
                      str(write_untrained_run(root / "two", seed=1, output_gain=20.0))])
    app = ExplorerApp(runs, AppConfig(port=0, record_seconds=2.0, record_dir=root / "recordings")).start()
    assert _wait(lambda: app.sim.sim_time > 1.2, 30)
    yield app
    app.stop()


@pytest.fixture
def client(app):
    forged = ForgedClient(app.server.get_port(), f"http://127.0.0.1:{app.server.get_port()}")
    forged.send(CAMERA)
    assert _wait(lambda: len(app.server.get_clients()) >= 1)
    yield forged
    forged.close()


def _refused(app, label: str) -> bool:
    return app.notice is not None and f"ignored input for {label!r}" in app.notice[1]


# ---------------------------------------------------------------- origins
@pytest.mark.parametrize("origin", ["http://evil.example", "http://evil.example:{port}", "null", None,
                                    "http://127.0.0.1:1", "http://localhost.evil.example:{port}",
                                    "file://", "ws://127.0.0.1:{port}"])
def test_a_page_of_another_origin_is_refused_and_what_it_sent_is_not_handled(app, origin):
    port = app.server.get_port()
    forged = ForgedClient(port, None if origin is None else origin.format(port=port))
    forged.send(CAMERA)
    forged.update(app.gui_speed, {"value": 2.5})  # sent at once, before the close can arrive
    assert forged.closed() and forged.close_code == 1008
    time.sleep(0.3)
    assert app.speed == 1.0 and app.gui_speed.value == 1.0
    assert "refused a websocket connection from origin" in app.notice[1]


@pytest.mark.parametrize("host", ["127.0.0.1", "localhost"])
def test_the_explorer_s_own_page_is_accepted(app, host):
    forged = ForgedClient(app.server.get_port(), f"http://{host}:{app.server.get_port()}")
    try:
        forged.send(CAMERA)
        forged.update(app.gui_speed, {"value": 2.5})
        assert _wait(lambda: app.speed == 2.5)
        forged.update(app.gui_speed, {"value": 1.0})
        assert _wait(lambda: app.speed == 1.0)
    finally:
        forged.close()


def test_the_origin_rule_and_its_opt_out():
    assert origin_allowed("http://127.0.0.1:8080", "127.0.0.1", 8080)
    assert origin_allowed("http://[::1]:8080", "127.0.0.1", 8080)
    assert not origin_allowed("http://127.0.0.1:8081", "127.0.0.1", 8080)
    assert not origin_allowed("http://robot-pc:8080", "0.0.0.0", 8080)  # bound everywhere: name it with the flag
    assert origin_allowed("http://robot-pc:8080", "0.0.0.0", 8080, ("http://robot-pc:8080/",))
    assert origin_allowed("http://192.168.1.5:8080", "192.168.1.5", 8080)
    assert not origin_allowed("http://evil.example", "127.0.0.1", 8080)
    assert origin_allowed("http://evil.example", "127.0.0.1", 8080, ("*",))
    assert not origin_allowed(None, "127.0.0.1", 8080) and origin_allowed(None, "127.0.0.1", 8080, ("*",))
    assert not origin_allowed("http://127.0.0.1:99999999", "127.0.0.1", 8080)  # an unparsable port


def test_allow_origin_accepts_the_named_page_end_to_end(root):
    runs = load_runs([str(root / "two")])
    other = ExplorerApp(runs, AppConfig(port=0, allowed_origins=("http://robot-pc:9000",))).start()
    try:
        forged = ForgedClient(other.server.get_port(), "http://robot-pc:9000")
        forged.send(CAMERA)
        forged.update(other.gui_speed, {"value": 2.0})
        assert _wait(lambda: other.speed == 2.0)
        forged.close()
        refused = ForgedClient(other.server.get_port(), "http://evil.example")
        assert refused.closed() and refused.close_code == 1008
    finally:
        other.stop()


# ---------------------------------------------------------------- values
def test_forged_values_are_ignored_and_shown_on_the_page(app, client):
    traversal = "gif/../../../../SOMEWHERE/ESCAPED.gif"
    cases = [
        (app.gui_speed, {"value": float("nan")}), (app.gui_speed, {"value": float("inf")}),
        (app.gui_speed, {"value": 99.0}), (app.gui_speed, {"value": "fast"}), (app.gui_speed, {"value": True}),
        (app.gui_lanes, {"value": 0}), (app.gui_lanes, {"value": 7}), (app.gui_vx, {"value": -1e300}),
        (app.gui_rec_format, {"value": traversal}), (app.gui_rec_format, {"value": "avi"}),
        (app.gui_run, {"value": "../../etc"}), (app.gui_pause, {"value": "yes"}), (app.gui_step, {"value": False}),
        (app.gui_rec_format, {"value": "gif", "disabled": False}), (app.gui_rec_format, {"options": [traversal]}),
        (app.gui_speed, {}), (app.gui_presets, {"value": "nowhere"}),
    ]
    for handle, updates in cases:
        before = handle.value
        app.notice = None
        client.update(handle, updates)
        assert _wait(lambda: _refused(app, handle.label)), (handle.label, updates, app.notice)
        assert handle.value == before
    assert app.speed == 1.0 and app.sim.lanes == 1 and app.gui_rec_format.options == ("mp4", "gif")
    assert _wait(lambda: "ignored input for" in app.gui_status.content)  # on the page, escaped
    t0 = app.sim.sim_time
    assert _wait(lambda: app.sim.sim_time > t0 + 0.2)  # and the session goes on


def test_a_recording_stays_in_its_folder(app, client, root):
    client.update(app.gui_rec_format, {"value": "gif/../../../../ESCAPED.gif"})
    assert _wait(lambda: _refused(app, "Format"))
    client.update(app.gui_rec_seconds, {"value": 1.0})
    client.update(app.gui_rec_format, {"value": "gif"})
    assert _wait(lambda: app.gui_rec_seconds.value == 1.0 and app.gui_rec_format.value == "gif")
    client.update(app.gui_rec_button, {"value": True})
    assert _wait(lambda: "Saved" in app.gui_rec_status.content, 60), app.gui_rec_status.content
    (saved,) = (root / "recordings").iterdir()
    assert saved.suffix == ".gif" and saved.name.startswith("explorer-run_x_one-")  # the run name made safe
    outside = [p for p in root.rglob("*") if p.is_file() and "recordings" not in p.parts
               and "checkpoints" not in p.parts]
    assert outside == []
    with pytest.raises(ValueError, match="recording format"):
        app.recording_path("gif/../../x.gif")
    with pytest.raises(ValueError, match="recording length"):
        app.record_async(float("nan"), "gif")


# ---------------------------------------------------------------- the loop
def test_the_loop_survives_an_exception_in_a_step_and_says_so(app, monkeypatch):
    step, calls = app.sim.step, []

    def failing_once():
        calls.append(1)
        if len(calls) == 1:
            raise KeyError("injected")
        return step()

    monkeypatch.setattr(app.sim, "step", failing_once)
    assert _wait(lambda: "loop error (KeyError" in app.gui_status.content)
    t0 = app.sim.sim_time
    assert _wait(lambda: app.sim.sim_time > t0 + 0.2)


def test_a_non_finite_speed_that_got_past_the_checks_does_not_stop_the_loop(app):
    app.speed = float("nan")  # what the NaN from the page did before it was refused
    assert _wait(lambda: app.speed == 1.0 and app.loop_error is not None)
    t0 = app.sim.sim_time
    assert _wait(lambda: app.sim.sim_time > t0 + 0.2)


# ---------------------------------------------------------------- property: any message leaves valid values
_VALUES = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10, 10), st.booleans(), st.none(),
                    st.text(max_size=12), st.sampled_from(["mp4", "gif", "robot 1", "—", "../x.gif"]),
                    st.lists(st.integers(), max_size=2))


@settings(max_examples=40, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data())
def test_any_gui_update_leaves_every_control_holding_a_valid_value(app, client, data):
    controls = [app.gui_tradeoff, app.gui_vx, app.gui_yaw, app.gui_stand, app.gui_pause, app.gui_speed,
                app.gui_follow, app.gui_rec_seconds, app.gui_rec_format, app.gui_lane, app.gui_front_pick]
    handle = data.draw(st.sampled_from(controls))
    updates = data.draw(st.one_of(st.fixed_dictionaries({"value": _VALUES}),
                                  st.dictionaries(st.sampled_from(["value", "options", "min", "disabled", "label"]),
                                                  _VALUES, max_size=3)))
    (client_id,) = app.server.get_clients()
    message = _messages.GuiUpdateMessage(handle._impl.uuid, updates)
    asyncio.run_coroutine_threadsafe(app.input_guard.handle(client_id, message),
                                     app.server.get_event_loop()).result(10)
    for control in controls:
        assert value_problem(control, control.value) is None, (control.label, control.value)
    assert np.isfinite(app.speed) and np.all(np.isfinite(app.sim.command))
    app._set_paused(False)
