"""The gymnasium registration passes gymnasium's own checker; stock rsl_rl PPO trains on the rsl_rl adapter."""

import warnings

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

import legged_cmorl.envs  # noqa: F401  (registers the gymnasium ids)
from legged_cmorl.envs import make
from legged_cmorl.envs.rsl_rl_env import RslRlVecEnv


@pytest.mark.parametrize("env_id", ["legged_cmorl/Quadruped-v0", "legged_cmorl/Biped-v0"])
def test_gymnasium_check_env(env_id):
    env = gymnasium.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # vector rewards (MO-Gymnasium convention) draw a warning, not an error
        check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=5)
    obs2, _ = env.reset(seed=5)
    np.testing.assert_array_equal(obs, obs2)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert reward.shape == (2,) and reward.dtype == np.float32
    assert info["cost"].shape == (3,) and env.observation_space.contains(obs)


def test_gymnasium_returns_final_obs_and_accepts_overrides():
    env = gymnasium.make("legged_cmorl/Quadruped-v0", episode_length_s=0.06, randomize=False)
    env.reset(seed=0)
    for _ in range(3):
        obs, _, terminated, truncated, _ = env.step(np.zeros(12, np.float32))
    assert truncated and not terminated
    assert obs[-2:] @ np.array([0.0, 1.0]) < 1.0  # last obs of the finished episode: phase not back at 0


def _ppo_cfg():
    return {
        "num_steps_per_env": 8,
        "save_interval": 100,
        "obs_groups": {"actor": ["policy"], "critic": ["policy"]},
        "algorithm": {"class_name": "PPO", "num_learning_epochs": 1, "num_mini_batches": 2, "learning_rate": 1e-3},
        "actor": {"class_name": "MLPModel", "hidden_dims": [32, 32], "activation": "elu", "obs_normalization": True,
                  "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": 1.0}},
        "critic": {"class_name": "MLPModel", "hidden_dims": [32, 32], "activation": "elu",
                   "obs_normalization": True},
    }


def test_stock_rsl_rl_ppo_trains_two_iterations():
    from rsl_rl.runners import OnPolicyRunner

    torch.manual_seed(0)
    env = make("quadruped", num_envs=16, seed=0)
    vec = RslRlVecEnv(env, preference=[0.7, 0.3], cost_weights=[0.5, 1.0, 1.0])
    assert vec.get_observations()["policy"].shape == (16, env.obs_dim + 2)
    runner = OnPolicyRunner(vec, _ppo_cfg(), log_dir=None, device="cpu")
    before = [p.detach().clone() for p in runner.alg.actor.parameters()]
    runner.learn(num_learning_iterations=2, init_at_random_ep_len=True)
    after = list(runner.alg.actor.parameters())
    assert runner.current_learning_iteration == 1
    assert any(not torch.equal(a, b) for a, b in zip(before, after))
    assert all(torch.isfinite(p).all() for p in after)


def test_rsl_rl_reward_is_scalarised():
    env = make("quadruped", num_envs=4, seed=0, randomize=False)
    vec = RslRlVecEnv(env, preference=[1.0, 0.0], cost_weights=[0.0, 0.0, 0.0])
    twin = make("quadruped", num_envs=4, seed=0, randomize=False)
    twin.reset()
    _, reward, dones, extras = vec.step(torch.zeros(4, 12))
    _, obj, cost, term, trunc, _ = twin.step(np.zeros((4, 12), np.float32))
    np.testing.assert_allclose(reward.numpy(), obj[:, 0], rtol=1e-6)
    assert extras["time_outs"].dtype == torch.bool and dones.shape == (4,)
    with pytest.raises(ValueError, match="preference"):
        RslRlVecEnv(env, preference=[0.5, 0.2])


def test_tasks_cli_lists_objectives_constraints_thresholds(capsys):
    import json

    from legged_cmorl.cli import main

    assert main(["tasks", "--json"]) == 0
    tasks = {t["task"]: t for t in json.loads(capsys.readouterr().out)["tasks"]}
    assert set(tasks) == {"quadruped", "biped"}
    quad = tasks["quadruped"]
    assert [o["name"] for o in quad["objectives"]] == ["velocity_tracking", "energy_efficiency"]
    assert {c["name"]: c["threshold"] for c in quad["constraints"]} == {
        "foot_contact": 0.4, "balance": 0.025, "height": 0.025}
    assert main(["tasks"]) == 0 and "foot_contact <= 0.4" in capsys.readouterr().out


