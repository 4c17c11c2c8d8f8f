"""Turn grid rollouts into the `front.json` document: per-point statistics, the CP front and its metrics.

A point's objectives and costs are weighted means over its episodes (`GridRollout.episode_weights`: the walking
commands and the stand command in the task's proportions) of the per-step means, i.e. estimates of the expected
per-step return under the task's command distribution, which is what the per-step thresholds bound. The costs on the
walking commands alone are kept beside them (`walking_costs`, `walking_feasible`), and every episode's own numbers
under `episodes`. Feasibility is judged on those means (the CMDP constraint is on an expectation), with the margin
threshold - cost kept per constraint so a reader can see by how much. Format: docs/contracts.md "Evaluation
output"; keys beyond the contract are documented in docs/evaluation.md.

With a `reference_point` (MO-Gymnasium tasks, whose rewards have no fixed bounds) the front and its metrics follow
morl-baselines instead: points are the discounted returns (`discounted_objectives`), unnormalised; hypervolume is
taken above the reference point, expected utility is the grid's mean of max w . return over the front, sparsity is
on the returns; `objectives_normalized` is None.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from legged_cmorl.evaluate.metrics import (
    constraint_margins,
    cp_front_mask,
    expected_utility,
    hypervolume,
    hypervolume_from,
    normalize,
    own_utility,
    sparsity,
)
from legged_cmorl.evaluate.rollout import GridRollout

EVAL_FORMAT = "legged-cmorl-eval/1"


def _floats(x: np.ndarray) -> list:
    return np.asarray(x, dtype=np.float64).tolist()


def build_report(
    rollout: GridRollout,
    *,
    task: str,
    objective_names: Sequence[str],
    constraint_names: Sequence[str],
    thresholds: np.ndarray,
    objective_min: np.ndarray | None,
    objective_max: np.ndarray | None,
    cost_max: np.ndarray,
    bounds_source: str,
    grid: int,
    seed: int,
    subject: dict[str, Any] | None = None,
    reference_point: np.ndarray | None = None,
) -> dict[str, Any]:
    thresholds = np.asarray(thresholds, dtype=np.float64)
    weights = np.asarray(rollout.episode_weights, dtype=np.float64)
    walking = np.asarray(rollout.walking, dtype=bool)
    any_walking = bool(walking.any())  # False only for explicit commands that are all (0, 0, 0)
    walk_weights = np.where(walking, weights, 0.0) / max(float(weights[walking].sum()), 1e-12)

    def mean(x: np.ndarray, over: np.ndarray = weights) -> np.ndarray:
        """Weighted mean over the episode axis (axis 1) of a [P, E, ...] array."""
        return np.tensordot(np.moveaxis(np.asarray(x, dtype=np.float64), 1, -1), over, axes=1)

    def std(x: np.ndarray) -> np.ndarray:
        centred = np.asarray(x, dtype=np.float64) - mean(x)[:, None]
        return np.sqrt(mean(centred**2))

    objectives = mean(rollout.objectives)  # [P, N]
    costs = mean(rollout.costs)  # [P, M]
    walking_costs = mean(rollout.costs, walk_weights)
    walking_feasible = np.all(walking_costs <= thresholds, axis=1)
    margins = constraint_margins(costs, thresholds)
    feasible = np.all(margins >= 0.0, axis=1)
    preferences = rollout.preferences
    if reference_point is None:  # fixed per-step bounds: normalised per-step means
        normalized = normalize(objectives, objective_min, objective_max)
        scored = normalized
    else:  # morl-baselines: raw discounted returns above a reference point
        normalized = None
        scored = mean(rollout.discounted_objectives)
    on_front = cp_front_mask(scored, costs, thresholds)
    front_scored = scored[on_front]
    horizon = rollout.horizon_steps
    discount_sum = horizon if rollout.gamma == 1.0 else (1.0 - rollout.gamma**horizon) / (1.0 - rollout.gamma)

    points = []
    for p in range(preferences.shape[0]):
        points.append({
            "preference": _floats(preferences[p]),
            "objectives": _floats(objectives[p]),
            "costs": _floats(costs[p]),
            "feasible": bool(feasible[p]),
            "on_front": bool(on_front[p]),
            "margins": _floats(margins[p]),
            "objectives_std": _floats(std(rollout.objectives)[p]),
            "costs_std": _floats(std(rollout.costs)[p]),
            "walking_costs": _floats(walking_costs[p]) if any_walking else None,
            "walking_feasible": bool(walking_feasible[p]) if any_walking else None,
            "objectives_normalized": None if normalized is None else _floats(normalized[p]),
            "utility": float(preferences[p] @ scored[p]),
            "discounted_objectives": _floats(mean(rollout.discounted_objectives)[p]),
            "discounted_costs": _floats(mean(rollout.discounted_costs)[p]),
            "fall_rate": float(mean(rollout.fell)[p]),
            "mean_steps_alive": float(mean(rollout.steps_alive)[p]),
            "invalid_action_rate": float(mean(rollout.invalid_actions)[p]),
            "physics_reset_rate": float(mean(rollout.physics_resets)[p]),
            # one row per episode, in the order of settings.commands: which command a point fails on (one fall
            # among a few episodes can decide a point's feasibility on its own)
            "episodes": [{"objectives": _floats(rollout.objectives[p, e]), "costs": _floats(rollout.costs[p, e]),
                          "fell": bool(rollout.fell[p, e]), "steps_alive": int(rollout.steps_alive[p, e])}
                         for e in range(len(weights))],
        })

    metrics = {
        "hypervolume": (hypervolume(front_scored) if reference_point is None
                        else hypervolume_from(front_scored, reference_point)),
        "sparsity": sparsity(front_scored),
        "expected_utility": expected_utility(preferences, front_scored),
        "own_utility": own_utility(preferences, scored, feasible),
        "front_size": int(on_front.sum()),
        "feasible_fraction": float(feasible.mean()),
        "walking_feasible_fraction": float(walking_feasible.mean()) if any_walking else None,
        "fall_rate": float(mean(rollout.fell).mean()),
        "num_points": int(preferences.shape[0]),
    }
    return {
        "format": EVAL_FORMAT,
        "task": task,
        "objective_names": list(objective_names),
        "constraint_names": list(constraint_names),
        "thresholds": _floats(thresholds),
        "objective_bounds": {"min": None if objective_min is None else _floats(objective_min),
                             "max": None if objective_max is None else _floats(objective_max), "source": bounds_source},
        "reference_point": None if reference_point is None else _floats(reference_point),
        "cost_bounds": {"max": [x if np.isfinite(x) else None for x in _floats(cost_max)]},  # None: unbounded
        "discounted_thresholds": _floats(thresholds * discount_sum),
        "points": points,
        "metrics": metrics,
        "settings": {
            "grid": int(grid),
            "episodes": int(walking.sum()),  # walking commands; the stand episode, if any, is `stand_share`
            "stand_share": float(weights[~walking].sum()),
            "episode_weights": _floats(weights),
            "horizon_steps": int(horizon),
            "horizon_s": float(horizon * rollout.control_dt),
            "control_dt": float(rollout.control_dt),
            "gamma": float(rollout.gamma),
            "seed": int(seed),
            "commands": _floats(rollout.commands),
            "env_overrides": rollout.env_overrides,
        },
        "subject": subject or {},
    }


def format_table(report: dict[str, Any]) -> str:
    """A fixed-width table of the grid for the terminal, then the metrics on one line. With a reference point the
    objective columns are the discounted returns the metrics use."""
    obj_names, con_names = report["objective_names"], report["constraint_names"]
    returns = report.get("reference_point") is not None
    key = "discounted_objectives" if returns else "objectives"
    headers = ["w"] + [f"{n} (return)" if returns else n for n in obj_names]
    headers += [f"{n}<={t:.3g}" for n, t in zip(con_names, report["thresholds"])]
    headers += ["falls", "feas", "front"]
    rows = []
    for point in report["points"]:
        rows.append(
            ["(" + ", ".join(f"{x:.2f}" for x in point["preference"]) + ")"]
            + [f"{x:.4f}" for x in point[key]] + [f"{x:.4f}" for x in point["costs"]]
            + [f"{point['fall_rate']:.2f}", "yes" if point["feasible"] else "no", "*" if point["on_front"] else ""]
        )
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(headers)]
    lines = ["  ".join(h.rjust(w) for h, w in zip(headers, widths))]
    lines += ["  ".join(c.rjust(w) for c, w in zip(row, widths)) for row in rows]
    m = report["metrics"]

    def show(x: float | None) -> str:
        return "n/a" if x is None else f"{x:.4f}"

    lines.append(f"hypervolume {show(m['hypervolume'])}  sparsity {show(m['sparsity'])}  expected_utility "
                 f"{show(m['expected_utility'])}  own_utility {show(m['own_utility'])}  front {m['front_size']}/"
                 f"{m['num_points']}  feasible {m['feasible_fraction']:.2f}  fall_rate {m['fall_rate']:.2f}")
    return "\n".join(lines)
