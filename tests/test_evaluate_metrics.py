"""Front metrics against independent references: brute-force hypervolumes, hand-made fronts, sparsity by hand."""

from __future__ import annotations

import itertools
from math import comb

import numpy as np
import pytest

from legged_cmorl.evaluate.grid import grid_size, preference_grid
from legged_cmorl.evaluate.metrics import (
    cp_front_mask,
    dominates,
    expected_utility,
    feasible_mask,
    hypervolume,
    non_dominated_mask,
    normalize,
    own_utility,
    sparsity,
)


# ---------------------------------------------------------------- grid
@pytest.mark.parametrize("n,k", [(2, 2), (2, 11), (3, 2), (3, 6), (4, 5)])
def test_grid_lies_on_simplex_with_lattice_count(n: int, k: int) -> None:
    grid = preference_grid(n, k)
    assert grid.shape == (comb(k + n - 2, n - 1), n) == (grid_size(n, k), n)
    assert np.all(grid >= 0.0)
    np.testing.assert_allclose(grid.sum(axis=1), 1.0, atol=1e-12)
    # Lattice: every coordinate a multiple of 1/(k-1), no duplicates, and all corners present.
    np.testing.assert_allclose(grid * (k - 1), np.round(grid * (k - 1)), atol=1e-9)
    assert len({tuple(np.round(row * (k - 1)).astype(int)) for row in grid}) == len(grid)
    for corner in np.eye(n):
        assert np.any(np.all(np.isclose(grid, corner), axis=1))


def test_grid_two_objectives_is_evenly_spaced() -> None:
    grid = preference_grid(2, 5)
    np.testing.assert_allclose(grid[:, 0], [1.0, 0.75, 0.5, 0.25, 0.0])
    np.testing.assert_allclose(grid[:, 1], 1.0 - grid[:, 0])


def test_grid_three_objectives_matches_brute_force_enumeration() -> None:
    k = 5
    expected = {(i, j, k - 1 - i - j) for i in range(k) for j in range(k) if i + j <= k - 1}
    got = {tuple(np.round(row * (k - 1)).astype(int)) for row in preference_grid(3, k)}
    assert got == expected and len(expected) == k * (k + 1) // 2


@pytest.mark.parametrize("bad", [1, 0, -3, 2.5])
def test_grid_rejects_bad_size(bad) -> None:
    with pytest.raises(ValueError, match="grid"):
        preference_grid(2, bad)


# ---------------------------------------------------------------- dominance / front
def test_dominance_on_hand_made_points() -> None:
    assert dominates([2, 2], [1, 2]) and not dominates([1, 2], [2, 2])
    assert not dominates([1, 1], [1, 1])  # equal points do not dominate each other
    assert not dominates([3, 0], [0, 3])  # a trade-off
    points = np.array([[1, 5], [2, 4], [2, 3], [4, 1], [3, 1], [0, 0], [4, 1]], dtype=float)
    #                  front   front  dom by 1 front  dom by 3  dom    duplicate of 3: kept
    np.testing.assert_array_equal(non_dominated_mask(points), [1, 1, 0, 1, 0, 0, 1])


def test_cp_front_ignores_infeasible_dominators() -> None:
    objectives = np.array([[10.0, 10.0], [1.0, 2.0], [2.0, 1.0], [0.5, 0.5], [1.5, 1.5]])
    costs = np.array([[0.5, 0.0], [0.1, 0.0], [0.2, 0.0], [0.0, 0.0], [0.3, 0.01]])
    thresholds = np.array([0.2, 0.01])
    # Point 0 dominates all but breaks constraint 0; point 4 breaks it too (0.3 > 0.2); point 2 sits on the bound.
    np.testing.assert_array_equal(feasible_mask(costs, thresholds), [0, 1, 1, 1, 0])
    np.testing.assert_array_equal(cp_front_mask(objectives, costs, thresholds), [0, 1, 1, 0, 0])


def test_front_matches_brute_force_on_random_sets() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        points = np.round(rng.uniform(size=(30, 3)), 1)  # rounding creates ties and duplicates
        expected = [not any(dominates(q, p) for q in points) for p in points]
        np.testing.assert_array_equal(non_dominated_mask(points), expected)


# ---------------------------------------------------------------- normalisation
def test_normalize_uses_fixed_bounds_and_clips() -> None:
    objectives = np.array([[0.0, -10.0], [1.5, 0.0], [3.0, 5.0]])
    out = normalize(objectives, np.array([0.0, -10.0]), np.array([1.5, 0.0]))
    np.testing.assert_allclose(out, [[0.0, 0.0], [1.0, 1.0], [1.0, 1.0]])
    with pytest.raises(ValueError, match="max > min"):
        normalize(objectives, np.array([1.0, 0.0]), np.array([1.0, 1.0]))


