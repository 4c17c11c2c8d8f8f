"""Baselines CoMOGA is compared with, trained and evaluated in the same framework (COMOGA.md, "Baselines").

* `ppo_lag`: stock rsl_rl PPO on w . r - lambda . c, one Dirichlet preference per env appended to its observation,
  Lagrange multipliers by projected dual ascent (`multipliers`) inside the env wrapper (`preference_env`).
* `loader`: lets `legged-cmorl eval` score a baseline run folder with the evaluation package.
* `curves`: learning curves from any run folder's metrics.jsonl (for `legged-cmorl bench learn`).

The CoMOGA-family baselines (LS, Lag, CAGrad-Lag) are step rules in `legged_cmorl.algo.aggregators`, trained by the
project's own trainer.
"""

from legged_cmorl.baselines.config import BaselineConfigError, PpoLagConfig
from legged_cmorl.baselines.loader import is_baseline_run, subject_from_baseline_run
from legged_cmorl.baselines.ppo_lag import main_from_train_args, ppo_lag_config, run, train_ppo_lag

__all__ = ["BaselineConfigError", "PpoLagConfig", "is_baseline_run", "subject_from_baseline_run",
           "main_from_train_args", "ppo_lag_config", "run", "train_ppo_lag"]
