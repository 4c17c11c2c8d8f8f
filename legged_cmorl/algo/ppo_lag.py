"""PPO-Lagrangian (ppo-lag): stock rsl_rl PPO on w . r - lambda . c, with w in the observation.

The algorithm is rsl_rl's PPO and `OnPolicyRunner`, untouched; what is Lagrangian lives in the env it trains on
(`legged_cmorl.algo.ppo_lag_env.PreferenceLagrangianVecEnv`) and the multipliers (`legged_cmorl.algo.multipliers`).
This module owns its settings (the `ppo_lag` config section) and the rsl_rl `train_cfg` they become. Where a setting
shares a meaning with the CoMOGA family's (gamma, GAE lambda, fall cost, cost margin, Dirichlet preferences) its
default is the same; PPO's own settings are rsl_rl's defaults for legged robots.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from legged_cmorl.algo.modules import NetworkConfig
from legged_cmorl.algo.registry import Algorithm
from legged_cmorl.envs.rsl_rl_env import MIRROR_AUGMENTATION
from legged_cmorl.settings import Check


@dataclass
class PpoLagSettings:
    """The `ppo_lag` config section: PPO's settings (rsl_rl's names) and the Lagrangian's."""

    gamma: float = 0.99
    lam: float = 0.95
    learning_rate: float = 1e-3
    num_learning_epochs: int = 5
    num_mini_batches: int = 4
    clip_param: float = 0.2
    value_loss_coef: float = 1.0
    # rsl_rl's legged-robot default is 0.01; on these tasks an entropy bonus grows the action std until the robot
    # stops walking, so none by default
    entropy_coef: float = 0.0
    desired_kl: float = 0.01
    schedule: str = "adaptive"
    max_grad_norm: float = 1.0
    dirichlet_alpha: float = 1.0
    # lambda <- max(0, lambda + multiplier_lr * (c_mean - d)), per iteration, costs and thresholds per step
    multiplier_lr: float = 0.05
    multiplier_init: float = 0.0
    fall_cost: float = 1.0
    # the multipliers chase d * (1 - cost_margin), as comoga.cost_margin (same margin, same comparison)
    cost_margin: float = 0.15
    # rsl_rl's symmetry extension: every mini-batch also holds the left/right mirror image of its states and actions
    # (`legged_cmorl.envs.rsl_rl_env.mirror_augmentation`), the counterpart of comoga.mirror_augmentation
    mirror_augmentation: bool = False


def ppo_lag_checks(p: PpoLagSettings, num_envs: int, steps_per_env: int) -> list[Check]:
    """The range of every `ppo_lag.*` setting (the batch size bounds the minibatch count)."""
    return [
        (0.0 < p.gamma < 1.0, "ppo_lag.gamma", "a number in (0, 1)", p.gamma),
        (0.0 <= p.lam <= 1.0, "ppo_lag.lam", "a number in [0, 1]", p.lam),
        (p.learning_rate > 0, "ppo_lag.learning_rate", "a number > 0", p.learning_rate),
        (p.num_learning_epochs >= 1, "ppo_lag.num_learning_epochs", "an integer >= 1", p.num_learning_epochs),
        (1 <= p.num_mini_batches <= num_envs * steps_per_env, "ppo_lag.num_mini_batches",
         "an integer in [1, num_envs * steps_per_env]", p.num_mini_batches),
        (p.clip_param > 0, "ppo_lag.clip_param", "a number > 0", p.clip_param),
        (p.value_loss_coef >= 0, "ppo_lag.value_loss_coef", "a number >= 0", p.value_loss_coef),
        (p.entropy_coef >= 0, "ppo_lag.entropy_coef", "a number >= 0", p.entropy_coef),
        (p.desired_kl > 0, "ppo_lag.desired_kl", "a number > 0", p.desired_kl),
        (p.schedule in ("adaptive", "fixed"), "ppo_lag.schedule", "'adaptive' or 'fixed'", p.schedule),
        (p.max_grad_norm > 0, "ppo_lag.max_grad_norm", "a number > 0", p.max_grad_norm),
        (p.dirichlet_alpha > 0, "ppo_lag.dirichlet_alpha", "a number > 0", p.dirichlet_alpha),
        (p.multiplier_lr > 0, "ppo_lag.multiplier_lr", "a number > 0", p.multiplier_lr),
        (p.multiplier_init >= 0, "ppo_lag.multiplier_init", "a number >= 0", p.multiplier_init),
        (p.fall_cost >= 0, "ppo_lag.fall_cost", "a number >= 0", p.fall_cost),
        (0.0 <= p.cost_margin < 1.0, "ppo_lag.cost_margin", "a share in [0, 1)", p.cost_margin),
    ]


def rsl_rl_train_cfg(p: PpoLagSettings, network: NetworkConfig, steps_per_env: int, save_interval: int
                     ) -> dict[str, Any]:
    """The OnPolicyRunner `train_cfg` dict (JSON-serialisable; kept in config.json so eval can rebuild the actor)."""
    net = network
    return {
        "num_steps_per_env": steps_per_env,
        "save_interval": save_interval,
        "obs_groups": {"actor": ["policy"], "critic": ["policy"]},
        "algorithm": {
            "class_name": "PPO", "num_learning_epochs": p.num_learning_epochs, "num_mini_batches": p.num_mini_batches,
            "clip_param": p.clip_param, "gamma": p.gamma, "lam": p.lam, "value_loss_coef": p.value_loss_coef,
            "entropy_coef": p.entropy_coef, "learning_rate": p.learning_rate, "max_grad_norm": p.max_grad_norm,
            "schedule": p.schedule, "desired_kl": p.desired_kl,
            **({"symmetry_cfg": {"use_data_augmentation": True, "use_mirror_loss": False,
                                 "data_augmentation_func": MIRROR_AUGMENTATION}} if p.mirror_augmentation else {}),
        },
        "actor": {"class_name": "MLPModel", "hidden_dims": list(net.actor_hidden), "activation": net.activation,
                  "obs_normalization": True,
                  "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": net.init_std}},
        "critic": {"class_name": "MLPModel", "hidden_dims": list(net.critic_hidden), "activation": net.activation,
                   "obs_normalization": True},
        "logger": "tensorboard",
    }


ALGORITHMS = (Algorithm("ppo-lag", "stock rsl_rl PPO on w . r - lambda . c, preference in the observation",
                        trainer="rsl_rl"),)
