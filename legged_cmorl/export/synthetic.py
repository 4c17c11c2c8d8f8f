"""A checkpoint from a freshly initialised actor: lets export be tested and benchmarked without training.

A fresh `UniversalActor` is a poor test subject on its own: its normaliser is the identity and its last layer is
scaled by 0.01, so a bug that drops the normaliser or the preference input would change the output by less than the
1e-5 tolerance. `random_actor` therefore gives the normaliser a non-trivial mean/std and restores a full-size last
layer, so every part of the function visibly matters.
"""

from __future__ import annotations

from typing import Any

import torch

from legged_cmorl.algo.modules import NetworkConfig, UniversalActor, build_actor
from legged_cmorl.checkpoint import make_payload


def random_actor(obs_dim: int, num_objectives: int, action_dim: int, config: NetworkConfig | None = None,
                 seed: int = 0) -> UniversalActor:
    """A deterministic (seeded) actor whose normaliser and every layer affect the output at O(1) scale."""
    generator_state = torch.random.get_rng_state()
    torch.manual_seed(seed)
    try:
        actor = build_actor(obs_dim, num_objectives, action_dim, config or NetworkConfig())
        with torch.no_grad():
            norm = actor.normalizer
            norm._mean.copy_(torch.randn_like(norm._mean) * 2.0)
            norm._var.copy_(torch.rand_like(norm._var) * 4.0 + 0.05)
            norm._std.copy_(norm._var.sqrt())
            norm.count.fill_(12345)
            last = actor.mean_net[-1]
            last.weight.mul_(100.0)  # undo the 0.01 start-up scaling
            last.bias.uniform_(-0.3, 0.3)
    finally:
        torch.random.set_rng_state(generator_state)
    return actor.eval()


def checkpoint_payload(actor: UniversalActor, task: str, objective_names: list[str], constraint_names: list[str],
                       task_overrides: dict[str, Any] | None = None, run_id: str = "synthetic",
                       iteration: int = 0, config: NetworkConfig | None = None) -> dict[str, Any]:
    """A policy-only checkpoint dict in the `legged_cmorl.checkpoint` format, for `save_checkpoint`."""
    if len(objective_names) != actor.num_objectives:
        raise ValueError(f"objective_names: expected {actor.num_objectives} names, got {len(objective_names)}")
    return make_payload(run_id=run_id, iteration=iteration, algo="comoga", task=task,
                        task_overrides=dict(task_overrides or {}), obs_dim=actor.obs_dim, action_dim=actor.action_dim,
                        objective_names=list(objective_names), constraint_names=list(constraint_names),
                        network=(config or NetworkConfig()).to_dict(), actor=actor.state_dict())
