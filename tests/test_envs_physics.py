"""The batched env on real MuJoCo physics: costs react to pushes, crouches and lifts; objectives match independent
computations; resets are seeded; bad input is rejected per env; the contract's shapes and dtypes hold."""

import mujoco
import numpy as np
import pytest

from legged_cmorl.envs import make

EXACT = dict(randomize=False, resample_commands=False)


@pytest.fixture(scope="module")
def quad():
    return make("quadruped", num_envs=4, seed=0, **EXACT)


def _settle(env, steps=25):
    zero = np.zeros((env.num_envs, env.action_dim), np.float32)
    for _ in range(steps):
        out = env.step(zero)
    return out


@pytest.mark.parametrize("task", ["quadruped", "biped"])
def test_contract_shapes_and_dtypes(task):
    env = make(task, num_envs=3, seed=1)
    obs = env.reset()
    assert obs.shape == (3, env.obs_dim) and obs.dtype == np.float32
    assert env.obs_layout[-1].stop == env.obs_dim and env.obs_layout[0].start == 0
    assert env.constraint_names == ("foot_contact", "balance", "height")
    assert env.constraint_thresholds.dtype == np.float32 and env.constraint_thresholds.shape == (3,)
    assert env.control_dt == pytest.approx(env.physics_dt * env.substeps)
    obs, obj, cost, term, trunc, info = env.step(np.zeros((3, env.action_dim), np.float32))
    assert obj.shape == (3, 2) and obj.dtype == np.float32
    assert cost.shape == (3, 3) and cost.dtype == np.float32 and np.all((cost >= 0) & (cost <= 1))
    assert term.dtype == bool and trunc.dtype == bool
    for key in ("final_obs", "time_outs", "invalid_action", "physics_reset"):
        assert key in info
    assert env.foot_contacts.shape == (3, len(env.robot.foot_geoms))
    assert np.all((env.gait_phase >= 0) & (env.gait_phase < 1))
    with pytest.raises(ValueError):
        env.qpos[0, 0] = 1.0  # read-only view


def test_standing_robot_is_feasible_and_stable(quad):
    quad.reset()
    quad.set_commands([0.0, 0.0, 0.0])
    obs, obj, cost, term, trunc, info = _settle(quad, 50)
    assert not term.any()
    np.testing.assert_array_equal(cost, 0.0)  # all feet down (= stand reference), upright, above min height
    assert quad.foot_contacts.all() and quad.stance_reference.all()
    assert np.all(quad.qpos[:, 2] > quad.robot.min_height)


def test_push_tilts_robot_and_raises_balance_cost(quad):
    quad.reset()
    quad.set_commands([0.0, 0.0, 0.0])
    _settle(quad, 10)
    qvel = quad.qvel.copy()
    qvel[0, 1] = 1.2  # a sideways shove: 1.2 m/s lateral base velocity on env 0 only
    quad.set_state(quad.qpos[:1], qvel[:1], env_ids=[0])
    balance = []
    for _ in range(15):
        _, _, cost, term, _, _ = quad.step(np.zeros((4, 12), np.float32))
        balance.append(cost[:, 1])
        if term[0]:
            break
    balance = np.array(balance)
    assert balance[:, 0].max() == 1.0
    assert balance[:, 1:].max() == 0.0


def test_crouch_raises_height_cost(quad):
    quad.reset()
    quad.set_commands([0.0, 0.0, 0.0])
    _settle(quad, 10)
    crouch = np.zeros((4, 12), np.float32)
    crouch[:2] = np.tile([0.0, (1.2 - 0.9) / 0.25, (-2.3 + 1.8) / 0.25], 4)  # thighs up, knees folded
    for i in range(50):
        _, _, cost, term, _, _ = quad.step(crouch * min(1.0, i / 25))  # lowered over half a second
    assert not term.any()
    np.testing.assert_array_equal(cost[:, 2], [1, 1, 0, 0])
    assert np.all(quad.qpos[:2, 2] < quad.robot.min_height)


