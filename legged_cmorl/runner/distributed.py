"""Data-parallel training under torchrun: the process group, the ranks' agreement, and the parameter check.

`legged-cmorl train` runs data-parallel when torchrun started it (its RANK / WORLD_SIZE variables are set); a plain
run never calls anything here and never initialises torch.distributed. Each rank steps `--num-envs` envs of its own
(rank r: global envs [r B, (r + 1) B), each with its own random stream from (seed, global index)), and
`algo.reduce.AllReduce` makes every rank compute the same update. Only rank 0 writes the run folder.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable
from datetime import timedelta
from typing import Any

import torch

from legged_cmorl.algo.reduce import AllReduce, Reducer

DEFAULT_TIMEOUT_S = 300.0


class DesyncError(RuntimeError):
    """The ranks' parameters differ: the run cannot go on (they must stay identical by construction)."""


def launched_by_torchrun() -> bool:
    """Whether torchrun (or another launcher setting its variables) started this process."""
    return "RANK" in os.environ and "WORLD_SIZE" in os.environ


def backend_for(device: str) -> str:
    """gloo for the CPU learner, nccl for CUDA."""
    return "nccl" if str(device).startswith("cuda") else "gloo"


def rank_device(device: str) -> str:
    """This rank's learner device: `cuda` becomes cuda:LOCAL_RANK (one GPU per rank, made current for nccl)."""
    if device == "cuda":
        device = f"cuda:{int(os.environ.get('LOCAL_RANK', '0'))}"
    if device.startswith("cuda") and torch.cuda.is_available():
        torch.cuda.set_device(torch.device(device))
    return device


def rank_env_factory(reducer: Reducer) -> Callable[[Any, int], Any]:
    """The session's env factory for this rank: its block of the global envs, each with its own stream."""
    from legged_cmorl.runner.session import make_task_env

    def factory(config: Any, seed: int) -> Any:
        return make_task_env(config, seed, env_index_offset=reducer.env_offset(config.run.num_envs))

    return factory


def init_process_group(device: str = "cpu", timeout_s: float = DEFAULT_TIMEOUT_S) -> AllReduce:
    """Join torchrun's process group; a collective that waits longer than `timeout_s` (a dead or stuck rank)
    raises instead of hanging."""
    import torch.distributed as dist

    if not dist.is_initialized():
        dist.init_process_group(backend_for(device), timeout=timedelta(seconds=float(timeout_s)))
    return AllReduce(device)


def collective_errors() -> tuple[type[BaseException], ...]:
    """What a failed collective raises (a peer that closed its connection, the process group's timeout)."""
    import torch.distributed as dist

    return (dist.DistError,)


def destroy_process_group() -> None:
    import torch.distributed as dist

    if dist.is_initialized():
        dist.destroy_process_group()


def any_rank(reducer: Reducer, flag: bool) -> bool:
    """True on every rank when `flag` is true on some rank (one process: `flag`)."""
    if not reducer.distributed:
        return flag
    total = reducer.sum_(torch.tensor([float(flag)], dtype=torch.float64, device=reducer.device))
    return bool(total.item() > 0)


def parameter_hash(trainer: Any) -> str:
    """SHA-256 of everything the ranks must agree on: the actor (normaliser included), the critic, the value scale
    and the multipliers."""
    digest = hashlib.sha256()
    tensors = list(trainer.actor.state_dict().values()) + list(trainer.critic.state_dict().values())
    scale = trainer.updater.value_scale
    tensors += [scale.mean, scale.std, trainer.updater.multipliers]
    for tensor in tensors:
        digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return digest.hexdigest()


def check_in_sync(reducer: Reducer, trainer: Any) -> None:
    """Raise `DesyncError` on every rank when the ranks' `parameter_hash` differ."""
    if reducer.distributed and not reducer.all_equal(parameter_hash(trainer)):
        raise DesyncError(f"data-parallel ranks hold different parameters at iteration {trainer.iteration} "
                          f"(world size {reducer.world_size}); stopping. Every rank must run the same code, config "
                          f"and torch build")


def gather_rank_states(reducer: AllReduce, trainer: Any) -> list[dict[str, Any]]:
    """Every rank's `Trainer.rank_state()`, in rank order (a collective: every rank calls it)."""
    import torch.distributed as dist

    states: list[Any] = [None] * reducer.world_size
    dist.all_gather_object(states, trainer.rank_state())
    return states
