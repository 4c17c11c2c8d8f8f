"""The checks shared by the adapters that turn the vector reward and costs into scalars (rsl_rl, Safety-Gymnasium)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def check_preference(preference: Sequence[float] | None, num_objectives: int) -> np.ndarray:
    """float32 [N] weights on the simplex; None gives the uniform preference. ValueError naming the problem."""
    n = num_objectives
    w = np.full(n, 1.0 / n) if preference is None else np.asarray(preference, dtype=np.float64)
    if w.shape != (n,) or not np.all(np.isfinite(w)) or np.any(w < 0) or abs(w.sum() - 1) > 1e-4:
        raise ValueError(f"preference: expected {n} non-negative weights summing to 1, got {np.ravel(w).tolist()}")
    return w.astype(np.float32)


def check_cost_weights(cost_weights: Sequence[float] | None, num_constraints: int) -> np.ndarray:
    """float32 [M] non-negative weights of the constraint costs; None gives ones. ValueError naming the problem."""
    m = num_constraints
    lam = np.ones(m) if cost_weights is None else np.asarray(cost_weights, dtype=np.float64)
    if lam.shape != (m,) or not np.all(np.isfinite(lam)) or np.any(lam < 0):
        raise ValueError(f"cost_weights: expected {m} non-negative numbers, got {np.ravel(lam).tolist()}")
    return lam.astype(np.float32)
