"""Run folders: exact resume, clean stop, and the refusals that must leave a folder untouched."""

from __future__ import annotations

import json
import os
import shutil
import signal

import numpy as np
import pytest
import torch
from analytic_env import AnalyticEnv

from legged_cmorl.checkpoint import CheckpointError, load_checkpoint
from legged_cmorl.policy import load_policy
from legged_cmorl.runner.config import TrainConfig, apply_overrides, scheduled_thresholds
from legged_cmorl.runner.logger import read_metrics
from legged_cmorl.runner.session import RunDirError, Session


def small_config(iterations: int = 4, critic_trunk: str = "separate") -> TrainConfig:
    config = TrainConfig()
    apply_overrides(config, [
        "run.task=analytic", "run.num_envs=16", "run.steps_per_env=6", f"run.iterations={iterations}",
        "run.save_interval=2", "comoga.num_groups=2", "comoga.distill_epochs=2", "comoga.critic_epochs=2",
        "network.actor_hidden=[16]", "network.critic_hidden=[16]", f"network.critic_trunk={critic_trunk}",
    ])
    return config


def analytic_factory(episode_steps: int = 5):
    return lambda config, seed: AnalyticEnv(config.run.num_envs, seed=seed, episode_steps=episode_steps)


def _numbers(rows):
    """Metrics that must repeat exactly (timings do not)."""
    return [{k: v for k, v in row.items() if "time" not in k and not k.startswith("perf/")} for row in rows]


@pytest.mark.parametrize("trunk", ["separate", "shared"])
def test_resume_continues_bit_identically(tmp_path, trunk):
    full = Session.new(small_config(4, trunk), tmp_path / "full", env_factory=analytic_factory())
    full.run(progress=False)

    part = Session.new(small_config(2, trunk), tmp_path / "part", env_factory=analytic_factory())
    part.run(progress=False)
    resumed = Session.resume(tmp_path / "part", iterations=4, env_factory=analytic_factory())
    assert resumed.exact_resume and resumed.resumed_from == 2
    resumed.run(progress=False)

    a = load_checkpoint(tmp_path / "full")
    b = load_checkpoint(tmp_path / "part")
    assert a["iteration"] == b["iteration"] == 4
    for key, value in a["actor"].items():
        assert torch.equal(value, b["actor"][key]), key
    for key, value in a["trainer_state"]["critic"].items():
        assert torch.equal(value, b["trainer_state"]["critic"][key]), key
    assert _numbers(read_metrics(tmp_path / "full")) == _numbers(read_metrics(tmp_path / "part"))
    assert json.loads((tmp_path / "part" / "config.json").read_text())["run"]["iterations"] == 4
    assert sorted(p.name for p in (tmp_path / "part" / "checkpoints").iterdir()) == [
        "iter_000002.pt", "iter_000004.pt", "latest.pt"]
    policy = load_policy(tmp_path / "part")  # the checkpoint is a policy file for evaluation/export too
    assert policy.meta["task"] == "analytic" and policy.num_objectives == 2


def test_resume_refuses_a_config_whose_network_is_not_the_checkpoints(tmp_path):
    part = Session.new(small_config(2), tmp_path / "part", env_factory=analytic_factory())
    part.run(progress=False)
    config_path = tmp_path / "part" / "config.json"
    config = json.loads(config_path.read_text())
    trunk = config["network"]["critic_trunk"]
    config["network"]["critic_trunk"] = "shared" if trunk != "shared" else "separate"
    config_path.write_text(json.dumps(config))
    other = config["network"]["critic_trunk"]
    with pytest.raises(CheckpointError, match=f"network: expected .*'critic_trunk': '{other}'.* got .*'{trunk}'"):
        Session.resume(tmp_path / "part", iterations=4, env_factory=analytic_factory())


