"""PPO-Lagrangian baseline: the multiplier rule, the per-env preference wrapper, and a real 2-iteration run that the
evaluation scores."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from legged_cmorl.algo.multipliers import LagrangeMultipliers
from legged_cmorl.algo.ppo_lag_env import PreferenceLagrangianVecEnv
from legged_cmorl.checkpoint import CheckpointError
from legged_cmorl.envs import make
from legged_cmorl.evaluate.subjects import is_rsl_rl_run, subject_from_rsl_rl_run
from legged_cmorl.policy import load_policy
from legged_cmorl.runner.config import ConfigError, PpoLagConfig, apply_overrides
from legged_cmorl.runner.ppo_lag import latest_checkpoint, train_ppo_lag


# ------------------------------------------------------------------------------------------------ multipliers
def test_multiplier_update_follows_its_definition() -> None:
    d = np.array([0.4, 0.025, 0.025])
    lam = LagrangeMultipliers(d, lr=0.5, initial=0.1)
    costs = np.array([0.6, 0.0, 0.025])  # violated, satisfied, exactly at the threshold
    new = lam.update(costs)
    np.testing.assert_allclose(new, [0.1 + 0.5 * 0.2, 0.1 - 0.5 * 0.025, 0.1], rtol=1e-12)
    assert new[0] > 0.1 and new[1] < 0.1  # rises when the cost exceeds its threshold, falls when below
    for _ in range(20):  # a satisfied constraint's multiplier is projected onto 0, never below
        lam.update(costs)
    assert lam.values[1] == 0.0 and lam.values[0] == pytest.approx(0.1 + 21 * 0.5 * 0.2)
    assert lam.values[2] == pytest.approx(0.1)
    # brute force: the projection of the unconstrained ascent step onto [0, inf) is the closest point of that set
    rng = np.random.default_rng(0)
    for _ in range(50):
        lam = LagrangeMultipliers(d, lr=float(rng.uniform(0.01, 2)), values=rng.uniform(0, 1, 3))
        c = rng.uniform(0, 1, 3)
        raw = lam.values + lam.lr * (c - d)
        candidates = np.linspace(0, 3, 30001)
        best = candidates[np.argmin(np.abs(candidates[None] - raw[:, None]), axis=1)]
        np.testing.assert_allclose(lam.update(c), best, atol=1e-4)


def test_multiplier_bad_input_names_the_field() -> None:
    with pytest.raises(ValueError, match="multiplier_lr"):
        LagrangeMultipliers(np.zeros(3), lr=0.0)
    with pytest.raises(ValueError, match="multiplier_init"):
        LagrangeMultipliers(np.zeros(3), initial=-1.0)
    with pytest.raises(ValueError, match="mean_costs"):
        LagrangeMultipliers(np.zeros(3)).update([0.1, 0.2])


# ------------------------------------------------------------------------------------------------ the wrapper
def _pair(num_envs: int, **overrides):
    """The wrapped env and an identical twin stepped alongside it, to check rewards independently."""
    kw = dict(randomize=False, **overrides)
    return make("quadruped", num_envs=num_envs, seed=3, **kw), make("quadruped", num_envs=num_envs, seed=3, **kw)


def test_per_env_preferences_lie_on_the_simplex_appear_in_obs_and_are_resampled_at_episode_start() -> None:
    env, twin = _pair(64, episode_length_s=0.1)  # 5 steps per episode
    lam = LagrangeMultipliers(env.constraint_thresholds, lr=0.1, values=[0.3, 0.2, 0.1])
    vec = PreferenceLagrangianVecEnv(env, lam, steps_per_iteration=1000, seed=7)
    w = vec.preferences
    assert w.shape == (64, 2) and np.all(w >= 0) and np.allclose(w.sum(1), 1, atol=1e-6)
    assert len(np.unique(w[:, 0])) == 64  # one preference per env, not a shared one
    assert abs(w[:, 0].mean() - 0.5) < 0.1 and w[:, 0].std() == pytest.approx(1 / np.sqrt(12), abs=0.06)  # U[0,1]
    obs = vec.get_observations()["policy"].numpy()
    assert obs.shape == (64, env.obs_dim + 2)
    np.testing.assert_array_equal(obs[:, -2:], w)
    np.testing.assert_array_equal(obs[:, : env.obs_dim], twin.reset())

    rng = np.random.default_rng(0)
    ended = np.zeros(64, dtype=int)
    for step in range(7):
        actions = rng.normal(0, 0.3, (64, 12)).astype(np.float32)
        if step == 1:
            actions[5] = np.nan  # rejected action: env 5 terminates (a failure, not a time-out)
        before = vec.preferences
        obs_t, reward, dones, extras = vec.step(torch.from_numpy(actions))
        t_obs, t_obj, t_cost, t_term, t_trunc, _ = twin.step(actions)
        done = t_term | t_trunc
        ended += done
        np.testing.assert_array_equal(dones.numpy().astype(bool), done)
        np.testing.assert_array_equal(extras["time_outs"].numpy(), t_trunc)
        fall = 0.99 / 0.01 * 1.0 * 0.6 * (t_term & ~t_trunc)
        expected = (t_obj * before).sum(1) - t_cost @ np.array([0.3, 0.2, 0.1]) - fall
        np.testing.assert_allclose(reward.numpy(), expected, rtol=1e-5, atol=1e-5)
        after = vec.preferences
        np.testing.assert_array_equal(after[~done], before[~done])  # mid-episode: the same w
        assert np.all(np.any(after[done] != before[done], axis=1))  # episode start: a fresh draw
        assert np.all(after >= 0) and np.allclose(after.sum(1), 1, atol=1e-6)
        obs = obs_t["policy"].numpy()
        np.testing.assert_array_equal(obs[:, -2:], after)  # the new episode's first obs carries its new w
        np.testing.assert_array_equal(obs[:, : env.obs_dim], t_obs)
        if step == 1:
            assert done[5] and t_term[5] and not t_trunc[5] and reward[5] < -50  # the absorbing fall penalty
    # every env timed out at step 5, except env 5: failed at step 2, then timed out 5 steps later
    np.testing.assert_array_equal(ended, 1 + (np.arange(64) == 5))


def test_the_wrapper_updates_the_multipliers_once_per_iteration_from_the_measured_costs() -> None:
    env, twin = _pair(16)
    lam = LagrangeMultipliers(env.constraint_thresholds, lr=0.5, initial=0.0)
    seen = []
    vec = PreferenceLagrangianVecEnv(env, lam, steps_per_iteration=4, seed=0, on_iteration=seen.append)
    twin.reset()
    rng = np.random.default_rng(1)
    costs = []
    for step in range(8):
        actions = rng.normal(0, 0.5, (16, 12)).astype(np.float32)
        vec.step(torch.from_numpy(actions))
        costs.append(twin.step(actions)[2].astype(np.float64))
        assert len(seen) == (step + 1) // 4
    d = env.constraint_thresholds.astype(np.float64)
    first = np.maximum(0, 0.5 * (np.mean(costs[:4], axis=(0, 1)) - d))
    second = np.maximum(0, first + 0.5 * (np.mean(costs[4:], axis=(0, 1)) - d))
    names = env.constraint_names
    np.testing.assert_allclose([seen[0][f"multipliers/{n}"] for n in names], first, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose([seen[1][f"multipliers_used/{n}"] for n in names], first, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(lam.values, second, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose([seen[1][f"costs/{n}"] for n in names], np.mean(costs[4:], axis=(0, 1)), rtol=1e-5)
    assert seen[1]["iteration"] == 2 and seen[1]["env_steps"] == 2 * 4 * 16
    assert first[0] > 0  # the random policy breaks the foot-contact pattern: its multiplier rose


# ------------------------------------------------------------------------------------------------ config
def test_config_overrides_and_errors_name_the_key() -> None:
    config = apply_overrides(PpoLagConfig(), ["ppo_lag.multiplier_lr=0.2", "steps_per_env=8",
                                              "run.env_overrides.randomize=false"])
    assert config.ppo_lag.multiplier_lr == 0.2 and config.run.steps_per_env == 8
    assert config.run.env_overrides == {"randomize": False}
    cfg = PpoLagConfig().train_cfg()  # the CoMOGA default's sizes and batch
    assert cfg["actor"]["hidden_dims"] == [128, 128] == cfg["critic"]["hidden_dims"]
    assert cfg["actor"]["activation"] == "elu" and cfg["num_steps_per_env"] == 24
    assert PpoLagConfig().run.num_envs == 512
    with pytest.raises(ConfigError, match="ppo_lag.no_such"):
        apply_overrides(PpoLagConfig(), ["ppo_lag.no_such=1"])
    with pytest.raises(ConfigError, match="ppo_lag.multiplier_lr"):
        apply_overrides(PpoLagConfig(), ["ppo_lag.multiplier_lr=-1"])
    with pytest.raises(ConfigError, match="run.num_envs"):
        apply_overrides(PpoLagConfig(), ["run.num_envs=many"])


def test_the_multipliers_chase_the_thresholds_tightened_by_the_cost_margin(tmp_path: Path) -> None:
    """ppo_lag.cost_margin m: lambda_1 = max(0, lr * (c - d (1 - m))) after one iteration from lambda_0 = 0; the
    logged violation flags still compare with the task's own d."""
    run_dir = tmp_path / "run"
    train_ppo_lag("quadruped", iterations=1, num_envs=16, seed=0, run_dir=run_dir, console=None,
                  overrides=["run.steps_per_env=8", "ppo_lag.cost_margin=0.5", "ppo_lag.multiplier_lr=1.0"])
    row = json.loads((run_dir / "metrics.jsonl").read_text().splitlines()[0])
    thresholds = make("quadruped", num_envs=1).constraint_thresholds
    for name, d in zip(("foot_contact", "balance", "height"), thresholds):
        cost = row[f"costs/{name}"]
        assert row[f"multipliers/{name}"] == pytest.approx(max(0.0, cost - 0.5 * float(d)), abs=1e-6)
        assert row[f"costs_violation/{name}"] == float(cost > d)
    assert row["multipliers/foot_contact"] > 0  # the check above is not vacuous: foot contact exceeds d / 2
    with pytest.raises(ConfigError, match="ppo_lag.cost_margin"):
        apply_overrides(PpoLagConfig(), ["ppo_lag.cost_margin=1"])


