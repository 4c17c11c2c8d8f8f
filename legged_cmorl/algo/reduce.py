"""The statistics the CoMOGA update takes over its samples, in one process or summed over data-parallel ranks.

The update (`algo.comoga_update`) computes every batch statistic through a reducer: means and variances of
advantages and returns, policy gradients, Fisher-vector products, minibatch gradients, KL checks. `Reducer` (one
process) is the torch operation itself, so a single-process run computes exactly what it always did.
`AllReduce` (torch.distributed, one rank per process) sums each statistic's parts over the ranks, so every rank
holds the same numbers, solves the same QP and takes the same step; torch.distributed is imported only there.
Rank r holds the global envs [r B, (r + 1) B), B envs per rank (`env_offset`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import torch
from torch import nn

from legged_cmorl.algo.fisher import make_fisher_vp


class Reducer:
    """One process: every statistic is local, computed by the torch operation itself."""

    rank = 0
    world_size = 1
    distributed = False
    device = torch.device("cpu")  # where the collectives' own tensors live (nccl: the rank's CUDA device)

    def env_offset(self, local_envs: int) -> int:
        """Global index of this process's env 0 (B envs per rank)."""
        return self.rank * local_envs

    def mean(self, x: torch.Tensor) -> torch.Tensor:
        """Mean over dim 0 of the samples of every rank."""
        return x.mean(0)

    def var(self, x: torch.Tensor) -> torch.Tensor:
        """Unbiased variance over dim 0 of the samples of every rank."""
        return x.var(0)

    def std(self, x: torch.Tensor) -> torch.Tensor:
        return x.std(0)

    def batch_mean(self, x: torch.Tensor, count: int) -> torch.Tensor:
        """Mean over dim 0 of a minibatch of `count` samples in all, this rank's share of them in `x`; the result is
        this rank's part of the mean (its gradient is summed by `sum_grads`)."""
        return x.mean(0)

    def sum_(self, x: torch.Tensor) -> torch.Tensor:
        """The sum of `x` over the ranks, in place."""
        return x

    def sum_grads(self, params: Sequence[nn.Parameter], loss: torch.Tensor) -> float:
        """Sum the parameters' gradients over the ranks, in place; returns the summed loss."""
        return float(loss.detach())

    def fisher_vp(self, actor: nn.Module, obs: torch.Tensor, count: int,
                  preference: torch.Tensor) -> Callable[[torch.Tensor], torch.Tensor]:
        """The Fisher-vector product on `count` states in all, this rank's share of them in `obs` (raw)."""
        return make_fisher_vp(actor, obs, preference)

    def all_equal(self, value: Any) -> bool:
        """Whether every rank holds the same `value` (a string: a parameter hash)."""
        return True


class AllReduce(Reducer):
    """torch.distributed ranks of one process group: statistics are sums of the ranks' parts (in float64)."""

    distributed = True

    def __init__(self, device: torch.device | str = "cpu") -> None:
        import torch.distributed as dist

        self.device = torch.device(device)

        if not dist.is_initialized():
            raise RuntimeError("AllReduce: torch.distributed is not initialised (run under torchrun)")
        self._dist = dist
        self.rank = dist.get_rank()
        self.world_size = dist.get_world_size()

    def sum_(self, x: torch.Tensor) -> torch.Tensor:
        self._dist.all_reduce(x)
        return x

    def _sums(self, x: torch.Tensor) -> tuple[torch.Tensor, float]:
        flat = x.reshape(x.shape[0], math.prod(x.shape[1:])).to(torch.float64)
        packed = torch.cat([flat.sum(0), torch.tensor([float(x.shape[0])], dtype=torch.float64, device=x.device)])
        self.sum_(packed)
        return packed[:-1].reshape(x.shape[1:]), float(packed[-1])

    def mean(self, x: torch.Tensor) -> torch.Tensor:
        total, count = self._sums(x)
        return (total / count).to(x.dtype)

    def var(self, x: torch.Tensor) -> torch.Tensor:
        total, count = self._sums(x)
        mean = total / count
        dev = (x.to(torch.float64) - mean).square().sum(0)
        self.sum_(dev)
        return (dev / (count - 1)).to(x.dtype)

    def std(self, x: torch.Tensor) -> torch.Tensor:
        return self.var(x).sqrt()

    def batch_mean(self, x: torch.Tensor, count: int) -> torch.Tensor:
        return x.sum(0) / count

    def sum_grads(self, params: Sequence[nn.Parameter], loss: torch.Tensor) -> float:
        grads = [torch.zeros_like(p) if p.grad is None else p.grad for p in params]
        flat = torch.cat([g.reshape(-1) for g in grads] + [loss.detach().reshape(1).to(grads[0].dtype)])
        self.sum_(flat)
        start = 0
        for p in params:
            p.grad = flat[start:start + p.numel()].view_as(p).clone()
            start += p.numel()
        return float(flat[-1])

    def fisher_vp(self, actor: nn.Module, obs: torch.Tensor, count: int,
                  preference: torch.Tensor) -> Callable[[torch.Tensor], torch.Tensor]:
        return SummedFisher(actor, obs, count, preference, self)

    def all_equal(self, value: Any) -> bool:
        values: list[Any] = [None] * self.world_size
        self._dist.all_gather_object(values, value)
        return all(v == values[0] for v in values)


class SummedFisher:
    """H v of the global subsample: the ranks' mean-parameter parts, weighted by their share of the states, summed;
    the log-std block (2 v, data-independent) added once."""

    batched = True

    def __init__(self, actor: nn.Module, obs: torch.Tensor, count: int, preference: torch.Tensor,
                 reducer: AllReduce) -> None:
        named = [(n, p) for n, p in actor.named_parameters() if p.requires_grad]
        self.num_params = sum(p.numel() for _, p in named)
        start = 0
        for name, p in named:
            if name == "log_std":
                self._log_std = slice(start, start + p.numel())
            start += p.numel()
        self._local = make_fisher_vp(actor, obs, preference) if obs.shape[0] else None
        self._share = obs.shape[0] / count
        self._reducer = reducer

    def __call__(self, v: torch.Tensor) -> torch.Tensor:
        block = v.unsqueeze(0) if v.dim() == 1 else v
        constant = torch.zeros_like(block)
        constant[:, self._log_std] = 2.0 * block[:, self._log_std]
        part = torch.zeros_like(block) if self._local is None else (self._local(block) - constant) * self._share
        out = self._reducer.sum_(part.contiguous()) + constant
        return out[0] if v.dim() == 1 else out