# ---------------------------------------------------------------- hypervolume
def hv_2d_sweep(points: np.ndarray) -> float:
    """Exact 2-D HV (maximisation, reference at the origin): sweep by decreasing x, add the new strip."""
    area, best_y = 0.0, 0.0
    ordered = points[np.argsort(-points[:, 0])]
    xs = list(ordered[:, 0]) + [0.0]
    for i, (x, y) in enumerate(ordered):
        best_y = max(best_y, y)
        area += (x - xs[i + 1]) * best_y
    return area


def hv_exact_cells(points: np.ndarray) -> float:
    """Exact HV in any dimension by coordinate compression: a grid cell is in or out as a whole."""
    n = points.shape[1]
    axes = [np.unique(np.concatenate([[0.0], points[:, j]])) for j in range(n)]
    volume = 0.0
    for cell in itertools.product(*[range(len(a) - 1) for a in axes]):
        upper = np.array([axes[j][c + 1] for j, c in enumerate(cell)])
        if np.any(np.all(points >= upper, axis=1)):
            volume += float(np.prod([axes[j][c + 1] - axes[j][c] for j, c in enumerate(cell)]))
    return volume


def test_hypervolume_by_hand() -> None:
    assert hypervolume(np.array([[1.0, 1.0]])) == pytest.approx(1.0)
    assert hypervolume(np.array([[0.5, 0.5]])) == pytest.approx(0.25)
    # Two rectangles 0.5 x 1 and 1 x 0.5 overlapping in 0.5 x 0.5.
    assert hypervolume(np.array([[0.5, 1.0], [1.0, 0.5]])) == pytest.approx(0.75)
    assert hypervolume(np.zeros((0, 2))) == 0.0
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        hypervolume(np.array([[1.2, 0.5]]))


def test_hypervolume_2d_matches_sweep() -> None:
    rng = np.random.default_rng(1)
    for size in (1, 2, 5, 17, 40):
        points = rng.uniform(size=(size, 2))
        assert hypervolume(points) == pytest.approx(hv_2d_sweep(points), abs=1e-12)


def test_hypervolume_3d_matches_monte_carlo_and_exact_cells() -> None:
    rng = np.random.default_rng(2)
    points = rng.uniform(0.2, 1.0, size=(12, 3))
    hv = hypervolume(points)
    assert hv == pytest.approx(hv_exact_cells(points), abs=1e-12)
    samples = rng.uniform(size=(200_000, 3))
    dominated = np.zeros(len(samples), dtype=bool)
    for p in points:
        dominated |= np.all(samples <= p, axis=1)
    estimate = dominated.mean()
    sigma = np.sqrt(estimate * (1 - estimate) / len(samples))
    assert abs(hv - estimate) < 4 * sigma  # ~0.0045: a wrong HV is off by far more


def test_hypervolume_ignores_dominated_points() -> None:
    front = np.array([[0.2, 0.9], [0.6, 0.6], [0.9, 0.1]])
    with_dominated = np.vstack([front, [[0.1, 0.1], [0.5, 0.5]]])
    assert hypervolume(with_dominated) == pytest.approx(hypervolume(front))


# ---------------------------------------------------------------- sparsity / utility
def test_sparsity_by_hand() -> None:
    front = np.array([[0.0, 1.0], [0.5, 0.5], [1.0, 0.0]])
    # Sorted gaps per objective: 0.5, 0.5 in each -> sum of squares 4 * 0.25 = 1, over |P| - 1 = 2.
    assert sparsity(front) == pytest.approx(0.5)
    # An uneven front of the same span is sparser (larger): gaps 0.9, 0.1 -> (0.81 + 0.01) * 2 / 2.
    assert sparsity(np.array([[0.0, 1.0], [0.9, 0.1], [1.0, 0.0]])) == pytest.approx(0.82)
    # Order of the points does not matter; fewer than two points is undefined.
    assert sparsity(front[::-1]) == pytest.approx(0.5)
    assert sparsity(front[:1]) is None and sparsity(np.zeros((0, 2))) is None


def test_expected_and_own_utility_by_hand() -> None:
    grid = preference_grid(2, 3)  # (1, 0), (0.5, 0.5), (0, 1)
    front = np.array([[1.0, 0.0], [0.0, 1.0]])
    # Best per w: 1, 0.5, 1 -> mean 2.5 / 3.
    assert expected_utility(grid, front) == pytest.approx(2.5 / 3)
    assert expected_utility(grid, np.zeros((0, 2))) is None
    normalized = np.array([[1.0, 0.0], [0.4, 0.4], [0.0, 1.0]])
    # Own answers: 1, 0.4, 1 (infeasible -> 0).
    assert own_utility(grid, normalized, np.array([True, True, True])) == pytest.approx(2.4 / 3)
    assert own_utility(grid, normalized, np.array([True, False, True])) == pytest.approx(2.0 / 3)
