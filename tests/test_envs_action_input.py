"""Property: whatever array a policy (or a caller) hands `env.step`, the env either refuses it with a ValueError
naming the expected shape, or steps and returns finite observations, objectives and costs, flags exactly the rows
it could not use (`info["invalid_action"]`: a NaN/inf anywhere in the row) and ends those episodes.

Real MuJoCo batches of both tasks; hypothesis (derandomized, tests/conftest.py) draws dtypes, shapes and values
including NaN, +-inf and magnitudes far beyond the action clip.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from legged_cmorl.envs import make

B = 3
_ENVS: dict[str, object] = {}


def _env(task: str):
    if task not in _ENVS:
        _ENVS[task] = make(task, num_envs=B, seed=0)
        _ENVS[task].reset()
    return _ENVS[task]


def _elements(dtype: np.dtype):
    if dtype.kind == "f":
        return st.floats(allow_nan=True, allow_infinity=True, width=8 * dtype.itemsize)
    if dtype.kind == "b":
        return st.booleans()
    info = np.iinfo(dtype)
    return st.integers(int(info.min), int(info.max))


def _actions(action_dim: int):
    right = (B, action_dim)
    shapes = st.sampled_from([right, right, right, (B, action_dim + 1), (B - 1, action_dim), (action_dim, B), (B,), (),
                              (1, B, action_dim)])
    dtypes = st.sampled_from([np.float64, np.float32, np.float16, np.int64, np.int8, np.bool_]).map(np.dtype)
    return st.tuples(shapes, dtypes).flatmap(lambda sd: hnp.arrays(sd[1], sd[0], elements=_elements(sd[1])))


@pytest.mark.parametrize("task", ["quadruped", "biped"])
@settings(max_examples=40)
@given(data=st.data())
def test_any_action_array_is_refused_or_stepped_with_finite_results(task, data):
    env = _env(task)
    actions = data.draw(_actions(env.action_dim))
    if actions.shape != (B, env.action_dim):
        with pytest.raises(ValueError, match=rf"actions: expected shape \({B}, {env.action_dim}\)"):
            env.step(actions)
        return
    obs, objectives, costs, terminated, truncated, info = env.step(actions)
    bad_rows = ~np.isfinite(actions.astype(np.float64)).all(axis=1)
    assert np.array_equal(info["invalid_action"], bad_rows)
    assert np.all(terminated[bad_rows])
    for name, value in (("obs", obs), ("objectives", objectives), ("costs", costs), ("qpos", env.qpos),
                        ("qvel", env.qvel)):
        assert np.all(np.isfinite(value)), name
    low, high = np.asarray(env.objective_bounds, dtype=np.float64).T
    assert np.all(objectives >= low - 1e-6) and np.all(objectives <= high + 1e-6)
    assert np.all((costs >= 0) & (costs <= 1))
