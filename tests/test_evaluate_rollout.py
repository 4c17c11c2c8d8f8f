"""Rollout accounting (fixed horizon, absorbing falls, discounting, chunking) against hand-computed values.

The env here is a tiny analytic one whose objectives and fall times are known in closed form, so every number the
rollout produces can be checked exactly; the real quadruped is exercised in test_evaluate_cli.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from legged_cmorl.evaluate.grid import preference_grid
from legged_cmorl.evaluate.rollout import RolloutConfig, rollout_grid
from legged_cmorl.evaluate.subjects import PreferenceAppendedPolicy

HORIZON, FALL_AT = 10, 3


class AnalyticEnv:
    """Objectives = the first N action entries, costs = (0.1 * a0, 0.05); rows whose command vx < 0 fall on
    their FALL_AT-th step (terminated), then auto-reset like the real env."""

    num_objectives, num_constraints, control_dt, max_episode_steps = 2, 2, 0.1, 1000

    def __init__(self, num_envs: int, seed: int = 0, **overrides) -> None:
        assert overrides.get("resample_commands") is False  # evaluation must freeze commands
        self.num_envs, self.overrides = num_envs, dict(overrides)
        self.command_ranges = np.array([[-1.0, 1.0], [0.0, 0.0], [0.0, 0.0]])
        self.commands = np.zeros((num_envs, 3), np.float32)
        self.t = np.zeros(num_envs, int)

    def reset(self) -> np.ndarray:
        self.t[:] = 0
        return np.zeros((self.num_envs, 4), np.float32)

    def set_commands(self, commands: np.ndarray) -> None:
        self.commands = np.broadcast_to(commands, (self.num_envs, 3)).astype(np.float32)

    def step(self, actions: np.ndarray):
        self.t += 1
        objectives = actions[:, :2].astype(np.float32)
        costs = np.stack([0.1 * actions[:, 0], np.full(self.num_envs, 0.05)], axis=1).astype(np.float32)
        terminated = (self.commands[:, 0] < 0) & (self.t == FALL_AT)
        self.t[terminated] = 0
        zeros = np.zeros(self.num_envs, bool)
        info = {"invalid_action": zeros, "physics_reset": zeros, "time_outs": zeros}
        return np.zeros((self.num_envs, 4), np.float32), objectives, costs, terminated, zeros, info


def copy_preference(obs: np.ndarray, w: np.ndarray) -> np.ndarray:
    return np.concatenate([w, np.zeros((len(w), 1))], axis=1)


LOWER, COST_MAX = np.array([-1.0, -2.0]), np.array([1.0, 1.0])
COMMANDS = np.array([[0.5, 0, 0], [-0.5, 0, 0]], np.float32)  # episode 0 walks, episode 1 falls at step 3


def run(max_envs: int = 1024, gamma: float = 0.9):
    config = RolloutConfig(episodes=2, horizon_s=HORIZON * 0.1, gamma=gamma, max_envs=max_envs, commands=COMMANDS)
    return rollout_grid(copy_preference, AnalyticEnv, preference_grid(2, 3), LOWER, COST_MAX, config)


def test_fixed_horizon_with_absorbing_falls_matches_closed_form() -> None:
    result = run()
    w = preference_grid(2, 3)
    assert result.horizon_steps == HORIZON and result.objectives.shape == (3, 2, 2)
    np.testing.assert_allclose(result.objectives[:, 0], w, atol=1e-6)
    np.testing.assert_allclose(result.costs[:, 0], np.stack([0.1 * w[:, 0], np.full(3, 0.05)], 1), atol=1e-6)
    # Falls on step 3: 3 real steps, then 7 steps at the fallen values.
    np.testing.assert_allclose(result.objectives[:, 1], (FALL_AT * w + 7 * LOWER) / HORIZON, atol=1e-6)
    real_cost = np.stack([0.1 * w[:, 0], np.full(3, 0.05)], 1)
    np.testing.assert_allclose(result.costs[:, 1], (FALL_AT * real_cost + 7 * COST_MAX) / HORIZON, atol=1e-6)
    np.testing.assert_array_equal(result.fell, [[False, True]] * 3)
    np.testing.assert_array_equal(result.steps_alive, [[HORIZON, FALL_AT]] * 3)


def test_discounted_returns_match_closed_form() -> None:
    gamma = 0.9
    result = run(gamma=gamma)
    w = preference_grid(2, 3)
    head = sum(gamma**t for t in range(FALL_AT))
    tail = sum(gamma**t for t in range(FALL_AT, HORIZON))
    np.testing.assert_allclose(result.discounted_objectives[:, 0], w * (head + tail), rtol=1e-6)
    np.testing.assert_allclose(result.discounted_objectives[:, 1], w * head + LOWER * tail, rtol=1e-6)


def test_chunking_does_not_change_numbers() -> None:
    whole, chunked = run(max_envs=1024), run(max_envs=2)  # 2 envs per chunk: one preference each
    np.testing.assert_array_equal(whole.objectives, chunked.objectives)
    np.testing.assert_array_equal(whole.costs, chunked.costs)


def test_bad_settings_are_named() -> None:
    with pytest.raises(ValueError, match="episodes"):
        RolloutConfig(episodes=0).validate()
    with pytest.raises(ValueError, match="commands"):
        config = RolloutConfig(episodes=3, commands=COMMANDS)
        rollout_grid(copy_preference, AnalyticEnv, preference_grid(2, 3), LOWER, COST_MAX, config)


def test_preference_appended_policy_feeds_obs_then_w() -> None:
    import torch

    seen = []

    def actor(x: torch.Tensor) -> torch.Tensor:
        seen.append(x.clone())
        return x[:, :2] * 2

    policy = PreferenceAppendedPolicy(actor)
    obs = np.arange(6, dtype=np.float32).reshape(2, 3)
    out = policy(obs, np.array([0.25, 0.75]))
    np.testing.assert_allclose(seen[0].numpy(), [[0, 1, 2, 0.25, 0.75], [3, 4, 5, 0.25, 0.75]])
    np.testing.assert_allclose(out, [[0, 2], [6, 8]])
    with pytest.raises(ValueError, match="preference"):
        policy(obs, np.ones((3, 2)) / 2)
