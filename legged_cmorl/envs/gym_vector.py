"""`LeggedVectorEnv`: the batched `LocomotionEnv` as a `gymnasium.vector.VectorEnv`, for libraries that take one.

    envs = gymnasium.make_vec("legged_cmorl/Quadruped-v0", num_envs=64, vectorization_mode="vector_entry_point")
    obs, info = envs.reset(seed=0)
    obs, rewards, terminations, truncations, info = envs.step(envs.action_space.sample())

One MuJoCo batch steps every env in one call (no Python loop over envs, unlike `SyncVectorEnv` of single envs).
Conventions: rewards are [num_envs, N] objective vectors (MO-Gymnasium's `MOSyncVectorEnv` convention);
`info["cost"]` is [num_envs, M]; ended envs reset in the same step (`AutoresetMode.SAME_STEP`), their last
observation in `info["final_obs"]` (an object array, None for envs that did not end) with the mask
`info["_final_obs"]`. The action box is the single env's (`LeggedGymEnv`, +-`action_bound` per joint).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space


class LeggedVectorEnv(VectorEnv):
    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, task: str = "quadruped", num_envs: int = 1, seed: int = 0, action_bound: float = 1.0,
                 render_mode: str | None = None, max_episode_steps: int | None = None, **overrides: Any) -> None:
        from legged_cmorl.envs import make

        if render_mode is not None:
            raise ValueError(f"render_mode: expected None (render a single env, LeggedGymEnv), got {render_mode!r}")
        self.env = make(task, num_envs=num_envs, seed=seed, **overrides)
        # The batch truncates episodes itself: at max_episode_steps (gymnasium.make_vec passes the spec's, 1000,
        # unless given another) when no episode_length_s override says otherwise.
        if (max_episode_steps is not None and max_episode_steps != self.env.max_episode_steps
                and "episode_length_s" not in overrides):
            self.env.close()
            self.env = make(task, num_envs=num_envs, seed=seed, **overrides,
                            episode_length_s=max_episode_steps * self.env.control_dt)
        clip = float(self.env.config.action_clip)
        if not 0 < float(action_bound) <= clip:
            raise ValueError(f"action_bound: expected a number in (0, {clip:g}], got {action_bound!r}")
        self.num_envs = self.env.num_envs
        self.render_mode = None
        self.single_observation_space = spaces.Box(-np.inf, np.inf, (self.env.obs_dim,), np.float32)
        self.single_action_space = spaces.Box(-float(action_bound), float(action_bound), (self.env.action_dim,),
                                              np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        bounds = self.env.objective_bounds
        self.reward_space = spaces.Box(bounds[:, 0], bounds[:, 1], (self.env.num_objectives,), np.float32)
        self.reward_dim = self.env.num_objectives

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs = self.env.reset(seed=seed)
        if seed is not None:
            self.action_space.seed(seed)
        return obs, {"command": self.env.commands, "_command": np.ones(self.num_envs, dtype=bool)}

    def step(self, actions):
        a = np.asarray(actions, dtype=np.float32)
        if a.shape != self.action_space.shape:
            raise ValueError(f"actions: expected shape {self.action_space.shape}, got {a.shape}")
        obs, objectives, costs, terminated, truncated, raw = self.env.step(a)
        every = np.ones(self.num_envs, dtype=bool)
        info: dict[str, Any] = {"cost": costs, "_cost": every, "power": raw["power"], "_power": every,
                                "invalid_action": raw["invalid_action"], "_invalid_action": every,
                                "physics_reset": raw["physics_reset"], "_physics_reset": every}
        ended = terminated | truncated
        if ended.any():
            final = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(ended):
                final[i] = raw["final_obs"][i]
            info["final_obs"], info["_final_obs"] = final, ended.copy()
        return obs, objectives, terminated, truncated, info

    def close_extras(self, **kwargs: Any) -> None:
        self.env.close()
