"""Batched deterministic rollouts of a preference-conditioned policy over a preference grid.

Layout: one env per (preference p, episode e), row b = p * E + e, chunked by whole preferences when P x E exceeds
`max_envs`. Episode e uses the same command for every p, and with domain randomisation off (the default) every
episode starts from the same noise-free state, so the points differ only by the preference. Commands are frozen
(`resample_commands=False`).

The command set mirrors the task's command distribution, so a point's costs estimate the constraint the task
defines (and the trainer keeps): `episodes` walking commands drawn from the robot's ranges, plus one stand command
(0, 0, 0) weighted by the task's share of stand commands (`env.stand_fraction`, 10 % on both robots). Each point
is then the weighted mean over its episodes (`GridRollout.episode_weights`). Without the stand episode, a policy
held to d in training on a mix that is 10 % cheap standing could walk at up to d / 0.9 and be judged infeasible.
`stand_share=0` gives a walking-only evaluation; explicit `commands` are weighted equally.

Fixed horizon, falls absorbing: every env runs exactly H control steps. Once an episode ends early (a fall, a
rejected action, a physics blow-up) the robot is counted as down for the rest of the horizon and each remaining
step scores the objectives' lower bounds and the costs' upper bounds (`legged_cmorl.evaluate.bounds`). Simply
averaging over the steps survived would reward a policy that falls at once — its few steps could look cheap and
safe — and stepping on in the auto-reset episode would hide the fall. Falls are counted as well.

Envs without velocity commands (MO-Gymnasium tasks, `legged_cmorl.envs.mo_gymnasium`) run `episodes` seeded
episodes per preference, weighted equally, with no evaluation overrides (`base_overrides={}`); their "fallen"
values are zeros (nothing is earned or paid after an episode ends) and `horizon_s=None` runs the env's whole
episode, so the discounted sums are the episodes' discounted returns.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from legged_cmorl.evaluate.subjects import PreferencePolicy

# Overrides every evaluation env gets; `env_overrides` of the config may add to them (e.g. domain randomisation).
EVAL_OVERRIDES: dict[str, Any] = {"resample_commands": False, "randomize": False}


@dataclass
class RolloutConfig:
    episodes: int = 4  # per preference; episode e has command e of the fixed command set
    horizon_s: float | None = 10.0  # capped at the env's max_episode_steps; None: the env's whole episode
    seed: int = 0
    gamma: float = 0.99  # for the discounted returns reported beside the per-step means
    max_envs: int = 1024  # envs per batch; larger grids run in chunks
    env_overrides: dict[str, Any] = field(default_factory=dict)
    commands: np.ndarray | None = None  # [E, 3] (vx, vy, yaw_rate); None: sampled from the robot's ranges
    # weight of the stand-command episode added to sampled commands; None: the task's `stand_fraction`, 0: none
    stand_share: float | None = None

    def validate(self) -> None:
        if not isinstance(self.episodes, (int, np.integer)) or self.episodes < 1:
            raise ValueError(f"episodes: expected an integer >= 1, got {self.episodes!r}")
        if self.horizon_s is not None and (not np.isfinite(self.horizon_s) or self.horizon_s <= 0):
            raise ValueError(f"horizon_s: expected a positive number of seconds, got {self.horizon_s!r}")
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"gamma: expected a discount in (0, 1], got {self.gamma!r}")
        if not isinstance(self.max_envs, (int, np.integer)) or self.max_envs < 1:
            raise ValueError(f"max_envs: expected an integer >= 1, got {self.max_envs!r}")
        if self.stand_share is not None and not (np.isfinite(self.stand_share) and 0.0 <= self.stand_share < 1.0):
            raise ValueError(f"stand_share: expected a share in [0, 1) or None (the task's), got {self.stand_share!r}")
        if self.commands is not None and self.stand_share:
            raise ValueError("stand_share: explicit commands are weighted equally; pass the stand command among "
                             "them instead (or leave stand_share at None / 0)")


@dataclass
class GridRollout:
    """Per (preference, episode) statistics; arrays are [P, E, ...]."""

    preferences: np.ndarray  # [P, N]
    commands: np.ndarray  # [E, 3]
    episode_weights: np.ndarray  # [E], sum 1: episode e's share of every point's mean
    walking: np.ndarray  # [E] bool: a walking command (False: the stand episode)
    horizon_steps: int
    control_dt: float
    gamma: float
    objectives: np.ndarray  # [P, E, N] mean per step over the horizon
    costs: np.ndarray  # [P, E, M] mean per step over the horizon
    discounted_objectives: np.ndarray  # [P, E, N] sum_t gamma^t r_t over the horizon
    discounted_costs: np.ndarray  # [P, E, M]
    fell: np.ndarray  # [P, E] bool: the episode ended before the horizon
    steps_alive: np.ndarray  # [P, E] int: control steps before (and including) the ending one
    invalid_actions: np.ndarray  # [P, E] bool: it ended because an action had NaN/inf
    physics_resets: np.ndarray  # [P, E] bool: it ended because the physics blew up
    env_overrides: dict[str, Any]  # the resolved overrides of the evaluation env


def evaluation_commands(env: Any, episodes: int, seed: int) -> np.ndarray:
    """E commands drawn uniformly from the env's command ranges (`env.command_ranges`) with their own seeded
    stream, so every preference (and every run of the same task and seed) walks the same commands."""
    ranges = np.asarray(env.command_ranges, dtype=np.float64)
    rng = np.random.default_rng([seed, 0xC0FFEE])
    low, high = ranges[:, 0], ranges[:, 1]
    return (low + (high - low) * rng.uniform(size=(episodes, 3))).astype(np.float32)


def _walking(env: Any, commands: np.ndarray) -> np.ndarray:
    """Which commands the task walks on: the env's own rule (`is_stand_command`), else every non-zero command."""
    if hasattr(env, "is_stand_command"):
        return ~np.asarray(env.is_stand_command(commands), dtype=bool)
    return ~np.all(commands == 0.0, axis=1)


