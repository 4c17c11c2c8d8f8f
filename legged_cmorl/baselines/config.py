"""Configuration of the PPO-Lagrangian baseline: plain dataclasses saved in RUN_DIR/config.json.

The defaults match the CoMOGA trainer's where the two share a meaning (`legged_cmorl.runner.config`): 512 envs x 24
steps per iteration, gamma 0.99, GAE lambda 0.95, fall cost 1, Dirichlet(1) preferences, [128, 128] ELU networks
with initial std 1, one torch thread. PPO's own settings are rsl_rl's defaults for legged robots.
"""

from __future__ import annotations

import json
import typing
from dataclasses import asdict, dataclass, field, fields
from typing import Any


class BaselineConfigError(ValueError):
    """A bad baseline config key or value; the message names it and what was expected."""


@dataclass
class BaselineRunConfig:
    task: str = "quadruped"
    algo: str = "ppo-lag"
    num_envs: int = 512
    seed: int = 0
    iterations: int = 800
    steps_per_env: int = 24
    save_interval: int = 50
    torch_threads: int = 1
    env_overrides: dict = field(default_factory=dict)


@dataclass
class PpoLagSettings:
    gamma: float = 0.99
    lam: float = 0.95
    learning_rate: float = 1e-3
    num_learning_epochs: int = 5
    num_mini_batches: int = 4
    clip_param: float = 0.2
    value_loss_coef: float = 1.0
    entropy_coef: float = 0.01
    desired_kl: float = 0.01
    schedule: str = "adaptive"
    max_grad_norm: float = 1.0
    dirichlet_alpha: float = 1.0
    # lambda <- max(0, lambda + multiplier_lr * (c_mean - d)), per iteration, costs and thresholds per step
    multiplier_lr: float = 0.05
    multiplier_init: float = 0.0
    fall_cost: float = 1.0


@dataclass
class BaselineNetworkConfig:
    actor_hidden: list[int] = field(default_factory=lambda: [128, 128])
    critic_hidden: list[int] = field(default_factory=lambda: [128, 128])
    activation: str = "elu"
    init_std: float = 1.0


@dataclass
class PpoLagConfig:
    run: BaselineRunConfig = field(default_factory=BaselineRunConfig)
    ppo_lag: PpoLagSettings = field(default_factory=PpoLagSettings)
    network: BaselineNetworkConfig = field(default_factory=BaselineNetworkConfig)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "PpoLagConfig":
        """Rebuild from config.json's sections (other top-level keys, e.g. "rsl_rl", are ignored)."""
        config = cls()
        for section in ("run", "ppo_lag", "network"):
            for key, value in (data.get(section) or {}).items():
                set_value(config, f"{section}.{key}", value)
        validate(config)
        return config


def _keys(config: PpoLagConfig) -> list[str]:
    return [f"{s.name}.{f.name}" for s in fields(config) for f in fields(getattr(config, s.name))]


def _coerce(value: Any, kind: Any, name: str) -> Any:
    if isinstance(value, str) and kind is not str:
        try:
            value = json.loads(value)
        except json.JSONDecodeError:
            raise BaselineConfigError(f"{name}: expected {kind}, got {value!r}") from None
    origin = typing.get_origin(kind) or kind
    ok = {
        bool: isinstance(value, bool),
        int: isinstance(value, int) and not isinstance(value, bool),
        float: isinstance(value, (int, float)) and not isinstance(value, bool),
        str: isinstance(value, str),
        dict: isinstance(value, dict),
        list: isinstance(value, list),
    }.get(origin, True)
    if not ok:
        raise BaselineConfigError(f"{name}: expected {getattr(origin, '__name__', origin)}, got {value!r}")
    return float(value) if origin is float else value


