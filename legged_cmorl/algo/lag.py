"""CoMOGA+Lag (`--algo lag`): CoMOGA's objective aggregation (rows g_i^T x >= w_i e_i) on the Lagrangian
gradients g_i - sum_k lambda_k b_k, with no cost rows and no recovery. The trainer owns the multipliers lambda and
updates them each iteration (`Algorithm.lagrangian`).
"""

from __future__ import annotations

import functools
from typing import Any

import torch

from legged_cmorl.algo.comoga import AggregateResult, aggregate, validate_inputs, with_original_changes
from legged_cmorl.algo.fisher import FisherVP
from legged_cmorl.algo.multipliers import checked_multipliers
from legged_cmorl.algo.registry import Algorithm


def lag_step(
    obj_grads: torch.Tensor,
    con_grads: torch.Tensor | None,
    con_margins: Any,
    preference: Any,
    fisher_vp: FisherVP,
    max_kl: float,
    cg_iters: int = 10,
    damping: float = 0.1,
    *,
    multipliers: Any,
    extend_to_boundary: bool = False,
) -> AggregateResult:
    """CoMOGA+Lag: CoMOGA's rows on g_i - lambda^T b; margins are only validated (they drive the caller's lambda)."""
    g, b, _, w = validate_inputs(obj_grads, con_grads, con_margins, preference, max_kl, cg_iters, damping)
    lam = torch.as_tensor(checked_multipliers(multipliers, b.shape[0]), dtype=g.dtype, device=g.device)
    penalised = g - (lam @ b)[None] if b.shape[0] else g
    res = aggregate(penalised, None, None, w, fisher_vp, max_kl, cg_iters, damping,
                    extend_to_boundary=extend_to_boundary)
    return with_original_changes(res, g, b)


def _rule(settings: Any, multipliers: torch.Tensor) -> Any:
    return functools.partial(lag_step, multipliers=multipliers, extend_to_boundary=settings.extend_to_boundary)


ALGORITHMS = (Algorithm("lag", "CoMOGA+Lag: CoMOGA's objective rows on Lagrangian gradients", trainer="universal",
                        step_rule=_rule, lagrangian=True),)
