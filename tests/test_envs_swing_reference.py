"""The swing reference (`TaskConfig.swing_reference`): feed-forward steps added to the joint targets."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from legged_cmorl.envs import LocomotionEnv, make, terms


def test_joint_targets_add_the_scaled_swing_pose_along_the_clock() -> None:
    env = make("biped", num_envs=3, randomize=False, resample_commands=False, swing_reference=0.5)
    env.reset(seed=0)
    env.set_commands(np.array([[0.5, 0.0, 0.0], [0.0, 0.0, 0.3], [0.0, 0.0, 0.0]]))
    pose = np.asarray(env.robot.gait.swing_pose)
    actions = np.random.default_rng(0).uniform(-1, 1, (3, env.action_dim))
    for _ in range(30):  # through stance and swing of both feet (the clock period is 37.5 steps)
        phase = env.gait_phase.copy()
        local = np.mod(phase[:, None] + np.asarray(env.robot.gait.phase_offsets)[None], 1.0)
        duty = env.robot.gait.duty
        lift = np.where(local >= duty, np.sin(np.pi * (local - duty) / (1 - duty)), 0.0)
        lift[2] = 0.0  # told to stand
        expected = np.asarray(env.default_pose) + env.robot.action_scale * actions + 0.5 * lift @ pose
        np.testing.assert_allclose(env.joint_targets(actions), expected, atol=1e-12)
        env.step(actions)


def test_off_by_default_and_then_the_plain_action_mapping() -> None:
    env = make("biped", num_envs=2, randomize=False)
    env.reset(seed=0)
    assert env.config.swing_reference == 0.0
    a = np.random.default_rng(1).uniform(-1, 1, (2, env.action_dim))
    np.testing.assert_array_equal(env.joint_targets(a), env.default_pose + env.robot.action_scale * a)


@pytest.mark.parametrize("task", ["biped", "quadruped"])
def test_with_zero_actions_the_feet_follow_the_clock(task: str) -> None:
    """Physics: under the reference alone the swing foot leaves the floor when the clock says swing, so the
    foot-contact cost over the first steps falls well below standing's (every foot down: 1 - duty per foot)."""
    costs = {}
    for scale in (0.0, 1.0):
        env = make(task, num_envs=2, randomize=False, resample_commands=False, swing_reference=scale)
        env.reset(seed=0)
        env.set_commands(np.array([0.5, 0.0, 0.0]))
        per_step = [env.step(np.zeros((2, env.action_dim)))[2][:, 0].mean() for _ in range(40)]
        costs[scale] = float(np.mean(per_step))
    assert costs[0.0] == pytest.approx(1 - make(task, num_envs=1).robot.gait.duty, abs=0.03)
    assert costs[1.0] < 0.7 * costs[0.0]


def test_a_robot_without_a_swing_pose_refuses_the_reference() -> None:
    env = make("quadruped", num_envs=1)
    bare = dataclasses.replace(env.robot, gait=dataclasses.replace(env.robot.gait, swing_pose=()))
    config = dataclasses.replace(env.config, swing_reference=1.0)
    with pytest.raises(ValueError, match="swing_pose"):
        LocomotionEnv(env.task_spec, bare, config, num_envs=1)
    LocomotionEnv(env.task_spec, bare, dataclasses.replace(config, swing_reference=0.0), num_envs=1)  # off: accepted


@pytest.mark.parametrize("task", ["biped", "quadruped"])
def test_swing_lift_and_stance_reference_agree(task: str) -> None:
    env = make(task, num_envs=1)
    phase = np.linspace(0, 1, 200, endpoint=False)
    standing = np.zeros(200, dtype=bool)
    g = env.robot.gait
    lift = terms.swing_lift(phase, np.asarray(g.phase_offsets), g.duty, standing)
    ref = terms.stance_reference(phase, np.asarray(g.phase_offsets), g.duty, standing)
    local = np.mod(phase[:, None] + np.asarray(g.phase_offsets)[None], 1.0)
    np.testing.assert_array_equal(lift[ref], 0.0)
    assert np.all(lift[local > g.duty] > 0)  # positive through the whole swing after its first instant
    assert np.all(~ref[local > g.duty])


@pytest.mark.parametrize("task", ["biped", "quadruped"])
def test_the_swing_term_reflects_as_the_mirror_map_does(task: str) -> None:
    """Mirror augmentation stays consistent with the swing on: the mirror image of a state sits half a period
    away on the clock (`envs.mirror`), and there the swing term is the mirror image of this one's."""
    env = make(task, num_envs=1, randomize=False, swing_reference=1.0)
    mirror, pose = env.mirror, np.asarray(env.robot.gait.swing_pose)
    offsets, duty = np.asarray(env.robot.gait.phase_offsets), env.robot.gait.duty
    standing = np.zeros(1, dtype=bool)
    lifted = 0
    for phase in np.linspace(0.0, 1.0, 41):
        here = terms.swing_lift(np.array([phase]), offsets, duty, standing) @ pose
        there = terms.swing_lift(np.array([phase + 0.5]), offsets, duty, standing) @ pose
        np.testing.assert_allclose(mirror.action(here), there, atol=1e-12)
        lifted += int(np.abs(here).max() > 0.1)
    assert lifted > 10  # the check ran through swing phases, not only stance
