"""CoMOGA+LS (`--algo ls`): the objectives scalarised to g_w = sum_i w_i g_i, then CoMOGA's QP with that one
objective row (target e_w = sqrt(2 eps g_w^T H^-1 g_w), so TRPO's step when no cost binds) and the same cost rows,
recovery and fallbacks. Not scale invariant: that is the point of the ablation. `objective_multipliers` and
`max_improvement` of its result refer to the single scalarised row; `predicted_objective_change` [N] and
`predicted_cost_change` [M] to the original gradients, as for every step rule.
"""

from __future__ import annotations

import functools
from typing import Any

import torch

from legged_cmorl.algo.comoga import AggregateResult, aggregate, validate_inputs, with_original_changes
from legged_cmorl.algo.fisher import FisherVP
from legged_cmorl.algo.registry import Algorithm


def ls_step(
    obj_grads: torch.Tensor,
    con_grads: torch.Tensor | None,
    con_margins: Any,
    preference: Any,
    fisher_vp: FisherVP,
    max_kl: float,
    cg_iters: int = 10,
    damping: float = 0.1,
    *,
    extend_to_boundary: bool = False,
) -> AggregateResult:
    """CoMOGA+LS: one objective g_w = w^T g under CoMOGA's trust region and cost handling."""
    g, b, m, w = validate_inputs(obj_grads, con_grads, con_margins, preference, max_kl, cg_iters, damping)
    scalarised = torch.as_tensor(w, dtype=g.dtype, device=g.device) @ g
    res = aggregate(scalarised[None], b, m, [1.0], fisher_vp, max_kl, cg_iters, damping,
                    extend_to_boundary=extend_to_boundary)
    return with_original_changes(res, g, b)


def _rule(settings: Any, multipliers: torch.Tensor) -> Any:
    return functools.partial(ls_step, extend_to_boundary=settings.extend_to_boundary)


ALGORITHMS = (Algorithm("ls", "CoMOGA+LS: the scalarised objective w^T g under CoMOGA's trust region and cost rows",
                        trainer="universal", step_rule=_rule),)
