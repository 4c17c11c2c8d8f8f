"""A run trained with a swing fade keeps, evaluates and exports the env as training left it: its checkpoints say
the share the fade reached (not the schedule a fresh env would restart), and resume continues the schedule."""

from __future__ import annotations

import json

import torch

from legged_cmorl.checkpoint import load_checkpoint
from legged_cmorl.cli import main as cli_main
from legged_cmorl.evaluate.subjects import subject_from_run

FADE = ["--set", "run.env_overrides.swing_reference=1.0", "--set", "run.env_overrides.swing_fade=[2,6]"]
SMALL = ["--task", "quadruped", "--num-envs", "16", "--no-progress", "--set", "run.steps_per_env=4",
         "--set", "comoga.warmup_iterations=1", "--set", "network.actor_hidden=[16]",
         "--set", "network.critic_hidden=[16]"]


def test_comoga_checkpoints_hold_the_settled_swing_and_resume_continues_the_fade(tmp_path, capsys):
    cli_main(["train", *SMALL, *FADE, "--iterations", "2", "--run-dir", str(tmp_path / "full")])
    cli_main(["train", *SMALL, *FADE, "--iterations", "1", "--run-dir", str(tmp_path / "part")])
    first = load_checkpoint(tmp_path / "part")
    assert first["trainer_state"]["env_state"]["batch_steps"] == 4  # one iteration of 4 steps per env
    assert first["task_overrides"]["swing_reference"] == 0.5 and first["task_overrides"]["swing_fade"] is None
    cli_main(["train", "--resume", str(tmp_path / "part"), "--iterations", "2", "--no-progress"])
    capsys.readouterr()

    full, part = load_checkpoint(tmp_path / "full"), load_checkpoint(tmp_path / "part")
    assert full["trainer_state"]["env_state"]["batch_steps"] == part["trainer_state"]["env_state"]["batch_steps"] == 8
    for key, value in full["actor"].items():
        assert torch.equal(value, part["actor"][key]), key
    assert full["task_overrides"]["swing_reference"] == 0.0 and full["task_overrides"]["swing_fade"] is None
    config = json.loads((tmp_path / "full" / "config.json").read_text())
    assert config["run"]["env_overrides"]["swing_fade"] == [2, 6]  # the run folder keeps the schedule it ran
    subject = subject_from_run(tmp_path / "full")
    assert subject.make_env(num_envs=1).swing_share == 0.0


def test_learnability_scores_the_policy_on_the_env_as_training_left_it(tmp_path, capsys):
    """With the fade over before training ends, the bench scores (and keeps) the policy without the swing."""
    run = tmp_path / "ppo"
    cli_main(["bench", "learnability", "--iterations", "2", "--num-envs", "16", "--steps", "8", "--json",
              "--no-progress", "--set", "run.env_overrides.swing_reference=1.0",
              "--set", "run.env_overrides.swing_fade=[0,8]", "--run-dir", str(run)])
    doc = json.loads(capsys.readouterr().out)
    assert doc["task_overrides"] == {"swing_reference": 1.0, "swing_fade": [0, 8]}
    assert doc["scored_on"]["swing_reference"] == 0.0 and doc["scored_on"]["swing_fade"] is None
    subject = subject_from_run(run)
    assert subject.task_overrides["swing_reference"] == 0.0 and subject.task_overrides["swing_fade"] is None


def test_a_ppo_lag_run_is_evaluated_on_the_env_as_its_checkpoint_left_it(tmp_path, capsys):
    run = tmp_path / "lag"
    cli_main(["train", "--algo", "ppo-lag", "--task", "quadruped", "--num-envs", "16", "--iterations", "1",
              "--no-progress", "--set", "run.steps_per_env=4", *FADE, "--run-dir", str(run)])
    capsys.readouterr()
    subject = subject_from_run(run)
    assert subject.iteration == 1 and subject.task_overrides["swing_reference"] == 0.5  # 4 of the fade's steps 2-6
    assert subject.make_env(num_envs=1).swing_share == 0.5
