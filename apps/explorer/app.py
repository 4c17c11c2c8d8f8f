"""The explorer page: viser GUI + the live loop that steps the robots, streams the scene and renders the side view.

One `ExplorerApp` is one shared session: every browser that connects sees and drives the same robots (GUI elements
are created on the server object, not per client), and a browser that leaves changes nothing because no state
lives in a client. Three threads touch the app:
  * viser's callback pool: only writes requests (preference, command, flags) into the app/sim under locks;
  * the loop thread: steps the sim, updates scene/plots, and is the only one that rebuilds sim or scene;
  * the render thread (`RenderThread`): all OpenGL.

Nothing a client sends is trusted: `apps/explorer/guard.py` closes connections from other pages' origins and drops
GUI values the page could not have sent before any callback sees them; recording names are built on the server; a
failing loop pass or callback is reported on the page and the session goes on.
"""

from __future__ import annotations

import contextlib
import html
import math
import re
import sys
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import viser

from . import simplex
from .frontplot import front_image
from .guard import InputGuard, OriginGuard, origin_allowed
from .readouts import SECONDS_AXIS, readout_html, tracking_readout
from .recording import StateBuffer, write_video
from .render import RenderThread, SideCamera
from .runs import LoadedRun
from .scene import SceneStream
from .sim import MAX_LANES, LiveSim, Pacer

LANE_SPACING = 0.8  # m between robots side by side
PLOT_STEPS = 250  # control steps shown in the live plots (5 s at 50 Hz)
FOOT_COLOURS = ("#e6194b", "#3cb44b", "#4363d8", "#f58231", "#911eb4", "#42d4f4")
OBJ_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728")
RECORD_FORMATS = ("mp4", "gif")
SPEED_RANGE = (0.1, 3.0)  # playback speed, x real time
NOTICE_SECONDS = 15.0  # how long the status shows a refused input or a failed callback


@dataclass
class AppConfig:
    host: str = "127.0.0.1"
    port: int = 8080
    lanes: int = 1
    seed: int = 0
    scene_hz: float = 30.0
    render_hz: float = 10.0
    plot_hz: float = 4.0
    render_width: int = 640
    render_height: int = 480
    record_seconds: float = 10.0
    record_fps: int = 30
    record_dir: Path = Path("recordings")
    # page origins accepted besides the explorer's own (`--allow-origin`; "*": any, no check)
    allowed_origins: tuple[str, ...] = ()