# ------------------------------------------------------------------------------------------------ a real run
def _tensorboard_tags(folder: Path) -> set[str]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tags: set[str] = set()
    for events in folder.glob("events.out.tfevents.*"):
        accumulator = EventAccumulator(str(events))
        accumulator.Reload()
        tags |= set(accumulator.Tags()["scalars"])
    return tags


def test_two_ppo_lag_iterations_on_the_quadruped_write_a_run_folder_that_eval_scores(tmp_path: Path) -> None:
    from legged_cmorl.evaluate import RolloutConfig, evaluate, write_outputs

    run_dir = tmp_path / "run"
    summary = train_ppo_lag("quadruped", iterations=2, num_envs=16, seed=0, run_dir=run_dir,
                            overrides=["run.steps_per_env=8", "run.save_interval=1"], console=None)
    assert summary["iterations"] == 2 and summary["env_steps"] == 2 * 16 * 8
    config = json.loads((run_dir / "config.json").read_text())
    assert config["run"]["algo"] == "ppo-lag" and config["rsl_rl"]["num_steps_per_env"] == 8
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == [1, 2] and rows[-1]["env_steps"] == 256
    multipliers = json.loads((run_dir / "multipliers.json").read_text())
    assert multipliers["values"] == [rows[-1][f"multipliers/{n}"] for n in multipliers["names"]]
    assert len(multipliers["history"]) == 2 and all(v >= 0 for v in multipliers["values"])
    # The layout of every algorithm: rsl_rl's events in tb/, checkpoints/iter_N.pt (N iterations done) + latest.pt.
    assert sorted(p.name for p in run_dir.iterdir()) == ["checkpoints", "config.json", "metrics.jsonl",
                                                         "multipliers.json", "summary.json", "tb", "train.log"]
    tags = _tensorboard_tags(run_dir / "tb")
    assert {"Loss/value", "Loss/surrogate", "/objective/velocity_tracking", "/cost/foot_contact"} <= tags
    assert sorted(p.name for p in (run_dir / "checkpoints").glob("*.pt")) == ["iter_000001.pt", "iter_000002.pt",
                                                                               "latest.pt"]
    assert latest_checkpoint(run_dir) == run_dir / "checkpoints" / "latest.pt"
    assert summary["checkpoint"] == "checkpoints/latest.pt"

    assert is_rsl_rl_run(run_dir) and is_rsl_rl_run(run_dir / "checkpoints" / "iter_000001.pt")
    subject = subject_from_rsl_rl_run(run_dir)
    assert subject.algo == "ppo-lag" and subject.iteration == 2 and subject.run_dir == run_dir
    first = subject_from_rsl_rl_run(run_dir / "checkpoints" / "iter_000001.pt")
    assert first.iteration == 1
    obs = make("quadruped", num_envs=2, seed=1).reset()
    w = np.array([[1.0, 0.0], [0.0, 1.0]], dtype=np.float32)
    assert not np.allclose(subject.policy(obs, w), first.policy(obs, w))  # the second iteration moved the actor
    # The project's loader reads the same file (explore, export): the converted actor computes rsl_rl's function.
    policy = load_policy(run_dir)
    assert policy.meta["algo"] == "ppo-lag" and policy.meta["iteration"] == 2
    obs = make("quadruped", num_envs=64, seed=2).reset()
    w = np.random.default_rng(0).dirichlet([1.0, 1.0], size=64).astype(np.float32)
    reference = subject.policy(obs, w)
    np.testing.assert_allclose(policy.act(obs, w), reference, rtol=0, atol=1e-5 * max(1.0, np.abs(reference).max()))
    report = evaluate(subject, grid=2, config=RolloutConfig(episodes=1, horizon_s=0.2))
    paths = write_outputs(report, run_dir / "eval")
    front = json.loads(paths["front.json"].read_text())
    assert front["subject"]["algo"] == "ppo-lag" and len(front["points"]) == 2
    assert set(front["metrics"]) >= {"hypervolume", "sparsity", "expected_utility"}

    with pytest.raises(ConfigError, match="already holds a run"):
        train_ppo_lag("quadruped", iterations=1, num_envs=4, run_dir=run_dir, console=None)
    with pytest.raises(CheckpointError, match="not an rsl_rl run folder"):
        subject_from_rsl_rl_run(tmp_path)
    with pytest.raises(ValueError, match="task"):
        train_ppo_lag("no-such-task", iterations=1, num_envs=4, run_dir=tmp_path / "x", console=None)
    assert not (tmp_path / "x").exists()  # nothing written for a bad task


