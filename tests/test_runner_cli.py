"""`legged-cmorl train` end to end on the legged tasks (short smoke runs) and its refusals of bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from legged_cmorl.checkpoint import load_checkpoint
from legged_cmorl.cli import main
from legged_cmorl.runner.logger import read_metrics

SMALL = ["--num-envs", "16", "--set", "run.steps_per_env=8", "--set", "comoga.num_groups=2", "--set",
         "run.save_interval=1", "--set", "comoga.distill_epochs=1", "--set", "comoga.critic_epochs=1",
         "--no-progress"]


@pytest.mark.parametrize("task", ["quadruped", "biped"])
def test_smoke_train_and_resume_on_legged_tasks(tmp_path, capsys, task):
    from legged_cmorl.envs import LocomotionEnv

    full, part = tmp_path / "full", tmp_path / "part"
    assert main(["train", "--task", task, "--iterations", "3", "--run-dir", str(full), *SMALL]) == 0
    assert main(["train", "--task", task, "--iterations", "2", "--run-dir", str(part), *SMALL]) == 0
    capsys.readouterr()
    assert main(["train", "--resume", str(part), "--iterations", "3", "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "resuming" in err and "iteration 2" in err

    rows = read_metrics(part)
    assert [r["iteration"] for r in rows] == [1, 2, 3]
    for row in rows:
        assert np.isfinite(row["objectives/velocity_tracking"]) and np.isfinite(row["kl_old_new"])
        assert row["modes/normal"] + row["modes/recovery"] == 2
    a, b = load_checkpoint(full), load_checkpoint(part)
    assert a["iteration"] == b["iteration"] == 3 and b["task"] == task
    assert b["constraint_names"] == ["foot_contact", "balance", "height"]
    if hasattr(LocomotionEnv, "state_dict"):  # the env can restore its episodes: resume is bit-exact
        for key, value in a["actor"].items():
            assert torch.equal(value, b["actor"][key]), key
    else:  # documented fallback: fresh episodes after resume, announced on stderr
        assert "not bit-exact" in err
        assert not b["trainer_state"]["env_state"]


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
    assert "comoga.max_kl: expected float, got 'big'" in capsys.readouterr().err
    assert main(["train", "--run-dir", str(run), "--set", "comoga.gamma=1.5"]) == 2
    assert "comoga.gamma: expected a number in (0, 1)" in capsys.readouterr().err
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


def test_ppo_lag_is_dispatched_to_the_baseline_runner(tmp_path, capsys):
    assert main(["train", "--algo", "ppo-lag", "--resume", str(tmp_path)]) == 2
    assert "ppo-lag baseline cannot continue a run" in capsys.readouterr().err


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
