"""Explorer parts that need no browser: simplex sliders, primitive meshes, MJCF -> viser scene poses, front.json."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from apps.explorer import simplex
from apps.explorer.geometry import capsule_mesh, cylinder_mesh
from apps.explorer.runs import ExplorerError, read_front


# ---------------------------------------------------------------- simplex
@pytest.mark.parametrize("n", [2, 3, 4])
def test_set_weight_stays_on_simplex_and_keeps_ratios(n):
    rng = np.random.default_rng(n)
    for _ in range(50):
        w = rng.dirichlet(np.ones(n))
        i, v = int(rng.integers(n)), float(rng.uniform())
        out = simplex.set_weight(w, i, v)
        assert out.sum() == pytest.approx(1.0) and np.all(out >= 0)
        assert out[i] == pytest.approx(v)
        others_before, others_after = np.delete(w, i), np.delete(out, i)
        np.testing.assert_allclose(others_after / others_after.sum(), others_before / others_before.sum(), rtol=1e-9)


def test_set_weight_from_a_corner_shares_equally():
    out = simplex.set_weight(np.array([0.0, 0.0, 1.0]), 2, 0.4)
    np.testing.assert_allclose(out, [0.3, 0.3, 0.4])


def test_trade_off_round_trip_and_presets():
    w = simplex.from_trade_off(np.array([0.5, 0.5]), 0.8)
    np.testing.assert_allclose(w, [0.2, 0.8])
    assert simplex.trade_off(w) == pytest.approx(0.8)
    p = simplex.presets(3)
    assert set(p) == {"corner 0", "corner 1", "corner 2", "centre"}
    np.testing.assert_allclose(p["centre"], [1 / 3] * 3)
    np.testing.assert_allclose(simplex.normalise(np.zeros(3)), [1 / 3] * 3)


# ---------------------------------------------------------------- meshes
def _volume(vertices, faces):
    """Signed volume by the divergence theorem: positive only if every face winds outward."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def test_cylinder_and_capsule_meshes_are_closed_outward_and_the_right_size():
    r, h = 0.05, 0.2
    v, f = cylinder_mesh(r, h, segments=64)
    assert _volume(v, f) == pytest.approx(np.pi * r * r * 2 * h, rel=0.01)
    v, f = capsule_mesh(r, h, segments=64, cap_rings=16)
    assert _volume(v, f) == pytest.approx(np.pi * r * r * 2 * h + 4 / 3 * np.pi * r ** 3, rel=0.01)
    assert v[:, 2].max() == pytest.approx(h + r) and v[:, 2].min() == pytest.approx(-h - r)
    radial = np.hypot(v[:, 0], v[:, 1])
    assert radial.max() == pytest.approx(r, rel=1e-9)


