"""`legged-cmorl eval` on the real quadruped env with a freshly initialised universal actor checkpoint."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest
import torch

from legged_cmorl.algo.modules import NetworkConfig, build_actor
from legged_cmorl.checkpoint import CHECKPOINT_FORMAT, CheckpointError, save_checkpoint
from legged_cmorl.cli import main as cli_main
from legged_cmorl.envs import make
from legged_cmorl.evaluate import EvalSubject, RolloutConfig, evaluate, subject_from_run
from legged_cmorl.evaluate.metrics import expected_utility, hypervolume, normalize, sparsity
from legged_cmorl.evaluate.rollout import EVAL_OVERRIDES

# A stand command (all-stance gait reference, so the foot-contact cost can be met by standing) and a walk command.
COMMANDS = ["--command", "0,0,0", "--command", "0.8,0,0.2"]
FAST = ["--grid", "3", "--horizon", "1.0"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("run")
    env = make("quadruped", num_envs=1)
    torch.manual_seed(0)
    config = NetworkConfig()
    actor = build_actor(env.obs_dim, env.num_objectives, env.action_dim, config)
    with torch.no_grad():  # a larger last layer than at init, so the preference visibly changes the actions
        actor.mean_net[-1].weight.normal_(0.0, 0.05)
    save_checkpoint(folder / "checkpoints" / "latest.pt", {
        "format": CHECKPOINT_FORMAT, "run_id": "fresh", "iteration": 0, "algo": "comoga", "task": "quadruped",
        "task_overrides": {}, "obs_dim": env.obs_dim, "action_dim": env.action_dim,
        "num_objectives": env.num_objectives, "num_constraints": env.num_constraints,
        "objective_names": list(env.objective_names), "constraint_names": list(env.constraint_names),
        "network": config.to_dict(), "actor": actor.state_dict(),
    })
    return folder


@pytest.fixture(scope="module")
def cli_report(run_dir: Path) -> dict:
    assert cli_main(["eval", str(run_dir), *FAST, *COMMANDS]) == 0
    return json.loads((run_dir / "eval" / "front.json").read_text())


def test_cli_writes_consistent_front(run_dir: Path, cli_report: dict) -> None:
    report = cli_report
    for key in ("task", "objective_names", "constraint_names", "thresholds", "objective_bounds", "points", "metrics"):
        assert key in report
    assert report["task"] == "quadruped" and len(report["points"]) == 3
    env = make("quadruped", num_envs=1)
    np.testing.assert_allclose(report["thresholds"], env.constraint_thresholds)
    assert report["settings"]["horizon_steps"] == round(1.0 / env.control_dt)
    thresholds = np.array(report["thresholds"])
    objectives = np.array([p["objectives"] for p in report["points"]])
    for point in report["points"]:
        costs = np.array(point["costs"])
        assert point["feasible"] == bool(np.all(costs <= thresholds))
        assert np.all((costs >= 0) & (costs <= 1))
        assert not point["on_front"] or point["feasible"]
        np.testing.assert_allclose(point["margins"], thresholds - costs, atol=1e-12)
        np.testing.assert_allclose(np.sum(point["preference"]), 1.0)
    feasible = np.array([p["feasible"] for p in report["points"]])
    front = np.array([p["on_front"] for p in report["points"]])
    for i in np.flatnonzero(feasible):
        others = objectives[feasible]
        dominated = np.any(np.all(others >= objectives[i], axis=1) & np.any(others > objectives[i], axis=1))
        assert front[i] == (not dominated)
    # The metrics follow from the points with the fixed bounds.
    bounds = report["objective_bounds"]
    normalized = normalize(objectives[front], np.array(bounds["min"]), np.array(bounds["max"]))
    assert report["metrics"]["hypervolume"] == pytest.approx(hypervolume(normalized))
    assert report["metrics"]["sparsity"] == sparsity(normalized)
    w = np.array([p["preference"] for p in report["points"]])
    assert report["metrics"]["expected_utility"] == expected_utility(w, normalized)
    for name in ("front.png", "constraints.png"):
        assert matplotlib.image.imread(run_dir / "eval" / name).shape[0] > 200


def test_point_matches_a_plain_single_env_rollout(run_dir: Path, cli_report: dict) -> None:
    """Batched layout check: re-run one preference's episodes, one command at a time, in a plain one-env loop."""
    subject = subject_from_run(run_dir)
    point = cli_report["points"][1]
    horizon = cli_report["settings"]["horizon_steps"]
    np.testing.assert_allclose(cli_report["settings"]["commands"], [[0, 0, 0], [0.8, 0, 0.2]], atol=1e-7)
    means_obj, means_cost = [], []
    for command in cli_report["settings"]["commands"]:
        env = make("quadruped", num_envs=1, **EVAL_OVERRIDES)
        env.reset()
        env.set_commands(np.array(command))
        obs = env.observe()
        total_obj, total_cost = np.zeros(env.num_objectives), np.zeros(env.num_constraints)
        for _ in range(horizon):
            obs, objectives, costs, terminated, _, _ = env.step(subject.policy(obs, np.array(point["preference"])))
            assert not terminated[0]  # a fresh actor stands for a second, so no fall accounting is involved
            total_obj += objectives[0]
            total_cost += costs[0]
        means_obj.append(total_obj / horizon)
        means_cost.append(total_cost / horizon)
    # Batched torch matmuls may round differently from batch-1 ones: allow float32 noise only.
    np.testing.assert_allclose(point["objectives"], np.mean(means_obj, axis=0), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(point["costs"], np.mean(means_cost, axis=0), rtol=1e-4, atol=1e-5)
    # The preference reaches the actions: the three points are not copies of each other.
    assert len({tuple(p["objectives"]) for p in cli_report["points"]}) == 3


def test_same_seed_same_numbers(run_dir: Path) -> None:
    subject = subject_from_run(run_dir)
    config = dict(episodes=2, horizon_s=0.5, seed=3)
    first = evaluate(subject, grid=3, config=RolloutConfig(**config))
    again = evaluate(subject, grid=3, config=RolloutConfig(**config))
    assert first["points"] == again["points"] and first["metrics"] == again["metrics"]
    # Domain randomisation on is still seeded: deterministic, but a different evaluation.
    dr = dict(config, env_overrides={"randomize": True})
    dr_first = evaluate(subject, grid=3, config=RolloutConfig(**dr))
    assert dr_first["points"] == evaluate(subject, grid=3, config=RolloutConfig(**dr))["points"]
    assert dr_first["points"] != first["points"]


def test_falls_are_absorbing_on_the_real_robot(run_dir: Path) -> None:
    """A policy that slams every joint to its limit falls; its remaining steps score the worst values."""
    env = make("quadruped", num_envs=1)

    calls = []

    def thrash(obs: np.ndarray, w: np.ndarray) -> np.ndarray:
        calls.append(None)  # full-scale bang-bang at 25 Hz on every joint
        sign = 1.0 if len(calls) % 4 < 2 else -1.0
        return np.full((len(obs), env.action_dim), 10.0 * sign, dtype=np.float32)

    subject = EvalSubject(policy=thrash, task="quadruped", num_objectives=env.num_objectives, algo="thrash")
    report = evaluate(subject, grid=2, config=RolloutConfig(episodes=1, horizon_s=3.0,
                                                           commands=np.zeros((1, 3))))
    horizon = report["settings"]["horizon_steps"]
    for point in report["points"]:
        assert point["fall_rate"] == 1.0 and point["mean_steps_alive"] < horizon
        down = (horizon - point["mean_steps_alive"]) / horizon
        assert np.all(np.array(point["costs"]) >= down - 1e-6)  # cost 1 on every step after the fall
        assert np.all(np.array(point["objectives"]) <= 1.5 * (1 - down) + 1e-6)
        assert not point["feasible"]
    assert report["metrics"]["front_size"] == 0 and report["metrics"]["hypervolume"] == 0.0


def test_json_flag_prints_the_document(run_dir: Path, capsys, tmp_path: Path) -> None:
    (run_dir / "config.json").write_text(json.dumps({"comoga": {"gamma": 0.9}}))  # the run's discount is used
    try:
        assert cli_main(["eval", str(run_dir), *FAST, "--episodes", "1", "--json", "--out", str(tmp_path)]) == 0
    finally:
        (run_dir / "config.json").unlink()
    printed = json.loads(capsys.readouterr().out)
    assert printed == json.loads((tmp_path / "front.json").read_text())
    assert printed["settings"]["episodes"] == 1 and printed["settings"]["gamma"] == 0.9
    horizon = printed["settings"]["horizon_steps"]
    np.testing.assert_allclose(printed["discounted_thresholds"],
                               np.array(printed["thresholds"]) * sum(0.9**t for t in range(horizon)))


def test_bad_input_gets_clear_errors(run_dir: Path, tmp_path: Path, capsys) -> None:
    assert cli_main(["eval", str(tmp_path)]) == 2
    assert "not a run folder" in capsys.readouterr().err
    broken = tmp_path / "broken"
    (broken / "checkpoints").mkdir(parents=True)
    (broken / "checkpoints" / "latest.pt").write_bytes(b"not a checkpoint")
    assert cli_main(["eval", str(broken)]) == 2
    assert "not a readable checkpoint" in capsys.readouterr().err
    for flag, value, words in (("--grid", "1", "--grid"), ("--episodes", "0", "--episodes"),
                               ("--command", "1,2", "--command")):
        with pytest.raises(SystemExit) as exc:
            cli_main(["eval", str(run_dir), flag, value])
        assert exc.value.code == 2
        assert words in capsys.readouterr().err
    with pytest.raises(ValueError, match="grid"):
        evaluate(subject_from_run(run_dir), grid=1)


PPO_CFG = {
    "num_steps_per_env": 8, "save_interval": 100, "obs_groups": {"actor": ["policy"], "critic": ["policy"]},
    "algorithm": {"class_name": "PPO", "num_learning_epochs": 1, "num_mini_batches": 2, "learning_rate": 1e-3},
    "actor": {"class_name": "MLPModel", "hidden_dims": [32, 32], "activation": "elu", "obs_normalization": True,
              "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": 1.0}},
    "critic": {"class_name": "MLPModel", "hidden_dims": [32, 32], "activation": "elu", "obs_normalization": True},
}


