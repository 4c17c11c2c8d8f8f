"""Front metrics of a constrained multi-objective evaluation: feasibility, the CP front, HV, sparsity, utility.

Every objective is maximised. Hypervolume, sparsity and utility are computed on objectives min-max normalised to
[0, 1] with FIXED per-task bounds (`legged_cmorl.evaluate.bounds`), never with the min/max of the points at hand:
data-dependent bounds would make every front span [0, 1] and the numbers of two runs incomparable.
"""

from __future__ import annotations

import numpy as np


def _as_points(points: np.ndarray, name: str = "points") -> np.ndarray:
    array = np.asarray(points, dtype=np.float64)
    if array.ndim != 2:
        raise ValueError(f"{name}: expected a 2-D array [num_points, num_objectives], got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name}: expected finite values, got {array.tolist()}")
    return array


def constraint_margins(costs: np.ndarray, thresholds: np.ndarray) -> np.ndarray:
    """threshold - cost per point and constraint: >= 0 satisfied, < 0 violated (by that much, per step)."""
    costs = _as_points(costs, "costs")
    thresholds = np.asarray(thresholds, dtype=np.float64)
    if thresholds.shape != (costs.shape[1],):
        raise ValueError(f"thresholds: expected shape ({costs.shape[1]},) (one per constraint), got {thresholds.shape}")
    return thresholds[None, :] - costs


def feasible_mask(costs: np.ndarray, thresholds: np.ndarray) -> np.ndarray:
    """True where every constraint holds: mean per-step cost <= its per-step threshold."""
    return np.all(constraint_margins(costs, thresholds) >= 0.0, axis=1)


def dominates(a: np.ndarray, b: np.ndarray) -> bool:
    """a Pareto-dominates b (maximisation): at least as good everywhere and strictly better somewhere."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return bool(np.all(a >= b) and np.any(a > b))


def non_dominated_mask(points: np.ndarray, candidates: np.ndarray | None = None) -> np.ndarray:
    """True for each candidate point that no other candidate dominates (duplicates are all kept).

    O(P^2 N), fine for evaluation grids of tens to hundreds of points.
    """
    points = _as_points(points)
    count = points.shape[0]
    candidates = np.ones(count, dtype=bool) if candidates is None else np.asarray(candidates, dtype=bool)
    if candidates.shape != (count,):
        raise ValueError(f"candidates: expected shape ({count},), got {candidates.shape}")
    keep = candidates.copy()
    pool = points[candidates]
    for i in np.flatnonzero(candidates):
        geq = np.all(pool >= points[i], axis=1)
        gt = np.any(pool > points[i], axis=1)
        if np.any(geq & gt):
            keep[i] = False
    return keep


def cp_front_mask(objectives: np.ndarray, costs: np.ndarray, thresholds: np.ndarray) -> np.ndarray:
    """The constrained-Pareto front: feasible points that no other *feasible* point dominates.

    An infeasible point never removes a feasible one: a policy that breaks a constraint is not an alternative.
    """
    feasible = feasible_mask(costs, thresholds)
    return non_dominated_mask(objectives, feasible)


def normalize(objectives: np.ndarray, lower: np.ndarray, upper: np.ndarray, clip: bool = True) -> np.ndarray:
    """(J - lower) / (upper - lower) per objective; clipped to [0, 1] unless `clip` is False."""
    objectives = _as_points(objectives, "objectives")
    lower, upper = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
    if lower.shape != (objectives.shape[1],) or upper.shape != lower.shape:
        raise ValueError(f"objective bounds: expected shape ({objectives.shape[1]},), got {lower.shape}, {upper.shape}")
    if np.any(upper <= lower):
        raise ValueError(f"objective bounds: expected max > min for every objective, got min {lower} max {upper}")
    scaled = (objectives - lower) / (upper - lower)
    return np.clip(scaled, 0.0, 1.0) if clip else scaled


def hypervolume(normalized: np.ndarray) -> float:
    """Volume of [0, 1]^N dominated by the (normalised, maximised) points, reference point at the origin.

    The origin is each objective's fixed lower bound, so HV is in [0, 1] and a point worse than the bound in any
    objective adds nothing. Computed by pymoo (minimisation of 1 - J with reference point 1).
    """
    normalized = _as_points(normalized, "normalized")
    if normalized.shape[0] == 0:
        return 0.0
    if np.any(normalized < 0.0) or np.any(normalized > 1.0):
        raise ValueError("normalized: expected values in [0, 1] (normalise and clip with the fixed bounds first)")
    from pymoo.indicators.hv import HV  # imported here: pymoo is slow to import and only HV needs it
    num_objectives = normalized.shape[1]
    return float(HV(ref_point=np.ones(num_objectives))(1.0 - normalized))


def hypervolume_from(points: np.ndarray, reference_point: np.ndarray) -> float:
    """Volume dominated by the (maximised, unnormalised) points above `reference_point` [N]: the hypervolume of
    MO-Gymnasium / morl-baselines (`morl_baselines.common.performance_indicators.hypervolume`); points not strictly
    above the reference point in every objective add nothing."""
    points = _as_points(points, "points")
    ref = np.asarray(reference_point, dtype=np.float64)
    if ref.shape != (points.shape[1],) or not np.all(np.isfinite(ref)):
        raise ValueError(f"reference_point: expected {points.shape[1]} finite numbers, got {ref.tolist()}")
    above = points[np.all(points > ref, axis=1)]
    if above.shape[0] == 0:
        return 0.0
    from pymoo.indicators.hv import HV

    return float(HV(ref_point=-ref)(-above))


def sparsity(front: np.ndarray) -> float | None:
    """Sparsity of a front (PG-MORL, Xu et al. 2020), lower is better:

        SP = 1 / (|P| - 1) * sum_j sum_i (S_j[i] - S_j[i + 1])^2,

    S_j the front's values of objective j sorted. It is the mean squared gap between neighbours along each
    objective: large when the front has holes. None for fewer than two points (undefined, not "perfect").
    """
    front = _as_points(front, "front")
    if front.shape[0] < 2:
        return None
    ordered = np.sort(front, axis=0)
    return float(np.sum(np.diff(ordered, axis=0) ** 2) / (front.shape[0] - 1))


def expected_utility(preferences: np.ndarray, front: np.ndarray) -> float | None:
    """Mean over the grid's w of max over front points of w^T J (normalised): how well the *set* serves a user
    whose preference is drawn from the grid, if they may pick any feasible non-dominated point. None if empty."""
    preferences, front = _as_points(preferences, "preferences"), _as_points(front, "front")
    if front.shape[0] == 0:
        return None
    if preferences.shape[1] != front.shape[1]:
        raise ValueError(f"preferences: expected {front.shape[1]} columns, got {preferences.shape[1]}")
    return float(np.mean(np.max(preferences @ front.T, axis=1)))


def own_utility(preferences: np.ndarray, normalized: np.ndarray, feasible: np.ndarray) -> float:
    """Mean over the grid of w^T J(pi_w) (normalised) for the policy's own answer to w, 0 where it is infeasible:
    what a user who sets w and takes what the universal policy gives gets. <= expected_utility when the front
    is made of the grid's own points."""
    preferences, normalized = _as_points(preferences, "preferences"), _as_points(normalized, "normalized")
    if preferences.shape != normalized.shape:
        raise ValueError(f"preferences: expected shape {normalized.shape}, got {preferences.shape}")
    utilities = np.sum(preferences * normalized, axis=1) * np.asarray(feasible, dtype=np.float64)
    return float(np.mean(utilities)) if utilities.size else 0.0
