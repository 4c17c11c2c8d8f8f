"""Lagrange multipliers of the PPO-Lagrangian baseline: projected dual ascent on the measured per-step costs.

    lambda_k <- max(0, lambda_k + lr * (c_mean_k - d_k))

c_mean_k is the mean per-step cost k over one iteration's rollout (all envs, all steps) and d_k the task's per-step
threshold. Both live on the per-step scale, so one learning rate fits every task: a cost exceeding its threshold by
0.1 per step raises its multiplier by 0.1 * lr per iteration. The projection keeps lambda_k >= 0 (a satisfied
constraint is never rewarded, only released).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch


def _vector(value: Sequence[float] | np.ndarray, count: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if arr.shape != (count,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected {count} finite numbers (one per constraint), got {arr.tolist()}")
    return arr


def checked_multipliers(value: Any, count: int) -> np.ndarray:
    """`value` (a tensor or numbers) as `count` float64 multipliers, ValueError unless all are finite and >= 0."""
    lam = np.asarray(
        value.detach().cpu() if isinstance(value, torch.Tensor) else value, dtype=np.float64
    ).reshape(-1)
    if lam.shape != (count,) or not np.all(np.isfinite(lam)) or np.any(lam < 0):
        raise ValueError(f"multipliers: expected {count} finite numbers >= 0 (one per constraint), got {lam.tolist()}")
    return lam


@dataclass
class LagrangeMultipliers:
    """Multipliers, their thresholds and their learning rate; `update` applies one projected ascent step."""

    thresholds: np.ndarray  # d [M], per step
    lr: float = 0.05
    initial: float = 0.0
    values: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        self.thresholds = np.asarray(self.thresholds, dtype=np.float64).reshape(-1)
        if not np.all(np.isfinite(self.thresholds)):
            raise ValueError(f"thresholds: expected finite numbers, got {self.thresholds.tolist()}")
        if not (np.isfinite(self.lr) and self.lr > 0):
            raise ValueError(f"multiplier_lr: expected a number > 0, got {self.lr!r}")
        if not (np.isfinite(self.initial) and self.initial >= 0):
            raise ValueError(f"multiplier_init: expected a number >= 0, got {self.initial!r}")
        m = self.thresholds.shape[0]
        if self.values is None:
            self.values = np.full(m, float(self.initial))
        else:
            self.values = _vector(self.values, m, "multipliers")
            if np.any(self.values < 0):
                raise ValueError(f"multipliers: expected numbers >= 0, got {self.values.tolist()}")

    def update(self, mean_costs: Sequence[float] | np.ndarray) -> np.ndarray:
        """One step from the iteration's mean per-step costs [M]; returns the new multipliers (a copy)."""
        c = _vector(mean_costs, self.thresholds.shape[0], "mean_costs")
        self.values = np.maximum(0.0, self.values + self.lr * (c - self.thresholds))
        return self.values.copy()
