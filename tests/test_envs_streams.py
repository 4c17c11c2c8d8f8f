"""Per-env random streams: an env's episodes depend only on (seed, global env index), so a split batch steps as one."""

from __future__ import annotations

import numpy as np
import pytest

from legged_cmorl.envs import make


def _run(env, steps: int, actions: np.ndarray) -> list[np.ndarray]:
    out = [env.reset()]
    for t in range(steps):
        obs, objectives, costs, terminated, truncated, _ = env.step(actions[t])
        out += [obs, objectives, costs, terminated]
    return out


def test_split_batch_steps_as_one():
    """Envs 0-1 and 2-3 built apart (offsets 0 and 2) reproduce a batch of 4 built at once, bit for bit."""
    overrides = {"push_interval_s": 0.04, "resample_s": 0.04}  # pushes and command resamples draw mid-episode
    actions = np.random.default_rng(0).uniform(-1, 1, (6, 4, 12)).astype(np.float32)
    whole = _run(make("quadruped", 4, seed=3, env_index_offset=0, **overrides), 6, actions)
    left = _run(make("quadruped", 2, seed=3, env_index_offset=0, **overrides), 6, actions[:, :2])
    right = _run(make("quadruped", 2, seed=3, env_index_offset=2, **overrides), 6, actions[:, 2:])
    for w, a, b in zip(whole, left, right):
        np.testing.assert_array_equal(w, np.concatenate([a, b]))


def test_per_env_state_round_trip_and_refusal():
    env = make("quadruped", 2, seed=1, env_index_offset=4)
    env.reset()
    state = env.state_dict()
    other = make("quadruped", 2, seed=1, env_index_offset=4)
    other.load_state_dict(state)
    a = np.zeros((2, 12), dtype=np.float32)
    np.testing.assert_array_equal(env.step(a)[0], other.step(a)[0])
    shifted = make("quadruped", 2, seed=1, env_index_offset=0)
    with pytest.raises(ValueError, match="env_state.rng"):
        shifted.load_state_dict(state)
    with pytest.raises(AttributeError, match="per-env"):
        _ = env.rng
