"""`legged-cmorl train --resume` of a ppo-lag run: the continued run equals the uninterrupted one bit for bit, a
Ctrl-C stops it between iterations with a checkpoint it continues from, and checkpoints it cannot continue are
refused before anything is written."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import numpy as np
import pytest
import torch

from legged_cmorl.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from legged_cmorl.cli import main
from legged_cmorl.runner.config import ConfigError
from legged_cmorl.runner.ppo_lag import resume, train_ppo_lag

# Short episodes and fast timers, so that time-outs, command resamples and pushes fall on both sides of the resume,
# which lands in the middle of episodes with randomised models.
SETTINGS = ["run.steps_per_env=8", "run.save_interval=2", "run.env_overrides.episode_length_s=0.2",
            "run.env_overrides.resample_s=0.1", "run.env_overrides.push_interval_s=0.12"]


def _train(run_dir: Path, iterations: int) -> dict:
    return train_ppo_lag("quadruped", iterations=iterations, num_envs=16, seed=1, run_dir=run_dir,
                         overrides=SETTINGS, console=None)


def _rows(run_dir: Path) -> list[dict]:
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    return [{k: v for k, v in row.items() if "time" not in k} for row in rows]


def _assert_same_tensors(a: dict, b: dict, where: str) -> None:
    assert a.keys() == b.keys(), where
    for key, value in a.items():
        if isinstance(value, dict):
            _assert_same_tensors(value, b[key], f"{where}.{key}")
        elif isinstance(value, torch.Tensor):
            assert torch.equal(value, b[key]), f"{where}.{key}"
        elif isinstance(value, np.ndarray):
            assert np.array_equal(value, b[key]), f"{where}.{key}"
        elif isinstance(value, list) and value and isinstance(value[0], dict):
            for i, (x, y) in enumerate(zip(value, b[key], strict=True)):
                _assert_same_tensors(x, y, f"{where}.{key}[{i}]")
        else:
            assert value == b[key], f"{where}.{key}"


def _assert_same_run(full: Path, part: Path) -> None:
    a, b = load_checkpoint(full), load_checkpoint(part)
    assert a["iteration"] == b["iteration"]
    _assert_same_tensors(a["actor"], b["actor"], "actor")
    state_a, state_b = dict(a["rsl_rl_state"]), dict(b["rsl_rl_state"])
    _assert_same_tensors(state_a, state_b, "rsl_rl_state")  # actor, critic, optimiser moments and learning rate
    vec_a, vec_b = a["ppo_lag_state"]["vec"], b["ppo_lag_state"]["vec"]
    for key in ("obs", "preferences", "multipliers"):
        assert np.array_equal(vec_a[key], vec_b[key]), key
    assert vec_a["rng"] == vec_b["rng"] and vec_a["iteration"] == vec_b["iteration"]
    assert torch.equal(a["ppo_lag_state"]["torch_rng"], b["ppo_lag_state"]["torch_rng"])
    assert _rows(full) == _rows(part)
    multipliers_a = json.loads((full / "multipliers.json").read_text())
    multipliers_b = json.loads((part / "multipliers.json").read_text())
    assert multipliers_a == multipliers_b  # the history too: the kept rows continue it


def test_a_resumed_ppo_lag_run_equals_the_uninterrupted_one(tmp_path: Path, capsys) -> None:
    full, part = tmp_path / "full", tmp_path / "part"
    _train(full, 5)
    _train(part, 3)  # checkpoints at iterations 1 and 3 (rsl_rl saves at its 0-based 0, 2 and the last)
    # As if the process had died during iteration 4 after logging it: a row past the checkpoint and a cut line.
    with open(part / "metrics.jsonl", "a", encoding="utf-8") as f:
        f.write(json.dumps({"iteration": 4, "objectives/velocity_tracking": 0.0}) + "\n" + '{"iteration": 5, "obj')
    capsys.readouterr()
    assert main(["train", "--resume", str(part), "--iterations", "5", "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert f"resuming {part} at iteration 3" in err and "done: 5 iterations" in err
    assert f"legged-cmorl eval {part}" in err  # the next commands
    _assert_same_run(full, part)
    config = json.loads((part / "config.json").read_text())
    assert config["run"]["iterations"] == 5 and config["rsl_rl"]["num_steps_per_env"] == 8
    summary = json.loads((part / "summary.json").read_text())
    assert summary["iterations"] == 5 and summary["resumed_from"] == 3 and not summary["interrupted"]
    # Episodes ended (and restarted with new preferences) on both sides of the resume.
    assert all(row["episodes/ended"] > 0 for row in _rows(part)[1:])


def test_ctrl_c_stops_a_ppo_lag_run_between_iterations_and_it_continues_exactly(tmp_path: Path, monkeypatch,
                                                                                capsys) -> None:
    from legged_cmorl.runner import ppo_lag

    full, part = tmp_path / "full", tmp_path / "part"
    _train(full, 4)
    log_row = ppo_lag._IterationLog.__call__

    def interrupt_at_two(self, stats):  # Ctrl-C during iteration 2's rollout, right after its last env step
        log_row(self, stats)
        if stats["iteration"] == 2:
            os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(ppo_lag._IterationLog, "__call__", interrupt_at_two)
    args = ["train", "--task", "quadruped", "--algo", "ppo-lag", "--iterations", "4", "--num-envs", "16", "--seed",
            "1", "--run-dir", str(part), "--no-progress"] + [f"--set={item}" for item in SETTINGS]
    capsys.readouterr()
    assert main(args) == 130
    assert (f"stopped at iteration 2; checkpoint {part / 'checkpoints' / 'latest.pt'}; continue with legged-cmorl "
            f"train --resume {part}") in capsys.readouterr().err
    monkeypatch.setattr(ppo_lag._IterationLog, "__call__", log_row)
    assert load_checkpoint(part)["iteration"] == 2  # iteration 2 finished (its update too) and saved
    assert [row["iteration"] for row in _rows(part)] == [1, 2]
    assert json.loads((part / "summary.json").read_text())["interrupted"]
    resume(part, console=None)  # up to the run's own total, 4
    _assert_same_run(full, part)


def _files(folder: Path) -> dict:
    return {p.relative_to(folder): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def test_what_a_ppo_lag_resume_cannot_continue_is_refused_before_anything_is_written(tmp_path: Path,
                                                                                     capsys) -> None:
    run = tmp_path / "run"
    _train(run, 2)
    before = _files(run)
    assert main(["train", "--resume", str(run), "--num-envs", "32"]) == 2
    assert "--num-envs cannot be changed" in capsys.readouterr().err
    assert main(["train", "--algo", "ppo-lag", "--resume", str(run)]) == 2
    assert "--algo cannot be changed" in capsys.readouterr().err
    assert main(["train", "--resume", str(run), "--device", "cuda"]) == 2  # the run's config.json names ppo-lag
    assert "--device cuda: --algo ppo-lag (rsl_rl's runner) trains on the CPU here" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="holds 2 iterations already"):
        resume(run, iterations=2, console=None)
    with pytest.raises(ConfigError, match="not a run folder"):
        resume(tmp_path / "nothing", console=None)
    assert _files(run) == before
    other = tmp_path / "other"  # a folder whose config.json names no known method: the trainer's resume refuses it
    other.mkdir()
    (other / "config.json").write_text(json.dumps({"run": {"algo": "nonsense"}}))
    assert main(["train", "--resume", str(other)]) == 2
    assert "run.algo: expected one of" in capsys.readouterr().err

    rows = (run / "metrics.jsonl").read_text()
    (run / "metrics.jsonl").write_text(rows.splitlines()[0] + "\n")
    with pytest.raises(CheckpointError, match="one row for each of the iterations 1..2"):
        resume(run, iterations=3, console=None)
    (run / "metrics.jsonl").write_text(rows)

    payload = load_checkpoint(run)
    payload.pop("_path")
    old = dict(payload)
    old.pop("ppo_lag_state")  # a checkpoint written before ppo-lag runs could be resumed
    save_checkpoint(run / "checkpoints" / "latest.pt", old)
    assert main(["train", "--resume", str(run), "--iterations", "3", "--no-progress"]) == 2
    assert "ppo_lag_state: expected the run's state between iterations" in capsys.readouterr().err
    bad = {**payload, "ppo_lag_state": {**payload["ppo_lag_state"],
                                        "vec": {**payload["ppo_lag_state"]["vec"], "obs": np.zeros((3, 3))}}}
    save_checkpoint(run / "checkpoints" / "latest.pt", bad)
    with pytest.raises(ValueError, match=r"ppo_lag_state.vec.obs: expected a finite array of shape \(16, "):
        resume(run, iterations=3, console=None)
    assert json.loads((run / "config.json").read_text())["run"]["iterations"] == 2
    actor = dict(payload["rsl_rl_state"]["actor_state_dict"])
    name = next(k for k, v in actor.items() if v.ndim == 2)
    actor[name] = actor[name][:, :-1]  # one input too few: not this run's network
    bad = {**payload, "rsl_rl_state": {**payload["rsl_rl_state"], "actor_state_dict": actor}}
    save_checkpoint(run / "checkpoints" / "latest.pt", bad)
    checkpoint = (run / "checkpoints" / "latest.pt").read_bytes()
    with pytest.raises(CheckpointError, match="rsl_rl_state: does not load into this run's networks"):
        resume(run, iterations=3, console=None)
    assert json.loads((run / "config.json").read_text())["run"]["iterations"] == 2
    assert {k: v for k, v in _files(run).items() if k.name != "latest.pt"} == \
        {k: v for k, v in before.items() if k.name != "latest.pt"}
    assert (run / "checkpoints" / "latest.pt").read_bytes() == checkpoint
