"""A policy-set cadence (`TaskConfig.cadence_span`): one action beyond the joints' sets the gait clock's rate."""

from __future__ import annotations

import numpy as np
import pytest

from legged_cmorl.envs import make, terms
from legged_cmorl.export.metadata import PolicyJsonError, build_policy_json

SPAN = 0.3


def _env(num_envs: int, **overrides):
    env = make("quadruped", num_envs=num_envs, randomize=False, resample_commands=False, cadence_span=SPAN,
               **overrides)
    env.reset(seed=0)
    return env


def test_off_by_default_one_action_per_joint_and_the_clock_of_episode_time() -> None:
    env = make("quadruped", num_envs=2, randomize=False)
    env.reset(seed=0)
    assert env.config.cadence_span == 0.0 and env.action_dim == env.num_joints == 12
    for _ in range(7):
        env.step(np.zeros((2, 12)))
    np.testing.assert_array_equal(env.gait_phase, np.mod(7 * env.control_dt / env.robot.gait.period_s, 1.0))
    assert "gait_phase" not in env.state_dict()


def test_the_last_action_sets_the_clock_rate_within_the_span() -> None:
    """After k steps at a constant cadence action c the phase is k dt (1 + s clip(c, -1, 1)) / period mod 1, and the
    gait reference (stance feet) is the trot's at that phase."""
    env = _env(5)
    assert env.action_dim == env.num_joints + 1
    cadence = np.array([-3.0, -0.5, 0.0, 0.5, 1.0])  # -3 clips to -1
    actions = np.zeros((5, env.action_dim))
    actions[:, -1] = cadence
    period, dt = env.robot.gait.period_s, env.control_dt
    for k in range(1, 41):
        env.step(actions)
        expected = np.mod(k * dt * (1.0 + SPAN * np.clip(cadence, -1.0, 1.0)) / period, 1.0)
        np.testing.assert_allclose(env.gait_phase, expected, atol=1e-9)
    reference = terms.stance_reference(env.gait_phase, np.asarray(env.robot.gait.phase_offsets),
                                       env.robot.gait.duty, env.standing)
    np.testing.assert_array_equal(env.stance_reference, reference)
    # the observation's clock is the policy's clock, and the last action term carries the cadence action
    clock = next(t for t in env.obs_layout if t.name == "gait_phase")
    angle = 2 * np.pi * env.gait_phase
    np.testing.assert_allclose(env.observe()[:, clock.start:clock.stop], np.stack([np.sin(angle), np.cos(angle)], 1),
                               atol=1e-6)
    last = next(t for t in env.obs_layout if t.name == "last_action")
    assert last.stop - last.start == env.action_dim
    np.testing.assert_allclose(env.observe()[:, last.stop - 1], cadence, atol=1e-6)


def test_the_cadence_action_is_not_a_joint_target() -> None:
    env = _env(2)
    a = np.random.default_rng(0).uniform(-1, 1, (2, env.action_dim))
    np.testing.assert_array_equal(env.joint_targets(a), env.default_pose + env.robot.action_scale * a[:, :12])


def test_a_reset_env_starts_its_clock_at_zero() -> None:
    env = _env(2, episode_length_s=0.1)  # 5 control steps: time-outs reset the envs
    actions = np.zeros((2, env.action_dim))
    actions[:, -1] = 1.0
    for _ in range(4):
        env.step(actions)
    assert np.all(env.gait_phase > 0)
    _, _, _, _, truncated, _ = env.step(actions)
    assert truncated.all()
    np.testing.assert_array_equal(env.gait_phase, 0.0)


def test_state_dict_carries_the_clock_and_a_restored_env_steps_alike() -> None:
    env = _env(3)
    rng = np.random.default_rng(1)
    for _ in range(13):
        env.step(rng.uniform(-1, 1, (3, env.action_dim)))
    twin = make("quadruped", num_envs=3, randomize=False, resample_commands=False, cadence_span=SPAN)
    twin.load_state_dict(env.state_dict())
    for _ in range(5):
        a = rng.uniform(-1, 1, (3, env.action_dim))
        np.testing.assert_array_equal(env.step(a)[0], twin.step(a)[0])
    np.testing.assert_array_equal(env.gait_phase, twin.gait_phase)
    bad = env.state_dict()
    bad["gait_phase"] = np.full(3, 1.5)
    with pytest.raises(ValueError, match="gait_phase"):
        twin.load_state_dict(bad)
    missing = env.state_dict()
    del missing["gait_phase"]
    with pytest.raises(ValueError, match="gait_phase"):
        twin.load_state_dict(missing)


def test_a_state_saved_before_a_config_field_existed_loads_at_that_fields_default() -> None:
    env = make("quadruped", num_envs=2, randomize=False)
    env.reset(seed=0)
    state = env.state_dict()
    del state["config"]["cadence_span"]  # what a run saved before the field existed holds
    twin = make("quadruped", num_envs=2, randomize=False)
    twin.load_state_dict(state)
    with pytest.raises(ValueError, match="gait_phase"):  # a clock-setting env needs the saved clock
        _env(2).load_state_dict(state)
    state["gait_phase"] = np.zeros(2)
    with pytest.raises(ValueError, match="cadence_span"):
        _env(2).load_state_dict(state)


def test_the_mirror_keeps_the_cadence_action_and_reflected_walking_stays_in_phase() -> None:
    env = _env(2)
    mirror = env.mirror
    assert mirror.action.index[-1] == env.num_joints and mirror.action.sign[-1] == 1.0
    assert mirror.action.is_involution() and mirror.obs.is_involution()
    rng = np.random.default_rng(4)
    a = rng.uniform(-1, 1, (1, env.action_dim))
    for _ in range(10):  # the same cadence action in both rows: the clocks stay equal
        env.step(np.concatenate([a, mirror.action(a)]))
    assert env.gait_phase[0] == env.gait_phase[1]


@pytest.mark.parametrize("span", [-0.1, 1.0, 1.5])
def test_a_span_outside_zero_to_one_is_refused(span: float) -> None:
    with pytest.raises(ValueError, match="cadence_span"):
        make("quadruped", num_envs=1, cadence_span=span)


def test_export_refuses_a_policy_that_sets_its_cadence() -> None:
    env = _env(1)
    with pytest.raises(PolicyJsonError, match="cadence_span"):
        build_policy_json({"action_dim": env.action_dim}, env)


def test_the_task_as_trained_randomised_and_resampled_steps_with_it() -> None:
    env = make("quadruped", num_envs=4, seed=2, cadence_span=SPAN)
    env.reset()
    rng = np.random.default_rng(3)
    for _ in range(20):
        obs, objectives, costs, *_ = env.step(rng.uniform(-1, 1, (4, env.action_dim)))
    assert obs.shape == (4, env.obs_dim) and np.isfinite(objectives).all() and np.isfinite(costs).all()
    assert len(set(np.round(env.gait_phase, 9))) == 4  # each env at the clock its own actions set


def test_a_finished_run_that_sets_its_cadence_is_not_told_to_export(tmp_path) -> None:
    import json

    from legged_cmorl.runner.next_steps import next_commands

    for span, exported in ((0.3, False), (0.0, True)):
        run = tmp_path / f"span{span}"
        run.mkdir()
        (run / "config.json").write_text(json.dumps({"run": {"task": "quadruped",
                                                             "env_overrides": {"cadence_span": span}}}))
        commands = [command for command, _ in next_commands(run)]
        assert any(c.startswith("legged-cmorl export") for c in commands) is exported
        assert any(c.startswith("legged-cmorl explore") for c in commands)