def test_resume_drops_metrics_logged_after_the_checkpoint(tmp_path):
    session = Session.new(small_config(3), tmp_path / "run", env_factory=analytic_factory())
    session.run(progress=False)  # checkpoints at 2 and 3; pretend iteration 3's checkpoint never got written
    (tmp_path / "run" / "checkpoints" / "iter_000003.pt").unlink()
    os.replace(tmp_path / "run" / "checkpoints" / "iter_000002.pt", tmp_path / "run" / "checkpoints" / "latest.pt")
    resumed = Session.resume(tmp_path / "run", env_factory=analytic_factory())
    assert resumed.resumed_from == 2
    resumed.run(progress=False)
    assert [row["iteration"] for row in read_metrics(tmp_path / "run")] == [1, 2, 3]


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "kill"])
def test_ctrl_c_stops_after_the_iteration_with_a_usable_checkpoint(tmp_path, signum):
    session = Session.new(small_config(50), tmp_path / "run", env_factory=analytic_factory())
    # the handlers in place before the run (a background shell starts Python with SIGINT ignored)
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

    def interrupt(metrics):
        if metrics["iteration"] == 3:
            os.kill(os.getpid(), signum)

    reached = session.run(progress=False, on_iteration=interrupt)
    assert session.interrupted and reached == 3
    assert load_checkpoint(tmp_path / "run")["iteration"] == 3
    assert Session.resume(tmp_path / "run", env_factory=analytic_factory()).resumed_from == 3
    assert {s: signal.getsignal(s) for s in before} == before  # the run put them back


def test_a_crash_mid_iteration_keeps_the_last_consistent_checkpoint(tmp_path):
    session = Session.new(small_config(50), tmp_path / "run", env_factory=analytic_factory())
    original = session.trainer.updater.distill

    def crash_in_iteration_3(*args, **kwargs):
        out = original(*args, **kwargs)  # the actor has moved, the iteration counter not yet
        if session.trainer.iteration == 2:
            raise KeyboardInterrupt  # e.g. a second Ctrl-C
        return out

    session.trainer.updater.distill = crash_in_iteration_3
    with pytest.raises(KeyboardInterrupt):
        session.run(progress=False)
    assert load_checkpoint(tmp_path / "run")["iteration"] == 2  # save_interval 2: written before the crash
    assert [row["iteration"] for row in read_metrics(tmp_path / "run")] == [1, 2]


def test_occupied_run_folder_is_refused_and_left_alone(tmp_path):
    Session.new(small_config(1), tmp_path / "run", env_factory=analytic_factory()).run(progress=False)
    before = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "run").rglob("*") if p.is_file()}
    with pytest.raises(RunDirError, match="already holds a run.*--resume.*--force"):
        Session.new(small_config(1), tmp_path / "run", env_factory=analytic_factory())
    after = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "run").rglob("*") if p.is_file()}
    assert before == after
    # --force replaces it
    Session.new(small_config(1), tmp_path / "run", force=True, env_factory=analytic_factory()).run(progress=False)
    assert [row["iteration"] for row in read_metrics(tmp_path / "run")] == [1]


def test_force_replaces_a_linked_checkpoints_folder_not_what_it_points_to(tmp_path):
    Session.new(small_config(1), tmp_path / "run", env_factory=analytic_factory()).run(progress=False)
    kept = tmp_path / "kept"
    shutil.move(tmp_path / "run" / "checkpoints", kept)
    (tmp_path / "run" / "checkpoints").symlink_to(kept, target_is_directory=True)
    before = sorted(p.name for p in kept.iterdir())
    Session.new(small_config(1), tmp_path / "run", force=True, env_factory=analytic_factory()).run(progress=False)
    assert sorted(p.name for p in kept.iterdir()) == before  # the link's target keeps its files
    assert not (tmp_path / "run" / "checkpoints").is_symlink()
    assert load_checkpoint(tmp_path / "run")["iteration"] == 1


