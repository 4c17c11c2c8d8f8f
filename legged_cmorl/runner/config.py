"""Run configurations: the `run` and `network` sections every trainer shares, plus the algorithm's own section.

A run's config is one of two flat dataclasses, by the trainer its algorithm runs on (`legged_cmorl.algo.registry`):
`TrainConfig` (run, comoga, network) for the universal trainer, `PpoLagConfig` (run, ppo_lag, network) for rsl_rl's
runner. Each is saved as RUN_DIR/config.json, the complete record of what a run did, and reads `--set KEY=VALUE`
with the one grammar of `legged_cmorl.settings`.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from legged_cmorl.algo.comoga_config import ComogaConfig, comoga_checks
from legged_cmorl.algo.modules import ACTIVATIONS, CRITIC_TRUNKS, NetworkConfig
from legged_cmorl.algo.ppo_lag import PpoLagSettings, ppo_lag_checks, rsl_rl_train_cfg
from legged_cmorl.algo.registry import algorithm_names, get_algorithm
from legged_cmorl.argtypes import SEED_MAX
from legged_cmorl.settings import (
    Check,
    ConfigError,
    apply_dotted_overrides,
    check_settings,
    fill_sections,
    flat_keys,
    override_key,
)

__all__ = ["ConfigError", "PpoLagConfig", "RunConfig", "TrainConfig", "apply_overrides", "changed_settings",
           "config_from_dict", "default_config_type", "load_config_file", "override_key", "scheduled_thresholds",
           "training_thresholds"]


@dataclass
class RunConfig:
    """What to train and for how long."""

    task: str = "quadruped"
    algo: str = "comoga"
    num_envs: int = 512
    seed: int = 0
    iterations: int = 350  # a task's declaration may set its own (the quadruped 700, the biped 500)
    steps_per_env: int = 24
    save_interval: int = 50
    # 1: the env's physics threads share the cores, and a second OpenMP thread spinning beside them slows the
    # update down many times over
    torch_threads: int = 1
    # env overrides passed to `legged_cmorl.envs.make(task, **env_overrides)`
    env_overrides: dict = field(default_factory=dict)


@dataclass
class TrainConfig:
    """The config of a universal-trainer run (`--algo comoga`, `ls`, `lag`, `cagrad-lag`)."""

    run: RunConfig = field(default_factory=RunConfig)
    comoga: ComogaConfig = field(default_factory=ComogaConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        """Rebuild from config.json; unknown sections or keys raise ConfigError listing the valid ones."""
        return fill_sections(cls(), data, validate)

    def flat_keys(self) -> list[str]:
        return flat_keys(self)


@dataclass
class PpoLagConfig:
    """The config of a `--algo ppo-lag` run (rsl_rl's runner)."""

    run: RunConfig = field(default_factory=lambda: RunConfig(algo="ppo-lag"))
    ppo_lag: PpoLagSettings = field(default_factory=PpoLagSettings)
    network: NetworkConfig = field(default_factory=NetworkConfig)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def train_cfg(self) -> dict[str, Any]:
        """The rsl_rl `OnPolicyRunner` train_cfg of this config."""
        return rsl_rl_train_cfg(self.ppo_lag, self.network, self.run.steps_per_env, self.run.save_interval)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PpoLagConfig:
        """Rebuild from config.json's sections (other top-level keys, e.g. "rsl_rl", are ignored)."""
        return fill_sections(cls(), data, validate_ppo_lag, sections=("run", "ppo_lag", "network"))

    def flat_keys(self) -> list[str]:
        return flat_keys(self)


CONFIG_TYPES: dict[str, type] = {"universal": TrainConfig, "rsl_rl": PpoLagConfig}  # by Algorithm.trainer


def default_config_type(algo: str) -> type:
    """The config class of `algo`'s runs (ValueError for an unknown algorithm)."""
    return CONFIG_TYPES[get_algorithm(algo).trainer]


# Settings that no longer exist, with the one value today's code behaves as: a config.json that holds one at that
# value reads as today's config (its run trained exactly so); any other value names the setting and refuses.
RETIRED_SETTINGS: dict[str, Any] = {"comoga.protect_unpreferred": True, "comoga.distill_fresh_optimizer": False}


def without_retired_settings(data: dict[str, Any]) -> dict[str, Any]:
    """`data` (a config.json object) without its `RETIRED_SETTINGS` keys; ConfigError for one at another value."""
    out = dict(data)
    for name, value in RETIRED_SETTINGS.items():
        section, key = name.split(".", 1)
        if isinstance(out.get(section), dict) and key in out[section]:
            if out[section][key] != value:
                raise ConfigError(f"{name}={json.dumps(out[section][key])}: this setting was removed; this version "
                                  f"trains only as {name}={json.dumps(value)}")
            out[section] = {k: v for k, v in out[section].items() if k != key}
    return out


def config_from_dict(data: Any) -> TrainConfig | PpoLagConfig:
    """A run's config.json as the config of its algorithm (`run.algo`; default comoga); settings that were removed
    are accepted at the value today's code behaves as (`RETIRED_SETTINGS`)."""
    if not isinstance(data, dict):
        raise ConfigError(f"config: expected a JSON object, got {type(data).__name__}")
    data = without_retired_settings(data)
    run = data.get("run") if isinstance(data.get("run"), dict) else {}
    algo = run.get("algo", RunConfig.algo)
    try:
        kind = default_config_type(algo) if isinstance(algo, str) else None
    except ValueError:
        kind = None
    if kind is None:
        raise ConfigError(f"run.algo: expected one of {', '.join(algorithm_names())}, got {algo!r}")
    return kind.from_dict(data)


def apply_overrides(config: Any, overrides: list[str]) -> Any:
    """`--set KEY=VALUE` strings applied to either config, then validated."""
    return apply_dotted_overrides(config, overrides, validate_ppo_lag if isinstance(config, PpoLagConfig) else validate)


def run_checks(run: RunConfig) -> list[Check]:
    """The range checks of the run section every trainer shares (its algo aside)."""
    return [
        (run.num_envs >= 1, "run.num_envs", "an integer >= 1", run.num_envs),
        (0 <= run.seed <= SEED_MAX, "run.seed", f"an integer in [0, {SEED_MAX}]", run.seed),
        (run.iterations >= 0, "run.iterations", "an integer >= 0", run.iterations),
        (run.steps_per_env >= 1, "run.steps_per_env", "an integer >= 1", run.steps_per_env),
        (run.save_interval >= 1, "run.save_interval", "an integer >= 1", run.save_interval),
        (run.torch_threads >= 1, "run.torch_threads", "an integer >= 1", run.torch_threads),
    ]


def network_checks(net: NetworkConfig) -> list[Check]:
    """The range checks of the network section every trainer shares."""
    return [
        (net.activation in ACTIVATIONS, "network.activation", f"one of {sorted(ACTIVATIONS)}", net.activation),
        (net.init_std > 0, "network.init_std", "a number > 0", net.init_std),
        (all(h >= 1 for h in net.actor_hidden), "network.actor_hidden", "a list of layer widths >= 1",
         net.actor_hidden),
        (all(h >= 1 for h in net.critic_hidden), "network.critic_hidden", "a list of layer widths >= 1",
         net.critic_hidden),
        (net.critic_trunk in CRITIC_TRUNKS, "network.critic_trunk", f"one of {list(CRITIC_TRUNKS)}",
         net.critic_trunk),
    ]


def validate(config: TrainConfig) -> None:
    """Every number finite, and each setting in its range: what would otherwise fail (or silently diverge) deep
    inside training, after the run folder was written."""
    names = algorithm_names("universal")
    algo_ok = (config.run.algo in names, "run.algo",
               f"one of {', '.join(names)} (or another trainer's algorithm: {', '.join(algorithm_names('rsl_rl'))})",
               config.run.algo)
    check_settings(config, [algo_ok] + run_checks(config.run) + comoga_checks(config.comoga, config.run.num_envs)
                   + network_checks(config.network))


def validate_ppo_lag(config: PpoLagConfig) -> None:
    """As `validate`, for a ppo-lag config; rsl_rl's runner needs at least one iteration."""
    run = config.run
    checks = [(run.algo == "ppo-lag", "run.algo", "'ppo-lag'", run.algo)] + run_checks(run) + [
        (run.iterations >= 1, "run.iterations", "an integer >= 1 (rsl_rl's runner needs one)", run.iterations)]
    check_settings(config, checks + ppo_lag_checks(config.ppo_lag, run.num_envs, run.steps_per_env)
                   + network_checks(config.network))


def load_config_file(path: str | Path) -> TrainConfig | PpoLagConfig:
    """A run folder's config.json, as its algorithm's config."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{path}: not a readable config.json ({exc})") from exc
    return config_from_dict(data)


# Settings `legged-cmorl train` takes as its own flags (--task, --algo, --iterations, --num-envs, --seed).
TRAIN_FLAG_KEYS = frozenset({"run.task", "run.algo", "run.iterations", "run.num_envs", "run.seed"})


def changed_settings(config: dict[str, Any]) -> list[str]:
    """`KEY=VALUE` for every setting of a run's config.json that differs from today's default (train's own flags
    aside), so a reproduce command states the whole run rather than trusting that the defaults did not move since,
    and a benchmark can tell a run trained with other settings from its own."""
    defaults = default_config_type(config.get("run", {}).get("algo", RunConfig.algo))().to_dict()
    config = without_retired_settings(config)
    out = []
    for section, values in defaults.items():
        for key, default in values.items():
            name = f"{section}.{key}"
            value = config.get(section, {}).get(key, default)
            if name in TRAIN_FLAG_KEYS or value == default:
                continue
            out.append(f"{name}={value if isinstance(value, str) else json.dumps(value)}")
    return out


def training_thresholds(thresholds: Any, cost_margin: float) -> np.ndarray:
    """The per-step thresholds a trainer enforces: d * (1 - cost_margin) (the `cost_margin` fields)."""
    return np.asarray(thresholds, dtype=np.float64) * (1.0 - float(cost_margin))


def scheduled_thresholds(trained: np.ndarray, names: Sequence[str], warmup: dict[str, float],
                         warmup_iterations: int, anneal_iterations: int, iteration: int) -> np.ndarray:
    """The thresholds enforced at `iteration` (0-based) under `comoga.warmup_thresholds`: warmup[name] in place of
    trained[k] for the first warmup_iterations, then a straight line to trained[k], reached after
    anneal_iterations more; `trained` (d (1 - cost_margin), [M]) itself from then on."""
    unknown = sorted(set(warmup) - set(names))
    if unknown:
        raise ValueError(f"comoga.warmup_thresholds: unknown constraint(s) {unknown}; this task's: {list(names)}")
    done = iteration - warmup_iterations  # iterations since the warm-up ended
    if not warmup or done >= anneal_iterations:
        return trained
    share = 0.0 if done < 0 else (done + 1) / (anneal_iterations + 1)  # of the way from warmup[name] to trained
    out = np.array(trained, dtype=np.float64)
    for k, name in enumerate(names):
        if name in warmup:
            out[k] = warmup[name] + share * (trained[k] - warmup[name])
    return out


def make_config(items: list[str]) -> TrainConfig | PpoLagConfig:
    """The config `legged-cmorl train` builds from `section.key=value` items (its flags and `--set`): the defaults of
    the items' algorithm (`run.algo`, default comoga), moved by its task's training recipe, then by the items."""
    from legged_cmorl.runner.task_defaults import configure

    algo = RunConfig.algo
    for item in items:
        if override_key(TrainConfig(), item) == "run.algo":
            algo = item.split("=", 1)[1].strip()
    try:
        kind = default_config_type(algo)
    except ValueError as exc:
        raise ConfigError(f"run.algo: {exc}") from None
    return configure(kind, apply_overrides, list(items))
