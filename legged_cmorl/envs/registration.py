"""gymnasium ids of the tasks (`legged_cmorl/Quadruped-v0`, `legged_cmorl/Biped-v0`), registered on import.

Each id has the single env (`LeggedGymEnv`) as its entry point, the batched `gymnasium.vector.VectorEnv` view
(`LeggedVectorEnv`) as its vector entry point, and the task's episode length in steps as `max_episode_steps`.
gymnasium >= 1.0 loads no plugins by entry point, so `gymnasium.make("legged_cmorl:legged_cmorl/Quadruped-v0")`
(gymnasium imports the module named before the colon) is the way to make one without importing the package first.
"""

from __future__ import annotations

import tomllib

from legged_cmorl.envs.tasks import TASKS


def gym_id(task: str) -> str:
    return f"legged_cmorl/{task.capitalize()}-v0"


def episode_steps(task: str) -> int | None:
    """Control steps of one default episode: the task's episode_length_s over its robot's control_dt.

    The robot's robot.toml is read for that one number without compiling its MJCF (registration runs on every
    `import legged_cmorl`); None where the file cannot be read, and `make` then says what is wrong with it.
    """
    from legged_cmorl.robots import robots_dir

    config = TASKS[task].config
    try:
        control_dt = float(tomllib.loads((robots_dir() / config.robot / "robot.toml").read_text())["control_dt"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return int(round(config.episode_length_s / control_dt)) if control_dt > 0 else None


def register_gymnasium() -> None:
    """Register every task once (a second call changes nothing); nothing happens without gymnasium."""
    try:
        import gymnasium
    except ImportError:  # gymnasium is a dependency, but the batched env does not need it
        return
    for task in TASKS:
        env_id = gym_id(task)
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point="legged_cmorl.envs.gym_env:LeggedGymEnv",
                               vector_entry_point="legged_cmorl.envs.gym_vector:LeggedVectorEnv",
                               max_episode_steps=episode_steps(task), kwargs={"task": task})