def test_a_stock_rsl_rl_baseline_checkpoint_is_scored_by_the_same_code(tmp_path: Path) -> None:
    """An OnPolicyRunner checkpoint trained on the RslRlVecEnv adapter ([obs, w] observations) loads as a
    subject whose actions equal the runner's own inference policy, and evaluates like any run."""
    from rsl_rl.runners import OnPolicyRunner
    from tensordict import TensorDict

    from legged_cmorl.envs.rsl_rl_env import RslRlVecEnv
    from legged_cmorl.evaluate import subject_from_rsl_rl

    torch.manual_seed(1)
    vec = RslRlVecEnv(make("quadruped", num_envs=8, seed=0), preference=[0.5, 0.5])
    runner = OnPolicyRunner(vec, json.loads(json.dumps(PPO_CFG)), log_dir=None, device="cpu")
    runner.learn(num_learning_iterations=1)  # moves the normaliser and weights off their initial values
    runner.save(str(tmp_path / "model_1.pt"))
    reference = runner.get_inference_policy()

    subject = subject_from_rsl_rl(tmp_path / "model_1.pt", PPO_CFG, task="quadruped")
    env = make("quadruped", num_envs=3, seed=5)
    obs = env.reset()
    w = np.array([[1.0, 0.0], [0.5, 0.5], [0.0, 1.0]], dtype=np.float32)
    with torch.no_grad():
        expected = reference(TensorDict({"policy": torch.as_tensor(np.concatenate([obs, w], 1))}, batch_size=[3]))
    np.testing.assert_allclose(subject.policy(obs, w), expected.numpy(), rtol=1e-5, atol=1e-6)
    assert not np.allclose(subject.policy(obs[:1], w[:1]), subject.policy(obs[:1], w[2:]))  # w reaches the actor

    report = evaluate(subject, grid=2, config=RolloutConfig(episodes=1, horizon_s=0.5))
    assert report["subject"]["algo"] == "ppo-lag" and len(report["points"]) == 2
    with pytest.raises(CheckpointError, match="rsl_rl"):
        subject_from_rsl_rl(tmp_path / "missing.pt", PPO_CFG, task="quadruped")


