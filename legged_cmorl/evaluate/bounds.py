"""Fixed bounds of the per-step objectives and costs that every evaluation normalises with.

Hypervolume depends on the normalisation. Bounds taken from the points at hand would stretch every front to span
[0, 1], so two runs (or two methods) could not be compared. Instead every objective term is bounded per step by
construction, and a run's mean per-step objective lies inside those bounds. Each term is registered with its
bounds, next to its function (`legged_cmorl.envs.terms.OBJECTIVES` / `CONSTRAINTS`; velocity_tracking [0, 1.5],
energy_efficiency [0, 1], smoothness [0, 1], every cost [0, 1]): a new term gets its bound where it is written, and
evaluation reads it from there rather than keeping a copy that could drift. Change a bound only deliberately: it
changes every hypervolume reported.

The lower objective bounds and the upper cost bounds double as the value of a *fallen* robot in evaluation: once an
episode ends in a fall, its remaining steps of the fixed horizon score these (see `legged_cmorl.evaluate.rollout`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

BOUNDS_SOURCE = "per-step ranges of the objective terms (legged_cmorl.envs.terms.OBJECTIVE_BOUNDS); costs in [0, 1]"


def objective_bounds_table() -> dict[str, tuple[float, float]]:
    from legged_cmorl.envs.terms import OBJECTIVE_BOUNDS

    return dict(OBJECTIVE_BOUNDS)


def task_bounds(task: str, objective_names: Sequence[str], constraint_names: Sequence[str]
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """(objective min [N], objective max [N], cost max [M], source) in the env's order; a clear error if absent."""
    table = objective_bounds_table()
    missing = [name for name in objective_names if name not in table]
    if missing:
        raise ValueError(f"objective_names: task {task!r} has objectives {missing} without fixed per-step bounds "
                         f"(known: {sorted(table)}); add them to legged_cmorl.envs.terms.OBJECTIVE_BOUNDS")
    lower = np.array([table[n][0] for n in objective_names], dtype=np.float64)
    upper = np.array([table[n][1] for n in objective_names], dtype=np.float64)
    if np.any(~np.isfinite(lower)) or np.any(~np.isfinite(upper)) or np.any(upper <= lower):
        raise ValueError(f"objective bounds of {list(objective_names)}: expected finite min < max, got "
                         f"min {lower.tolist()} max {upper.tolist()}")
    from legged_cmorl.envs.terms import CONSTRAINTS

    unknown = [name for name in constraint_names if name not in CONSTRAINTS]
    if unknown:
        raise ValueError(f"constraint_names: task {task!r} has constraints {unknown} that are not registered terms "
                         f"(known: {sorted(CONSTRAINTS)}, legged_cmorl.envs.terms.CONSTRAINTS)")
    cost_max = np.array([CONSTRAINTS[n].bounds[1] for n in constraint_names], dtype=np.float64)
    return lower, upper, cost_max, BOUNDS_SOURCE