def test_lifted_robot_inverts_contact_pattern(quad):
    """Stand command: reference all-stance. Feet on the floor match it (cost 0); lifted into the air, cost 1."""
    quad.reset()
    quad.set_commands([0.0, 0.0, 0.0])
    _settle(quad, 10)
    qpos = quad.qpos.copy()
    qpos[1, 2] += 0.5
    quad.set_state(qpos[1:2], np.zeros((1, quad.model.nv)), env_ids=[1])
    assert not quad.foot_contacts[1].any() and quad.foot_contacts[0].all()
    _, _, cost, _, _, _ = quad.step(np.zeros((4, 12), np.float32))
    assert cost[0, 0] == 0.0 and cost[1, 0] == 1.0


def test_tracking_maximal_when_base_velocity_equals_command():
    """In free flight (no contact, no drag) the base keeps the velocity set by set_state through one step."""
    env = make("quadruped", num_envs=2, seed=0, **EXACT)
    env.reset()
    cmd = np.array([0.8, -0.2, 0.4])
    env.set_commands(cmd)
    qpos = env.qpos.copy()
    qpos[:, 2] = 1.0
    yaw = 0.7
    qpos[:, 3:7] = [np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]
    world_v = np.array([np.cos(yaw) * cmd[0] - np.sin(yaw) * cmd[1], np.sin(yaw) * cmd[0] + np.cos(yaw) * cmd[1]])
    qvel = np.zeros((2, env.model.nv))
    qvel[0, 0:2] = world_v  # env 0: exactly the command (in the base frame)
    qvel[0, 5] = cmd[2]
    qvel[1, 0:2] = world_v + [0.5, 0.0]  # env 1: 0.5 m/s off
    qvel[1, 5] = cmd[2]
    env.set_state(qpos, qvel)
    _, obj, _, _, _, _ = env.step(np.zeros((2, 12), np.float32))
    assert obj[0, 0] == pytest.approx(1.5, abs=2e-3)
    assert obj[1, 0] == pytest.approx(np.exp(-0.25 / 0.25) + 0.5, abs=2e-2)


def test_energy_matches_hand_stepped_mjdata():
    env = make("quadruped", num_envs=2, seed=3, **EXACT)
    env.reset()
    model = env.model
    data = mujoco.MjData(model)
    data.qpos[:] = env.qpos[0]
    data.qvel[:] = env.qvel[0]
    data.ctrl[:] = env.default_pose
    dof = [model.joint(j).dofadr[0] for j in env.robot.joint_names]
    rng = np.random.default_rng(0)
    for _ in range(15):
        a = rng.uniform(-1, 1, (2, 12)).astype(np.float32)
        _, obj, _, _, _, info = env.step(a)
        data.ctrl[:] = env.default_pose + env.robot.action_scale * a[0].astype(np.float64)
        power = 0.0
        for _ in range(env.substeps):
            qdot = data.qvel[dof].copy()
            mujoco.mj_step(model, data)  # actuator_force is computed from the state before the step
            power += np.sum(np.abs(data.actuator_force * qdot))
        power /= env.substeps
        assert info["power"][0] == pytest.approx(power, rel=1e-5, abs=1e-6)
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, data.qpos[3:7])
        v_base = rot.reshape(3, 3).T @ data.qvel[0:3]
        cmd = env.commands[0].astype(np.float64)
        error = np.sum((v_base[:2] - cmd[:2]) ** 2) + (data.qvel[5] - cmd[2]) ** 2
        expected = np.exp(-power / env.config.power_scale_w - error / env.config.tracking_sigma2)
        assert obj[0, 1] == pytest.approx(expected, rel=1e-5)
    np.testing.assert_allclose(env.qpos[0], data.qpos, atol=1e-6)  # same physics, not just the same formula
    assert info["power"][0] > 1.0  # random actions do work


def _rollout(seed, steps=30, threads=2):
    env = make("quadruped", num_envs=6, seed=seed, episode_length_s=0.3, num_threads=threads)
    obs = [env.reset()]
    rng = np.random.default_rng(123)
    out = []
    for _ in range(steps):
        o, obj, cost, term, trunc, info = env.step(rng.normal(0, 0.5, (6, 12)).astype(np.float32))
        out += [o, obj, cost, term, trunc, info["final_obs"]]
    return obs + out, env