def command_set(env: Any, config: RolloutConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(commands [E, 3], episode weights [E], walking [E]) of an evaluation; see the module docstring. An env
    without commands (no `command_ranges`) gets E empty commands [E, 0], weighted equally."""
    if not hasattr(env, "command_ranges"):
        if config.commands is not None or config.stand_share:
            raise ValueError("commands / stand_share: this task has no velocity commands")
        return (np.zeros((config.episodes, 0), dtype=np.float32), np.full(config.episodes, 1.0 / config.episodes),
                np.ones(config.episodes, dtype=bool))
    if config.commands is not None:
        commands = _validate_commands(config.commands, config.episodes)
        weights = np.full(len(commands), 1.0 / len(commands))
        return commands, weights, _walking(env, commands)
    commands = evaluation_commands(env, config.episodes, config.seed)
    share = float(getattr(env, "stand_fraction", 0.0)) if config.stand_share is None else float(config.stand_share)
    weights = np.full(len(commands), 1.0 / len(commands))
    if share > 0.0:
        commands = np.concatenate([commands, np.zeros((1, 3), dtype=np.float32)])
        weights = np.append((1.0 - share) * weights, share)
    return commands, weights, _walking(env, commands)


def _validate_commands(commands: np.ndarray, episodes: int) -> np.ndarray:
    commands = np.asarray(commands, dtype=np.float32)
    if commands.shape != (episodes, 3) or not np.all(np.isfinite(commands)):
        raise ValueError(f"commands: expected finite (vx, vy, yaw_rate) rows, shape ({episodes}, 3) (one per "
                         f"episode), got shape {commands.shape}")
    return commands


def rollout_grid(
    policy: PreferencePolicy,
    make_env: Callable[..., Any],
    preferences: np.ndarray,
    fallen_objectives: np.ndarray,
    fallen_costs: np.ndarray,
    config: RolloutConfig,
    base_overrides: dict[str, Any] | None = None,
) -> GridRollout:
    """Roll `policy` out at every preference row on every command of `command_set` (the `config.episodes` walking
    ones and, by default, the stand episode); see the module docstring.

    `make_env(num_envs, seed, **overrides)` builds the task env; `fallen_*` are the per-step values of a robot that
    is down (lower objective bounds, upper cost bounds). `base_overrides` (default `EVAL_OVERRIDES`) go under
    `config.env_overrides`.
    """
    config.validate()
    preferences = np.asarray(preferences, dtype=np.float32)
    num_points = preferences.shape[0]
    base = EVAL_OVERRIDES if base_overrides is None else base_overrides
    overrides = {**base, **config.env_overrides}
    # the command set (and so the episode count) is known once the task's env exists: a one-env probe
    probe = make_env(num_envs=1, seed=config.seed, **overrides)
    commands, weights, walking = command_set(probe, config)
    del probe
    episodes = len(commands)
    points_per_chunk = max(1, config.max_envs // episodes)

    chunks: list[dict[str, np.ndarray]] = []
    meta: dict[str, Any] = {}
    for chunk_index, start in enumerate(range(0, num_points, points_per_chunk)):
        chunk_w = preferences[start : start + points_per_chunk]
        env = make_env(num_envs=len(chunk_w) * episodes, seed=config.seed + chunk_index, **overrides)
        if not meta:
            horizon = int(env.max_episode_steps)
            if config.horizon_s is not None:
                horizon = min(int(round(config.horizon_s / env.control_dt)), horizon)
            if preferences.shape[1] != env.num_objectives:
                raise ValueError(f"preferences: expected {env.num_objectives} columns (the task's objectives), "
                                 f"got {preferences.shape[1]}")
            meta = {"control_dt": float(env.control_dt), "overrides": dict(env.overrides), "horizon": max(horizon, 1)}
        chunks.append(_rollout_chunk(policy, env, chunk_w, commands, meta["horizon"], fallen_objectives,
                                     fallen_costs, config.gamma))

    def stack(key: str) -> np.ndarray:
        return np.concatenate([c[key] for c in chunks], axis=0)

    return GridRollout(
        preferences=preferences.astype(np.float64), commands=commands, episode_weights=weights, walking=walking,
        horizon_steps=meta["horizon"],
        control_dt=meta["control_dt"], gamma=config.gamma, objectives=stack("objectives"), costs=stack("costs"),
        discounted_objectives=stack("discounted_objectives"), discounted_costs=stack("discounted_costs"),
        fell=stack("fell"), steps_alive=stack("steps_alive"), invalid_actions=stack("invalid_actions"),
        physics_resets=stack("physics_resets"), env_overrides=meta["overrides"],
    )


def _rollout_chunk(
    policy: PreferencePolicy,
    env: Any,
    preferences: np.ndarray,
    commands: np.ndarray,
    horizon: int,
    fallen_objectives: np.ndarray,
    fallen_costs: np.ndarray,
    gamma: float,
) -> dict[str, np.ndarray]:
    num_points, episodes = preferences.shape[0], commands.shape[0]
    batch = num_points * episodes
    w = np.repeat(preferences, episodes, axis=0)  # row p * E + e
    obs = env.reset()
    if commands.shape[1]:
        env.set_commands(np.tile(commands, (num_points, 1)))
        # Commands are part of the observation: rebuild it after setting them (envs without `observe` would show
        # the reset's commands for the first step only).
        if hasattr(env, "observe"):
            obs = env.observe()

    fallen_obj = np.asarray(fallen_objectives, dtype=np.float64)
    fallen_cost = np.asarray(fallen_costs, dtype=np.float64)
    sum_obj = np.zeros((batch, env.num_objectives))
    sum_cost = np.zeros((batch, env.num_constraints))
    disc_obj, disc_cost = np.zeros_like(sum_obj), np.zeros_like(sum_cost)
    alive = np.ones(batch, dtype=bool)
    steps_alive = np.zeros(batch, dtype=np.int64)
    invalid = np.zeros(batch, dtype=bool)
    blown = np.zeros(batch, dtype=bool)
    discount = 1.0
    for t in range(horizon):
        if not alive.any():
            # Everyone is down: the rest of the horizon is the fallen value, in closed form.
            remaining = horizon - t
            tail = remaining if gamma == 1.0 else discount * (1.0 - gamma**remaining) / (1.0 - gamma)
            sum_obj += remaining * fallen_obj
            sum_cost += remaining * fallen_cost
            disc_obj += tail * fallen_obj
            disc_cost += tail * fallen_cost
            break
        actions = np.asarray(policy(obs, w), dtype=np.float32)
        obs, objectives, costs, terminated, _truncated, info = env.step(actions)
        step_obj = np.where(alive[:, None], objectives, fallen_obj[None, :])
        step_cost = np.where(alive[:, None], costs, fallen_cost[None, :])
        sum_obj += step_obj
        sum_cost += step_cost
        disc_obj += discount * step_obj
        disc_cost += discount * step_cost
        discount *= gamma
        steps_alive += alive
        ended = alive & np.asarray(terminated, dtype=bool)
        invalid |= ended & np.asarray(info.get("invalid_action", np.zeros(batch, bool)), dtype=bool)
        blown |= ended & np.asarray(info.get("physics_reset", np.zeros(batch, bool)), dtype=bool)
        alive &= ~ended
        # A time-out inside the horizon (episode-length randomisation) is not a fall: the env goes on.

    def grid(x: np.ndarray) -> np.ndarray:
        return x.reshape(num_points, episodes, *x.shape[1:])

    return {
        "objectives": grid(sum_obj / horizon), "costs": grid(sum_cost / horizon),
        "discounted_objectives": grid(disc_obj), "discounted_costs": grid(disc_cost),
        "fell": grid(~alive), "steps_alive": grid(steps_alive), "invalid_actions": grid(invalid),
        "physics_resets": grid(blown),
    }


def domain_randomization_overrides(enabled: bool) -> dict[str, Any]:
    """The env overrides that switch the task's domain randomisation on or off for evaluation.

    `randomize=False` also removes the initial-state noise and pushes: every episode with the same command starts
    from the same state, so evaluation numbers are exact functions of (policy, preference, command)."""
    return {"randomize": bool(enabled)}
