"""A gymnasium single env per task (MO-Gymnasium convention): vector reward of length N, `info["cost"]` of length M.

Registered as `legged_cmorl/Quadruped-v0` and `legged_cmorl/Biped-v0` on `import legged_cmorl`:

    env = gymnasium.make("legged_cmorl/Quadruped-v0", randomize=False)   # other keyword arguments are task overrides
    env = gymnasium.make("legged_cmorl/Quadruped-v0", render_mode="rgb_array")   # MUJOCO_GL=egl without a display

It wraps a one-env `LocomotionEnv`. The batched env resets ended envs by itself; here an ended step returns the
finished episode's last observation, and the next `reset()` starts the new episode, as gymnasium expects. Since the
batched env has already reset the robot by then, `render()` after the ending step shows the state one step before the
end (the last one there is).

The action space is a box of +-`action_bound` (default 1): one unit moves a joint's PD target by the robot's
`action_scale` (0.25 rad for both robots) from the default pose, so `action_space.sample()` and clipping wrappers stay
near the pose. Actions beyond the box are applied as the batched env applies them, clipped at +-`action_clip` (10),
which is the range the policies trained here use.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces


class TrackingCamera:
    """`mujoco.Renderer` frames of env 0 from a camera that follows the robot's base (side-on, a little above)."""

    def __init__(self, model: Any, base_body: int, width: int, height: int) -> None:
        import mujoco

        self.model = model
        self.data = mujoco.MjData(model)
        self.renderer = mujoco.Renderer(model, height=height, width=width)
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        self.camera.trackbodyid = base_body
        self.camera.distance, self.camera.azimuth, self.camera.elevation = 1.6, 90.0, -20.0

    def frame(self, qpos: np.ndarray) -> np.ndarray:
        import mujoco

        self.data.qpos[:] = qpos
        mujoco.mj_forward(self.model, self.data)
        self.renderer.update_scene(self.data, self.camera)
        return self.renderer.render()

    def close(self) -> None:
        self.renderer.close()


class LeggedGymEnv(gymnasium.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, task: str = "quadruped", render_mode: str | None = None, action_bound: float = 1.0,
                 render_width: int = 480, render_height: int = 360, **overrides: Any):
        from legged_cmorl.envs import make

        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode: expected None or one of {self.metadata['render_modes']}, "
                             f"got {render_mode!r}")
        self.env = make(task, num_envs=1, seed=0, **overrides)
        clip = float(self.env.config.action_clip)
        if not 0 < float(action_bound) <= clip:
            raise ValueError(f"action_bound: expected a number in (0, {clip:g}] (the env clips at action_clip "
                             f"{clip:g}), got {action_bound!r}")
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.env.control_dt))}
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.env.obs_dim,), np.float32)
        self.action_space = spaces.Box(-float(action_bound), float(action_bound), (self.env.action_dim,), np.float32)
        bounds = self.env.objective_bounds
        self.reward_space = spaces.Box(bounds[:, 0], bounds[:, 1], (self.env.num_objectives,), np.float32)
        self.cost_space = spaces.Box(0.0, 1.0, (self.env.num_constraints,), np.float32)
        self.reward_dim = self.env.num_objectives
        self._render_size = (int(render_width), int(render_height))
        self._camera: TrackingCamera | None = None
        self._shown_qpos = np.array(self.env.qpos[0])  # what render() draws

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs = self.env.reset(seed=seed)
        self._shown_qpos = np.array(self.env.qpos[0])
        return obs[0], {"command": self.env.commands[0]}

    def step(self, action):
        a = np.asarray(action, dtype=np.float32)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action: expected shape {self.action_space.shape}, got {a.shape}")
        obs, objectives, costs, terminated, truncated, info = self.env.step(a[None, :])
        ended = bool(terminated[0] or truncated[0])
        out_obs = info["final_obs"][0] if ended else obs[0]
        if not ended:  # an ended episode's robot is already back home: keep showing its last state before that
            self._shown_qpos = np.array(self.env.qpos[0])
        step_info = {"cost": costs[0], "invalid_action": bool(info["invalid_action"][0]),
                     "physics_reset": bool(info["physics_reset"][0]), "power": float(info["power"][0])}
        return out_obs, objectives[0], bool(terminated[0]), bool(truncated[0]), step_info

    def render(self) -> np.ndarray | None:
        """An RGB frame [H, W, 3] uint8 of the robot (render_mode "rgb_array"), else None."""
        if self.render_mode != "rgb_array":
            return None
        if self._camera is None:
            width, height = self._render_size
            self._camera = TrackingCamera(self.env.model, self.env.model.body(self.env.robot.base_body).id, width,
                                          height)
        return self._camera.frame(self._shown_qpos)

    def close(self):
        if self._camera is not None:
            self._camera.close()
            self._camera = None
        if self.env is not None:
            self.env.close()