def test_same_seed_identical_different_seed_differs():
    a, env = _rollout(7)
    b, _ = _rollout(7, threads=1)  # the batch is bit-identical at any thread count
    c, _ = _rollout(8)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert not all(np.array_equal(x, y) for x, y in zip(a, c))
    # randomised models differ across envs and stay within the configured range
    mu = [env.physics.env_model(i).geom_friction[env._foot_geoms[0], 0] for i in range(6)]
    assert len(set(mu)) == 6 and all(0.4 <= m <= 1.25 for m in mu)


def test_timeout_is_truncation_with_final_obs():
    env = make("quadruped", num_envs=2, seed=0, episode_length_s=0.1, **EXACT)  # 5 control steps
    env.reset()
    for _ in range(5):
        obs, _, _, term, trunc, info = env.step(np.zeros((2, 12), np.float32))
    assert trunc.all() and not term.any() and np.array_equal(info["time_outs"], trunc)
    assert not np.array_equal(info["final_obs"], obs)  # obs is the next episode's first
    np.testing.assert_array_equal(env.episode_step, 0)


def test_upside_down_robot_terminates():
    env = make("quadruped", num_envs=2, seed=0, **EXACT)
    env.reset()
    qpos = env.qpos.copy()
    qpos[1, 3:7] = [0.0, 1.0, 0.0, 0.0]  # rolled 180 degrees
    qpos[1, 2] = 0.15
    env.set_state(qpos, np.zeros((2, env.model.nv)))
    _, _, cost, term, trunc, _ = env.step(np.zeros((2, 12), np.float32))
    np.testing.assert_array_equal(term, [False, True])
    assert cost[1, 1] == 1.0 and not trunc.any()


def test_bad_actions():
    env = make("quadruped", num_envs=3, seed=0, **EXACT)
    env.reset()
    with pytest.raises(ValueError, match=r"expected shape \(3, 12\)"):
        env.step(np.zeros((3, 11), np.float32))
    with pytest.raises(ValueError, match="actions"):
        env.step(np.zeros(12, np.float32))
    _settle(env, 3)
    a = np.zeros((3, 12), np.float32)
    a[1, 4] = np.nan
    a[2, 0] = np.inf
    obs, obj, cost, term, trunc, info = env.step(a)
    np.testing.assert_array_equal(info["invalid_action"], [False, True, True])
    np.testing.assert_array_equal(term, [False, True, True])
    np.testing.assert_array_equal(env.episode_step, [4, 0, 0])
    assert np.isfinite(obs).all() and np.isfinite(obj).all()


def test_physics_blowup_resets_env_without_nan():
    env = make("quadruped", num_envs=3, seed=0, **EXACT)
    env.reset()
    qvel = env.qvel.copy()
    qvel[2, 6:] = 1e7  # absurd joint velocities
    env.set_state(env.qpos, qvel)
    obs, obj, cost, term, trunc, info = env.step(np.zeros((3, 12), np.float32))
    np.testing.assert_array_equal(info["physics_reset"], [False, False, True])
    assert term[2] and not term[:2].any()
    assert np.isfinite(obs).all() and np.isfinite(info["final_obs"]).all() and np.isfinite(obj).all()
    obs, _, _, _, _, info = env.step(np.zeros((3, 12), np.float32))  # the reset env runs normally again
    assert not info["physics_reset"].any() and np.isfinite(obs).all()


def test_commands_sampled_in_ranges_with_standing_share():
    env = make("quadruped", num_envs=400, seed=0, randomize=False)
    env.reset()
    cmd = env.commands
    rng_ = env.task_spec.commands
    moving = ~env.standing
    assert np.all((cmd[:, 0] >= rng_.lin_vel_x[0]) & (cmd[:, 0] <= rng_.lin_vel_x[1]))
    assert np.all(np.abs(cmd[:, 2]) <= rng_.yaw_rate[1] + 1e-6)
    assert 0.05 < env.standing.mean() < 0.25 and np.all(cmd[~moving] == 0)
    with pytest.raises(ValueError, match="commands"):
        env.set_commands(np.zeros((2, 3)))


