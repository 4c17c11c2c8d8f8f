"""MO-Gymnasium envs as batched tasks (`make("mo-gymnasium:ENV_ID")`): the env contract, the costs, the errors,
and two-iteration CoMOGA runs, on real MO-Gymnasium MuJoCo envs."""

import gymnasium
import mo_gymnasium
import numpy as np
import pytest
from env_contract import check_contract

from legged_cmorl.envs import make
from legged_cmorl.runner.config import make_config
from legged_cmorl.runner.session import Session
from legged_cmorl.runner.task_defaults import task_defaults

CHEETAH = "mo-gymnasium:mo-halfcheetah-v5"
COSTLY = "test/CostlyCheetah-v0"  # an env that reports its own info["cost"]


class CostlyCheetah(gymnasium.Wrapper):
    """mo-halfcheetah-v5 with a Safety-Gymnasium style info["cost"]: 1 when the first action exceeds 0.5."""

    def __init__(self, **kwargs):
        super().__init__(mo_gymnasium.make("mo-halfcheetah-v5", **kwargs))

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, {**info, "cost": float(action[0] > 0.5)}


if COSTLY not in gymnasium.registry:
    gymnasium.register(COSTLY, entry_point=CostlyCheetah, max_episode_steps=1000)


@pytest.mark.parametrize("task", ["quadruped", CHEETAH])
def test_env_contract(task):
    if task == "quadruped":
        exact = {"randomize": False, "resample_commands": False}
        check_contract(lambda n, s: make(task, n, s), lambda n, s: make(task, n, s, episode_length_s=0.1, **exact))
    else:
        check_contract(lambda n, s: make(task, n, s, cost=["velocity"]),
                       lambda n, s: make(task, n, s, env_kwargs={"max_episode_steps": 4}))


def test_objectives_are_the_mo_env_reward_and_the_velocity_cost_is_safety_gymnasiums():
    env = make(CHEETAH, 2, seed=3, cost="velocity")
    assert env.objective_names == ("forward_velocity", "energy") and env.constraint_names == ("velocity",)
    np.testing.assert_allclose(env.constraint_thresholds, [0.025])
    plain = mo_gymnasium.make("mo-halfcheetah-v5")
    np.testing.assert_array_equal(env.reset()[0], plain.reset(seed=3)[0].astype(np.float32))
    rng = np.random.default_rng(0)
    fast = 0
    for _ in range(60):
        a = rng.uniform(-1.5, 1.5, (2, env.action_dim)).astype(np.float32)
        _, obj, cost, _, _, info = env.step(a)
        _, reward, _, _, plain_info = plain.step(np.clip(a[0], -1, 1))  # actions are clipped to the box
        np.testing.assert_allclose(obj[0], reward, rtol=1e-5, atol=1e-6)
        np.testing.assert_array_equal(cost[:, 0], (info["x_velocity"] > 3.2096).astype(np.float32))
        fast += int(cost.sum())
    assert env.overrides["cost"] == ["velocity"]


def test_hopper_terminations_end_episodes_with_their_final_obs():
    env = make("mo-gymnasium:mo-hopper-v5", 4, seed=0)
    assert env.num_objectives == 3 and env.num_constraints == 0
    env.reset()
    rng = np.random.default_rng(1)
    ended = 0
    for _ in range(80):
        obs, obj, cost, term, trunc, info = env.step(rng.uniform(-1, 1, (4, env.action_dim)).astype(np.float32))
        assert cost.shape == (4, 0) and not trunc.any()
        if term.any():
            ended += int(term.sum())
            assert not np.array_equal(info["final_obs"][term], obs[term])
    assert ended > 0


def test_info_cost_is_read_when_the_env_reports_one():
    env = make(f"mo-gymnasium:{COSTLY}", 2, seed=0)
    assert env.constraint_names == ("cost",) and env.overrides["cost"] == ["info"]
    env.reset()
    _, _, cost, _, _, _ = env.step(np.array([[1.0] + [0.0] * 5, [0.0] * 6], np.float32))
    np.testing.assert_array_equal(cost, [[1.0], [0.0]])
    assert make(f"mo-gymnasium:{COSTLY}", 1, cost=[]).num_constraints == 0


