"""Preference grids over the simplex: the w's a universal policy is evaluated at.

A regular lattice rather than random samples, so two runs (or two methods) are scored on exactly the same
preferences and their fronts, hypervolumes and plots can be compared point by point.
"""

from __future__ import annotations

from math import comb

import numpy as np


def grid_size(num_objectives: int, k: int) -> int:
    """Number of points of `preference_grid(num_objectives, k)`: C(k - 1 + N - 1, N - 1)."""
    return comb(k - 1 + num_objectives - 1, num_objectives - 1)


def preference_grid(num_objectives: int, k: int) -> np.ndarray:
    """The simplex lattice with `k` points per edge, as float64 [P, N], each row >= 0 summing to 1.

    N = 2 gives k evenly spaced w = (a, 1 - a), a = 1, (k-2)/(k-1), ..., 0 (objective 0's corner first);
    N = 3 gives the k (k + 1) / 2 points of the triangle lattice with spacing 1 / (k - 1) (Das-Dennis).
    Every corner (one-hot w) is included, so the single-objective extremes are always evaluated.
    """
    if not isinstance(num_objectives, (int, np.integer)) or num_objectives < 1:
        raise ValueError(f"num_objectives: expected an integer >= 1, got {num_objectives!r}")
    if not isinstance(k, (int, np.integer)) or k < 2:
        raise ValueError(f"grid: expected an integer >= 2 (points per simplex edge), got {k!r}")
    if num_objectives == 1:
        return np.ones((1, 1))
    divisions = k - 1
    rows: list[list[int]] = []

    def fill(prefix: list[int], remaining: int, slots: int) -> None:
        # Compositions of `remaining` into `slots` non-negative parts, largest first part first.
        if slots == 1:
            rows.append(prefix + [remaining])
            return
        for first in range(remaining, -1, -1):
            fill(prefix + [first], remaining - first, slots - 1)

    fill([], divisions, num_objectives)
    grid = np.asarray(rows, dtype=np.float64) / divisions
    assert grid.shape == (grid_size(num_objectives, k), num_objectives)
    return grid
