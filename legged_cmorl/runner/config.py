"""Training configuration: plain dataclasses, saved as RUN_DIR/config.json and overridable with `--set key=value`.

Flat sections (no inheritance) so that a dotted key such as ``comoga.max_kl`` names exactly one field, and
``config.json`` reads as the complete record of what a run did.
"""

from __future__ import annotations

import json
import math
import typing
from dataclasses import asdict, dataclass, field, fields, is_dataclass
from typing import Any, Callable

import numpy as np

from legged_cmorl.algo.modules import ACTIVATIONS, CRITIC_TRUNKS, NetworkConfig
from legged_cmorl.argtypes import SEED_MAX


@dataclass
class RunConfig:
    """What to train and for how long."""

    task: str = "quadruped"
    algo: str = "comoga"
    num_envs: int = 512
    seed: int = 0
    iterations: int = 350  # 12.5 min here: 150 warm-up + 200 universal iterations (docs/training.md)
    steps_per_env: int = 24
    save_interval: int = 50
    # 1 by default: with the env's physics threads and other processes on two cores, a second OpenMP thread spins
    # and made the update 5-20x slower in measurements (docs/training.md)
    torch_threads: int = 1
    # env overrides passed to `legged_cmorl.envs.make(task, **env_overrides)`
    env_overrides: dict = field(default_factory=dict)


@dataclass
class ComogaConfig:
    """CoMOGA step and universal-policy fitting (COMOGA.md). Defaults sized for 512 envs on two CPU cores."""

    gamma: float = 0.99
    lam: float = 0.95
    # per-step cost of the absorbing state a termination (fall) leads to; 1 = every cost's maximum, as evaluation
    fall_cost: float = 1.0
    # train against thresholds d * (1 - cost_margin); evaluation still judges against d. A constrained update
    # settles on its boundary, and the deterministic policy on fixed commands sat 0.02-0.04 above the stochastic one
    # on sampled ones; 0.15 also forced the trot earlier and gave HV 0.72 against 0.49 at 0 (docs/training.md)
    cost_margin: float = 0.15
    # preference groups per update, and how their preferences are drawn: "dirichlet" (paper's best) or "hybrid"
    # (a 50/50 mix of one-hot and Dirichlet, paper appendix D.3). Hybrid by default: on the quadruped only the
    # runs that trained the one-hot corners gave a policy whose gait depends on w (docs/training.md)
    num_groups: int = 4
    preference_sampling: str = "hybrid"
    dirichlet_alpha: float = 1.0
    # train on these preferences only (cycled over the groups) instead of sampling, e.g. [[1, 0]] for a
    # single-objective run; each must have one weight per objective and lie on the simplex
    fixed_preferences: list[list[float]] = field(default_factory=list)
    # the first warmup_iterations train on warmup_preferences only (cycled over the groups; empty: the one-hot of
    # the first objective, the task's primary one), then sampling starts. Universal runs from scratch settled on
    # standing still (the energy corner's optimum) before any group found a gait; 150 iterations at the velocity
    # corner learn a trot first (docs/training.md)
    warmup_iterations: int = 150
    warmup_preferences: list[list[float]] = field(default_factory=list)
    # local region 1/2 dtheta^T H dtheta <= max_kl, with the true-KL check below. 0.1: on the quadruped 0.03 moved
    # the policy ~0.012 KL per iteration and learned no gait in 150 iterations; 0.1 moved it ~0.03 and trotted by 100
    max_kl: float = 0.1
    # lengthen each QP step (a direction) to the region boundary, never past a linearised cost constraint
    # (legged_cmorl.algo.comoga.aggregate); the bare minimum-norm step measured 0.001-0.004 KL and did not walk
    extend_to_boundary: bool = True
    # CoMOGA only: keep the rows g_i^T dtheta >= 0 of objectives with w_i = 0 (the paper's rule: no step hurts any
    # objective). False leaves them out, so a one-hot w takes linear scalarisation's step: an experiment
    protect_unpreferred: bool = True
    # a group step whose true mean KL from pi_old exceeds ratio * max_kl is halved, at most this many times
    # (TRPO's check; the quadratic region alone let true KLs reach 0.2-0.4 at max_kl 0.03)
    kl_backtrack_ratio: float = 1.5
    kl_backtrack_steps: int = 6
    cg_iters: int = 10
    damping: float = 0.05
    # fraction of each group's states used for Fisher-vector products (TRPO-style subsampling; gradients use all)
    fisher_fraction: float = 0.1
    # distillation of the P targets into the universal policy: Adam from theta_old
    distill_epochs: int = 5
    distill_minibatches: int = 4
    distill_lr: float = 1e-3
    distill_fresh_optimizer: bool = False
    # fit the shared log-std by distillation too (False: it takes the mean of the groups' log-std steps). False:
    # Adam moved it at its own rate whatever the gradient (std 0.5 -> 0.87 in 80 iterations, docs/training.md)
    distill_log_std: bool = False
    # where the fit starts: "mean_step" (theta_old + mean of the P steps, the distillation objective's solution in
    # its quadratic model when the groups' Fishers agree) or "old" (theta_old, as in the paper)
    distill_init: str = "mean_step"
    # critics: MSE to GAE returns, each head's loss divided by its return variance (keeps objective scales apart)
    critic_epochs: int = 5
    critic_minibatches: int = 4
    critic_lr: float = 1e-3
    max_grad_norm: float = 1.0
    # floor of the policy std after distillation (keeps exploration from collapsing to zero)
    min_std: float = 0.05
    # Lagrangian baselines only (run.algo lag / cagrad-lag): lambda <- max(0, lambda + lr * (mean cost - d)) per
    # iteration, per-step units, as the ppo-lag baseline; their cost gradients b_k are those CoMOGA gets
    multiplier_lr: float = 0.05
    multiplier_init: float = 0.0


