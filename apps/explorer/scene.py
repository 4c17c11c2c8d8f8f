"""Stream any MjModel's geoms to viser as primitive nodes, and move them from MjData every frame.

The browser renders the scene itself, so the server only sends body poses: one viser frame per moving body (its
geoms are children with fixed local poses), which keeps a frame update at ~2 messages per body instead of per geom.
Several robots ("lanes") share one scene, each offset sideways. All nodes hang under one root frame; following the
robot moves that root the other way, so every browser's camera keeps its own orbit and nobody's drag is overridden.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from .geometry import capsule_mesh, cylinder_mesh

VISIBLE_GROUPS = (0, 1, 2)  # what MuJoCo's own viewer draws by default
PLANE_EXTENT = 40.0  # m, the half size drawn for an infinite (size 0) plane
LOOP_TIMEOUT_S = 5.0  # the longest a frame waits for viser's event loop to apply it


def on_event_loop(loop: asyncio.AbstractEventLoop, work: Callable[[], None], timeout: float = LOOP_TIMEOUT_S) -> None:
    """Run `work` on viser's event loop and wait for it.

    viser wakes its per-client senders through an asyncio.Event that it sets from whichever thread queues a message;
    from the simulation thread that races the loop removing a disconnecting client's waiter ("deque mutated during
    iteration"), and the frame is lost half way. Queued from the loop's own thread the same messages are safe.
    """
    try:
        if asyncio.get_running_loop() is loop:
            work()
            return
    except RuntimeError:  # no loop runs in this thread: the usual case
        pass
    done: concurrent.futures.Future[None] = concurrent.futures.Future()

    def run() -> None:
        try:
            work()
        except BaseException as exc:  # handed to the waiting thread
            done.set_exception(exc)
        else:
            done.set_result(None)

    loop.call_soon_threadsafe(run)
    done.result(timeout=timeout)


def geom_rgba(model: mujoco.MjModel, g: int) -> np.ndarray:
    """The colour MuJoCo draws: the material's when the geom has one, else the geom's own rgba."""
    mat = int(model.geom_matid[g])
    return np.asarray(model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g], dtype=np.float64)


def visible_geoms(model: mujoco.MjModel) -> list[int]:
    return [g for g in range(model.ngeom)
            if int(model.geom_group[g]) in VISIBLE_GROUPS and geom_rgba(model, g)[3] > 0.0]


def _rgb(rgba: np.ndarray) -> tuple[int, int, int]:
    return tuple(int(round(255 * float(np.clip(c, 0.0, 1.0)))) for c in rgba[:3])  # type: ignore[return-value]


def add_geom(scene, name: str, model: mujoco.MjModel, g: int, position, wxyz) -> object | None:
    """One viser node for geom `g` at the given pose (parent frame). Returns None for types not drawn (hfield, sdf)."""
    kind = int(model.geom_type[g])
    size = np.asarray(model.geom_size[g], dtype=np.float64)
    rgba = geom_rgba(model, g)
    style = dict(color=_rgb(rgba), opacity=None if rgba[3] >= 1.0 else float(rgba[3]), position=position, wxyz=wxyz)
    T = mujoco.mjtGeom
    if kind == T.mjGEOM_BOX:
        return scene.add_box(name, dimensions=tuple(2.0 * size), **style)
    if kind == T.mjGEOM_SPHERE:
        return scene.add_icosphere(name, radius=float(size[0]), subdivisions=2, **style)
    if kind == T.mjGEOM_ELLIPSOID:
        return scene.add_icosphere(name, radius=1.0, subdivisions=2, scale=tuple(size), **style)
    if kind == T.mjGEOM_CAPSULE:
        vertices, faces = capsule_mesh(float(size[0]), float(size[1]))
        return scene.add_mesh_simple(name, vertices, faces, **style)
    if kind == T.mjGEOM_CYLINDER:
        vertices, faces = cylinder_mesh(float(size[0]), float(size[1]))
        return scene.add_mesh_simple(name, vertices, faces, **style)
    if kind == T.mjGEOM_MESH:
        mesh = int(model.geom_dataid[g])
        v0, nv = int(model.mesh_vertadr[mesh]), int(model.mesh_vertnum[mesh])
        f0, nf = int(model.mesh_faceadr[mesh]), int(model.mesh_facenum[mesh])
        return scene.add_mesh_simple(name, np.asarray(model.mesh_vert[v0:v0 + nv]),
                                     np.asarray(model.mesh_face[f0:f0 + nf]), flat_shading=True, **style)
    if kind == T.mjGEOM_PLANE:
        # A thin box (opaque, depth-tested like the robot) plus grid lines just above it; viser's grid plane alone
        # is drawn as a transparent layer that washes out whatever stands on it.
        half = [float(s) if s > 0 else PLANE_EXTENT for s in size[:2]]
        floor = scene.add_frame(name, show_axes=False, position=position, wxyz=wxyz)
        scene.add_box(f"{name}/slab", dimensions=(2 * half[0], 2 * half[1], 0.002), position=(0.0, 0.0, -0.0011),
                      color=_rgb(np.clip(rgba * 0.45, 0.0, 1.0)), cast_shadow=False, receive_shadow=0.4)
        scene.add_grid(f"{name}/lines", width=2 * half[0], height=2 * half[1], plane="xy", cell_size=0.5,
                       section_size=1.0, plane_opacity=0.0, cell_color=(150, 160, 170),
                       section_color=(200, 205, 215), position=(0.0, 0.0, 0.0005))
        return floor
    return None


@dataclass
class _Lane:
    frame: object
    bodies: dict[int, object] = field(default_factory=dict)


class SceneStream:
    """The viser nodes of `lanes` copies of one model; `update(datas)` moves them to the given MjData poses."""

    def __init__(self, server, model: mujoco.MjModel, lanes: int, lane_spacing: float = 1.0,
                 root: str = "/explorer") -> None:
        self.server, self.model, self.root = server, model, root
        self.lane_offsets = np.array([[0.0, -lane_spacing * k, 0.0] for k in range(lanes)])
        self.root_frame = server.scene.add_frame(root, show_axes=False)
        geoms = visible_geoms(model)
        self.static_geoms = [g for g in geoms if int(model.geom_bodyid[g]) == 0 or _is_static(model, g)]
        moving = [g for g in geoms if g not in self.static_geoms]
        self.moving_bodies = sorted({int(model.geom_bodyid[g]) for g in moving})
        self.drawn: list[str] = []
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        for g in self.static_geoms:
            name = f"{root}/world/g{g}"
            wxyz = np.empty(4)
            mujoco.mju_mat2Quat(wxyz, data.geom_xmat[g])
            if add_geom(server.scene, name, model, g, data.geom_xpos[g].copy(), wxyz) is not None:
                self.drawn.append(name)
        self.lanes: list[_Lane] = []
        for k in range(lanes):
            lane = _Lane(server.scene.add_frame(f"{root}/lane{k}", show_axes=False, position=self.lane_offsets[k]))
            for b in self.moving_bodies:
                lane.bodies[b] = server.scene.add_frame(f"{root}/lane{k}/b{b}", show_axes=False)
            for g in moving:
                name = f"{root}/lane{k}/b{int(model.geom_bodyid[g])}/g{g}"
                if add_geom(server.scene, name, model, g, model.geom_pos[g].copy(), model.geom_quat[g].copy()):
                    self.drawn.append(name)
            self.lanes.append(lane)
        self.updates = 0

    def update(self, datas: list[mujoco.MjData], follow: np.ndarray | None = None) -> None:
        """Move every lane's bodies to its MjData (kinematics must be current); `follow` = world xy to centre on.

        The poses are queued on viser's event loop (`on_event_loop`), one atomic group per frame."""
        def move() -> None:
            with self.server.atomic():
                for lane, data in zip(self.lanes, datas):
                    for b, frame in lane.bodies.items():
                        frame.position = data.xpos[b]
                        frame.wxyz = data.xquat[b]
                if follow is not None:
                    self.root_frame.position = (-float(follow[0]), -float(follow[1]), 0.0)

        on_event_loop(self.server.get_event_loop(), move)
        self.updates += 1

    def remove(self) -> None:
        self.root_frame.remove()


def _is_static(model: mujoco.MjModel, g: int) -> bool:
    """A geom on a body welded (no joints up the chain) to the world never moves."""
    body = int(model.geom_bodyid[g])
    while body != 0:
        if int(model.body_jntnum[body]) > 0:
            return False
        body = int(model.body_parentid[body])
    return True
