"""`legged-cmorl train` end to end on the legged tasks (short smoke runs) and its refusals of bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from legged_cmorl.checkpoint import load_checkpoint
from legged_cmorl.cli import main
from legged_cmorl.runner.logger import read_metrics
from legged_cmorl.runner.next_steps import next_commands_text

SMALL = ["--num-envs", "16", "--set", "run.steps_per_env=8", "--set", "comoga.num_groups=2", "--set",
         "run.save_interval=1", "--set", "comoga.distill_epochs=1", "--set", "comoga.critic_epochs=1",
         "--no-progress"]


# Short episodes and fast timers, so the 4 x 8 steps per env cross time-outs, command resamples and pushes, and the
# resume (at step 16) lands in the middle of episodes with randomised models.
FAST_ENV = ["--set", "run.env_overrides.episode_length_s=0.2", "--set", "run.env_overrides.resample_s=0.1",
            "--set", "run.env_overrides.push_interval_s=0.12"]


def _numbers(rows):
    """Metrics that must repeat exactly (timings do not)."""
    return [{k: v for k, v in row.items() if "time" not in k and not k.startswith("perf/")} for row in rows]


@pytest.mark.parametrize("task", ["quadruped", "biped"])
def test_interrupted_and_resumed_legged_training_equals_the_uninterrupted_run(tmp_path, capsys, task):
    full, part = tmp_path / "full", tmp_path / "part"
    args = ["train", "--task", task, "--num-envs", "32", *SMALL, *FAST_ENV]
    assert main([*args, "--iterations", "4", "--run-dir", str(full)]) == 0
    assert main([*args, "--iterations", "2", "--run-dir", str(part)]) == 0
    capsys.readouterr()
    assert main(["train", "--resume", str(part), "--iterations", "4", "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "resuming" in err and "iteration 2" in err and "not bit-exact" not in err
    # The end says what happened and what to run next.
    assert f"done: 4 iterations; checkpoint {part / 'checkpoints' / 'latest.pt'}" in err
    assert err.rstrip().splitlines()[-5:] == [line for line in next_commands_text(part).splitlines()]
    assert f"legged-cmorl eval {part}" in err and f"tensorboard --logdir {part / 'tb'}" in err

    a, b = load_checkpoint(full), load_checkpoint(part)
    assert a["iteration"] == b["iteration"] == 4 and b["task"] == task
    assert b["constraint_names"] == ["foot_contact", "balance", "height"]
    assert b["trainer_state"]["env_state"]["task"] == task
    for key, value in a["actor"].items():
        assert torch.equal(value, b["actor"][key]), f"actor.{key}"
    for key, value in a["trainer_state"]["critic"].items():
        assert torch.equal(value, b["trainer_state"]["critic"][key]), f"critic.{key}"
    assert np.array_equal(a["trainer_state"]["obs"], b["trainer_state"]["obs"])

    rows_a, rows_b = read_metrics(full), read_metrics(part)
    assert [r["iteration"] for r in rows_b] == [1, 2, 3, 4]
    assert _numbers(rows_a) == _numbers(rows_b)
    for row in rows_b:
        assert np.isfinite(row["objectives/velocity_tracking"]) and np.isfinite(row["kl_old_new"])
        assert row["modes/normal"] + row["modes/recovery"] == 2
        # one explained variance per objective head and per constraint head; at most 1 by definition
        assert all(row[f"critic_explained_variance/{i}"] <= 1 for i in range(2))
        assert all(row[f"cost_critic_explained_variance/{k}"] <= 1 for k in range(3))
    assert all(row["episodes/ended"] > 0 for row in rows_b[1:])  # resets happened on both sides of the resume
    # TensorBoard: the project's tags and rsl_rl's names for the same quantities, one value per iteration.
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    (events,) = (full / "tb").glob("events.out.tfevents.*")
    accumulator = EventAccumulator(str(events))
    accumulator.Reload()
    tags = set(accumulator.Tags()["scalars"])
    assert {"objectives/velocity_tracking", "costs/foot_contact", "Loss/value", "Loss/distillation_kl",
            "Model/mean_policy_std", "Training/mean_episode_length", "Training/mean_return/velocity_tracking",
            "Performance/steps_per_second", "Performance/collection_time", "Performance/learning_time"} <= tags
    assert [e.value for e in accumulator.Scalars("Loss/value")] == pytest.approx(
        [r["critic_loss"] for r in rows_a], rel=1e-6)
    assert [e.step for e in accumulator.Scalars("Model/mean_policy_std")] == [1, 2, 3, 4]


def _files(folder):
    return {p.relative_to(folder): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def test_bad_input_gets_a_clear_error_and_writes_nothing(tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["train", "--task", "quadruped", "--run-dir", str(run), "--set", "comoga.maxkl=0.1"]) == 2
    err = capsys.readouterr().err
    assert "unknown config key 'comoga.maxkl'" in err and "comoga.max_kl" in err
    assert main(["train", "--run-dir", str(run), "--set", "nonsense=1"]) == 2
    assert "valid keys: run.task" in capsys.readouterr().err
    assert main(["train", "--run-dir", str(run), "--set", "comoga.max_kl=big"]) == 2
    assert "comoga.max_kl: expected a number, got 'big'" in capsys.readouterr().err
    assert main(["train", "--run-dir", str(run), "--set", "comoga.gamma=1.5"]) == 2
    assert "comoga.gamma: expected a number in (0, 1)" in capsys.readouterr().err
    assert main(["train", "--run-dir", str(run), "--set", "comoga.cost_margin=1"]) == 2
    assert "comoga.cost_margin: expected a share in [0, 1)" in capsys.readouterr().err
    assert main(["train", "--task", "hexapod", "--run-dir", str(run)]) == 2
    assert "hexapod" in capsys.readouterr().err
    assert main(["train", "--task", "quadruped", "--run-dir", str(run), "--set",
                 "comoga.fixed_preferences=[[0.2,0.2]]"]) == 2
    assert "simplex" in capsys.readouterr().err
    assert not run.exists()

    assert main(["train", "--task", "quadruped", "--iterations", "1", "--run-dir", str(run), *SMALL]) == 0
    before = _files(run)
    capsys.readouterr()
    assert main(["train", "--task", "quadruped", "--iterations", "1", "--run-dir", str(run), *SMALL]) == 2
    assert "already holds a run" in capsys.readouterr().err
    assert main(["train", "--resume", str(run), "--num-envs", "32"]) == 2
    assert "--num-envs cannot be changed" in capsys.readouterr().err
    (run / "checkpoints" / "latest.pt").write_bytes(b"garbage")
    before[(run / "checkpoints" / "latest.pt").relative_to(run)] = b"garbage"
    assert main(["train", "--resume", str(run), "--iterations", "2", "--no-progress"]) == 2
    assert "not a readable checkpoint" in capsys.readouterr().err
    assert _files(run) == before
    assert json.loads((run / "config.json").read_text())["run"]["iterations"] == 1


def test_a_run_whose_every_step_blew_up_is_an_error_not_done(tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["train", "--task", "quadruped", "--iterations", "1", "--run-dir", str(run), *SMALL,
                 "--set", "run.env_overrides.init_vel_noise=1e9"]) == 1
    err = capsys.readouterr().err
    assert "error: on every env step of this run the physics blew up and was reset" in err and "done:" not in err


def test_ppo_lag_is_dispatched_to_the_baseline_runner(tmp_path, capsys):
    assert main(["train", "--algo", "ppo-lag", "--resume", str(tmp_path)]) == 2
    assert "--algo cannot be changed" in capsys.readouterr().err  # the run's own config.json names its algorithm
    # (tests/test_ppo_lag_resume.py continues a ppo-lag run through `train --resume RUN_DIR` alone)


def test_bench_update_reports_the_split_and_the_ppo_baseline(capsys):
    assert main(["bench", "update", "--num-envs", "16", "--steps", "4", "--iterations", "1", "--warmup", "0",
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    parts = ("rollout", "critic", "gradients", "fisher_cg", "qp", "distillation", "update_other")
    assert all(out["comoga_s"][p] >= 0 for p in parts)
    assert sum(out["comoga_s"][p] for p in parts) <= out["comoga_s"]["iteration"] * 1.01
    assert out["ppo_s"]["rollout"] > 0 and out["ppo_s"]["update"] > 0
    ratio = out["comoga_s"]["iteration"] / out["ppo_s"]["iteration"]
    assert abs(out["ratio_iteration_comoga_over_ppo"] - ratio) < 1e-9
    assert out["batch"] == 64 and out["qp_fraction_of_iteration"] < 1
    assert out["overrides"] == []
    # the PPO timed is the ppo-lag baseline's rsl_rl configuration (same networks and initial std as CoMOGA)
    from legged_cmorl.algo.modules import NetworkConfig
    from legged_cmorl.runner.config import PpoLagConfig

    baseline = PpoLagConfig()
    baseline.run.num_envs, baseline.run.steps_per_env = 16, 4
    expected = baseline.train_cfg()
    timed = out["ppo_train_cfg"]
    assert {k: timed[k] for k in expected if k != "save_interval"} == {k: v for k, v in expected.items()
                                                                        if k != "save_interval"}
    assert timed["actor"]["distribution_cfg"]["init_std"] == NetworkConfig().init_std


def test_bench_update_takes_config_overrides_and_names_a_bad_key(capsys):
    args = ["bench", "update", "--num-envs", "16", "--steps", "4", "--iterations", "1", "--warmup", "0"]
    assert main([*args, "--set", "comoga.num_groups=2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["num_groups"] == 2 and out["overrides"] == ["comoga.num_groups=2"]
    assert main([*args, "--set", "network.init_std=0.3", "--json"]) == 0  # networks stay the same on both sides
    assert json.loads(capsys.readouterr().out)["ppo_train_cfg"]["actor"]["distribution_cfg"]["init_std"] == 0.3
    assert main([*args, "--set", "comoga.nope=1"]) == 2
    assert "comoga.nope" in capsys.readouterr().err