def test_corrupt_or_mismatched_checkpoints_are_refused(tmp_path):
    Session.new(small_config(2), tmp_path / "run", env_factory=analytic_factory()).run(progress=False)
    latest = tmp_path / "run" / "checkpoints" / "latest.pt"
    good = latest.read_bytes()

    class ThreeObjectives(AnalyticEnv):
        objective_names = ("a", "b", "c")

        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.num_objectives = 3

    with pytest.raises(CheckpointError, match="num_objectives: expected 3"):
        Session.resume(tmp_path / "run", env_factory=lambda c, s: ThreeObjectives(c.run.num_envs, seed=s))

    class OtherTask(AnalyticEnv):
        task = "other"

    with pytest.raises(CheckpointError, match="task: expected 'other'"):
        Session.resume(tmp_path / "run", env_factory=lambda c, s: OtherTask(c.run.num_envs, seed=s))

    latest.write_bytes(good[: len(good) // 2])
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        Session.resume(tmp_path / "run", env_factory=analytic_factory())
    assert latest.read_bytes() == good[: len(good) // 2]  # nothing rewritten on refusal

    (tmp_path / "run" / "config.json").write_text("{not json")
    with pytest.raises(ValueError, match="config.json"):
        Session.resume(tmp_path / "run", env_factory=analytic_factory())
    with pytest.raises(RunDirError, match="not a run folder"):
        Session.resume(tmp_path / "nothing", env_factory=analytic_factory())


def test_fixed_preferences_are_validated_against_the_env(tmp_path):
    for bad, match in (("[[1.0,0.0,0.0]]", "expected length 2"), ("[[0.7,0.7]]", "simplex")):
        config = small_config(1)
        apply_overrides(config, [f"comoga.fixed_preferences={bad}"])
        with pytest.raises(ValueError, match=f"comoga.fixed_preferences.*{match}"):
            Session.new(config, tmp_path / "run", env_factory=analytic_factory())
        assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("algo", ["ls", "lag", "cagrad-lag"])
def test_baseline_step_rules_train_and_resume(tmp_path, algo):
    config = small_config(2)
    apply_overrides(config, [f"run.algo={algo}", "comoga.multiplier_lr=1.0"])
    session = Session.new(config, tmp_path / "run", env_factory=analytic_factory())
    session.run(progress=False)
    rows = read_metrics(tmp_path / "run")
    assert all(np.isfinite(r["kl_old_new"]) and r["kl_old_new"] > 0 for r in rows)
    payload = load_checkpoint(tmp_path / "run")
    assert payload["algo"] == algo
    if algo != "ls":  # cost a_y ~ N(0, 1) at first: mean above -inf, so lambda = max(0, lr * (c - 0.5)) is exact
        lam = payload["trainer_state"]["updater"]["multipliers"]
        expected = 0.0
        for row in rows:
            expected = max(0.0, expected + 1.0 * (row["costs/height"] - 0.5))
        assert abs(float(lam[0]) - expected) < 1e-5
    resumed = Session.resume(tmp_path / "run", iterations=3, env_factory=analytic_factory())
    assert resumed.trainer.updater.algo == algo
    resumed.run(progress=False)


def test_warmup_trains_on_its_preferences_then_sampling_takes_over(tmp_path):
    config = small_config(4)
    apply_overrides(config, ["comoga.warmup_iterations=2", "comoga.warmup_preferences=[[1,0]]",
                             "comoga.preference_sampling=dirichlet"])
    session = Session.new(config, tmp_path / "run", env_factory=analytic_factory())
    trainer = session.trainer
    seen = []
    collect = trainer.collect

    def spy(preferences):
        seen.append(np.array(preferences, copy=True))
        return collect(preferences)

    trainer.collect = spy
    session.run(progress=False)
    assert len(seen) == 4
    for prefs in seen[:2]:
        np.testing.assert_array_equal(prefs, [[1.0, 0.0], [1.0, 0.0]])
    for prefs in seen[2:]:  # Dirichlet draws: interior points of the simplex, different per group
        assert np.all(prefs > 0) and np.allclose(prefs.sum(1), 1.0, atol=1e-6) and not np.allclose(prefs[0], prefs[1])


def test_warmup_defaults_to_the_first_objectives_corner(tmp_path):
    config = small_config(1)
    apply_overrides(config, ["comoga.warmup_iterations=1"])
    session = Session.new(config, tmp_path / "run", env_factory=analytic_factory())
    np.testing.assert_array_equal(session.trainer.warmup_preferences, [[1.0, 0.0], [1.0, 0.0]])
    apply_overrides(config, ["comoga.warmup_preferences=[[0.5,0.6]]"])
    with pytest.raises(ValueError, match="comoga.warmup_preferences.*simplex"):
        Session.new(config, tmp_path / "other", env_factory=analytic_factory())
    assert not (tmp_path / "other").exists()


def test_scheduled_thresholds_hold_the_warmup_value_then_ramp_to_the_trained_one():
    trained = np.array([0.32, 0.02])
    names = ["foot_contact", "balance"]
    got = [scheduled_thresholds(trained, names, {"foot_contact": 1.0}, 3, 3, i)[0] for i in range(8)]
    # 3 warm-up iterations at 1.0, then 1.0 - (0.68 / 4) per iteration, the trained 0.32 from iteration 6 on
    np.testing.assert_allclose(got, [1.0, 1.0, 1.0, 0.83, 0.66, 0.49, 0.32, 0.32], atol=1e-12)
    assert all(scheduled_thresholds(trained, names, {"foot_contact": 1.0}, 3, 3, i)[1] == 0.02 for i in range(8))
    assert scheduled_thresholds(trained, names, {"foot_contact": 1.0}, 3, 0, 3) is trained  # no ramp: a step
    assert scheduled_thresholds(trained, names, {}, 3, 3, 0) is trained
    with pytest.raises(ValueError, match=r"comoga.warmup_thresholds: unknown constraint\(s\) \['gait'\]"):
        scheduled_thresholds(trained, names, {"gait": 1.0}, 3, 3, 0)


def test_warmup_thresholds_are_enforced_logged_and_resumed_exactly(tmp_path):
    def config(iterations):
        c = small_config(iterations)
        apply_overrides(c, ["comoga.warmup_iterations=2", 'comoga.warmup_thresholds={"height": 0.9}',
                            "comoga.threshold_anneal_iterations=2", "comoga.cost_margin=0.2"])
        return c

    full = Session.new(config(5), tmp_path / "full", env_factory=analytic_factory())
    full.run(progress=False)
    enforced = [row["thresholds_enforced/height"] for row in read_metrics(tmp_path / "full")]
    trained = 0.5 * 0.8  # the analytic env's d = 0.5, less the 20 % margin
    expected = [0.9, 0.9, 0.9 + (trained - 0.9) / 3, 0.9 + 2 * (trained - 0.9) / 3, trained]
    np.testing.assert_allclose(enforced, expected, rtol=1e-6)
    Session.new(config(3), tmp_path / "part", env_factory=analytic_factory()).run(progress=False)
    resumed = Session.resume(tmp_path / "part", iterations=5, env_factory=analytic_factory())  # mid-ramp
    resumed.run(progress=False)
    assert _numbers(read_metrics(tmp_path / "full")) == _numbers(read_metrics(tmp_path / "part"))
    config_bad = config(1)
    apply_overrides(config_bad, ['comoga.warmup_thresholds={"gait": 0.9}'])
    with pytest.raises(ValueError, match="unknown constraint"):
        Session.new(config_bad, tmp_path / "bad", env_factory=analytic_factory())
    assert not (tmp_path / "bad").exists()
    with pytest.raises(ValueError, match="comoga.warmup_thresholds: expected constraint name -> a per-step"):
        apply_overrides(config(1), ['comoga.warmup_thresholds={"height": -1}'])


def _killed_mid_write(target) -> str:
    """Run an atomic write of `target` in a child process that SIGKILLs itself inside it; the name it left."""
    import subprocess
    import sys

    code = ("import os, sys; from legged_cmorl.io import atomic_path\n"
            "with atomic_path(sys.argv[1]) as tmp:\n    tmp.write_bytes(b'half'); os.kill(os.getpid(), 9)\n")
    assert subprocess.run([sys.executable, "-c", code, str(target)]).returncode == -signal.SIGKILL
    (left,) = [p.name for p in target.parent.glob(f".{target.name}.*.tmp")]
    return left


def test_resume_removes_what_a_killed_writer_left(tmp_path, capsys):
    Session.new(small_config(2), tmp_path / "run", env_factory=analytic_factory()).run(progress=False)
    checkpoints = tmp_path / "run" / "checkpoints"
    left = [_killed_mid_write(checkpoints / "iter_000004.pt"), _killed_mid_write(tmp_path / "run" / "config.json")]
    legacy = checkpoints / ".latest.pt.k3j4h5g6.tmp"  # named before temporaries carried their writer's PID
    legacy.write_bytes(b"half")
    live = checkpoints / f".latest.pt.{os.getpid()}-abcdefgh.tmp"  # a writer that still runs: not ours to remove
    live.write_bytes(b"half")
    resumed = Session.resume(tmp_path / "run", iterations=3, env_factory=analytic_factory())
    assert sorted(p.name for p in resumed.removed_temporaries) == sorted(left + [legacy.name])
    assert sorted(p.name for p in checkpoints.iterdir()) == sorted(["iter_000002.pt", "latest.pt", live.name])
    assert not list((tmp_path / "run").glob(".config.json.*"))