def test_ppo_lag_force_replaces_a_linked_checkpoints_folder_not_what_it_points_to(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    train_ppo_lag("quadruped", iterations=1, num_envs=4, run_dir=run_dir, overrides=["steps_per_env=4"], console=None)
    kept = tmp_path / "kept"
    (run_dir / "checkpoints").rename(kept)
    (run_dir / "checkpoints").symlink_to(kept, target_is_directory=True)
    before = sorted(p.name for p in kept.iterdir())
    assert before  # the first run's checkpoint, now behind the link
    train_ppo_lag("quadruped", iterations=1, num_envs=4, run_dir=run_dir, overrides=["steps_per_env=4"], force=True,
                  console=None)
    assert sorted(p.name for p in kept.iterdir()) == before
    assert not (run_dir / "checkpoints").is_symlink() and latest_checkpoint(run_dir) is not None


def test_the_train_command_arguments_drive_a_ppo_lag_run(tmp_path: Path, capsys) -> None:
    """`legged-cmorl train --algo ppo-lag ...` hands its parsed arguments to `main_from_train_args`."""
    import argparse

    from legged_cmorl.runner.cli import add_arguments
    from legged_cmorl.runner.ppo_lag import main_from_train_args

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    run_dir = tmp_path / "run"
    args = parser.parse_args(["--algo", "ppo-lag", "--iterations", "1", "--num-envs", "4", "--seed", "3",
                              "--run-dir", str(run_dir), "--set", "steps_per_env=4", "--no-progress"])
    assert main_from_train_args(args) == 0
    config = json.loads((run_dir / "config.json").read_text())
    assert config["run"]["seed"] == 3 and config["run"]["num_envs"] == 4 and config["run"]["steps_per_env"] == 4
    assert "done: 1 iterations" in capsys.readouterr().err
    assert main_from_train_args(parser.parse_args(["--algo", "ppo-lag", "--run-dir", str(run_dir)])) == 2
    assert "already holds a run" in capsys.readouterr().err
    assert main_from_train_args(parser.parse_args(["--algo", "ppo-lag", "--resume", str(run_dir)])) == 2
    assert "--resume continues a run with its own config.json; --algo cannot be changed" in capsys.readouterr().err
    assert main_from_train_args(parser.parse_args(["--resume", str(run_dir), "--iterations", "2",
                                                   "--no-progress"])) == 0
    assert f"resuming {run_dir} at iteration 1" in capsys.readouterr().err
    bad = parser.parse_args(["--algo", "ppo-lag", "--run-dir", str(tmp_path / "b"), "--set", "ppo_lag.gamma=2"])
    assert main_from_train_args(bad) == 2 and "ppo_lag.gamma" in capsys.readouterr().err


def test_saving_checkpoints_does_not_change_the_ppo_lag_run(tmp_path: Path) -> None:
    """Writing checkpoints (the actor conversion included) leaves torch's generator, and so training, as it was."""
    rows = {}
    for interval in (1, 100):
        run_dir = tmp_path / f"every-{interval}"
        train_ppo_lag("quadruped", iterations=3, num_envs=8, seed=2, run_dir=run_dir, console=None,
                      overrides=["run.steps_per_env=8", f"run.save_interval={interval}"])
        rows[interval] = [{k: v for k, v in json.loads(line).items() if "time" not in k}
                          for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert len(list((tmp_path / "every-1" / "checkpoints").glob("iter_*.pt"))) == 3
    assert len(list((tmp_path / "every-100" / "checkpoints").glob("iter_*.pt"))) == 2  # rsl_rl: it 0 and the last
    assert rows[1] == rows[100]
