"""Batched legged-locomotion tasks (`make`, `list_tasks`) and their gymnasium registrations.

    env = make("quadruped", num_envs=256, seed=0)            # or "biped"; overrides as keyword arguments
    obs = env.reset()
    obs, objectives, costs, terminated, truncated, info = env.step(actions)

Any registered MO-Gymnasium env is a task too, spelled "mo-gymnasium:ENV_ID" (`legged_cmorl.envs.mo_gymnasium`):

    env = make("mo-gymnasium:mo-halfcheetah-v5", num_envs=16, seed=0, cost=["velocity"])

Importing `legged_cmorl` (or this package) registers `legged_cmorl/Quadruped-v0` and `legged_cmorl/Biped-v0` with
gymnasium (`legged_cmorl.envs.registration`).
"""

from __future__ import annotations

from typing import Any

from legged_cmorl.envs.config import TaskConfig
from legged_cmorl.envs.env import LocomotionEnv
from legged_cmorl.envs.mo_gymnasium import is_mo_gymnasium_task
from legged_cmorl.envs.observation import ObsTerm
from legged_cmorl.envs.registration import register_gymnasium
from legged_cmorl.envs.tasks import TASKS, CommandRanges, TaskSpec, list_tasks, resolve_config, task_spec

__all__ = ["make", "list_tasks", "task_spec", "LocomotionEnv", "ObsTerm", "TaskConfig", "TaskSpec", "CommandRanges",
           "TASKS"]


def make(task: str = "quadruped", num_envs: int = 1, seed: int = 0, env_index_offset: int | None = None,
         physics: str = "mujoco", device: str | None = None, **overrides: Any) -> Any:
    """Build `num_envs` batched envs of `task` (a legged task, or `mo-gymnasium:ENV_ID`); unknown tasks or override
    keys raise ValueError naming them.

    Legged tasks only: `env_index_offset` is None (one random stream for the batch) or the global index of env 0,
    giving every env its own stream seeded from (seed, global index) (`envs.streams`; data-parallel training uses
    it); `physics` is "mujoco" (default) or "warp" (MuJoCo Warp on `device`: "cpu", "cuda", "cuda:1"; Warp's
    default when None), which needs the `warp` extra (docs/tasks.md, "Physics backends")."""
    from legged_cmorl.robots import load_robot

    if is_mo_gymnasium_task(task):
        from legged_cmorl.envs.mo_gymnasium import MoGymnasiumEnv

        if env_index_offset is not None or physics != "mujoco" or device is not None:
            raise ValueError(f"{task}: env_index_offset, physics and device are for the legged tasks; an "
                             f"MO-Gymnasium env steps gymnasium's own simulation and seeds env i with seed + i")
        return MoGymnasiumEnv(task, num_envs=num_envs, seed=seed, **overrides)

    config = resolve_config(task, overrides)
    robot = load_robot(config.robot)
    return LocomotionEnv(task_spec(task), robot, config, num_envs=num_envs, seed=seed,
                         env_index_offset=env_index_offset, physics=physics, device=device)


register_gymnasium()
