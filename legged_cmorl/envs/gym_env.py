"""A gymnasium single env per task (MO-Gymnasium convention): vector reward of length N, `info["cost"]` of length M.

Registered as `legged_cmorl/Quadruped-v0` and `legged_cmorl/Biped-v0` when `legged_cmorl.envs` is imported:

    env = gymnasium.make("legged_cmorl/Quadruped-v0", randomize=False)   # keyword arguments are task overrides

It wraps a one-env `LocomotionEnv`. The batched env resets ended envs by itself; here an ended step returns the
finished episode's last observation, and the next `reset()` starts the new episode, as gymnasium expects.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces


class LeggedGymEnv(gymnasium.Env):
    metadata = {"render_modes": [], "render_fps": 50}

    def __init__(self, task: str = "quadruped", render_mode: str | None = None, **overrides: Any):
        from legged_cmorl.envs import make

        if render_mode is not None:
            raise ValueError(f"render_mode: expected None (render with the explorer), got {render_mode!r}")
        self.env = make(task, num_envs=1, seed=0, **overrides)
        self.render_mode = None
        clip = float(self.env.config.action_clip)
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.env.obs_dim,), np.float32)
        self.action_space = spaces.Box(-clip, clip, (self.env.action_dim,), np.float32)
        bounds = self.env.objective_bounds
        self.reward_space = spaces.Box(bounds[:, 0], bounds[:, 1], (self.env.num_objectives,), np.float32)
        self.cost_space = spaces.Box(0.0, 1.0, (self.env.num_constraints,), np.float32)
        self.reward_dim = self.env.num_objectives

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs = self.env.reset(seed=seed)
        return obs[0], {"command": self.env.commands[0]}

    def step(self, action):
        a = np.asarray(action, dtype=np.float32).reshape(1, -1)
        obs, objectives, costs, terminated, truncated, info = self.env.step(a)
        ended = bool(terminated[0] or truncated[0])
        out_obs = info["final_obs"][0] if ended else obs[0]
        step_info = {"cost": costs[0], "invalid_action": bool(info["invalid_action"][0]),
                     "physics_reset": bool(info["physics_reset"][0]), "power": float(info["power"][0])}
        return out_obs, objectives[0], bool(terminated[0]), bool(truncated[0]), step_info

    def close(self):
        if self.env is not None:
            self.env.close()
