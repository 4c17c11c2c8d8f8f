"""The swing fade (`TaskConfig.swing_fade`): the feed-forward swing's share over the batch's control steps, its
exact resume, and the settled config evaluation and export rebuild the trained env from."""

from __future__ import annotations

import numpy as np
import pytest

from legged_cmorl.envs import make, terms
from legged_cmorl.envs.config import settled_overrides

FADE = {"swing_reference": 0.8, "swing_fade": [3, 7]}


def _expected_share(steps: int) -> float:
    """The schedule written out: 0.8 through step 3, 0.8 * (7 - t) / 4 on the way down, 0 from step 7."""
    return {0: 0.8, 1: 0.8, 2: 0.8, 3: 0.8, 4: 0.6, 5: 0.4, 6: 0.2}.get(steps, 0.0)


def _swing_term(env) -> np.ndarray:
    """The swing pose along the clock at share 1, computed from the gait terms [B, nu]."""
    g = env.robot.gait
    lift = terms.swing_lift(env.gait_phase, np.asarray(g.phase_offsets), g.duty, env.standing)
    return lift @ np.asarray(g.swing_pose)


def test_the_share_holds_then_falls_linearly_to_zero_and_the_targets_follow() -> None:
    env = make("quadruped", num_envs=2, seed=0, randomize=False, resample_commands=False, **FADE)
    plain = make("quadruped", num_envs=2, seed=0, randomize=False, resample_commands=False)
    env.reset(seed=0)
    env.set_commands(np.array([0.5, 0.0, 0.0]))
    actions = np.random.default_rng(0).uniform(-1, 1, (2, env.action_dim))
    swung = 0
    for t in range(10):
        assert env.batch_steps == t and env.swing_share == pytest.approx(_expected_share(t), abs=1e-12)
        lift = env.joint_targets(actions) - plain.joint_targets(actions)  # plain: no swing, same mapping
        expected = _expected_share(t) * _swing_term(env)
        np.testing.assert_allclose(lift, expected, atol=1e-12)
        swung += int(np.abs(expected).max() > 1e-3)
        env.step(actions)
    assert swung >= 2  # the check saw the swing move the targets, not only zeros
    env.reset(seed=1)
    assert env.batch_steps == 10  # a reset does not restart the schedule: it counts the training's steps


def test_a_restored_env_continues_the_fade_exactly() -> None:
    actions = np.random.default_rng(2).uniform(-1, 1, (3, 12))
    first = make("quadruped", num_envs=3, seed=4, **FADE)
    first.reset(seed=4)
    for _ in range(4):
        first.step(actions)
    state = first.state_dict()
    assert state["batch_steps"] == 4
    second = make("quadruped", num_envs=3, seed=9, **FADE)
    second.load_state_dict(state)
    for _ in range(5):
        a, b = first.step(actions), second.step(actions)
        np.testing.assert_array_equal(a[0], b[0])
        assert first.swing_share == second.swing_share
    assert first.swing_share == 0.0


def test_state_without_a_fade_is_unchanged_and_a_bad_count_is_refused() -> None:
    assert "batch_steps" not in make("quadruped", num_envs=1).state_dict()
    env = make("quadruped", num_envs=1, **FADE)
    for bad in (-1, 2.5, True):
        state = env.state_dict()
        state["batch_steps"] = bad
        with pytest.raises(ValueError, match="batch_steps"):
            env.load_state_dict(state)
    state = env.state_dict()
    del state["batch_steps"]
    with pytest.raises(ValueError, match="batch_steps"):
        env.load_state_dict(state)


@pytest.mark.parametrize("fade", [[7, 3], [3, 3], [-1, 4]])
def test_a_fade_that_does_not_run_forward_is_refused(fade: list[int]) -> None:
    with pytest.raises(ValueError, match="swing_fade"):
        make("quadruped", num_envs=1, swing_reference=1.0, swing_fade=fade)


def test_a_fade_without_a_swing_is_refused() -> None:
    with pytest.raises(ValueError, match="swing_fade"):
        make("quadruped", num_envs=1, swing_fade=[3, 7])


@pytest.mark.parametrize("steps", [0, 5, 6, 7, 40])
def test_the_settled_config_makes_an_env_that_acts_as_the_faded_one(steps: int) -> None:
    """`env.overrides` after `steps` steps makes an env whose joint targets at the same clock match the faded
    env's there: evaluation and export see the swing the policy last trained with."""
    kwargs = {"num_envs": 2, "seed": 0, "randomize": False, "resample_commands": False}
    env = make("quadruped", **kwargs, **FADE)
    zeros = np.zeros((2, env.action_dim))
    env.reset(seed=0)
    env.set_commands(np.array([0.5, 0.0, 0.0]))
    for _ in range(steps):
        env.step(zeros)
    settled = env.overrides
    assert settled["swing_fade"] is None and settled["swing_reference"] == pytest.approx(_expected_share(steps))
    assert settled_overrides(FADE, steps) == {**FADE, "swing_reference": settled["swing_reference"],
                                              "swing_fade": None}
    rebuilt = make("quadruped", **{**settled, **kwargs})  # fresh: it has taken no step
    rebuilt.reset(seed=0)
    rebuilt.set_commands(np.array([0.5, 0.0, 0.0]))
    rebuilt.episode_step[:] = env.episode_step  # the same point of the gait clock
    assert rebuilt.swing_share == pytest.approx(env.swing_share, abs=1e-12)
    actions = np.random.default_rng(3).uniform(-1, 1, (2, env.action_dim))
    np.testing.assert_allclose(rebuilt.joint_targets(actions), env.joint_targets(actions), atol=1e-12)
    full = env.joint_targets(actions) + (0.8 - env.swing_share) * _swing_term(env)
    if steps in (5, 6):  # mid-fade, a foot in swing: the unfaded share would have moved the targets
        assert np.abs(full - env.joint_targets(actions)).max() > 1e-3


def test_without_a_fade_the_overrides_are_the_config() -> None:
    env = make("quadruped", num_envs=1, swing_reference=0.5)
    assert env.overrides == env.config.to_dict()
    assert settled_overrides({"swing_reference": 0.5}, 10**6) == {"swing_reference": 0.5}
