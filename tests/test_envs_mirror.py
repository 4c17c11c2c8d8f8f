"""The left/right mirror maps (`legged_cmorl.envs.mirror`) against MuJoCo itself: the observation of a physically
reflected state is the reflected observation, and a reflected action drives the reflected state to the reflection
of the next state, with the same objectives and costs and the twin feet in contact."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch

from legged_cmorl.envs import make
from legged_cmorl.envs.mirror import Mirror, SignedPermutation, joint_mirror, mirror_maps

ROBOTS = ("quadruped", "biped")


def _reflect_state(qpos: np.ndarray, qvel: np.ndarray, joints: SignedPermutation, qadr: np.ndarray,
                   vadr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The state reflected in the world's x-z plane, written out from MuJoCo's free-joint conventions."""
    qpos, qvel = qpos.copy(), qvel.copy()
    qpos[:, 1] *= -1.0  # base position y
    qpos[:, 3:7] *= np.array([1.0, -1.0, 1.0, -1.0])  # orientation F R F: quaternion (w, -x, y, -z)
    qvel[:, 1] *= -1.0  # base linear velocity (world frame) y
    qvel[:, 3:6] *= np.array([-1.0, 1.0, -1.0])  # angular velocity (body frame), a pseudo-vector
    qpos[:, qadr] = joints(qpos[:, qadr])
    qvel[:, vadr] = joints(qvel[:, vadr])
    return qpos, qvel


def _walked_state(task: str, steps: int = 30, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A generic asymmetric state: random actions from a randomised start (with a sideways and a turn command)."""
    env = make(task, num_envs=1, seed=seed)
    env.reset()
    rng = np.random.default_rng(seed)
    action = np.zeros((1, env.action_dim))
    for _ in range(steps):
        action = rng.uniform(-0.5, 0.5, (1, env.action_dim))
        env.step(action)
    return env.qpos.copy(), env.qvel.copy(), action


@pytest.fixture(scope="module", params=ROBOTS)
def task(request):
    return request.param


def test_both_robots_have_a_mirror_that_is_an_involution(task):
    env = make(task, num_envs=1)
    mirror = env.mirror
    assert isinstance(mirror, Mirror)
    assert mirror.obs.is_involution() and mirror.action.is_involution()
    twins = {"quadruped": (3, 4, 5, 0, 1, 2, 9, 10, 11, 6, 7, 8), "biped": (5, 6, 7, 8, 9, 0, 1, 2, 3, 4)}[task]
    assert mirror.action.index == twins
    # roll/abduction and yaw joints change sign, pitch joints keep it
    names = env.robot.joint_names
    flipped = {names[i] for i, s in enumerate(mirror.action.sign) if s < 0}
    assert flipped == {n for n in names if any(k in n for k in ("_hip_joint", "hip_yaw", "hip_roll"))}


def test_the_reflected_state_observes_the_reflected_observation(task):
    """obs(M state, phase + half a period) = M_obs obs(state, phase), term by term, for both gaits."""
    env = make(task, num_envs=1, seed=3)
    qpos, qvel, action = _walked_state(task)
    mirror = env.mirror
    rqpos, rqvel = _reflect_state(qpos, qvel, mirror.action, env._qadr, env._vadr)
    command = np.array([[0.4, -0.3, 0.5]])
    phase = np.array([0.137])
    obs = env._obs(qpos, qvel, command, action, phase)
    reflected = env._obs(rqpos, rqvel, command * np.array([1.0, -1.0, -1.0]), mirror.action(action), phase + 0.5)
    np.testing.assert_allclose(mirror.obs(obs), reflected, atol=1e-6)
    assert not np.allclose(obs, reflected, atol=1e-3)  # the state is not its own mirror image


def test_a_reflected_action_drives_the_reflected_state_to_the_reflected_next_state(task):
    env = make(task, num_envs=2, seed=1, randomize=False, resample_commands=False)
    env.reset()
    qpos, qvel, _ = _walked_state(task, steps=25, seed=2)
    mirror = env.mirror
    rqpos, rqvel = _reflect_state(qpos, qvel, mirror.action, env._qadr, env._vadr)
    env.set_state(np.concatenate([qpos, rqpos]), np.concatenate([qvel, rqvel]))
    command = np.array([0.5, 0.2, -0.4])
    env.set_commands(np.stack([command, command * np.array([1.0, -1.0, -1.0])]))
    rng = np.random.default_rng(5)
    contacts_seen = 0
    for _ in range(5):
        a = rng.uniform(-0.5, 0.5, (1, env.action_dim))
        obs, objectives, costs, terminated, _, _ = env.step(np.concatenate([a, mirror.action(a)]))
        assert not terminated.any()
        # the gait clock is the one term the shared episode time does not reflect (half a period apart)
        np.testing.assert_allclose(mirror.obs(obs[0])[:-2], obs[1][:-2], atol=1e-4)
        np.testing.assert_allclose(objectives[0], objectives[1], atol=1e-4)
        balance_and_height = [env.constraint_names.index(n) for n in ("balance", "height")]
        np.testing.assert_allclose(costs[0, balance_and_height], costs[1, balance_and_height], atol=1e-6)
        feet = env.foot_contacts
        foot_twins = {"quadruped": [1, 0, 3, 2], "biped": [1, 0]}[task]
        np.testing.assert_array_equal(feet[0][foot_twins], feet[1])
        contacts_seen += int(feet.sum())
    assert contacts_seen > 0


def test_signed_permutation_works_on_numpy_and_torch_alike():
    p = SignedPermutation((1, 0, 2), (-1.0, 1.0, -1.0))
    x = np.arange(6.0).reshape(2, 3)
    np.testing.assert_array_equal(p(x), [[-1.0, 0.0, -2.0], [-4.0, 3.0, -5.0]])
    np.testing.assert_array_equal(p(torch.as_tensor(x, dtype=torch.float32)).numpy(), p(x))
    for bad in (((0, 0, 2), (1.0, 1.0, 1.0)), ((0, 1), (1.0, 1.0, 1.0)), ((0, 1, 2), (1.0, 0.5, 1.0))):
        with pytest.raises(ValueError, match="permutation"):
            SignedPermutation(*bad)


def test_a_robot_that_is_not_its_own_mirror_image_has_no_mirror(task):
    env = make(task, num_envs=1)
    m, robot, qpos0 = env.model, env.robot, env._qpos0.copy()
    assert mirror_maps(m, robot, env.obs_layout, qpos0) is not None
    twisted = qpos0.copy()
    twisted[env._qadr[0]] += 0.2  # one left joint bent: the pose is not its own reflection
    assert joint_mirror(m, robot, twisted) is None
    moved = mujoco.MjModel.from_xml_path(str(robot.scene_xml))
    hip = moved.joint(robot.joint_names[0]).id
    moved.body_pos[moved.jnt_bodyid[hip], 1] += 0.01  # one hip 1 cm further out than its twin
    assert joint_mirror(moved, robot, qpos0) is None
