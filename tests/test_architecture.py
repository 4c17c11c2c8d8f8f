"""The code's shape: the layer contracts hold, and an algorithm is one registered module."""

from __future__ import annotations

import functools
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from analytic_env import AnalyticEnv

from legged_cmorl.algo import registry
from legged_cmorl.algo.comoga import aggregate
from legged_cmorl.algo.registry import Algorithm, algorithm_names, get_algorithm
from legged_cmorl.runner.config import ConfigError, PpoLagConfig, TrainConfig, apply_overrides, make_config
from legged_cmorl.runner.trainer import Trainer

ROOT = Path(__file__).resolve().parents[1]


def test_import_contracts_hold():
    """pyproject.toml's import-linter contracts: layers import only downward, evaluate and export are independent,
    the package never imports the apps."""
    lint = shutil.which("lint-imports", path=str(Path(sys.executable).parent))
    assert lint is not None, "import-linter is a dev dependency (make install)"
    proc = subprocess.run([lint, "--no-cache"], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]
    assert "0 broken" in proc.stdout


def test_ruff_finds_nothing():
    """pyproject.toml's ruff rules hold for every Python file of the repository."""
    ruff = shutil.which("ruff", path=str(Path(sys.executable).parent))
    assert ruff is not None, "ruff is a dev dependency (make install)"
    proc = subprocess.run([ruff, "check", "--no-cache", "--output-format", "concise", "."], cwd=ROOT,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]


def test_every_algorithm_is_registered_once_with_its_trainer():
    names = algorithm_names()
    assert names[0] == "comoga" and set(names) >= {"comoga", "ls", "lag", "cagrad-lag", "ppo-lag"}
    assert "ppo-lag" in algorithm_names("rsl_rl") and "comoga" in algorithm_names("universal")
    for name in names:
        config = make_config([f"run.algo={name}"])
        assert config.run.algo == name
        assert isinstance(config, PpoLagConfig if get_algorithm(name).trainer == "rsl_rl" else TrainConfig)
    with pytest.raises(ConfigError, match="unknown algorithm 'nope'; expected one of comoga"):
        make_config(["run.algo=nope"])
    from legged_cmorl.runner.cli import algorithms_help

    assert all(f"{name}: {get_algorithm(name).summary}" in algorithms_help() for name in names)  # --algo's help
    with pytest.raises(ValueError, match="step_rule"):
        Algorithm("broken", "a universal algorithm without a step rule", trainer="universal")


def test_a_new_step_rule_trains_with_nothing_but_its_registration(monkeypatch):
    """What adding an algorithm takes: an `Algorithm` with a step rule. The config accepts it by name and the
    trainer runs it, with no other change; here the rule is CoMOGA's own step with the region halved, so one
    iteration must move the policy by a smaller KL than CoMOGA's."""
    def rule(settings, multipliers):
        return functools.partial(lambda *a, max_kl, **k: aggregate(*a, max_kl=max_kl / 2, **k),
                                 extend_to_boundary=settings.extend_to_boundary)

    registry._load()
    monkeypatch.setitem(registry._REGISTRY, "half-region", Algorithm("half-region", "CoMOGA at half the region",
                                                                      trainer="universal", step_rule=rule))
    kls = {}
    for name in ("comoga", "half-region"):
        config = apply_overrides(TrainConfig(), [
            f"run.algo={name}", "run.task=analytic", "run.num_envs=32", "run.steps_per_env=6",
            "comoga.num_groups=2", "comoga.warmup_iterations=0", "comoga.kl_backtrack_steps=0",
            "network.actor_hidden=[16]", "network.critic_hidden=[16]"])
        torch.manual_seed(0)
        trainer = Trainer(config, AnalyticEnv(32, seed=0))
        kls[name] = trainer.train_iteration()["step/kl_actual"]
    assert 0 < kls["half-region"] < kls["comoga"]