class ExplorerApp:
    def __init__(self, runs: list[LoadedRun], config: AppConfig | None = None) -> None:
        if not runs:
            raise ValueError("runs: expected at least one loaded run")
        self.runs, self.config = runs, config or AppConfig()
        self.run_index = 0
        self.paused = False
        self.follow = True
        self.selected_lane = 0
        self.speed = 1.0
        self._step_requests = 0
        self._rebuild: tuple[int, int] | None = None
        self._stop = threading.Event()
        self._sync = threading.local()  # set while the server itself writes GUI values (no feedback loops)
        self.frame_version = 0  # increments whenever a new headless frame reaches the image panel
        self.last_frame: np.ndarray | None = None
        self.loop_error: str | None = None
        self._loop_error_at = 0.0
        self.measured_speed: float | None = None  # simulated seconds per wall second over the last ~2 s
        self.buffer = StateBuffer(self.config.record_seconds, self.config.record_fps)
        self.render_thread = RenderThread(self.config.render_width, self.config.render_height)
        self.notice: tuple[float, str] | None = None  # (time, text): the last refused input or failed callback
        with contextlib.redirect_stdout(sys.stderr):  # viser prints a banner; stdout stays the caller's
            self.server = viser.ViserServer(host=self.config.host, port=self.config.port,
                                            label="legged-cmorl explorer", verbose=False)
        # Before any GUI exists: nothing a client sends reaches a handler unchecked.
        port, host, allowed = self.server.get_port(), self.config.host, tuple(self.config.allowed_origins)
        self.origin_guard = OriginGuard(self.server, lambda origin: origin_allowed(origin, host, port, allowed),
                                        self.report)
        self.input_guard = InputGuard(self.server, self.report)
        # Following keeps the robots' centre at the origin, so the camera can look there for any lane count.
        self.server.initial_camera.position = (1.0, -1.6, 0.7)
        self.server.initial_camera.look_at = (0.0, 0.0, 0.15)
        self.sim = LiveSim(self.run.policy, self.config.lanes, self.config.seed)
        self.scene = SceneStream(self.server, self.sim.model, self.sim.lanes, LANE_SPACING)
        self.pacer = Pacer(self.sim.control_dt)
        self._build_gui()
        self._thread = threading.Thread(target=self._loop, name="explorer-loop", daemon=True)

    # ------------------------------------------------------------------ lifecycle
    @property
    def run(self) -> LoadedRun:
        return self.runs[self.run_index]

    @property
    def url(self) -> str:
        return f"http://{self.config.host}:{self.server.get_port()}"

    def start(self) -> ExplorerApp:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(5.0)
        self.render_thread.close()
        with contextlib.redirect_stdout(sys.stderr):
            self.server.stop()

    # ------------------------------------------------------------------ GUI
    def _build_gui(self) -> None:
        gui = self.server.gui
        sim = self.sim
        n = sim.num_objectives
        # No share button: it would tunnel this session to a public URL, and the explorer binds loopback on purpose.
        gui.configure_theme(control_width="large", show_share_button=False)
        # Fixed height: a status that grows and shrinks would shift every control under the user's pointer.
        self.gui_status = gui.add_html(self._status_html("Starting…"))
        # Above the fold, beside the sliders: what the robot achieves against what it is told, and its power.
        self.gui_readout = gui.add_html(readout_html(None))

        # Folded with one run (nothing to choose), so the sliders come up under the readout, above the fold.
        with gui.add_folder("Run", expand_by_default=len(self.runs) > 1):
            self.gui_run = gui.add_dropdown("Run", tuple(r.name for r in self.runs), initial_value=self.run.name,
                                            disabled=len(self.runs) < 2)
            self.gui_run_info = gui.add_markdown(self._run_info())
            self.gui_run.on_update(self._reported(self._on_run))

        with gui.add_folder("Preference"):
            self.gui_lane = gui.add_dropdown("Editing robot", tuple(f"robot {k + 1}" for k in range(sim.lanes)),
                                             initial_value="robot 1")
            self.gui_lane.on_update(self._reported(self._on_lane))
            names = sim.objective_names
            self.gui_tradeoff = gui.add_slider(f"Trade-off ({names[0]} → others)" if n > 2 else
                                               f"Trade-off {names[0]} ↔ {names[1]}", min=0.0, max=1.0, step=0.01,
                                               initial_value=simplex.trade_off(sim.preferences[0]))
            self.gui_tradeoff.on_update(self._reported(self._on_tradeoff))
            self.gui_weights = []
            if n > 2:
                for i, name in enumerate(names):
                    slider = gui.add_slider(f"w[{i}] {name}", min=0.0, max=1.0, step=0.01,
                                            initial_value=float(sim.preferences[0][i]))
                    slider.on_update(self._reported(self._weight_callback(i)))
                    self.gui_weights.append(slider)
            self.gui_w = gui.add_markdown(self._w_text())
            presets = simplex.presets(n)
            self.gui_presets = gui.add_button_group("Presets", tuple(presets))
            self.gui_presets.on_click(self._reported(lambda event: self._set_w(presets[event.target.value])))

        with gui.add_folder("Command"):
            ranges = sim.command_ranges
            self.gui_vx = gui.add_slider("Forward velocity (m/s)", min=ranges["vx"][0], max=ranges["vx"][1],
                                         step=0.05, initial_value=float(np.clip(0.5, *ranges["vx"])))
            self.gui_vy = gui.add_slider("Lateral velocity (m/s)", min=ranges["vy"][0],
                                         max=ranges["vy"][1] if sim.has_lateral else ranges["vy"][0] + 1e-3,
                                         step=0.05, initial_value=0.0, visible=sim.has_lateral)
            self.gui_yaw = gui.add_slider("Yaw rate (rad/s)", min=ranges["yaw"][0], max=ranges["yaw"][1], step=0.05,
                                          initial_value=0.0)
            self.gui_stand = gui.add_checkbox("Stand", initial_value=False)
            for handle in (self.gui_vx, self.gui_vy, self.gui_yaw, self.gui_stand):
                handle.on_update(self._reported(self._on_command))
            self._on_command(None)
            self.gui_pause = gui.add_checkbox("Pause", initial_value=False)
            self.gui_pause.on_update(self._reported(lambda e: self._set_paused(bool(self.gui_pause.value))))
            self.gui_step = gui.add_button("Step (while paused)")
            self.gui_step.on_click(self._reported(lambda e: self._request_step()))
            self.gui_reset = gui.add_button("Reset robots")
            self.gui_reset.on_click(self._reported(lambda e: self.sim.reset("reset by the user")))
            self.gui_speed = gui.add_slider("Playback speed (x real time)", min=SPEED_RANGE[0], max=SPEED_RANGE[1],
                                            step=0.1, initial_value=1.0)
            self.gui_speed.on_update(self._reported(lambda e: self.set_speed(self.gui_speed.value)))
            self.gui_lanes = gui.add_slider("Robots side by side", min=1, max=MAX_LANES, step=1,
                                            initial_value=sim.lanes)
            self.gui_lanes.on_update(self._reported(lambda e: self._request_rebuild(self.run_index,
                                                                                    int(self.gui_lanes.value))))
            self.gui_follow = gui.add_checkbox("Camera follows robots", initial_value=True)
            self.gui_follow.on_update(self._reported(lambda e: setattr(self, "follow", bool(self.gui_follow.value))))

        with gui.add_folder("Side view (server render)"):
            blank = np.zeros((self.config.render_height // 2, self.config.render_width // 2, 3), np.uint8)
            self.gui_image = gui.add_image(blank, label="MuJoCo offscreen (EGL)", format="jpeg", jpeg_quality=80)

        with gui.add_folder("Live"):
            self.gui_constraints = gui.add_html(self._constraint_html())
            self.gui_obj_plot = gui.add_uplot(*self._objective_plot_data(),
                                              title="Objectives per step (robot being edited)",
                                              aspect=2.0, scales=SECONDS_AXIS)
            self.gui_contact_plot = gui.add_uplot(*self._contact_plot_data(), title="Foot contact vs gait "
                                                  "reference (dashed)", aspect=2.0, scales=SECONDS_AXIS)

        with gui.add_folder("CP front"):
            self.gui_front_note = gui.add_markdown("")
            self.gui_front_image = gui.add_image(np.zeros((34, 42, 3), np.uint8), format="png", visible=False)
            self.front_axes = (0, 1)
            if n > 2:  # the picture is 2-D: choose which two objectives span it
                names = tuple(sim.objective_names)
                self.gui_front_x = gui.add_dropdown("Front x axis", names, initial_value=names[0])
                self.gui_front_y = gui.add_dropdown("Front y axis", names, initial_value=names[1])
                for handle in (self.gui_front_x, self.gui_front_y):
                    handle.on_update(self._reported(self._on_front_axes))
            self.gui_front_pick = gui.add_dropdown("Go to front point", ("—",), initial_value="—")
            self.gui_front_pick.on_update(self._reported(self._on_front_pick))
            self._refresh_front(force=True)

        with gui.add_folder("Record"):
            self.gui_rec_seconds = gui.add_slider("Last N seconds", min=min(1.0, self.config.record_seconds),
                                                  max=self.config.record_seconds,
                                                  step=1.0, initial_value=min(5.0, self.config.record_seconds))
            self.gui_rec_format = gui.add_dropdown("Format", RECORD_FORMATS, initial_value=RECORD_FORMATS[0])
            self.gui_rec_button = gui.add_button("Save recording")
            self.gui_rec_button.on_click(self._reported(lambda e: self.record_async(self.gui_rec_seconds.value,
                                                                                    self.gui_rec_format.value)))
            self.gui_rec_status = gui.add_markdown(f"Saves to `{self.config.record_dir}/`.")

    def _synced(self, fn) -> None:
        """Run `fn` (which assigns GUI values) without its own on_update callbacks acting on them."""
        self._sync.active = True
        try:
            fn()
        finally:
            self._sync.active = False

    def _from_server(self, event) -> bool:
        return getattr(self._sync, "active", False) or (event is not None and event.client is None)

    def report(self, text: str) -> None:
        """Show `text` in the page's status for a while (a refused input, a failed callback) and log it."""
        self.notice = (time.monotonic(), text)
        print(f"explorer: {text}", file=sys.stderr)

    def _reported(self, callback: Callable[[Any], None]) -> Callable[[Any], None]:
        """`callback` with any exception it raises reported on the page instead of lost in viser's thread pool."""
        def guarded(event: Any) -> None:
            try:
                callback(event)
            except Exception as exc:  # the session goes on; the user sees what failed
                self.report(f"control failed ({type(exc).__name__}: {exc})")
                traceback.print_exc()
        return guarded

    def set_speed(self, speed: float) -> None:
        """Playback speed, kept in SPEED_RANGE; a non-finite value is ignored (the slider cannot send one)."""
        if isinstance(speed, (int, float)) and math.isfinite(speed):
            self.speed = float(min(max(speed, SPEED_RANGE[0]), SPEED_RANGE[1]))

    # ---- preference
    def _weight_callback(self, index: int):
        def callback(event) -> None:
            if not self._from_server(event):
                self.move_weight(index, float(event.target.value))
        return callback

    def move_weight(self, index: int, value: float) -> np.ndarray:
        """What dragging objective `index`'s slider does: set it, rescale the others, show the result."""
        w = simplex.set_weight(self.sim.preferences[self.selected_lane], index, value)
        self._set_w(w)
        return self.sim.preferences[self.selected_lane].copy()

    def _on_tradeoff(self, event) -> None:
        if self._from_server(event):
            return
        self._set_w(simplex.from_trade_off(self.sim.preferences[self.selected_lane], float(self.gui_tradeoff.value)))

    def _set_w(self, w: np.ndarray) -> None:
        """The one place a preference changes: sim first, then every slider shows the resulting w."""
        w = self.sim.set_preference(self.selected_lane, w)
        self._show_w(w)

    def _show_w(self, w: np.ndarray) -> None:
        def assign() -> None:
            self.gui_tradeoff.value = round(simplex.trade_off(w), 4)
            for i, slider in enumerate(self.gui_weights):
                slider.value = round(float(w[i]), 4)
            self.gui_w.content = self._w_text()
        self._synced(assign)
        self._refresh_front()

    def _on_lane(self, event) -> None:
        lane = int(str(self.gui_lane.value).split()[-1]) - 1
        self.selected_lane = min(lane, self.sim.lanes - 1)
        self._show_w(self.sim.preferences[self.selected_lane])

    def _w_text(self) -> str:
        rows = [f"robot {k + 1}: w = {simplex.format_w(w)}" + (" ← editing" if k == self.selected_lane else "")
                for k, w in enumerate(self.sim.preferences)]
        names = ", ".join(self.sim.objective_names)
        return f"Objectives: {names}  \n" + "  \n".join(rows)

    # ---- commands and flags
    def _on_command(self, event) -> None:
        self.sim.set_command(vx=float(self.gui_vx.value), vy=float(self.gui_vy.value) if self.sim.has_lateral else 0.0,
                             yaw=float(self.gui_yaw.value), stand=bool(self.gui_stand.value))

    def _request_step(self) -> None:
        if self.paused:  # steps asked for while running would otherwise all fire at the next pause
            self._step_requests += 1

    def _set_paused(self, paused: bool) -> None:
        self._step_requests = 0
        self.paused = paused

    def _request_rebuild(self, run_index: int, lanes: int) -> None:
        self._rebuild = (run_index, lanes)

    def _on_run(self, event) -> None:
        names = [r.name for r in self.runs]
        self._request_rebuild(names.index(str(self.gui_run.value)), self.sim.lanes)

    def _run_info(self) -> str:
        run = self.run
        meta = run.policy.meta
        return (f"**{run.name}** — task `{run.task}`, {meta.get('algo')} iteration {meta.get('iteration')}  \n"
                f"`{run.path}`")

    # ---- front
    def _refresh_front(self, force: bool = False) -> None:
        front = self.run.front
        if front is None:
            if force:
                self.gui_front_note.content = f"No CP front for this run: {self.run.front_note}."
                self.gui_front_image.visible = False
                self._synced(lambda: setattr(self.gui_front_pick, "options", ("—",)))
            return
        current = front.nearest(self.sim.preferences[self.selected_lane])
        live = None
        if len(self.sim.history) > 10:
            live = np.mean([r.objectives[self.selected_lane] for r in list(self.sim.history)], axis=0)
        self.gui_front_image.image = front_image(front, current, axes=self.front_axes, live=live)
        self.gui_front_image.visible = True
        if force:
            hv = front.metrics.get("hypervolume")
            self.gui_front_note.content = (f"{len(front.points)} evaluated preferences, "
                                           f"{sum(p.on_front for p in front.points)} on the CP front"
                                           + (f", hypervolume {hv:.4g}" if isinstance(hv, (int, float)) else ""))
            options = ("—",) + tuple(self._front_label(k) for k in range(len(front.points)))
            self._synced(lambda: setattr(self.gui_front_pick, "options", options))

    def _on_front_axes(self, event) -> None:
        names = list(self.sim.objective_names)
        self.front_axes = (names.index(str(self.gui_front_x.value)), names.index(str(self.gui_front_y.value)))
        self._refresh_front()

    def _front_label(self, k: int) -> str:
        p = self.run.front.points[k]  # type: ignore[union-attr]
        tag = "front" if p.on_front else ("feasible" if p.feasible else "infeasible")
        return f"{k}: w={simplex.format_w(p.preference)} J={simplex.format_w(p.objectives)} {tag}"

    def _on_front_pick(self, event) -> None:
        if self._from_server(event) or self.run.front is None or self.gui_front_pick.value == "—":
            return
        k = int(str(self.gui_front_pick.value).split(":")[0])
        self._set_w(self.run.front.points[k].preference)
        # Back to "—" so the same point can be chosen again later; the plot's ring shows where w now is.
        self._synced(lambda: setattr(self.gui_front_pick, "value", "—"))

    # ---- live plots and readouts
    def readout(self):
        """Commanded vs achieved velocity and power of the robot being edited, over the last second."""
        return tracking_readout(self.sim.history, min(self.selected_lane, self.sim.lanes - 1), self.sim.control_dt)

    def _objective_plot_data(self):
        history = list(self.sim.history)[-PLOT_STEPS:]
        lane = min(self.selected_lane, self.sim.lanes - 1)
        t = np.array([r.sim_time for r in history] or [0.0])
        series = [{"label": "t (s)"}]
        data = [t]
        for i, name in enumerate(self.sim.objective_names):
            data.append(np.array([r.objectives[lane, i] for r in history] or [0.0]))
            series.append({"label": name, "stroke": OBJ_COLOURS[i % len(OBJ_COLOURS)], "width": 1.5})
        return tuple(data), tuple(series)

    def _contact_plot_data(self):
        history = list(self.sim.history)[-PLOT_STEPS // 2:]
        lane = min(self.selected_lane, self.sim.lanes - 1)
        t = np.array([r.sim_time for r in history] or [0.0])
        feet = self.sim.env.robot.foot_geoms
        series = [{"label": "t (s)"}]
        data = [t]
        for f, name in enumerate(feet):
            colour = FOOT_COLOURS[f % len(FOOT_COLOURS)]
            data.append(np.array([f + 0.7 * r.contacts[lane, f] for r in history] or [float(f)]))
            series.append({"label": name, "stroke": colour, "width": 2})
            data.append(np.array([f + 0.1 + 0.7 * r.stance_reference[lane, f] for r in history] or [float(f)]))
            series.append({"label": f"{name} ref", "stroke": colour, "width": 1, "dash": (4, 4)})
        return tuple(data), tuple(series)

    def _constraint_html(self) -> str:
        means = self.sim.constraint_means()
        rows = []
        for k in range(self.sim.lanes):
            cells = []
            for m, _name in enumerate(self.sim.constraint_names):
                bad = means[k, m] > self.sim.thresholds[m]
                colour = "#d62728" if bad else "#2ca02c"
                cells.append(f"<td style='color:{colour};padding:0 6px'>{means[k, m]:.3f} / "
                             f"{self.sim.thresholds[m]:.3f}{' ✗' if bad else ''}</td>")
            rows.append(f"<tr><td>robot {k + 1}</td>{''.join(cells)}</tr>")
        head = "".join(f"<th style='padding:0 6px'>{n}</th>" for n in self.sim.constraint_names)
        return ("<div style='font-size:0.8em'>Constraint cost, mean of last 2 s / threshold (red: violated)"
                f"<table><tr><th></th>{head}</tr>{''.join(rows)}</table></div>")

    @staticmethod
    def _status_html(*lines: str) -> str:
        body = "<br>".join(html.escape(line) for line in lines)
        return f"<div style='height:5.2em;overflow:hidden;font-size:0.85em;line-height:1.3em'>{body}</div>"

    def _status_text(self) -> str:
        sim = self.sim
        state = "paused" if self.paused else (f"running at {self.speed:.1f}x" + (
            f" (measured {self.measured_speed:.2f}x real time)" if self.measured_speed is not None else ""))
        lines = [f"{state} — t = {sim.sim_time:.1f} s, {sim.lanes} robot(s), resets: {sim.resets}"]
        if self.loop_error:
            lines.append(f"⚠ {self.loop_error}")
        if self.notice is not None and time.monotonic() - self.notice[0] < NOTICE_SECONDS:
            lines.append(f"⚠ {self.notice[1]}")
        lines += [f"• {e}" for e in list(sim.events)[-3:]]
        return self._status_html(*lines[:4])

    def _update_plots(self) -> None:
        data, _ = self._objective_plot_data()
        self.gui_obj_plot.data = data
        data, _ = self._contact_plot_data()
        self.gui_contact_plot.data = data
        self.gui_constraints.content = self._constraint_html()
        self.gui_status.content = self._status_text()
        self.gui_readout.content = readout_html(self.readout())
        self.gui_w.content = self._w_text()

    # ------------------------------------------------------------------ recording
    def record(self, seconds: float, fmt: str = "mp4", path: Path | None = None) -> Path:
        """Render the last `seconds` of simulated time headlessly and write them as MP4 or GIF (blocking).

        Without `path` the file goes into the recordings folder under a name built from server-side values only
        (`recording_path`); `fmt` just picks one of RECORD_FORMATS."""
        if path is None:
            path = self.recording_path(fmt)
        states = self.buffer.last(seconds)
        if not states:
            raise ValueError("recording: nothing simulated yet")
        frames = self.render_thread.render_many(self.sim.model, states, self.scene.lane_offsets[:len(states[0])],
                                                SideCamera()).result()
        return write_video(path, frames, self.buffer.fps)

    def recording_path(self, fmt: str) -> Path:
        """recordings/explorer-RUN-TIME.FMT: the suffix is RECORD_FORMATS' own string, the run name reduced to
        [A-Za-z0-9._-], and the resolved path must lie in the recordings folder (ValueError otherwise)."""
        if fmt not in RECORD_FORMATS:
            raise ValueError(f"recording format: expected one of {RECORD_FORMATS}, got {fmt!r}")
        suffix = RECORD_FORMATS[RECORD_FORMATS.index(fmt)]
        name = re.sub(r"[^A-Za-z0-9._-]+", "_", self.run.name).strip("._") or "run"
        folder = Path(self.config.record_dir).resolve()
        path = (folder / f"explorer-{name}-{time.strftime('%Y%m%d-%H%M%S')}.{suffix}").resolve()
        if path.parent != folder:
            raise ValueError(f"recording path {path} is not in the recordings folder {folder}")
        return path

    def record_async(self, seconds: float, fmt: str) -> None:
        """Start a recording in the background; the page shows its progress and where it went."""
        if not (isinstance(seconds, (int, float)) and math.isfinite(seconds)
                and 0 < seconds <= self.config.record_seconds):
            raise ValueError(f"recording length: expected seconds in (0, {self.config.record_seconds}], got "
                             f"{seconds!r}")

        def job() -> None:
            self.gui_rec_status.content = f"Rendering {seconds:.0f} s…"
            try:
                path = self.record(seconds, fmt)
                self.gui_rec_status.content = f"Saved `{path}`"
            except Exception as exc:  # reported on the page; the session goes on
                self.gui_rec_status.content = f"Recording failed: {exc}"
        threading.Thread(target=job, name="explorer-record", daemon=True).start()

    # ------------------------------------------------------------------ loop
    def _rebuild_now(self, run_index: int, lanes: int) -> None:
        run_changed = run_index != self.run_index
        old_prefs = self.sim.preferences
        self.run_index = run_index
        self.sim = LiveSim(self.run.policy, lanes, self.config.seed)
        if not run_changed:
            k = min(len(old_prefs), lanes)
            self.sim.preferences[:k] = old_prefs[:k]
        self.sim.set_command(vx=float(self.gui_vx.value), yaw=float(self.gui_yaw.value),
                             vy=float(self.gui_vy.value) if self.sim.has_lateral else 0.0,
                             stand=bool(self.gui_stand.value))
        self.scene.remove()
        self.scene = SceneStream(self.server, self.sim.model, lanes, LANE_SPACING)
        self.pacer = Pacer(self.sim.control_dt)
        self.buffer.clear()
        self.selected_lane = min(self.selected_lane, lanes - 1)
        def lane_menu() -> None:
            self.gui_lane.options = tuple(f"robot {k + 1}" for k in range(lanes))
            self.gui_lane.value = f"robot {self.selected_lane + 1}"
        self._synced(lane_menu)
        self.gui_run_info.content = self._run_info()
        self._show_w(self.sim.preferences[self.selected_lane])
        self._refresh_front(force=True)

    def _follow_point(self, datas) -> np.ndarray:
        return np.mean([d.xpos[1][:2] + self.scene.lane_offsets[k][:2] for k, d in enumerate(datas)], axis=0)

    def _loop(self) -> None:
        """Tick until stopped. Whatever a tick raises is reported on the page and recovered from; the loop and the
        page go on (a bad value that got in, a bug, a render failure)."""
        clock = _LoopClock(rate_wall=time.perf_counter(), rate_sim=self.sim.sim_time)
        while not self._stop.is_set():
            try:
                self._tick(clock)
                wait = min(self.pacer.wait(), 0.01) if not self.paused else 0.02
            except Exception as exc:  # the session must survive anything one step throws
                clock.pending_render = None
                self._recover(exc)
                wait = 0.2
            time.sleep(wait)

    def _tick(self, clock: _LoopClock) -> None:
        """One pass: rebuild if asked, step what is due, stream the scene, render, refresh plots and status."""
        cfg = self.config
        if self._rebuild is not None:
            request, self._rebuild = self._rebuild, None
            self._rebuild_now(*request)
            clock.pending_render = None
            clock.rate_wall, clock.rate_sim = time.perf_counter(), self.sim.sim_time
        self.pacer.speed = self.speed
        due = self.pacer.due()
        if self.paused:
            due = 0
            if self._step_requests > 0:
                self._step_requests -= 1
                due = 1
        for _ in range(due):
            self.sim.step()
            self.buffer.offer(self.sim.sim_time, self.sim.qpos())
        now = time.perf_counter()
        scene_key = (id(self.scene), self.sim.version, self.follow)
        if now - clock.last_scene >= 1.0 / cfg.scene_hz and scene_key != clock.streamed:  # nothing moved: send nothing
            datas = self.sim.kinematics()
            self.scene.update(datas, self._follow_point(datas) if self.follow else np.zeros(2))
            clock.last_scene, clock.streamed = now, scene_key
        if clock.pending_render is not None and clock.pending_render.done():
            self.last_frame = clock.pending_render.result()
            self.gui_image.image = self.last_frame
            self.frame_version += 1
            clock.pending_render = None
        state_key = (id(self.sim), self.sim.version)  # paused: the picture cannot change, do not redraw it
        if clock.pending_render is None and now - clock.last_render >= 1.0 / cfg.render_hz and \
                state_key != clock.rendered:
            clock.pending_render = self.render_thread.render(self.sim.model, self.sim.qpos(),
                                                             self.scene.lane_offsets, SideCamera())
            clock.last_render, clock.rendered = now, state_key
        if now - clock.last_plot >= 1.0 / cfg.plot_hz:
            if now - clock.rate_wall >= 2.0:  # measured, not requested, speed: shows when the CPU cannot keep up
                self.measured_speed = max(0.0, self.sim.sim_time - clock.rate_sim) / (now - clock.rate_wall)
                clock.rate_wall, clock.rate_sim = now, self.sim.sim_time
            self._update_plots()
            if self.run.front is not None and int(now * cfg.plot_hz) % 8 == 0:
                self._refresh_front()
            clock.last_plot = now
        if self.loop_error is not None and time.monotonic() - self._loop_error_at > NOTICE_SECONDS:
            self.loop_error = None  # shown long enough, and ticks have run cleanly since

    def _recover(self, exc: Exception) -> None:
        """After a failed tick: say so on the page, reset the robots and the pacing, restore a finite speed."""
        self.loop_error = f"loop error ({type(exc).__name__}: {exc}); robots reset"
        self._loop_error_at = time.monotonic()
        traceback.print_exc()
        if not math.isfinite(self.speed):
            self.speed = 1.0
        for action in (lambda: setattr(self, "pacer", Pacer(self.sim.control_dt)),
                       lambda: self.sim.reset(self.loop_error),
                       lambda: setattr(self.gui_status, "content", self._status_text())):
            try:
                action()
            except Exception:
                traceback.print_exc()


@dataclass
class _LoopClock:
    """What the live loop remembers between ticks: when each stream last went out, and what it showed."""

    rate_wall: float
    rate_sim: float
    last_scene: float = 0.0
    last_plot: float = 0.0
    last_render: float = 0.0
    pending_render: Any = None
    rendered: tuple | None = None
    streamed: tuple | None = None
