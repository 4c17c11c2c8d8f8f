"""Configuration of the PPO-Lagrangian baseline: plain dataclasses saved in RUN_DIR/config.json.

The defaults match the CoMOGA trainer's where the two share a meaning (`legged_cmorl.runner.config`): 512 envs x 24
steps per iteration, gamma 0.99, GAE lambda 0.95, fall cost 1, Dirichlet(1) preferences, [128, 128] ELU networks
with initial std 1, one torch thread. PPO's own settings are rsl_rl's defaults for legged robots.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from typing import Any

from legged_cmorl.algo.modules import NetworkConfig
from legged_cmorl.runner.config import (ConfigError, RunConfig, apply_dotted_overrides, check_settings, fill_sections,
                                        network_checks, run_checks)


# One error type for every config: the baselines take `--set` exactly as the CoMOGA trainer does.
BaselineConfigError = ConfigError


@dataclass
class PpoLagSettings:
    gamma: float = 0.99
    lam: float = 0.95
    learning_rate: float = 1e-3
    num_learning_epochs: int = 5
    num_mini_batches: int = 4
    clip_param: float = 0.2
    value_loss_coef: float = 1.0
    entropy_coef: float = 0.0  # 0.01 with std 1.0 grew the std to 1.27 and the quadruped stood; 0.0 with std 0.5 walked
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


@dataclass
class PpoLagConfig:
    # the run and network sections are the CoMOGA trainer's own, so "same budget, same networks" is one definition
    run: RunConfig = field(default_factory=lambda: RunConfig(algo="ppo-lag"))
    ppo_lag: PpoLagSettings = field(default_factory=PpoLagSettings)
    network: NetworkConfig = field(default_factory=NetworkConfig)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "PpoLagConfig":
        """Rebuild from config.json's sections (other top-level keys, e.g. "rsl_rl", are ignored)."""
        return fill_sections(cls(), data, validate, sections=("run", "ppo_lag", "network"))


def apply_overrides(config: PpoLagConfig, overrides: list[str]) -> PpoLagConfig:
    """`KEY=VALUE` strings, as `legged-cmorl train --set`."""
    return apply_dotted_overrides(config, overrides, validate)


def validate(config: PpoLagConfig) -> None:
    """Every number finite and each setting in its range (the run and network checks are the trainer's own)."""
    run, p = config.run, config.ppo_lag
    checks = [(run.algo == "ppo-lag", "run.algo", "'ppo-lag'", run.algo)] + run_checks(run) + [
        (run.iterations >= 1, "run.iterations", "an integer >= 1", run.iterations),
        (0.0 < p.gamma < 1.0, "ppo_lag.gamma", "a number in (0, 1)", p.gamma),
        (0.0 <= p.lam <= 1.0, "ppo_lag.lam", "a number in [0, 1]", p.lam),
        (p.learning_rate > 0, "ppo_lag.learning_rate", "a number > 0", p.learning_rate),
        (p.num_learning_epochs >= 1, "ppo_lag.num_learning_epochs", "an integer >= 1", p.num_learning_epochs),
        (1 <= p.num_mini_batches <= run.num_envs * run.steps_per_env, "ppo_lag.num_mini_batches",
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
    ] + network_checks(config.network)
    check_settings(config, checks)


def rsl_rl_train_cfg(config: PpoLagConfig) -> dict[str, Any]:
    """The OnPolicyRunner `train_cfg` dict (JSON-serialisable; kept in config.json so eval can rebuild the actor)."""
    p, net = config.ppo_lag, config.network
    return {
        "num_steps_per_env": config.run.steps_per_env,
        "save_interval": config.run.save_interval,
        "obs_groups": {"actor": ["policy"], "critic": ["policy"]},
        "algorithm": {
            "class_name": "PPO", "num_learning_epochs": p.num_learning_epochs, "num_mini_batches": p.num_mini_batches,
            "clip_param": p.clip_param, "gamma": p.gamma, "lam": p.lam, "value_loss_coef": p.value_loss_coef,
            "entropy_coef": p.entropy_coef, "learning_rate": p.learning_rate, "max_grad_norm": p.max_grad_norm,
            "schedule": p.schedule, "desired_kl": p.desired_kl,
        },
        "actor": {"class_name": "MLPModel", "hidden_dims": list(net.actor_hidden), "activation": net.activation,
                  "obs_normalization": True,
                  "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": net.init_std}},
        "critic": {"class_name": "MLPModel", "hidden_dims": list(net.critic_hidden), "activation": net.activation,
                   "obs_normalization": True},
        "logger": "tensorboard",
    }
