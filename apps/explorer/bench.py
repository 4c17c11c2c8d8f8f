"""`legged-cmorl bench explore --json`: can the explorer keep up in real time on this machine?

Figures, each with its baseline measured in this process:
  * live loop (policy + env step + recording buffer + scene streaming at the page's rate), 1 and 3 robots, as a
    real-time factor, against the bare batched env step with zero actions (the physics floor);
  * scene updates/s (viser pose messages for every moving body of every robot);
  * headless side-view frames/s at 640x480 from the render thread, fast settings (what the page uses) against
    MuJoCo's default quality (shadows, reflections, MSAA) on the same thread.
Targets: >= 1x real time with 3 robots, >= 15 frames/s.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import tempfile
import time

os.environ.setdefault("MUJOCO_GL", "egl")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run", nargs="?", default=None, metavar="RUN_DIR",
                        help="policy to drive the robots (default: the shipped one, else an untrained actor)")
    parser.add_argument("--task", default="quadruped")
    parser.add_argument("--seconds", type=float, default=3.0, help="wall time per measurement (default 3)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _timed(fn, seconds: float) -> tuple[int, float]:
    """Call fn() repeatedly for about `seconds`; returns (calls, wall seconds)."""
    fn()  # warm-up (first torch call, first render compiles shaders)
    count, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        fn()
        count += 1
    return count, time.perf_counter() - start


def main(args: argparse.Namespace) -> int:
    import mujoco
    import numpy as np
    import torch
    import viser

    from legged_cmorl.policy import load_policy, shipped_policy_dir

    from .recording import StateBuffer
    from .render import RenderThread, SideCamera
    from .scene import SceneStream
    from .sim import LiveSim
    from .untrained import write_untrained_run

    torch.set_num_threads(1)  # what the explorer does: a batch of 1-3 observations gains nothing from more
    source = args.run
    tmp = None
    if source is None:
        try:
            source = str(shipped_policy_dir(args.task))
        except Exception:
            tmp = tempfile.TemporaryDirectory(prefix="bench-explore-")
            source = str(write_untrained_run(os.path.join(tmp.name, "untrained"), task=args.task))
    policy = load_policy(source)
    result: dict = {"benchmark": "explore", "task": policy.task, "policy": policy.meta.get("algo"),
                    "seconds_per_figure": args.seconds}
    with contextlib.redirect_stdout(sys.stderr):  # viser's banner must not break the JSON on stdout
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    scene_hz = 30.0
    try:
        for lanes in (1, 3):
            sim = LiveSim(policy, lanes=lanes)
            sim.set_command(vx=0.5)
            scene = SceneStream(server, sim.model, lanes, root=f"/bench{lanes}")
            buffer = StateBuffer(10.0, 30)
            every = max(1, int(round(1.0 / (scene_hz * sim.control_dt))))

            def live_step() -> None:
                sim.step()
                buffer.offer(sim.sim_time, sim.qpos())
                if sim.steps % every == 0:
                    scene.update(sim.kinematics(), np.zeros(2))

            steps, wall = _timed(live_step, args.seconds)
            zeros = np.zeros((lanes, sim.env.action_dim), np.float32)
            raw_steps, raw_wall = _timed(lambda: sim.env.step(zeros), args.seconds)
            datas = sim.kinematics()
            updates, update_wall = _timed(lambda: scene.update(datas, np.zeros(2)), min(args.seconds, 1.5))
            live_rtf = steps * sim.control_dt / wall
            raw_rtf = raw_steps * sim.control_dt / raw_wall
            result[f"robots_{lanes}"] = {
                "live_steps_per_s": round(steps / wall, 1), "live_real_time_factor": round(live_rtf, 2),
                "env_only_real_time_factor": round(raw_rtf, 2), "live_vs_env_only": round(live_rtf / raw_rtf, 3),
                "scene_updates_per_s": round(updates / update_wall, 1),
                "scene_messages_per_update": 2 * len(scene.moving_bodies) * lanes,
            }
            scene.remove()
            sim.env.close()

        model = LiveSim(policy, lanes=1).model
        qpos = np.array(model.qpos0)[None, :]
        offsets3 = np.array([[0.0, -0.8 * k, 0.0] for k in range(3)])
        fast = RenderThread(640, 480, fast=True)
        slow = RenderThread(640, 480, fast=False)
        try:
            def frames_per_s(thread: RenderThread, q, offsets) -> float:
                n, wall = _timed(lambda: thread.render(model, q, offsets, SideCamera()).result(), args.seconds)
                return n / wall

            fast1 = frames_per_s(fast, qpos, np.zeros((1, 3)))
            fast3 = frames_per_s(fast, np.repeat(qpos, 3, axis=0), offsets3)
            default1 = frames_per_s(slow, qpos, np.zeros((1, 3)))
        finally:
            fast.close()
            slow.close()
        result["render_640x480"] = {
            "frames_per_s_1_robot": round(fast1, 1), "frames_per_s_3_robots": round(fast3, 1),
            "default_quality_frames_per_s": round(default1, 1), "fast_vs_default": round(fast1 / default1, 2),
            "gl": os.environ.get("MUJOCO_GL"), "mujoco": mujoco.__version__,
        }
        result["targets"] = {
            "real_time_with_3_robots": result["robots_3"]["live_real_time_factor"] >= 1.0,
            "render_15_fps": fast1 >= 15.0,
        }
        result["cpu_count"] = os.cpu_count()
        result["load_average_1min"] = round(os.getloadavg()[0], 2)
    finally:
        with contextlib.redirect_stdout(sys.stderr):
            server.stop()
        if tmp is not None:
            tmp.cleanup()
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key}: {value}")
    return 0
