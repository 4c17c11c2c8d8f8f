"""`legged-cmorl eval` and `legged-cmorl export` on a run of an MO-Gymnasium task: morl-baselines' scoring
(discounted returns, hypervolume above its reference point), no tracking, no robot section."""

import json

import mo_gymnasium
import numpy as np
import pytest

from legged_cmorl.cli import main
from legged_cmorl.evaluate.metrics import hypervolume_from
from legged_cmorl.policy import load_policy
from legged_cmorl.runner.config import make_config
from legged_cmorl.runner.session import Session

STEPS = 40  # episode length of the run's env (env_kwargs), so an evaluation episode is short


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("mo") / "run"
    config = make_config(["run.task=mo-gymnasium:mo-halfcheetah-v5", "run.iterations=1", "run.num_envs=4",
                          "run.steps_per_env=8", "comoga.num_groups=2", 'run.env_overrides.cost=["velocity"]',
                          f'run.env_overrides.env_kwargs={{"max_episode_steps": {STEPS}}}'])
    Session.new(config, folder).run(progress=False)
    return folder


def test_hypervolume_above_a_reference_point():
    assert hypervolume_from(np.array([[1.0, 2.0], [2.0, 1.0]]), np.zeros(2)) == pytest.approx(3.0)
    assert hypervolume_from(np.array([[-1.0, 5.0]]), np.zeros(2)) == 0.0  # not above the reference point


def test_eval_scores_discounted_returns_above_morl_baselines_reference_point(run_dir, capsys):
    assert main(["eval", str(run_dir), "--grid", "3", "--episodes", "1", "--json"]) == 0
    captured = capsys.readouterr()
    report = json.loads(captured.out)
    assert "tracking evaluation skipped" in captured.err
    assert report["reference_point"] == [-100.0, -100.0] and report["settings"]["horizon_steps"] == STEPS
    points = report["points"]
    returns = np.array([p["discounted_objectives"] for p in points])
    front = np.array([p["on_front"] for p in points])
    assert report["metrics"]["hypervolume"] == pytest.approx(hypervolume_from(returns[front], np.full(2, -100.0)))
    assert not (run_dir / "eval" / "tracking.json").exists() and (run_dir / "eval" / "front.png").is_file()

    # the point at w = (1, 0) is the discounted return of one plain MO-Gymnasium episode from seed 0
    policy, env = load_policy(run_dir), mo_gymnasium.make("mo-halfcheetah-v5", max_episode_steps=STEPS)
    obs, _ = env.reset(seed=0)
    total, discount = np.zeros(2), 1.0
    for _ in range(STEPS):
        action = policy.act(obs[None].astype(np.float32), np.array([[1.0, 0.0]], np.float32))[0]
        obs, reward, terminated, truncated, _ = env.step(np.clip(action, -1.0, 1.0))
        total += discount * reward
        discount *= 0.99
    assert points[0]["preference"] == [1.0, 0.0]
    np.testing.assert_allclose(points[0]["discounted_objectives"], total, rtol=1e-4, atol=1e-4)


def test_eval_refuses_the_legged_only_flags(run_dir, capsys):
    assert main(["eval", str(run_dir), "--command", "0.5,0,0"]) == 2
    assert "for the legged tasks only" in capsys.readouterr().err


def test_export_writes_a_policy_json_without_robot(run_dir, tmp_path):
    assert main(["export", str(run_dir), "--out", str(tmp_path / "export")]) == 0
    doc = json.loads((tmp_path / "export" / "policy.json").read_text())
    assert not {"robot", "termination", "gait", "commands"} & set(doc)
    assert doc["task"]["name"] == "mo-gymnasium:mo-halfcheetah-v5" and doc["control"]["action_high"] == [1.0] * 6


def test_eval_of_a_run_without_constraints(tmp_path, capsys):
    config = make_config(["run.task=mo-gymnasium:mo-hopper-v5", "run.iterations=1", "run.num_envs=4",
                          "run.steps_per_env=8", "comoga.num_groups=2",
                          'run.env_overrides.env_kwargs={"max_episode_steps": 20}'])
    Session.new(config, tmp_path / "run").run(progress=False)
    assert main(["eval", str(tmp_path / "run"), "--grid", "2", "--episodes", "1", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["constraint_names"] == [] and report["reference_point"] == [-100.0] * 3
    assert (tmp_path / "run" / "eval" / "front.png").is_file()
    assert not (tmp_path / "run" / "eval" / "constraints.png").exists()  # nothing to plot
