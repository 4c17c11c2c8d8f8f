"""Headless MuJoCo rendering from ONE dedicated thread.

An OpenGL context is current in exactly one thread, and `mujoco.Renderer` binds its context to the thread that made
it. viser runs callbacks in a thread pool and the simulation has its own loop, so every render (the live image panel,
recordings, the benchmark) is a job handed to this thread; callers get a `Future`. Set MUJOCO_GL=egl before mujoco
is imported (the explorer package does so by default) so no display is needed.

Several robots ("lanes") go in one picture: the first lane's scene is built normally, the other lanes' moving geoms
(mjCAT_DYNAMIC) are appended with `mjv_addGeoms` and shifted sideways by their lane offset.
"""

from __future__ import annotations

import copy
import queue
import threading
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass

import mujoco
import numpy as np


@dataclass
class SideCamera:
    """A side view that keeps its angles and distance and only slides along with the robots' centre."""

    azimuth: float = 65.0  # degrees: the left side, turned a little so robots side by side do not hide each other
    elevation: float = -22.0
    distance: float = 1.3
    height: float = 0.25  # m, the look-at point's height above the floor


class RenderThread:
    """Owns the GL context and the `mujoco.Renderer`s. `fast=True` turns off shadows, reflections and MSAA, which
    is what makes a software (llvmpipe) EGL reach interactive rates on a CPU-only machine."""

    def __init__(self, width: int = 640, height: int = 480, fast: bool = True) -> None:
        self.width, self.height, self.fast = width, height, fast
        self._jobs: queue.Queue = queue.Queue()
        self._thread = threading.Thread(target=self._run, name="explorer-render", daemon=True)
        self._renderers: dict[int, tuple] = {}  # id(model) -> (model, render copy, Renderer, [MjData])
        self.frames_rendered = 0
        self._perturb = mujoco.MjvPerturb()
        self.track_body = 1  # the body the camera follows: the first one after the world (a robot's base)
        self._thread.start()

    # ---- public API (any thread) ----
    def submit(self, fn: Callable[[RenderThread], object]) -> Future:
        future: Future = Future()
        self._jobs.put((fn, future))
        return future

    def render(self, model: mujoco.MjModel, qpos: np.ndarray, lane_offsets: np.ndarray,
               camera: SideCamera | None = None) -> Future:
        """One RGB frame [H, W, 3] uint8 of `qpos` [lanes, nq], each lane shifted by `lane_offsets` [lanes, 3]."""
        qpos = np.array(qpos, dtype=np.float64, ndmin=2)
        offsets = np.array(lane_offsets, dtype=np.float64).reshape(-1, 3)
        return self.submit(lambda rt: rt._render_now(model, qpos, offsets, camera or SideCamera()))

    def render_many(self, model: mujoco.MjModel, states: list[np.ndarray], lane_offsets: np.ndarray,
                    camera: SideCamera | None = None) -> Future:
        """A list of frames, one per entry of `states` (each [lanes, nq]), in one job (recordings)."""
        offsets = np.array(lane_offsets, dtype=np.float64).reshape(-1, 3)
        states = [np.array(s, dtype=np.float64, ndmin=2) for s in states]
        cam = camera or SideCamera()
        return self.submit(lambda rt: [rt._render_now(model, s, offsets, cam) for s in states])

    def close(self, timeout: float = 5.0) -> None:
        self._jobs.put(None)
        self._thread.join(timeout)

    # ---- render thread only ----
    def _run(self) -> None:
        while True:
            item = self._jobs.get()
            if item is None:
                break
            fn, future = item
            if not future.set_running_or_notify_cancel():
                continue
            try:
                future.set_result(fn(self))
            except BaseException as exc:  # handed to the caller, never kills the thread
                future.set_exception(exc)
        for entry in self._renderers.values():
            entry[2].close()
        self._renderers.clear()

    def _renderer_for(self, model: mujoco.MjModel, lanes: int) -> tuple[mujoco.MjModel, mujoco.Renderer,
                                                                        list[mujoco.MjData]]:
        # Keyed by id(model) while holding `model` itself, so the id cannot be reused by another model meanwhile.
        entry = self._renderers.get(id(model))
        if entry is None or entry[0] is not model or len(entry[3]) < lanes:
            if entry is not None:
                entry[2].close()
            while len(self._renderers) >= 2:  # the app renders one model at a time; drop the oldest
                oldest = next(iter(self._renderers))
                self._renderers.pop(oldest)[2].close()
            render_model = copy.deepcopy(model)  # visual settings only; the simulation's model stays untouched
            if self.fast:
                render_model.vis.quality.offsamples = 0
            renderer = mujoco.Renderer(render_model, self.height, self.width)
            if self.fast:
                renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
                renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
            entry = (model, render_model, renderer, [mujoco.MjData(render_model) for _ in range(max(lanes, 3))])
            self._renderers[id(model)] = entry
        return entry[1], entry[2], entry[3]

    @staticmethod
    def _base_height(model: mujoco.MjModel) -> float:
        """Height of the free-floating root in the model's initial pose (0.3 if the model has no free joint)."""
        if model.njnt and int(model.jnt_type[0]) == int(mujoco.mjtJoint.mjJNT_FREE):
            return float(model.qpos0[int(model.jnt_qposadr[0]) + 2])
        return 0.3

    def _render_now(self, model: mujoco.MjModel, qpos: np.ndarray, offsets: np.ndarray,
                    cam: SideCamera) -> np.ndarray:
        render_model, renderer, datas = self._renderer_for(model, len(qpos))
        for data, q in zip(datas, qpos):
            data.qpos[:] = q
            mujoco.mj_kinematics(render_model, data)
        centre = np.mean([datas[k].xpos[self.track_body] + offsets[k] for k in range(len(qpos))], axis=0)
        camera = mujoco.MjvCamera()
        camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        # Tall robots (a biped) get a proportionally farther camera: scale by the model's initial base height.
        scale = max(1.0, self._base_height(render_model) / 0.3) ** 0.75
        camera.lookat[:] = (centre[0], centre[1], cam.height * scale)
        camera.distance = cam.distance * scale + 0.7 * (len(qpos) - 1)
        camera.azimuth, camera.elevation = cam.azimuth, cam.elevation
        renderer.update_scene(datas[0], camera)
        scene = renderer.scene
        dynamic = int(mujoco.mjtCatBit.mjCAT_DYNAMIC)
        if np.any(offsets[0]):
            for i in range(scene.ngeom):
                if scene.geoms[i].category == dynamic:
                    scene.geoms[i].pos[:] = scene.geoms[i].pos + offsets[0]
        for k in range(1, len(qpos)):
            start = scene.ngeom
            mujoco.mjv_addGeoms(render_model, datas[k], renderer._scene_option, self._perturb, dynamic, scene)
            for i in range(start, scene.ngeom):
                scene.geoms[i].pos[:] = scene.geoms[i].pos + offsets[k]
        image = renderer.render()
        self.frames_rendered += 1
        return image