def set_value(config: PpoLagConfig, key: str, value: Any) -> None:
    """Set `section.name` (or a bare name unique across sections; `run.env_overrides.X` sets one env override)."""
    if "." not in key:
        owners = [s for s in _keys(config) if s.split(".", 1)[1] == key]
        if len(owners) != 1:
            raise BaselineConfigError(f"unknown config key {key!r}; valid keys: {', '.join(_keys(config))}")
        key = owners[0]
    section, name = key.split(".", 1)
    if section == "run" and name.startswith("env_overrides."):
        if isinstance(value, str):
            try:
                value = json.loads(value)
            except json.JSONDecodeError:
                pass
        config.run.env_overrides[name.split(".", 1)[1]] = value
        return
    if key not in _keys(config):
        raise BaselineConfigError(f"unknown config key {key!r}; valid keys: {', '.join(_keys(config))}")
    target = getattr(config, section)
    kind = typing.get_type_hints(type(target))[name]
    setattr(target, name, _coerce(value, kind, key))


def apply_overrides(config: PpoLagConfig, overrides: list[str]) -> PpoLagConfig:
    """`KEY=VALUE` strings, as `legged-cmorl train --set`."""
    for item in overrides:
        if "=" not in item:
            raise BaselineConfigError(f"--set {item!r}: expected KEY=VALUE, e.g. ppo_lag.multiplier_lr=0.1")
        key, value = item.split("=", 1)
        set_value(config, key.strip(), value)
    validate(config)
    return config


def validate(config: PpoLagConfig) -> None:
    run, p, net = config.run, config.ppo_lag, config.network
    checks = [
        (run.algo == "ppo-lag", "run.algo", "'ppo-lag'", run.algo),
        (run.num_envs >= 1, "run.num_envs", "an integer >= 1", run.num_envs),
        (run.iterations >= 1, "run.iterations", "an integer >= 1", run.iterations),
        (run.steps_per_env >= 1, "run.steps_per_env", "an integer >= 1", run.steps_per_env),
        (run.save_interval >= 1, "run.save_interval", "an integer >= 1", run.save_interval),
        (run.torch_threads >= 1, "run.torch_threads", "an integer >= 1", run.torch_threads),
        (0.0 < p.gamma < 1.0, "ppo_lag.gamma", "a number in (0, 1)", p.gamma),
        (0.0 <= p.lam <= 1.0, "ppo_lag.lam", "a number in [0, 1]", p.lam),
        (p.learning_rate > 0, "ppo_lag.learning_rate", "a number > 0", p.learning_rate),
        (p.num_learning_epochs >= 1, "ppo_lag.num_learning_epochs", "an integer >= 1", p.num_learning_epochs),
        (1 <= p.num_mini_batches <= run.num_envs * run.steps_per_env, "ppo_lag.num_mini_batches",
         "an integer in [1, num_envs * steps_per_env]", p.num_mini_batches),
        (p.clip_param > 0, "ppo_lag.clip_param", "a number > 0", p.clip_param),
        (p.entropy_coef >= 0, "ppo_lag.entropy_coef", "a number >= 0", p.entropy_coef),
        (p.schedule in ("adaptive", "fixed"), "ppo_lag.schedule", "'adaptive' or 'fixed'", p.schedule),
        (p.dirichlet_alpha > 0, "ppo_lag.dirichlet_alpha", "a number > 0", p.dirichlet_alpha),
        (p.multiplier_lr > 0, "ppo_lag.multiplier_lr", "a number > 0", p.multiplier_lr),
        (p.multiplier_init >= 0, "ppo_lag.multiplier_init", "a number >= 0", p.multiplier_init),
        (p.fall_cost >= 0, "ppo_lag.fall_cost", "a number >= 0", p.fall_cost),
        (net.activation in ("elu", "tanh", "relu", "silu"), "network.activation", "elu, tanh, relu or silu",
         net.activation),
        (net.init_std > 0, "network.init_std", "a number > 0", net.init_std),
        (all(isinstance(h, int) and h >= 1 for h in net.actor_hidden + net.critic_hidden),
         "network.actor_hidden/critic_hidden", "lists of integers >= 1", (net.actor_hidden, net.critic_hidden)),
    ]
    for ok, name, expected, got in checks:
        if not ok:
            raise BaselineConfigError(f"{name}: expected {expected}, got {got!r}")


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