@pytest.mark.parametrize(("task", "overrides", "message"), [
    ("mo-gymnasium:mo-nonexistent-v0", {}, "MO-Gymnasium ids: .*mo-halfcheetah-v5"),
    ("mo-gymnasium:Pendulum-v1", {}, "not a multi-objective env"),
    ("mo-gymnasium:", {}, "ENV_ID"),
    ("mo-gymnasium:deep-sea-treasure-v0", {}, "needs Box action"),
    (CHEETAH, {"randomize": False}, "valid keys"),
    (CHEETAH, {"cost": ["info"]}, "does not report"),
    (CHEETAH, {"cost": ["speed"]}, "unknown cost 'speed'"),
    ("mo-gymnasium:mo-mountaincarcontinuous-v0", {"cost": ["velocity"]}, "Safety-Gymnasium limits"),
    (CHEETAH, {"cost": ["velocity"], "cost_thresholds": [0.1, 0.2]}, "cost_thresholds"),
])
def test_clear_errors(task, overrides, message):
    with pytest.raises(ValueError, match=message):
        make(task, 1, **overrides)


@pytest.mark.parametrize(("task", "items", "m"), [
    (CHEETAH, ['run.env_overrides.cost=["velocity"]'], 1),
    (f"mo-gymnasium:{COSTLY}", [], 1),  # info["cost"], found by itself
    ("mo-gymnasium:mo-hopper-v5", [], 0),  # no constraint at all; terminations
])
def test_two_iterations(tmp_path, task, items, m):
    config = make_config([f"run.task={task}", "run.iterations=2", "run.num_envs=8", "run.steps_per_env=8",
                          "comoga.num_groups=2", *items])
    assert config.comoga.fall_cost == 0.0 and config.comoga.warmup_iterations == 0  # the MO-Gymnasium recipe
    session = Session.new(config, tmp_path / "run")
    assert session.run(progress=False) == 2
    assert (tmp_path / "run" / "checkpoints" / "latest.pt").is_file()
    assert session.trainer.env.num_constraints == m


def test_training_recipe():
    assert task_defaults(CHEETAH) == {"warmup_iterations": 0, "fall_cost": 0.0}


def test_tasks_cli_lists_the_spelling(capsys):
    import json

    from legged_cmorl.cli import main

    assert main(["tasks", "--json"]) == 0
    mo = json.loads(capsys.readouterr().out)["mo_gymnasium"]
    assert mo["task"] == "mo-gymnasium:ENV_ID" and "mo-halfcheetah-v5" in mo["registered_ids"]
    assert mo["velocity_limits"]["mo-halfcheetah"] == 3.2096 and mo["costs"] == ["info", "velocity"]


def test_the_envs_info_passes_through_on_the_step_every_env_ends():
    env = make(CHEETAH, 2, seed=0, env_kwargs={"max_episode_steps": 2})
    env.reset()
    zero = np.zeros((2, env.action_dim), np.float32)
    _, _, _, _, _, first = env.step(zero)
    _, _, _, _, trunc, last = env.step(zero)  # both envs time out: their step info is in the final info only
    assert trunc.all() and {"x_velocity", "reward_ctrl"} <= set(first) & set(last)


def test_train_cost_flag_names_the_constraint(tmp_path, capsys):
    """`train --cost velocity` is the one flag for a constrained MO-Gymnasium task; bad names and resume say why."""
    import json

    from legged_cmorl.cli import main

    run = tmp_path / "run"
    base = ["train", "--task", CHEETAH, "--iterations", "1", "--num-envs", "4", "--set", "run.steps_per_env=8",
            "--set", "comoga.num_groups=2", "--no-progress"]
    assert main([*base, "--cost", "velocity", "--run-dir", str(run)]) == 0
    config = json.loads((run / "config.json").read_text())
    assert config["run"]["env_overrides"]["cost"] == ["velocity"]
    assert main([*base, "--cost", "speed", "--run-dir", str(tmp_path / "bad")]) == 2
    assert "unknown cost 'speed'" in capsys.readouterr().err
    assert main(["train", "--resume", str(run), "--iterations", "2", "--cost", "velocity"]) == 2
    assert "--cost cannot be changed" in capsys.readouterr().err
