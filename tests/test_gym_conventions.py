"""The tasks speak gymnasium, MO-Gymnasium and Safety-Gymnasium as their users expect.

Registration on `import legged_cmorl`, the spec's episode length, rgb_array rendering through gymnasium's own
RecordVideo, the action box, the shape check, the cost wrapper, the `VectorEnv` view, and MO-Gymnasium's wrappers
(LinearReward, MORecordEpisodeStatistics, MOSyncVectorEnv and its vector statistics) on them.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import gymnasium
import mo_gymnasium
import numpy as np
import pytest
from mo_gymnasium.wrappers import LinearReward, MORecordEpisodeStatistics
from mo_gymnasium.wrappers.vector import MORecordEpisodeStatistics as MOVectorStatistics
from mo_gymnasium.wrappers.vector import MOSyncVectorEnv

import legged_cmorl  # noqa: F401  (registers the ids)
from legged_cmorl.envs import make
from legged_cmorl.envs.gym_env import LeggedGymEnv
from legged_cmorl.envs.gym_vector import LeggedVectorEnv
from legged_cmorl.envs.safety import SafetyCostWrapper

REPO = Path(__file__).resolve().parents[1]
QUAD = "legged_cmorl/Quadruped-v0"


def _python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)


def test_import_legged_cmorl_registers_the_ids_and_the_module_prefix_needs_no_import():
    done = _python("import gymnasium, legged_cmorl\n"
                   "env = gymnasium.make('legged_cmorl/Biped-v0')\n"
                   "print(env.spec.id, env.spec.max_episode_steps)")
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["legged_cmorl/Biped-v0", "1000"]
    done = _python("import gymnasium\n"
                   "env = gymnasium.make('legged_cmorl:legged_cmorl/Quadruped-v0')\n"
                   "print(env.unwrapped.env.task)")
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "quadruped"


@pytest.mark.parametrize("task", ["quadruped", "biped"])
def test_spec_episode_length_is_the_tasks_and_the_time_limit_agrees(task):
    env_id = f"legged_cmorl/{task.capitalize()}-v0"
    env = gymnasium.make(env_id, randomize=False)
    assert env.spec.max_episode_steps == env.unwrapped.env.max_episode_steps == 1000
    assert isinstance(env, gymnasium.wrappers.TimeLimit) or any(
        isinstance(w, gymnasium.wrappers.TimeLimit) for w in _wrappers(env))
    short = gymnasium.make(env_id, max_episode_steps=3, randomize=False)
    short.reset(seed=0)
    ends = [short.step(np.zeros(short.action_space.shape, np.float32))[3] for _ in range(3)]
    assert ends == [False, False, True]


def _wrappers(env):
    while isinstance(env, gymnasium.Wrapper):
        yield env
        env = env.env


def test_action_box_is_one_action_scale_about_the_pose_and_shapes_are_checked():
    env = gymnasium.make(QUAD, randomize=False)
    base = env.unwrapped
    assert env.action_space == gymnasium.spaces.Box(-1.0, 1.0, (12,), np.float32)
    env.action_space.seed(0)
    offsets = np.stack([base.env.robot.action_scale * env.action_space.sample() for _ in range(200)])
    assert np.abs(offsets).max() <= 0.25 + 1e-6  # rad from the default pose: 0.25, not 2.5
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action: expected shape \(12,\), got \(1, 12\)"):
        env.step(np.zeros((1, 12), np.float32))
    wide = gymnasium.make(QUAD, action_bound=10.0)
    assert wide.action_space.high.max() == 10.0
    with pytest.raises(ValueError, match="action_bound"):
        gymnasium.make(QUAD, action_bound=11.0)


def test_rgb_array_frames_follow_the_robot_and_record_video_writes_the_episode(tmp_path):
    env = gymnasium.make(QUAD, render_mode="rgb_array", episode_length_s=0.2, randomize=False, render_width=160,
                         render_height=120)
    assert env.metadata["render_fps"] == 50
    env = gymnasium.wrappers.RecordVideo(env, str(tmp_path / "videos"), episode_trigger=lambda k: k == 0,
                                         disable_logger=True)
    env.reset(seed=0)
    first = env.render()
    assert first.shape == (120, 160, 3) and first.dtype == np.uint8 and first.std() > 10
    rng = np.random.default_rng(0)
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 12).astype(np.float32))
        done = terminated or truncated
    assert np.abs(env.render().astype(int) - first.astype(int)).max() > 0  # the robot moved in the picture
    env.close()
    videos = list((tmp_path / "videos").glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000
    with pytest.raises(ValueError, match="render_mode: expected None or one of"):
        LeggedGymEnv(render_mode="ansi")


def test_safety_wrapper_returns_the_scalar_reward_and_cost_in_safety_gymnasium_order():
    env = SafetyCostWrapper(gymnasium.make(QUAD, randomize=False), preference=[0.7, 0.3])
    twin = make("quadruped", num_envs=1, seed=0, randomize=False)
    obs, _ = env.reset(seed=3)
    np.testing.assert_array_equal(obs, twin.reset(seed=3)[0])
    rng = np.random.default_rng(1)
    for _ in range(5):
        action = rng.uniform(-1, 1, 12).astype(np.float32)
        out = env.step(action)
        assert len(out) == 6
        obs, reward, cost, terminated, truncated, info = out
        _, objectives, costs, _, _, _ = twin.step(action[None])
        assert isinstance(reward, float) and isinstance(cost, float)
        assert reward == pytest.approx(float(np.dot([0.7, 0.3], objectives[0])), rel=1e-6)
        assert cost == pytest.approx(float(costs[0].sum()), rel=1e-6, abs=1e-9)
        np.testing.assert_array_equal(info["cost"], costs[0])
    weighted = SafetyCostWrapper(gymnasium.make(QUAD), cost_weights=[0.0, 1.0, 0.0])
    assert weighted.cost_weights.tolist() == [0.0, 1.0, 0.0]
    with pytest.raises(ValueError, match="preference"):
        SafetyCostWrapper(gymnasium.make(QUAD), preference=[0.5, 0.2])


def test_vector_env_is_the_batched_env_with_same_step_autoreset():
    envs = gymnasium.make_vec(QUAD, num_envs=4, vectorization_mode="vector_entry_point", max_episode_steps=5,
                              randomize=False)
    assert isinstance(envs.unwrapped, LeggedVectorEnv)
    assert envs.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.SAME_STEP
    assert envs.action_space.shape == (4, 12) and envs.single_action_space.high.max() == 1.0
    twin = make("quadruped", num_envs=4, seed=0, randomize=False, episode_length_s=5 * 0.02)
    obs, _ = envs.reset(seed=7)
    np.testing.assert_array_equal(obs, twin.reset(seed=7))
    rng = np.random.default_rng(0)
    for _ in range(5):
        actions = rng.uniform(-1, 1, (4, 12)).astype(np.float32)
        obs, rewards, terminations, truncations, info = envs.step(actions)
        t_obs, objectives, costs, t_term, t_trunc, t_info = twin.step(actions)
        np.testing.assert_array_equal(obs, t_obs)
        np.testing.assert_array_equal(rewards, objectives)
        np.testing.assert_array_equal(info["cost"], costs)
    assert truncations.all() and info["_final_obs"].all()  # the 5th step ended every episode
    np.testing.assert_array_equal(np.stack(info["final_obs"]), t_info["final_obs"])
    with pytest.raises(ValueError, match=r"actions: expected shape \(4, 12\)"):
        envs.step(np.zeros((12,), np.float32))


def test_mo_gymnasium_wrappers_work_on_the_single_and_the_vector_env():
    env = MORecordEpisodeStatistics(gymnasium.make(QUAD, episode_length_s=0.1, randomize=False), gamma=0.9)
    scalar = LinearReward(env, weight=np.array([0.7, 0.3], dtype=np.float32))
    scalar.reset(seed=0)
    total = np.zeros(2)
    for _ in range(5):
        _, reward, terminated, truncated, info = scalar.step(np.zeros(12, np.float32))
        assert np.isscalar(reward) or np.ndim(reward) == 0
        assert reward == pytest.approx(float(np.dot([0.7, 0.3], info["vector_reward"])), rel=1e-6)
        total += info["vector_reward"]
    assert truncated and info["episode"]["l"] == 5
    np.testing.assert_allclose(info["episode"]["r"], total, rtol=1e-5)
    assert info["episode"]["dr"].shape == (2,)

    sync = MOSyncVectorEnv([lambda: gymnasium.make(QUAD, randomize=False) for _ in range(2)])
    sync.reset(seed=0)
    _, rewards, _, _, info = sync.step(np.zeros((2, 12), np.float32))
    assert rewards.shape == (2, 2) and info["cost"].shape == (2, 3)

    batched = MOVectorStatistics(gymnasium.make_vec(QUAD, num_envs=3, vectorization_mode="vector_entry_point",
                                                    max_episode_steps=4, randomize=False), gamma=0.9)
    batched.reset(seed=0)
    for _ in range(4):
        _, rewards, _, truncations, info = batched.step(np.zeros((3, 12), np.float32))
    assert rewards.shape == (3, 2) and truncations.all()
    assert info["episode"]["r"].shape == (3, 2) and info["episode"]["l"].tolist() == [4, 4, 4]
    assert mo_gymnasium.__version__