def test_objective_set_is_configurable_and_unknown_task_fails():
    env = make("biped", num_envs=2, objectives=("velocity_tracking", "energy_efficiency", "smoothness"))
    env.reset()
    _, obj, _, _, _, _ = env.step(np.ones((2, env.action_dim), np.float32))
    assert obj.shape == (2, 3) and env.objective_names[2] == "smoothness"
    assert obj[0, 2] == pytest.approx(np.exp(-1.0 / 0.1), rel=1e-5)  # first step: a_prev = 0
    assert env.overrides["objectives"] == ["velocity_tracking", "energy_efficiency", "smoothness"]
    with pytest.raises(ValueError, match="known tasks"):
        make("hexapod", 1)
    with pytest.raises(ValueError, match="valid keys"):
        make("quadruped", 1, frictoin_range=(0.5, 1.0))


def test_observation_terms_follow_documented_formulas():
    from scipy.spatial.transform import Rotation

    env = make("biped", num_envs=1, seed=0, **EXACT)
    env.reset()
    env.set_commands([0.5, 0.0, -0.2])
    rot = Rotation.from_euler("xyz", [20, -10, 45], degrees=True)
    qpos = env.qpos.copy()
    qpos[0, 3:7] = np.roll(rot.as_quat(), 1)  # scipy (x, y, z, w) -> MuJoCo (w, x, y, z)
    qpos[0, env._qadr] = env.default_pose + 0.1
    qvel = np.zeros((1, env.model.nv))
    qvel[0, 0:3] = [0.3, -0.2, 0.1]  # world frame
    qvel[0, 3:6] = [0.4, -0.8, 1.2]
    qvel[0, env._vadr] = 2.0
    env.set_state(qpos, qvel)
    obs = env.observe()[0]
    t = {term.name: obs[term.start:term.stop] / np.array(term.scale) for term in env.obs_layout}
    np.testing.assert_allclose(t["base_lin_vel"], rot.inv().apply([0.3, -0.2, 0.1]), atol=1e-6)
    np.testing.assert_allclose(t["base_ang_vel"], [0.4, -0.8, 1.2], rtol=1e-6)
    np.testing.assert_allclose(t["projected_gravity"], rot.inv().apply([0, 0, -1.0]), atol=1e-6)
    np.testing.assert_allclose(t["command"], [0.5, 0.0, -0.2], atol=1e-6)
    np.testing.assert_allclose(t["joint_pos"], 0.1, atol=1e-6)
    np.testing.assert_allclose(t["joint_vel"], 2.0, rtol=1e-6)
    np.testing.assert_allclose(t["last_action"], 0.0)
    np.testing.assert_allclose(t["gait_phase"], [0.0, 1.0], atol=1e-7)  # t = 0 at an episode's start
    assert [term.name for term in env.obs_layout] == ["base_lin_vel", "base_ang_vel", "projected_gravity", "command",
                                                      "joint_pos", "joint_vel", "last_action", "gait_phase"]


def test_frozen_commands_survive_automatic_resets():
    env = make("quadruped", num_envs=2, seed=0, episode_length_s=0.06, **EXACT)
    env.reset()
    env.set_commands([[0.7, 0.0, 0.1], [0.0, 0.0, 0.0]])
    for _ in range(4):  # crosses an episode end (3 steps)
        _, _, _, _, trunc, _ = env.step(np.zeros((2, 12), np.float32))
    np.testing.assert_allclose(env.commands, [[0.7, 0.0, 0.1], [0.0, 0.0, 0.0]], rtol=1e-6)
    resampling = make("quadruped", num_envs=2, seed=0, episode_length_s=0.06, randomize=False)
    resampling.reset()
    resampling.set_commands([0.7, 0.0, 0.1])
    for _ in range(3):
        resampling.step(np.zeros((2, 12), np.float32))
    assert not np.allclose(resampling.commands, [0.7, 0.0, 0.1])  # a new episode draws new commands
