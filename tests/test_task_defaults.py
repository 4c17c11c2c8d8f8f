"""A task's own training defaults (`runner.task_defaults`): every way of starting a run trains the task's recipe,
and a flag or `--set` still wins over it."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from legged_cmorl.bench.learn import (
    default_iterations,
    expected_changes,
    markdown_table,
    method_settings,
    reusable_run,
    summarise,
)
from legged_cmorl.checkpoint import make_payload, save_checkpoint
from legged_cmorl.cli.tasks import describe
from legged_cmorl.envs import TASKS
from legged_cmorl.runner.cli import add_arguments, build_config
from legged_cmorl.runner.config import ConfigError, PpoLagConfig, TrainConfig, changed_settings
from legged_cmorl.runner.ppo_lag import ppo_lag_config
from legged_cmorl.runner.task_defaults import task_default_items, task_defaults


def _train_args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    return parser.parse_args(list(argv))


def test_every_default_names_a_task_and_a_setting_some_method_has() -> None:
    # a misspelt key would otherwise be skipped silently (an item a method lacks does not apply to it)
    for task, spec in TASKS.items():
        values = spec.training
        assert task_defaults(task) == values
        taken = {item.split("=", 1)[0].rsplit(".", 1)[-1] for config in (TrainConfig(), PpoLagConfig())
                 for item in task_default_items(config, task)}
        assert taken == {key.rsplit(".", 1)[-1] for key in values}, f"{task}: a setting of no method"
        assert describe(task)["training_defaults"] == values  # `legged-cmorl tasks` shows the recipe


def test_each_task_trains_its_recipe() -> None:
    biped = build_config(_train_args("--task", "biped"))
    assert (biped.run.iterations, biped.comoga.warmup_iterations, biped.comoga.cost_margin) == (500, 300, 0.5)
    quadruped, plain = build_config(_train_args()), TrainConfig()
    recipe = (quadruped.run.iterations, quadruped.comoga.mirror_augmentation,
              quadruped.comoga.hold_unweighted_objectives)
    assert recipe == (700, True, False)  # its recipe
    assert build_config(_train_args("--task", "quadruped", "--algo", "ls")).comoga == quadruped.comoga
    quadruped.run.iterations = plain.run.iterations
    quadruped.comoga.mirror_augmentation = plain.comoga.mirror_augmentation
    quadruped.comoga.hold_unweighted_objectives = plain.comoga.hold_unweighted_objectives
    assert quadruped.to_dict() == plain.to_dict()
    # the task named through --set gets its defaults as well as through --task
    assert build_config(_train_args("--set", "run.task=biped")).comoga.warmup_iterations == 300


def test_flags_and_set_items_win_over_the_task_defaults() -> None:
    config = build_config(_train_args("--task", "biped", "--iterations", "7", "--set", "comoga.cost_margin=0.1",
                                      "--set", "warmup_iterations=20"))
    assert (config.run.iterations, config.comoga.cost_margin, config.comoga.warmup_iterations) == (7, 0.1, 20)
    with pytest.raises(ConfigError, match="comoga.cost_margin"):
        build_config(_train_args("--task", "biped", "--set", "comoga.cost_margin=2"))  # still validated


def test_ppo_lag_takes_the_defaults_it_has_a_field_for() -> None:
    config = ppo_lag_config("biped")
    assert (config.run.iterations, config.ppo_lag.cost_margin) == (500, 0.5)  # no warm-up field: not applied
    assert task_default_items(PpoLagConfig(), "biped") == ["run.iterations=500", "ppo_lag.cost_margin=0.5"]
    assert ppo_lag_config("biped", iterations=3, overrides=["cost_margin=0.3"]).ppo_lag.cost_margin == 0.3
    quadruped = ppo_lag_config("quadruped")
    assert (quadruped.run.iterations, quadruped.ppo_lag.mirror_augmentation) == (700, True)
    quadruped.run.iterations = PpoLagConfig().run.iterations
    quadruped.ppo_lag.mirror_augmentation = False
    assert quadruped.to_dict() == PpoLagConfig().to_dict()
    assert task_default_items(TrainConfig(), "no-such-task") == []  # the env reports an unknown task


def test_bench_learn_trains_and_reuses_the_task_recipe(tmp_path: Path) -> None:
    assert (default_iterations("quadruped"), default_iterations("biped")) == (700, 500)
    assert expected_changes("ls", [], "biped") == {"comoga.cost_margin=0.5", "comoga.warmup_iterations=300"}
    assert expected_changes("ppo-lag", [], "biped") == {"ppo_lag.cost_margin=0.5"}
    assert expected_changes("ppo-lag", [], "quadruped") == {"ppo_lag.mirror_augmentation=true"}
    assert expected_changes("ls", [], "quadruped") == {"comoga.mirror_augmentation=true",
                                                        "comoga.hold_unweighted_objectives=false"}
    # a --set on top of the recipe, and one restating it, validate against the task's configs
    assert method_settings(["ls", "ppo-lag"], ["cost_margin=0.3"], "biped") == {"ls": ["cost_margin=0.3"],
                                                                             "ppo-lag": ["cost_margin=0.3"]}
    assert expected_changes("ls", ["comoga.warmup_iterations=300"], "biped") == expected_changes("ls", [], "biped")

    # a run trained by `legged-cmorl train --task biped --algo ls` (here: its record) is the benchmark's own
    config = build_config(_train_args("--task", "biped", "--algo", "ls", "--iterations", "2", "--num-envs", "8",
                                      "--set", "run.steps_per_env=4")).to_dict()
    run_dir = tmp_path / "ls-seed0"
    run_dir.mkdir()
    (run_dir / "config.json").write_text(json.dumps(config))
    (run_dir / "metrics.jsonl").write_text("".join(json.dumps({"iteration": i}) + "\n" for i in (1, 2)))
    save_checkpoint(run_dir / "checkpoints" / "latest.pt", make_payload(  # the record of its last iteration
        run_id=run_dir.name, iteration=2, algo="ls", task="biped", task_overrides={}, obs_dim=1, action_dim=1,
        objective_names=["a"], constraint_names=["b"], network={}, actor={}))
    assert set(changed_settings(config)) - {"run.steps_per_env=4"} == expected_changes("ls", [], "biped")
    assert reusable_run("ls", "biped", 2, 8, 4, 0, run_dir) is not None
    # a biped run at the dataclass defaults (trained before the recipe existed) is not
    config["comoga"]["warmup_iterations"] = TrainConfig().comoga.warmup_iterations
    (run_dir / "config.json").write_text(json.dumps(config))
    assert reusable_run("ls", "biped", 2, 8, 4, 0, run_dir) is None


def test_bench_learn_table_names_the_task_defaults() -> None:
    doc = {"task": "biped", "iterations": 500, "num_envs": 512, "steps_per_env": 24, "budget_env_steps": 6144000,
           "env_steps_per_run": 6144000, "seeds": [0], "algos": ["ls"], "eval": {"grid": 11, "episodes": 4,
           "horizon_s": 10.0}, "methods": {"ls": {**summarise([]), "runs": []}}, "settings": {"ls": []},
           "task_defaults": task_defaults("biped")}
    assert ("Settings: every method at its defaults and the biped's own (iterations=500, warmup_iterations=300, "
            "cost_margin=0.5).") in markdown_table(doc)
