"""`legged_cmorl.shipping`: a shipped folder is small, policy-only, complete, and replaced only whole."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "apps" / "explorer"))
from untrained import write_untrained_run  # noqa: E402

from legged_cmorl.checkpoint import CheckpointError, load_checkpoint  # noqa: E402
from legged_cmorl.evaluate.evaluation import evaluate, evaluate_tracking_grid, write_outputs, write_tracking  # noqa: E402
from legged_cmorl.evaluate.rollout import RolloutConfig  # noqa: E402
from legged_cmorl.evaluate.subjects import subject_from_run  # noqa: E402
from legged_cmorl.evaluate.tracking import TrackingConfig  # noqa: E402
from legged_cmorl.io import default_mode  # noqa: E402
from legged_cmorl.policy import load_policy  # noqa: E402
from legged_cmorl.shipping import CHECK_SETTINGS, ship, short_check  # noqa: E402


def _evaluated_run(tmp_path: Path) -> Path:
    run = write_untrained_run(tmp_path / "run", "quadruped", output_gain=20.0)
    payload = torch.load(run / "checkpoints" / "latest.pt", weights_only=False)
    payload["trainer_state"] = {"critics": torch.zeros(100_000)}  # what a training checkpoint carries besides
    torch.save(payload, run / "checkpoints" / "latest.pt")
    (run / "config.json").write_text(json.dumps({"run": {"task": "quadruped", "algo": "comoga", "iterations": 0,
                                                         "num_envs": 512, "seed": 0}}))
    report = evaluate(subject_from_run(run), grid=2, config=RolloutConfig(episodes=1, horizon_s=0.5))
    write_outputs(report, run / "eval")
    tracking = evaluate_tracking_grid(subject_from_run(run), grid=2, config=TrackingConfig(horizon_s=0.5, settle_s=0.2))
    write_tracking(tracking, run / "eval")
    return run


def test_ship_writes_a_small_policy_only_folder_that_loads_and_whose_check_reruns(tmp_path):
    run = _evaluated_run(tmp_path)
    folder = ship(run, tmp_path / "policies")
    assert folder == tmp_path / "policies" / "quadruped"
    names = sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file())
    assert names == ["REPRODUCE.md", "check.json", "checkpoints/latest.pt", "config.json", "eval/constraints.png",
                     "eval/front.json", "eval/front.png", "eval/tracking.json", "eval/tracking.png"]
    shipped = load_checkpoint(folder)
    assert "trainer_state" not in shipped
    shipped, trained = folder / "checkpoints" / "latest.pt", run / "checkpoints" / "latest.pt"
    assert shipped.stat().st_size < 0.5 * trained.stat().st_size
    original, copy = load_policy(run), load_policy(folder)
    for key, value in original.actor.state_dict().items():
        assert torch.equal(value, copy.actor.state_dict()[key])
    check = json.loads((folder / "check.json").read_text())
    assert check["settings"] == CHECK_SETTINGS
    assert len(check["points"]) == CHECK_SETTINGS["grid"]
    assert short_check(folder) == check  # deterministic: the test suite's re-run reproduces it
    assert "legged-cmorl train --task quadruped" in (folder / "REPRODUCE.md").read_text()
    # The folder and its files have the umask's modes, not mkdtemp's 0700 / mkstemp's 0600.
    assert folder.stat().st_mode & 0o777 == default_mode(folder=True)
    assert {p.stat().st_mode & 0o777 for p in folder.rglob("*") if p.is_file()} == {default_mode()}


def test_a_failed_ship_leaves_the_shipped_folder_as_it_was(tmp_path):
    run = _evaluated_run(tmp_path)
    folder = ship(run, tmp_path / "policies")
    before = {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()}
    (run / "eval" / "front.png").unlink()
    with pytest.raises(CheckpointError, match="front.png"):
        ship(run, tmp_path / "policies")
    assert {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()} == before
    assert sorted(p.name for p in (tmp_path / "policies").iterdir()) == ["quadruped"]  # no staging left behind


def test_the_randomised_tracking_evaluation_ships_where_the_run_has_it_and_only_whole(tmp_path):
    run = _evaluated_run(tmp_path)
    config = TrackingConfig(horizon_s=0.5, settle_s=0.2, robots=2, randomize=True)
    doc = evaluate_tracking_grid(subject_from_run(run), grid=2, config=config)
    write_tracking(doc, run / "eval", "tracking_randomized")
    folder = ship(run, tmp_path / "policies")
    shipped = json.loads((folder / "eval" / "tracking_randomized.json").read_text())
    assert shipped["config"]["randomize"] is True
    assert shipped["points"] == doc["points"]
    # Its subject names the shipped folder, as tracking.json's does.
    assert shipped["subject"] == json.loads((folder / "eval" / "tracking.json").read_text())["subject"]
    assert shipped["subject"]["source"] == f"{folder.as_posix()}/checkpoints/latest.pt"
    assert (folder / "eval" / "tracking_randomized.png").read_bytes() == (run / "eval" /
                                                                          "tracking_randomized.png").read_bytes()
    assert "legged-cmorl eval runs/ship-quadruped --randomize" in (folder / "REPRODUCE.md").read_text()
    (run / "eval" / "tracking_randomized.png").unlink()
    before = {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()}
    with pytest.raises(CheckpointError, match=r"tracking_randomized.png.*--randomize"):
        ship(run, tmp_path / "policies")
    assert {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()} == before


def test_the_reproduce_command_restates_every_setting_that_differs_from_the_defaults():
    """Parsing the `--set` items back onto today's defaults gives the run's config exactly (flags aside)."""
    from legged_cmorl.runner.config import TrainConfig, apply_overrides, changed_settings

    config = TrainConfig()
    apply_overrides(config, ["comoga.cost_margin=0.35", "comoga.warmup_preferences=[[0.5,0.5]]",
                             "comoga.preference_sampling=dirichlet", "network.actor_hidden=[64,64]",
                             "run.env_overrides.randomize=false", "run.seed=3"])
    recorded = config.to_dict()
    items = changed_settings(recorded)
    assert len(items) == 5 and not any(item.startswith("run.seed") for item in items)  # the seed is a flag
    rebuilt = apply_overrides(TrainConfig(), items)
    rebuilt.run.seed = 3
    assert rebuilt.to_dict() == recorded
    assert changed_settings(TrainConfig().to_dict()) == []
