"""The learner's torch device (`train --device`): refused clearly where torch cannot use it, and (on a machine with
CUDA) the same training as on the CPU to float tolerance."""

from __future__ import annotations

import pytest
import torch
from analytic_env import AnalyticEnv

from legged_cmorl.runner.config import TrainConfig, apply_overrides
from legged_cmorl.runner.trainer import Trainer, learner_device


def _config() -> TrainConfig:
    config = TrainConfig()
    apply_overrides(config, ["run.task=analytic", "run.num_envs=16", "run.steps_per_env=5", "comoga.num_groups=2",
                             "comoga.warmup_iterations=0", "network.actor_hidden=[16]", "network.critic_hidden=[16]"])
    return config


def _train(device: str, iterations: int = 2) -> Trainer:
    config = _config()
    trainer = Trainer(config, AnalyticEnv(config.run.num_envs, seed=0), device=device)
    for _ in range(iterations):
        trainer.train_iteration()
    return trainer


def test_explicit_cpu_is_the_default_run():
    default, cpu = _train("cpu"), Trainer(_config(), AnalyticEnv(16, seed=0))
    for _ in range(2):
        cpu.train_iteration()
    for key, value in default.actor.state_dict().items():
        assert torch.equal(value, cpu.actor.state_dict()[key]), key


@pytest.mark.parametrize("name", ["tpu", "cuda:x", "cuda:99"])
def test_unusable_devices_are_refused(name):
    with pytest.raises(ValueError, match="--device"):
        learner_device(name)


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA")
def test_cuda_without_a_gpu_is_refused_before_training():
    with pytest.raises(ValueError, match="no CUDA device"):
        Trainer(_config(), AnalyticEnv(16, seed=0), device="cuda")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_cuda_learner_follows_the_cpu_one():
    cpu, gpu = _train("cpu"), _train("cuda")
    assert gpu.actor.log_std.device.type == "cuda"
    for key, value in cpu.actor.state_dict().items():
        torch.testing.assert_close(gpu.actor.state_dict()[key].cpu().double(), value.double(), atol=1e-4, rtol=1e-3)
