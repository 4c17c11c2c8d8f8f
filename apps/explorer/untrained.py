"""A checkpoint of a freshly initialised `UniversalActor` for a task: what the explorer's tests and benchmark load
before (or without) a trained run. It is a real checkpoint in the shared format, so the explorer goes through the
same `load_policy` path as for a trained run; the robot just does not walk well."""

from __future__ import annotations

import os
from pathlib import Path

import torch

from legged_cmorl.algo.modules import NetworkConfig, build_actor
from legged_cmorl.checkpoint import env_record, make_payload, save_checkpoint


def write_untrained_run(run_dir: str | os.PathLike, task: str = "quadruped", seed: int = 0,
                        output_gain: float = 1.0, **task_overrides) -> Path:
    """Create RUN_DIR/checkpoints/latest.pt for `task`. `output_gain` scales the last layer (the stock init makes
    it 0.01x, i.e. the policy barely depends on w; tests that need a visible preference effect raise it)."""
    from legged_cmorl.envs import make

    env = make(task, num_envs=1, seed=seed, **task_overrides)
    torch.manual_seed(seed)
    config = NetworkConfig()
    actor = build_actor(env.obs_dim, env.num_objectives, env.action_dim, config)
    with torch.no_grad():
        actor.mean_net[-1].weight.mul_(output_gain)
    run_dir = Path(run_dir)
    payload = make_payload(run_id=run_dir.name, iteration=0, algo="untrained", **env_record(env),
                           network=config.to_dict(), actor=actor.state_dict())
    save_checkpoint(run_dir / "checkpoints" / "latest.pt", payload)
    env.close()
    return run_dir
