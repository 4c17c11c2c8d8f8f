"""Every policy shipped in the package loads, runs, and still shows the constraint satisfaction recorded for it.

`legged_cmorl.shipping` recorded check.json by running CHECK_SETTINGS on the shipped folder; this re-runs the same
short evaluation (deterministic: fixed commands, no randomisation) and compares.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from legged_cmorl.policy import SHIPPED_POLICIES_DIR, load_policy, shipped_policy_dir
from legged_cmorl.shipping import CHECK_SETTINGS, short_check, train_command

SHIPPED = sorted(p.name for p in SHIPPED_POLICIES_DIR.glob("*") if (p / "checkpoints" / "latest.pt").is_file())


def test_a_policy_is_shipped_for_every_task():
    from legged_cmorl.envs import list_tasks

    assert SHIPPED == sorted(list_tasks()), f"shipped: {SHIPPED}"


@pytest.mark.parametrize("task", SHIPPED)
def test_shipped_policy_is_small_and_loads_for_its_task(task):
    folder = shipped_policy_dir(task)
    assert (folder / "checkpoints" / "latest.pt").stat().st_size < 1_000_000
    policy = load_policy(folder, expect_task=task)
    env = policy.make_env(num_envs=2, seed=0, randomize=False)
    obs = env.reset()
    w = np.full(policy.num_objectives, 1.0 / policy.num_objectives)
    for _ in range(10):
        obs, objectives, costs, terminated, truncated, info = env.step(policy.act(obs, w))
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(objectives))
    for name in ("config.json", "REPRODUCE.md", "eval/front.json", "eval/front.png", "eval/constraints.png",
                 "eval/tracking.json", "eval/tracking.png"):
        assert (folder / name).is_file(), name


@pytest.mark.parametrize("task", SHIPPED)
def test_shipped_policy_still_meets_its_recorded_constraint_satisfaction(task):
    folder = shipped_policy_dir(task)
    recorded = json.loads((folder / "check.json").read_text())
    assert recorded["settings"] == CHECK_SETTINGS
    now = short_check(folder)
    assert [p["preference"] for p in now["points"]] == [p["preference"] for p in recorded["points"]]
    for old, new in zip(recorded["points"], now["points"]):
        assert new["satisfied"] == old["satisfied"], (old["preference"], old["costs"], new["costs"])
        np.testing.assert_allclose(new["costs"], old["costs"], atol=0.02)
        np.testing.assert_allclose(new["objectives"], old["objectives"], atol=0.02)


@pytest.mark.parametrize("task", SHIPPED)
def test_shipped_reproduce_command_restates_the_settings_that_differ_from_todays_defaults(task):
    """A default that moves after shipping must show up as a `--set` in REPRODUCE.md, or the command trains
    something else."""
    folder = shipped_policy_dir(task)
    config = json.loads((folder / "config.json").read_text())
    assert train_command(task, config) in (folder / "REPRODUCE.md").read_text()


@pytest.mark.parametrize("task", SHIPPED)
def test_shipped_policy_still_walks_as_its_tracking_evaluation_records(task):
    """Both ends of the slider, re-run on the forward commands: the achieved velocities of eval/tracking.json
    (deterministic: no randomisation, every robot starts from the same state, so any subset reproduces exactly)."""
    from legged_cmorl.evaluate.subjects import subject_from_run
    from legged_cmorl.evaluate.tracking import TrackingConfig, evaluate_tracking, forward_rows

    folder = shipped_policy_dir(task)
    recorded = json.loads((folder / "eval" / "tracking.json").read_text())
    ends = [recorded["points"][0], recorded["points"][-1]]
    subject = subject_from_run(folder)
    config = TrackingConfig(**{k: recorded["config"][k] for k in ("horizon_s", "settle_s", "robots", "seed")})
    now = evaluate_tracking(subject.policy, subject.make_env, np.array([p["preference"] for p in ends]), config)
    forward = forward_rows(recorded)
    for old, new in zip(ends, now["points"]):
        for i in forward:
            np.testing.assert_allclose(new["commands"][i]["achieved"], old["commands"][i]["achieved"], atol=1e-6)
            assert new["commands"][i]["fell"] == old["commands"][i]["fell"]
            np.testing.assert_allclose(new["commands"][i]["costs"], old["commands"][i]["costs"], atol=1e-6)
            np.testing.assert_allclose(new["commands"][i]["gait"]["stance_share"],
                                       old["commands"][i]["gait"]["stance_share"], atol=1e-9)
            for key in ("all_feet_down", "touchdown_hz", "step_hz", "clock_hz"):
                assert new["commands"][i]["gait"][key] == pytest.approx(old["commands"][i]["gait"][key], abs=1e-9)