# ---------------------------------------------------------------- scene stream
XML = """
<mujoco>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 0.1" rgba="0.3 0.3 0.3 1"/>
    <body name="a" pos="0 0 1">
      <freejoint/>
      <geom type="box" size="0.1 0.2 0.3" pos="0.1 0 0" euler="0 0.3 0" rgba="1 0 0 1"/>
      <geom type="capsule" size="0.05 0.2" pos="0 0.2 0" rgba="0 1 0 1"/>
      <body name="b" pos="0.3 0 0">
        <joint type="hinge" axis="0 1 0"/>
        <geom type="cylinder" size="0.04 0.1" pos="0 0 -0.1" rgba="0 0 1 1"/>
        <geom type="sphere" size="0.03" pos="0 0 -0.2"/>
        <geom type="ellipsoid" size="0.03 0.02 0.01" rgba="1 1 0 1"/>
        <geom type="box" size="0.01 0.01 0.01" group="4" rgba="1 1 1 1"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def _quat_mul(a, b):
    out = np.empty(4)
    mujoco.mju_mulQuat(out, np.asarray(a, float), np.asarray(b, float))
    return out


def test_scene_stream_poses_match_mujoco_geom_poses():
    import viser

    from apps.explorer.scene import SceneStream

    model = mujoco.MjModel.from_xml_string(XML)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    data.qpos[:3] = (0.4, -0.2, 0.9)
    quat = rng.normal(size=4)
    data.qpos[3:7] = quat / np.linalg.norm(quat)
    data.qpos[7] = 0.7
    mujoco.mj_kinematics(model, data)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        stream = SceneStream(server, model, lanes=2, lane_spacing=1.0)
        stream.update([data, data], follow=np.array([0.5, 0.25]))
        # group 4 is hidden (MuJoCo does not draw it by default); the plane is static, everything else moves.
        assert len(stream.drawn) == 1 + 2 * 5
        assert stream.static_geoms == [0]
        np.testing.assert_allclose(stream.root_frame.position, [-0.5, -0.25, 0.0])
        for k, lane in enumerate(stream.lanes):
            np.testing.assert_allclose(lane.frame.position, [0.0, -1.0 * k, 0.0])
            for g in range(1, 6):
                body = int(model.geom_bodyid[g])
                frame = lane.bodies[body]
                # Compose the streamed body pose with the geom's local pose: must land on MuJoCo's geom_xpos/xmat.
                rot = np.empty(9)
                mujoco.mju_quat2Mat(rot, frame.wxyz)
                world = rot.reshape(3, 3) @ model.geom_pos[g] + frame.position
                np.testing.assert_allclose(world, data.geom_xpos[g], atol=1e-9)
                wq = _quat_mul(frame.wxyz, model.geom_quat[g])
                mat = np.empty(9)
                mujoco.mju_quat2Mat(mat, wq)
                np.testing.assert_allclose(mat, data.geom_xmat[g], atol=1e-9)
    finally:
        server.stop()


def test_scene_messages_are_queued_on_viser_s_event_loop():
    """viser's sender wake-up is only safe from its own loop's thread: work handed over runs there, its errors come
    back to the caller, and from the loop itself it runs inline (no deadlock)."""
    import asyncio
    import threading

    import viser

    from apps.explorer.scene import on_event_loop

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        loop = server.get_event_loop()
        seen: list[int] = []
        on_event_loop(loop, lambda: seen.append(threading.get_ident()))
        async def loop_thread() -> int:
            return threading.get_ident()

        assert seen == [asyncio.run_coroutine_threadsafe(loop_thread(), loop).result(5)] != [threading.get_ident()]

        def fail() -> None:
            raise ValueError("bad pose")

        with pytest.raises(ValueError, match="bad pose"):
            on_event_loop(loop, fail)

        async def nested() -> list[str]:
            out: list[str] = []
            on_event_loop(loop, lambda: out.append("inline"))
            return out

        assert asyncio.run_coroutine_threadsafe(nested(), loop).result(5) == ["inline"]
    finally:
        server.stop()


# ---------------------------------------------------------------- front.json
def _front(tmp_path, **change):
    doc = {"task": "quadruped", "objective_names": ["a", "b"], "constraint_names": ["c"], "thresholds": [0.1],
           "objective_bounds": {"min": [0, 0], "max": [1, 1]},
           "points": [{"preference": [1, 0], "objectives": [0.9, 0.1], "costs": [0.0], "feasible": True,
                       "on_front": True, "extra": 1},
                      {"preference": [0, 1], "objectives": [0.2, 0.8], "costs": [0.3], "feasible": False,
                       "on_front": False}],
           "metrics": {"hypervolume": 0.5}}
    doc.update(change)
    file = tmp_path / "front.json"
    file.write_text(json.dumps(doc))
    return file


def test_read_front_uses_contract_keys_and_finds_nearest(tmp_path):
    front = read_front(_front(tmp_path), 2, 1)
    assert [p.on_front for p in front.points] == [True, False]
    assert front.nearest(np.array([0.2, 0.8])) == 1
    assert front.metrics["hypervolume"] == 0.5


def test_read_front_rejects_bad_files(tmp_path):
    with pytest.raises(ExplorerError, match="points\\[0\\]: expected preference and objectives of length 3"):
        read_front(_front(tmp_path), 3, 1)
    with pytest.raises(ExplorerError, match="points: expected at least one"):
        read_front(_front(tmp_path, points=[]), 2, 1)
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ExplorerError, match="not a readable JSON front"):
        read_front(tmp_path / "bad.json", 2, 1)
    doc = json.loads(_front(tmp_path).read_text())
    del doc["points"][0]["costs"]
    (tmp_path / "nocost.json").write_text(json.dumps(doc))
    with pytest.raises(ExplorerError, match="front.json format"):
        read_front(tmp_path / "nocost.json", 2, 1)
