"""The batched-env contract (docs/contracts.md, "Batched env") as one check any env factory must pass.

`check_contract(make, make_short)`: `make(num_envs, seed)` builds the env, `make_short(num_envs, seed)` the same env
with episodes a few steps long (its `max_episode_steps`), so the time-limit path is exercised.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

Factory = Callable[[int, int], Any]


def _steps(env: Any, actions: np.ndarray) -> list[np.ndarray]:
    out = [env.reset()]
    for a in actions:
        obs, obj, cost, term, trunc, info = env.step(a)
        out += [obs, obj, cost, term, trunc, info["final_obs"]]
    return out


def check_contract(make: Factory, make_short: Factory) -> None:
    env = make(3, 1)
    n, m = env.num_objectives, env.num_constraints
    assert len(env.objective_names) == n >= 1 and len(env.constraint_names) == m
    assert isinstance(env.objective_names, tuple) and isinstance(env.constraint_names, tuple)
    assert env.constraint_thresholds.dtype == np.float32 and env.constraint_thresholds.shape == (m,)
    assert env.control_dt > 0 and env.max_episode_steps >= 1 and isinstance(env.task, str)
    obs = env.reset()
    assert obs.shape == (3, env.obs_dim) and obs.dtype == np.float32
    obs, obj, cost, term, trunc, info = env.step(np.zeros((3, env.action_dim), np.float32))
    assert obs.shape == (3, env.obs_dim) and obs.dtype == np.float32
    assert obj.shape == (3, n) and obj.dtype == np.float32
    assert cost.shape == (3, m) and cost.dtype == np.float32
    assert term.dtype == bool and trunc.dtype == bool and term.shape == trunc.shape == (3,)
    assert info["final_obs"].shape == obs.shape and info["final_obs"].dtype == np.float32
    np.testing.assert_array_equal(info["time_outs"], trunc)
    assert info["invalid_action"].dtype == bool and not info["invalid_action"].any()
    with pytest.raises(ValueError):
        env.step(np.zeros((2, env.action_dim), np.float32))
    bad = np.zeros((3, env.action_dim), np.float32)
    bad[1, 0] = np.nan
    *_, info = env.step(bad)
    np.testing.assert_array_equal(info["invalid_action"], [False, True, False])

    actions = np.random.default_rng(5).uniform(-1, 1, (12, 3, env.action_dim)).astype(np.float32)
    a, b, c = _steps(make(3, 7), actions), _steps(make(3, 7), actions), _steps(make(3, 8), actions)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert not all(np.array_equal(x, y) for x, y in zip(a, c))

    short = make_short(2, 0)
    short.reset()
    zero = np.zeros((2, short.action_dim), np.float32)
    for _ in range(short.max_episode_steps):
        obs, _, _, term, trunc, info = short.step(zero)
    assert trunc.all() and not term.any() and np.array_equal(info["time_outs"], trunc)
    assert not np.array_equal(info["final_obs"], obs)  # obs is the next episode's first
    obs, _, _, _, trunc, info = short.step(zero)
    assert not trunc.any() and np.array_equal(info["final_obs"], obs)  # final_obs is obs where nothing ended
