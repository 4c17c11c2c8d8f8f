"""A data-parallel training run for tests/test_distributed.py: every rank trains and saves what it ended with.

    torchrun --standalone --nproc-per-node K tests/dist_worker.py OUT NUM_ENVS ITERATIONS
    python tests/dist_worker.py OUT NUM_ENVS ITERATIONS        # the single-process reference (Reducer)

Each process writes OUT/rank<r>.pt: actor and critic parameters, every iteration's metrics, and the QP multipliers
of every group's step.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import torch

from legged_cmorl.algo import comoga
from legged_cmorl.algo.reduce import Reducer
from legged_cmorl.runner.config import make_config
from legged_cmorl.runner.session import make_task_env
from legged_cmorl.runner.trainer import Trainer

SETTINGS = ["run.task=quadruped", "run.seed=3", "run.steps_per_env=8", "comoga.warmup_iterations=1",
            "comoga.num_groups=3", "comoga.critic_minibatches=3", "comoga.distill_minibatches=3",
            "comoga.distill_epochs=2", "comoga.critic_epochs=2", "network.actor_hidden=[32,32]",
            "network.critic_hidden=[32,32]"]


def config(num_envs: int, iterations: int) -> Any:
    return make_config(SETTINGS + [f"run.num_envs={num_envs}", f"run.iterations={iterations}"])


def main(out: Path, num_envs: int, iterations: int) -> None:
    from legged_cmorl.runner.distributed import init_process_group, launched_by_torchrun

    reducer = init_process_group("cpu", 60) if launched_by_torchrun() else Reducer()
    multipliers: list[list[float]] = []

    def recording_aggregate(*args: Any, **kwargs: Any) -> Any:
        res = comoga.aggregate(*args, **kwargs)
        multipliers.append(list(res.objective_multipliers) + list(res.cost_multipliers))
        return res

    cfg = config(num_envs, iterations)
    env = make_task_env(cfg, cfg.run.seed, env_index_offset=reducer.env_offset(num_envs))
    trainer = Trainer(cfg, env, recording_aggregate, reducer)
    metrics = [trainer.train_iteration() for _ in range(iterations)]
    torch.save({"actor": trainer.actor.state_dict(), "critic": trainer.critic.state_dict(), "metrics": metrics,
                "multipliers": torch.tensor(multipliers, dtype=torch.float64)}, out / f"rank{reducer.rank}.pt")


if __name__ == "__main__":
    main(Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]))