def test_sampled_commands_get_a_stand_episode_at_the_tasks_share(run_dir: Path) -> None:
    """The default command set mirrors the task's commands: E walking ones plus (0, 0, 0) at `stand_fraction`. Its
    numbers must equal an independent combination of a walking-only and a stand-only evaluation."""
    subject = subject_from_run(run_dir)
    env = make("quadruped", num_envs=1)
    share = env.stand_fraction
    assert 0 < share < 1
    base = dict(horizon_s=0.5, seed=1)
    mixed = evaluate(subject, grid=3, config=RolloutConfig(episodes=2, **base))
    walking = evaluate(subject, grid=3, config=RolloutConfig(episodes=2, stand_share=0.0, **base))
    standing = evaluate(subject, grid=3, config=RolloutConfig(episodes=1, commands=np.zeros((1, 3)), **base))
    settings = mixed["settings"]
    assert settings["episodes"] == 2 and settings["stand_share"] == pytest.approx(share)
    np.testing.assert_allclose(settings["episode_weights"], [(1 - share) / 2, (1 - share) / 2, share])
    np.testing.assert_allclose(settings["commands"][:2], walking["settings"]["commands"])
    assert settings["commands"][2] == [0.0, 0.0, 0.0] and walking["settings"]["stand_share"] == 0.0
    for m, w, s in zip(mixed["points"], walking["points"], standing["points"]):
        for key in ("objectives", "costs", "discounted_costs"):
            np.testing.assert_allclose(m[key], (1 - share) * np.array(w[key]) + share * np.array(s[key]),
                                       rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(m["walking_costs"], w["costs"], rtol=1e-5, atol=1e-6)
        assert m["feasible"] == bool(np.all(np.array(m["costs"]) <= mixed["thresholds"]))
        assert m["walking_feasible"] == w["feasible"]
    # a stand command given explicitly is one equally weighted episode, and is not counted as walking: with no
    # walking episode at all there are no walking costs
    assert standing["settings"]["stand_share"] == 1.0 and standing["settings"]["episodes"] == 0
    assert standing["points"][0]["walking_costs"] is None and standing["metrics"]["walking_feasible_fraction"] is None


def test_walking_episodes_follow_the_tasks_stand_rule() -> None:
    """A command below the task's stand threshold is a stand command for the env, so it is not a walking episode."""
    from legged_cmorl.evaluate.rollout import command_set

    env = make("quadruped", num_envs=1)
    slow = [[0.05, 0.0, 0.0], [0.8, 0.0, 0.2], [0.0, 0.0, 0.0]]
    _, weights, walking = command_set(env, RolloutConfig(episodes=3, commands=np.array(slow)))
    assert walking.tolist() == [False, True, False] and np.allclose(weights, 1 / 3)
    assert walking.tolist() == (~env.is_stand_command(np.array(slow))).tolist()
    commands, weights, walking = command_set(env, RolloutConfig(episodes=2, stand_share=0.2))
    assert walking.tolist() == [True, True, False] and np.allclose(weights, [0.4, 0.4, 0.2])
    assert commands[-1].tolist() == [0.0, 0.0, 0.0]


def test_stand_share_is_checked_and_reachable_from_the_cli(run_dir: Path, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="stand_share"):
        RolloutConfig(stand_share=1.0).validate()
    with pytest.raises(ValueError, match="stand_share: explicit commands"):
        RolloutConfig(episodes=1, commands=np.zeros((1, 3)), stand_share=0.1).validate()
    assert cli_main(["eval", str(run_dir), *FAST, "--episodes", "1", "--stand-share", "0.25",
                     "--out", str(tmp_path)]) == 0
    settings = json.loads((tmp_path / "front.json").read_text())["settings"]
    assert settings["stand_share"] == 0.25 and settings["episode_weights"] == [0.75, 0.25]
    assert cli_main(["eval", str(run_dir), *FAST, "--stand-share", "-0.5", "--out", str(tmp_path)]) == 2


def test_without_run_dir_the_shipped_policy_is_scored_into_a_user_folder(tmp_path: Path, capsys,
                                                                         monkeypatch) -> None:
    import hashlib

    from legged_cmorl.io import default_mode
    from legged_cmorl.policy import SHIPPED_POLICIES_DIR, shipped_policy_dir

    def digest() -> dict[str, str]:
        return {str(p): hashlib.sha256(p.read_bytes()).hexdigest() for p in SHIPPED_POLICIES_DIR.rglob("*")
                if p.is_file()}

    before = digest()
    monkeypatch.chdir(tmp_path)
    short = ["--grid", "2", "--episodes", "1", "--horizon", "0.3", "--stand-share", "0"]
    assert cli_main(["eval", "--task", "biped", *short]) == 0
    out = tmp_path / "runs" / "shipped-biped" / "eval"
    assert json.loads((out / "front.json").read_text())["task"] == "biped"
    assert {p.stat().st_mode & 0o777 for p in out.iterdir()} == {default_mode()}  # not mkstemp's 0600
    assert "wrote runs/shipped-biped/eval/front.json" in capsys.readouterr().out
    # The shipped folder given as RUN_DIR: the same user folder, never the package's eval/.
    assert cli_main(["eval", str(shipped_policy_dir("quadruped")), *short]) == 0
    assert (tmp_path / "runs" / "shipped-quadruped" / "eval" / "front.png").is_file()
    capsys.readouterr()
    inside = SHIPPED_POLICIES_DIR / "quadruped" / "eval"
    assert cli_main(["eval", "--out", str(inside), *short]) == 2
    assert "inside the installed package" in capsys.readouterr().err
    assert cli_main(["eval", str(shipped_policy_dir("quadruped")), "--task", "biped", *short]) == 2
    assert "--task picks a shipped policy" in capsys.readouterr().err
    assert digest() == before


def test_push_interval_sets_the_randomized_tracking_pushes(run_dir: Path, tmp_path: Path, capsys) -> None:
    from legged_cmorl.evaluate.tracking import TrackingConfig

    base = ["--grid", "2", "--horizon", "1.0", *COMMANDS, "--randomize", "--robots", "1"]
    assert cli_main(["eval", str(run_dir), *base, "--push-interval", "100", "--out", str(tmp_path / "calm")]) == 0
    assert cli_main(["eval", str(run_dir), *base, "--out", str(tmp_path / "pushed")]) == 0
    calm = json.loads((tmp_path / "calm" / "tracking_randomized.json").read_text())
    pushed = json.loads((tmp_path / "pushed" / "tracking_randomized.json").read_text())
    assert calm["config"]["push_interval_s"] == 100.0
    assert pushed["config"]["push_interval_s"] == TrackingConfig.push_interval_s
    # the same draws (same seed) with and without pushes: only the pushes differ, and they move the robots
    assert calm["commands"] == pushed["commands"] and calm["points"] != pushed["points"]
    capsys.readouterr()
    assert cli_main(["eval", str(run_dir), *FAST, "--push-interval", "3", "--out", str(tmp_path / "x")]) == 2
    assert "add --randomize" in capsys.readouterr().err
    for value in ("0", "-1", "nan"):
        with pytest.raises(SystemExit) as exc:
            cli_main(["eval", str(run_dir), *base, "--push-interval", value])
        assert exc.value.code == 2 and "--push-interval" in capsys.readouterr().err


def test_draw_range_flags_set_the_randomized_tracking_draws(run_dir: Path, tmp_path: Path, capsys) -> None:
    base = ["--grid", "2", "--horizon", "1.0", *COMMANDS, "--randomize", "--robots", "2"]
    fixed = ["--friction", "1,1", "--link-mass-scale", "1,1", "--base-mass-add", "0,0"]
    assert cli_main(["eval", str(run_dir), *base, *fixed, "--out", str(tmp_path / "fixed")]) == 0
    assert cli_main(["eval", str(run_dir), *base, "--out", str(tmp_path / "drawn")]) == 0
    fixed_doc = json.loads((tmp_path / "fixed" / "tracking_randomized.json").read_text())
    drawn_doc = json.loads((tmp_path / "drawn" / "tracking_randomized.json").read_text())
    assert fixed_doc["config"]["friction_range"] == [1.0, 1.0]
    assert fixed_doc["config"]["link_mass_scale"] == [1.0, 1.0]
    assert fixed_doc["config"]["base_mass_add_kg"] == [0.0, 0.0]
    assert drawn_doc["config"]["friction_range"] is None  # the task's own ranges
    # Same seed, same pushes and reset noise: only the model draws differ, and they change how the robots move.
    assert fixed_doc["commands"] == drawn_doc["commands"] and fixed_doc["points"] != drawn_doc["points"]
    capsys.readouterr()
    assert cli_main(["eval", str(run_dir), *FAST, "--friction", "0.5,1", "--out", str(tmp_path / "x")]) == 2
    assert "--friction: set the randomised tracking evaluation; add --randomize" in capsys.readouterr().err
    # a range the task refuses (friction must be positive) is refused before anything is written
    assert cli_main(["eval", str(run_dir), *base, "--friction=-1,1", "--out", str(tmp_path / "neg")]) == 2
    assert "friction_range" in capsys.readouterr().err and not (tmp_path / "neg").exists()
    for flag, value in (("--friction", "1"), ("--link-mass-scale", "1.1,0.9"), ("--base-mass-add", "nan,1")):
        with pytest.raises(SystemExit) as exc:
            cli_main(["eval", str(run_dir), *base, flag, value])
        assert exc.value.code == 2 and flag in capsys.readouterr().err
