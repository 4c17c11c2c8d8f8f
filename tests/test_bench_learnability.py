"""`legged-cmorl bench learnability`: stock PPO on velocity tracking alone, scored by the tracking evaluation."""

from __future__ import annotations

import json

import numpy as np
import pytest

from legged_cmorl.bench.learnability import verdict
from legged_cmorl.cli import main as cli_main


def test_verdict_needs_every_command_within_tolerance_and_no_fall():
    good = {"max_lin_error": 0.09, "max_yaw_error": 0.1, "fell": 0.0}
    assert verdict(good, 0.1)["tracks_every_command"]
    assert not verdict({**good, "max_lin_error": 0.11}, 0.1)["tracks_every_command"]
    assert not verdict({**good, "max_yaw_error": 0.16}, 0.1)["tracks_every_command"]
    assert not verdict({**good, "fell": 0.125}, 0.1)["tracks_every_command"]
    assert not verdict({**good, "max_lin_error": None}, 0.1)["tracks_every_command"]  # a robot fell unmeasured


def test_two_iterations_train_score_and_fail_the_verdict(capsys):
    """An all but untrained policy stands: the check runs end to end and says it does not track (exit 1)."""
    rc = cli_main(["bench", "learnability", "--iterations", "2", "--num-envs", "32", "--steps", "8", "--json"])
    out, err = capsys.readouterr()
    doc = json.loads(out)
    assert "2/2" in err  # the progress bar counted both iterations (on stderr: stdout stays one JSON object)
    assert rc == 1 and doc["verdict"] == "PPO does not track every command"
    assert doc["iterations"] == 2 and doc["ppo_train_cfg"]["num_steps_per_env"] == 8
    for name in ("deterministic", "randomized"):
        v = doc[name]["verdict"]
        assert v["tracks_every_command"] is False and v["lin_tolerance"] == 0.1
        assert v["max_lin_error"] == pytest.approx(1.5, abs=0.15)  # standing still misses the 1.5 m/s command
    assert doc["randomized"]["tracking"]["config"]["randomize"] is True


def test_run_dir_keeps_the_scored_policy_and_the_env_it_trained_on(tmp_path, capsys):
    """--run-dir keeps the policy the bench scored, with the task overrides it trained under, and the bench scores
    it on that env: with the swing reference an all but untrained policy steps with the clock on walking
    commands (foot-contact cost well below standing's 0.5), which it cannot do on the env without it."""
    from legged_cmorl.evaluate.subjects import subject_from_run

    run = tmp_path / "ppo"
    args = ["bench", "learnability", "--iterations", "2", "--num-envs", "16", "--steps", "8", "--json",
            "--no-progress", "--set", "run.env_overrides.swing_reference=1.0", "--run-dir", str(run)]
    cli_main(args)
    doc = json.loads(capsys.readouterr().out)
    assert doc["task_overrides"] == {"swing_reference": 1.0} and doc["run_dir"] == str(run.resolve())
    assert json.loads((run / "learnability.json").read_text()) == doc
    subject = subject_from_run(run)
    assert subject.algo == "ppo" and subject.iteration == 2 and subject.task_overrides["swing_reference"] == 1.0
    walking = [c for c in doc["deterministic"]["tracking"]["points"][0]["commands"] if any(c["command"])]
    assert max(c["costs"][0] for c in walking) < 0.4

    with pytest.raises(SystemExit, match="not empty"):  # a second run does not overwrite the first ...
        cli_main(args)
    (run / "notes.txt").write_text("mine")
    with pytest.raises(SystemExit, match="not empty"):  # ... and --force never deletes what it did not write
        cli_main(args + ["--force"])
    assert (run / "notes.txt").read_text() == "mine" and (run / "learnability.json").is_file()


def test_the_kept_policy_acts_as_the_trained_one(tmp_path):
    """The checkpoint in RUN_DIR, loaded as `eval` and `explore` load it, gives the trained runner's actions."""
    from legged_cmorl.bench.learnability import save_policy_folder, train_tracking_ppo
    from legged_cmorl.envs import make
    from legged_cmorl.evaluate.subjects import subject_from_run

    trained = train_tracking_ppo("quadruped", 2, 16, 8, 0, [])
    save_policy_folder(tmp_path, trained, {"verdict": "-"})
    subject = subject_from_run(tmp_path)
    env = make("quadruped", num_envs=4, seed=1)
    obs = env.reset(seed=1)
    for _ in range(5):
        obs = env.step(np.random.default_rng(0).uniform(-1, 1, (4, env.action_dim)))[0]
    w = np.array([[1.0, 0.0], [0.5, 0.5], [0.0, 1.0], [1.0, 0.0]], dtype=np.float32)
    np.testing.assert_allclose(subject.policy(obs, w), trained.policy(obs, w), rtol=0, atol=1e-5)
    assert np.abs(trained.policy(obs, w)).max() > 0.01  # the comparison is not of two zero outputs