@dataclass
class TrainConfig:
    run: RunConfig = field(default_factory=RunConfig)
    comoga: ComogaConfig = field(default_factory=ComogaConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "TrainConfig":
        """Rebuild from config.json; unknown sections or keys raise ConfigError listing the valid ones. A key that
        a config written before it existed lacks takes the value such runs used (`LEGACY_VALUES`)."""
        return fill_sections(cls(), with_legacy_values(data), validate)

    def flat_keys(self) -> list[str]:
        return flat_keys(self)


# Settings added after runs had been written, with the value those runs were trained with: a config.json (or a
# checkpoint's `network` record) without the key means this value, whatever today's default is.
LEGACY_VALUES: dict[str, Any] = {"network.critic_trunk": "separate"}


def with_legacy_values(data: Any) -> Any:
    """`data` (a config.json object) with every `LEGACY_VALUES` key its present sections lack filled in."""
    if not isinstance(data, dict):
        return data
    out = dict(data)
    for name, value in LEGACY_VALUES.items():
        section, key = name.split(".", 1)
        if isinstance(out.get(section), dict) and key not in out[section]:
            out[section] = {**out[section], key: value}
    return out


class ConfigError(ValueError):
    """A bad configuration value or key; the message names it and what was expected."""


def _section(config: Any, name: str) -> Any:
    names = [f.name for f in fields(config)]
    if name not in names:
        raise ConfigError(f"unknown config section {name!r}; valid keys: {', '.join(flat_keys(config))}")
    return getattr(config, name)


def _field_type(obj: Any, key: str) -> Any:
    hints = typing.get_type_hints(type(obj))
    return hints[key]


def _coerce(value: Any, kind: Any, name: str) -> Any:
    origin = typing.get_origin(kind)
    try:
        if kind is bool:
            if isinstance(value, str):
                if value.lower() in ("1", "true", "yes", "on"):
                    return True
                if value.lower() in ("0", "false", "no", "off"):
                    return False
                raise ValueError(value)
            if isinstance(value, (bool, int)):
                return bool(value)
            raise ValueError(value)
        if kind is int:
            if isinstance(value, bool):
                raise ValueError(value)
            if isinstance(value, float) and not value.is_integer():
                raise ValueError(value)
            return int(value)
        if kind is float:
            if isinstance(value, bool):
                raise ValueError(value)
            return float(value)
        if kind is str:
            if not isinstance(value, str):
                raise ValueError(value)
            return value
        if kind is dict or origin is dict:
            if isinstance(value, str):
                value = json.loads(value)
            if not isinstance(value, dict):
                raise ValueError(value)
            return value
        if kind is list or origin is list:
            if isinstance(value, str):
                value = json.loads(value)
            if not isinstance(value, list):
                raise ValueError(value)
            (item,) = typing.get_args(kind) or (Any,)
            return [_coerce(v, item, name) if item is not Any else v for v in value]
    except (ValueError, TypeError, OverflowError, json.JSONDecodeError):
        pass
    else:
        return value
    raise ConfigError(f"{name}: expected {kind.__name__ if isinstance(kind, type) else kind}, got {value!r}")


def _set_field(obj: Any, section: str, key: str, value: Any) -> None:
    names = [f.name for f in fields(obj)]
    if key not in names:
        valid = ", ".join(f"{section}.{n}" for n in names)
        raise ConfigError(f"unknown config key '{section}.{key}'; valid keys in {section}: {valid}")
    setattr(obj, key, _coerce(value, _field_type(obj, key), f"{section}.{key}"))


def fill_sections(config: Any, data: Any, validate_fn: Callable[[Any], None],
                  sections: tuple[str, ...] | None = None) -> Any:
    """Set `data[section][key]` on a config of dataclass sections (config.json -> config) and validate it.

    Unknown sections or keys raise ConfigError listing the valid ones; with `sections` given, only those are read
    and other top-level keys are left to the caller.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"config: expected a JSON object, got {type(data).__name__}")
    for section, values in data.items():
        if sections is not None and section not in sections:
            continue
        target = _section(config, section)
        if not isinstance(values, dict):
            raise ConfigError(f"config section {section!r}: expected an object, got {type(values).__name__}")
        for key, value in values.items():
            _set_field(target, section, key, value)
    validate_fn(config)
    return config


def flat_keys(config: Any) -> list[str]:
    """Every `section.key` of a config made of dataclass sections (TrainConfig, the baselines' configs)."""
    return [f"{f.name}.{g.name}" for f in fields(config) for g in fields(getattr(config, f.name))]


def override_key(config: Any, item: str) -> str | None:
    """The `section.name` that the `--set` item `KEY=VALUE` sets in `config`: KEY itself when it has a dot, else
    the one section with a field KEY (None when no section or several have one). ConfigError without a '='."""
    if "=" not in item:
        raise ConfigError(f"--set {item!r}: expected KEY=VALUE, e.g. comoga.max_kl=0.02")
    key = item.split("=", 1)[0].strip()
    if "." in key:
        return key
    owners = [f.name for f in fields(config) if key in [g.name for g in fields(getattr(config, f.name))]]
    return f"{owners[0]}.{key}" if len(owners) == 1 else None


def apply_dotted_overrides(config: Any, overrides: list[str], validate_fn: Callable[[Any], None]) -> Any:
    """Apply `section.key=value` strings to any config made of dataclass sections, then `validate_fn` it.

    Values are parsed as JSON where they are lists/dicts; a bare key is accepted when it is unique across sections;
    `run.env_overrides.NAME=VALUE` sets one env override. Shared by every trainer so `--set` means one thing.
    """
    for item in overrides:
        key, value = override_key(config, item), item.split("=", 1)[1]
        if key is None:
            raise ConfigError(f"unknown config key {item.split('=', 1)[0].strip()!r}; "
                              f"valid keys: {', '.join(flat_keys(config))}")
        section, name = key.split(".", 1)
        if name.startswith("env_overrides.") and section == "run":
            config.run.env_overrides[name.split(".", 1)[1]] = _parse_scalar(value)
            continue
        _set_field(_section(config, section), section, name, value)
    validate_fn(config)
    return config


def apply_overrides(config: TrainConfig, overrides: list[str]) -> TrainConfig:
    """`--set` strings for the CoMOGA trainer's config."""
    return apply_dotted_overrides(config, overrides, validate)


def _parse_scalar(value: str) -> Any:
    try:
        return json.loads(value)
    except json.JSONDecodeError:
        return value


def non_finite_setting(config: Any) -> tuple[str, Any] | None:
    """The first `section.key` (with `[i]` / `.name` inside lists and dicts) holding a NaN or infinite number, and
    that value; None when every number of the config is finite."""
    def walk(value: Any, name: str) -> tuple[str, Any] | None:
        if isinstance(value, float) and not math.isfinite(value):
            return name, value
        items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
        for key, item in items:
            found = walk(item, f"{name}[{key}]" if isinstance(key, int) else f"{name}.{key}")
            if found is not None:
                return found
        return None

    for section, values in asdict(config).items():
        for key, value in values.items():
            found = walk(value, f"{section}.{key}")
            if found is not None:
                return found
    return None


def check_settings(config: Any, checks: list[tuple[bool, str, str, Any]]) -> None:
    """Refuse the first non-finite number of `config`, then the first failed `(ok, name, expected, got)` check."""
    found = non_finite_setting(config)
    if found is not None:
        raise ConfigError(f"{found[0]}: expected a finite number, got {found[1]!r}")
    for ok, name, expected, got in checks:
        if not ok:
            raise ConfigError(f"{name}: expected {expected}, got {got!r}")


def run_checks(run: RunConfig) -> list[tuple[bool, str, str, Any]]:
    """The range checks of the run section every trainer shares (its algo aside)."""
    return [
        (run.num_envs >= 1, "run.num_envs", "an integer >= 1", run.num_envs),
        (0 <= run.seed <= SEED_MAX, "run.seed", f"an integer in [0, {SEED_MAX}]", run.seed),
        (run.iterations >= 0, "run.iterations", "an integer >= 0", run.iterations),
        (run.steps_per_env >= 1, "run.steps_per_env", "an integer >= 1", run.steps_per_env),
        (run.save_interval >= 1, "run.save_interval", "an integer >= 1", run.save_interval),
        (run.torch_threads >= 1, "run.torch_threads", "an integer >= 1", run.torch_threads),
    ]


def network_checks(net: NetworkConfig) -> list[tuple[bool, str, str, Any]]:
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
    run, c = config.run, config.comoga
    checks = run_checks(run) + [
        (run.algo in ("comoga", "ls", "lag", "cagrad-lag"), "run.algo",
         "one of comoga, ls, lag, cagrad-lag (ppo-lag: `legged-cmorl train --algo ppo-lag`)", run.algo),
        (c.multiplier_lr >= 0, "comoga.multiplier_lr", "a number >= 0", c.multiplier_lr),
        (c.multiplier_init >= 0, "comoga.multiplier_init", "a number >= 0", c.multiplier_init),
        (0.0 < c.gamma < 1.0, "comoga.gamma", "a number in (0, 1)", c.gamma),
        (0.0 <= c.lam <= 1.0, "comoga.lam", "a number in [0, 1]", c.lam),
        (c.fall_cost >= 0.0, "comoga.fall_cost", "a number >= 0", c.fall_cost),
        (0.0 <= c.cost_margin < 1.0, "comoga.cost_margin", "a share in [0, 1)", c.cost_margin),
        (1 <= c.num_groups <= run.num_envs, "comoga.num_groups", f"an integer in [1, run.num_envs={run.num_envs}]",
         c.num_groups),
        (c.preference_sampling in ("dirichlet", "hybrid"), "comoga.preference_sampling", "'dirichlet' or 'hybrid'",
         c.preference_sampling),
        (c.dirichlet_alpha > 0, "comoga.dirichlet_alpha", "a number > 0", c.dirichlet_alpha),
        (c.max_kl > 0, "comoga.max_kl", "a number > 0", c.max_kl),
        (c.kl_backtrack_ratio >= 1, "comoga.kl_backtrack_ratio", "a number >= 1", c.kl_backtrack_ratio),
        (c.warmup_iterations >= 0, "comoga.warmup_iterations", "an integer >= 0", c.warmup_iterations),
        (c.kl_backtrack_steps >= 0, "comoga.kl_backtrack_steps", "an integer >= 0", c.kl_backtrack_steps),
        (c.cg_iters >= 1, "comoga.cg_iters", "an integer >= 1", c.cg_iters),
        (c.damping >= 0, "comoga.damping", "a number >= 0", c.damping),
        (0.0 < c.fisher_fraction <= 1.0, "comoga.fisher_fraction", "a number in (0, 1]", c.fisher_fraction),
        (c.distill_init in ("mean_step", "old"), "comoga.distill_init", "'mean_step' or 'old'", c.distill_init),
        (c.distill_epochs >= 0, "comoga.distill_epochs", "an integer >= 0", c.distill_epochs),
        (c.distill_minibatches >= 1, "comoga.distill_minibatches", "an integer >= 1", c.distill_minibatches),
        (c.critic_epochs >= 0, "comoga.critic_epochs", "an integer >= 0", c.critic_epochs),
        (c.critic_minibatches >= 1, "comoga.critic_minibatches", "an integer >= 1", c.critic_minibatches),
        (c.distill_lr > 0, "comoga.distill_lr", "a number > 0", c.distill_lr),
        (c.critic_lr > 0, "comoga.critic_lr", "a number > 0", c.critic_lr),
        (c.max_grad_norm > 0, "comoga.max_grad_norm", "a number > 0", c.max_grad_norm),
        (c.min_std > 0, "comoga.min_std", "a number > 0", c.min_std),
    ] + network_checks(config.network)
    check_settings(config, checks)


def load_config_file(path: Any) -> TrainConfig:
    from pathlib import Path

    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{path}: not a readable config.json ({exc})") from exc
    return TrainConfig.from_dict(data)


assert is_dataclass(TrainConfig)


# Settings `legged-cmorl train` takes as its own flags (--task, --algo, --iterations, --num-envs, --seed).
TRAIN_FLAG_KEYS = frozenset({"run.task", "run.algo", "run.iterations", "run.num_envs", "run.seed"})


def changed_settings(config: dict[str, Any]) -> list[str]:
    """`KEY=VALUE` for every setting of a run's config.json that differs from today's default (train's own flags
    aside), so a reproduce command states the whole run rather than trusting that the defaults did not move since,
    and a benchmark can tell a run trained with other settings from its own."""
    if config.get("run", {}).get("algo") == "ppo-lag":
        from legged_cmorl.baselines.config import PpoLagConfig  # imports this module: not at the top

        defaults = PpoLagConfig().to_dict()
    else:
        defaults = TrainConfig().to_dict()
        config = with_legacy_values(config)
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