def test_bench_env_reports_ratios(capsys):
    import json

    from legged_cmorl.cli import main

    assert main(["bench", "env", "--task", "biped", "--num-envs", "4", "--steps", "2", "--rounds", "1",
                 "--sync-envs", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("env_steps_per_s", "physics_steps_per_s_limit", "ratio_env_vs_physics_limit",
                "ratio_env_vs_sync_vector_env"):
        assert out[key] > 0
    assert out["sync_vector_env"]["num_envs"] == 2


def test_mirror_augmentation_appends_each_states_mirror_image():
    """rsl_rl's symmetry contract: [batch; mirrored batch], the task part of the observation reflected by the env's
    mirror map (checked against MuJoCo in test_envs_mirror), the appended preference kept; twice is the identity."""
    from legged_cmorl.envs.rsl_rl_env import mirror_augmentation

    env = make("quadruped", num_envs=6, seed=3)
    vec = RslRlVecEnv(env, preference=[0.7, 0.3])
    rng = np.random.default_rng(0)
    for _ in range(5):
        obs, *_ = vec.step(torch.from_numpy(rng.uniform(-1, 1, (6, 12)).astype(np.float32)))
    actions = torch.from_numpy(rng.uniform(-1, 1, (6, 12)).astype(np.float32))
    out_obs, out_actions = mirror_augmentation(vec, obs, actions)
    x, n = obs["policy"], env.obs_dim
    assert out_obs["policy"].shape == (12, n + 2) and out_actions.shape == (12, 12)
    torch.testing.assert_close(out_obs["policy"][:6], x)
    torch.testing.assert_close(out_obs["policy"][6:, :n], torch.from_numpy(env.mirror.obs(x[:, :n].numpy())).float())
    torch.testing.assert_close(out_obs["policy"][6:, n:], x[:, n:])  # w is not reflected
    torch.testing.assert_close(out_actions[6:], torch.from_numpy(env.mirror.action(actions.numpy())).float())
    assert not torch.allclose(out_obs["policy"][6:], x, atol=1e-3)
    twice, _ = mirror_augmentation(vec, out_obs[6:], None)
    torch.testing.assert_close(twice["policy"][6:], x)
    assert mirror_augmentation(vec, None, actions)[0] is None


def test_ppo_lag_mirror_augmentation_is_rsl_rls_symmetry_extension(tmp_path):
    """`ppo_lag.mirror_augmentation` hands rsl_rl's PPO the project's reflection: its mini-batches are doubled
    with mirrored states, its config.json stays JSON, and a robot without a mirror image refuses it."""
    import copy
    import json

    from rsl_rl.runners import OnPolicyRunner

    from legged_cmorl.envs.mirror import required_mirror
    from legged_cmorl.envs.rsl_rl_env import mirror_augmentation
    from legged_cmorl.runner.ppo_lag import ppo_lag_config, run

    config = ppo_lag_config("quadruped", 2, 16, 0, ["ppo_lag.mirror_augmentation=true", "run.steps_per_env=8",
                                                    "ppo_lag.num_mini_batches=2"])
    cfg = config.train_cfg()
    assert cfg["algorithm"]["symmetry_cfg"]["use_data_augmentation"] is True
    assert "symmetry_cfg" not in ppo_lag_config("biped", 2, 16, 0, []).train_cfg()["algorithm"]
    # the quadruped's training recipe sets the bare key mirror_augmentation, which every method with the field takes
    assert ppo_lag_config("quadruped", 2, 16, 0, []).ppo_lag.mirror_augmentation is True
    torch.manual_seed(0)
    vec = RslRlVecEnv(make("quadruped", num_envs=16, seed=0), preference=[1.0, 0.0])
    runner = OnPolicyRunner(vec, copy.deepcopy(cfg), log_dir=None, device="cpu")
    assert runner.alg.symmetry.data_augmentation_func is mirror_augmentation
    seen = []
    runner.alg.symmetry.data_augmentation_func = lambda **kw: seen.append(kw["obs"]) or mirror_augmentation(**kw)
    runner.learn(num_learning_iterations=1)
    batches = [o for o in seen if o is not None]  # rsl_rl also mirrors the action means alone, for its log
    assert len(batches) == 5 * 2 and all(len(o) == 16 * 8 // 2 for o in batches)  # 5 epochs x 2 mini-batches
    assert all(torch.isfinite(p).all() for p in runner.alg.actor.parameters())

    summary = run(config, tmp_path / "run", console=None)
    assert summary["iterations"] == 2
    saved = json.loads((tmp_path / "run" / "config.json").read_text())
    assert saved["ppo_lag"]["mirror_augmentation"] is True and saved["rsl_rl"] == cfg

    class NoMirror:
        task, mirror = "lopsided", None

    class NoMirrorAttribute:  # as an MO-Gymnasium task
        task = "mo-gymnasium:mo-hopper-v5"

    for env in (NoMirror(), NoMirrorAttribute()):
        with pytest.raises(ValueError, match="mirror image"):
            required_mirror(env, "ppo_lag.mirror_augmentation")
