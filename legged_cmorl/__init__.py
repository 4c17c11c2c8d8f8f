"""legged-cmorl: constrained multi-objective RL (CoMOGA) for legged robots in MuJoCo.

Importing the package registers the tasks with gymnasium: `gymnasium.make("legged_cmorl/Quadruped-v0")`.
"""

__version__ = "0.1.0"

import legged_cmorl.envs  # noqa: E402,F401  (registers the gymnasium ids; see legged_cmorl.envs.registration)
