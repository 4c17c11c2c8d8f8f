"""CoMOGA's per-preference step: conflict-averse aggregation of objective gradients under linearised cost constraints.

`aggregate` is the step of docs/algorithm.md ("The step for one preference"):

1. solve (H + damping I) y = r for the N + M gradients r = [g; b] with one block CG (one batched FVP per iteration);
2. form the Gram matrix r_i^T H^-1 r_j from the CG solutions;
3. `dual_qp.plan_step` solves the dual QP (piqp) on that Gram matrix -> coefficients, mode, fallbacks;
4. step = coefficients @ Y, then shrink onto the trust region if 1/2 x^T H x > eps (measured with one more FVP, so
   CG error in the Gram matrix cannot push the step outside the region).

Only steps 1 and 4 touch D-dimensional vectors; step 3 is a function of reduced quantities, so data-parallel ranks
can all-reduce the gradients (and the FVP) and then solve identically.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from legged_cmorl.algo import dual_qp
from legged_cmorl.algo.fisher import FisherVP, as_block_fvp, solve_many
from legged_cmorl.algo.registry import Algorithm

_SIMPLEX_TOL = 1e-4


@dataclass
class AggregateResult:
    """The step for one preference and what went into it (all diagnostics are plain floats / numpy arrays)."""

    step: torch.Tensor  # [D], add to the flat parameters
    mode: str  # "normal" (Eq. 5) or "recovery" (Eq. 6)
    infeasible: bool  # the linearised QP had no solution; see `fallback`
    # "none", "relaxed_objectives", "pareto_stationary", "costs_only", "min_norm_costs", "violation_sum", "zero"
    fallback: str
    objective_multipliers: np.ndarray  # [N]
    cost_multipliers: np.ndarray  # [M]
    qp_status: str
    qp_solve_time: float  # seconds inside piqp
    qp_iterations: int
    cg_residuals: np.ndarray  # [N + M], ||r - (H + damping I) y|| / ||r|| per right-hand side
    cg_iterations: int
    max_improvement: np.ndarray  # [N], e_i = sqrt(2 eps g_i^T H^-1 g_i)
    predicted_objective_change: np.ndarray  # [N], g_i^T step
    predicted_cost_change: np.ndarray  # [M], b_k^T step
    kl_quadratic: float  # 1/2 step^T (H + damping I) step, after scaling
    scale: float  # factor applied to reach the trust region (1.0 when inside)
    # fraction of the objective targets kept: 1.0 unless the normal QP was infeasible or a recovery step kept the
    # objectives (`dual_qp.plan_step(recovery_objectives=True)`)
    relaxation: float
    dropped_rows: list[int] = field(default_factory=list)  # rows with a zero gradient, or with weight 0 left out

    def log_dict(self, prefix: str = "comoga/") -> dict[str, float]:
        """Scalars for TensorBoard / metrics.jsonl."""
        out: dict[str, Any] = {
            "recovery": float(self.mode == "recovery"),
            "infeasible": float(self.infeasible),
            "qp_solve_time": self.qp_solve_time,
            "cg_residual_max": float(np.max(self.cg_residuals, initial=0.0)),
            "kl_quadratic": self.kl_quadratic,
            "scale": self.scale,
            "relaxation": self.relaxation,
        }
        return {prefix + k: float(v) for k, v in out.items()}


def _as_matrix(value: Any, name: str, width: int | None) -> torch.Tensor:
    t = torch.as_tensor(value)
    if t.dim() == 1 and width is not None and t.numel() == 0:
        t = t.reshape(0, width)
    if t.dim() != 2:
        raise ValueError(f"{name}: expected a 2-D [rows, D] tensor, got shape {tuple(t.shape)}")
    if width is not None and t.shape[1] != width:
        raise ValueError(f"{name}: expected D={width} columns (as obj_grads), got {t.shape[1]}")
    if not torch.isfinite(t).all():
        raise ValueError(f"{name}: contains NaN or inf")
    return t


def _as_vector(value: Any, name: str, length: int) -> np.ndarray:
    arr = np.asarray(value.detach().cpu() if isinstance(value, torch.Tensor) else value, dtype=np.float64).reshape(-1)
    if arr.shape != (length,):
        raise ValueError(f"{name}: expected {length} entries, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains NaN or inf")
    return arr


def validate_inputs(
    obj_grads: Any, con_grads: Any, con_margins: Any, preference: Any, max_kl: float, cg_iters: int, damping: float
) -> tuple[torch.Tensor, torch.Tensor, np.ndarray, np.ndarray]:
    """Shapes, finiteness and the simplex; every error names the argument and what was expected."""
    g = _as_matrix(obj_grads, "obj_grads", None)
    if g.shape[0] < 1:
        raise ValueError("obj_grads: expected at least one objective row")
    b = _as_matrix(torch.zeros(0, g.shape[1]) if con_grads is None else con_grads, "con_grads", g.shape[1]).to(g)
    m = _as_vector([] if con_margins is None else con_margins, "con_margins", b.shape[0])
    w = _as_vector(preference, "preference", g.shape[0])
    if np.any(w < -_SIMPLEX_TOL) or abs(w.sum() - 1.0) > _SIMPLEX_TOL:
        raise ValueError(f"preference: expected a point of the simplex (w >= 0, sum 1), got {w.tolist()}")
    w = np.clip(w, 0.0, None)
    w = w / w.sum()
    if not (np.isfinite(max_kl) and max_kl > 0):
        raise ValueError(f"max_kl: expected a positive number, got {max_kl}")
    if int(cg_iters) < 1:
        raise ValueError(f"cg_iters: expected >= 1, got {cg_iters}")
    if not (np.isfinite(damping) and damping >= 0):
        raise ValueError(f"damping: expected >= 0, got {damping}")
    return g, b, m, w


def aggregate(
    obj_grads: torch.Tensor,
    con_grads: torch.Tensor | None,
    con_margins: Any,
    preference: Any,
    fisher_vp: FisherVP,
    max_kl: float,
    cg_iters: int = 10,
    damping: float = 0.1,
    *,
    cg_rtol: float = 1e-10,
    extend_to_boundary: bool = False,
    extend_recovery: bool = True,
    hold_unweighted: bool = True,
    recovery_objectives: bool = False,
) -> AggregateResult:
    """The CoMOGA step for one preference.

    obj_grads [N, D]: gradients of the objectives' surrogates (ascent directions); con_grads [M, D] (or None / [0, D]):
    gradients of the costs' surrogates; con_margins [M]: J_Ck - d_k (> 0 violated -> recovery step); preference [N]
    on the simplex; fisher_vp: H v without damping, [D] -> [D] (or [K, D] -> [K, D] if it has ``.batched = True``,
    then the N + M CG solves share one product per iteration); max_kl: eps of 1/2 x^T H x <= eps.

    extend_to_boundary: treat the QP solution as a *direction* and lengthen it to the trust-region boundary, but never
    past a linearised cost constraint (so the result is still a feasible point of the same QP). The minimum-norm QP
    solution asks each objective for only w_i of its best gain, so for a spread-out w it sits deep inside the region
    and learning crawls; the paper's authors also treat the QP's solution as a direction. Off by default: then the
    step is exactly the QP's solution, shrunk onto the region when it lies outside (what the primal-QP tests check).
    extend_recovery: with `extend_to_boundary`, lengthen recovery steps too; False keeps a recovery step the QP's
    minimum-norm solution (the paper's recovery step), which takes each violated cost to its threshold, to first order,
    instead of as far below it as the region allows.

    hold_unweighted: objectives with weight 0 keep their rows g_i^T x >= 0 (the paper's QP); False leaves them out.
    recovery_objectives: a violated cost keeps the objective rows, at the largest share of their targets that fits
    the region beside the recovery (False: the paper's recovery step, the cost rows alone; `dual_qp.plan_step`).
    """
    g, b, margins, w = validate_inputs(obj_grads, con_grads, con_margins, preference, max_kl, cg_iters, damping)
    n_obj = g.shape[0]
    rows = torch.cat([g, b], dim=0)
    cg = solve_many(fisher_vp, rows, int(cg_iters), float(damping), cg_rtol)
    solutions = cg.solutions
    gram = (rows.double() @ solutions.double().T).cpu().numpy()
    plan = dual_qp.plan_step(gram, n_obj, margins, w, max_kl, hold_unweighted, recovery_objectives)
    extend = extend_to_boundary and (extend_recovery or plan.mode != "recovery")
    return finish_step(plan, rows, solutions, fisher_vp, damping, max_kl, n_obj, gram, cg,
                       margins=margins if extend else None)


def held_tolerance(dtype: torch.dtype) -> float:
    """Relative tolerance within which a cost row counts as held: sqrt(eps) of the step's precision, which covers
    the rounding of a QP solution that lies on the row (measured: up to 1e-9 relative in float64, 1e-5 in float32)
    with a wide margin, yet is far below any violation the QP means."""
    return float(np.sqrt(torch.finfo(dtype).eps))


def boundary_scale(kl: float, max_kl: float, cost_change: np.ndarray, margins: np.ndarray,
                   rtol: float = held_tolerance(torch.float64)) -> float:
    """The factor s >= 1 that brings a step of quadratic KL `kl` to the region boundary, capped so that no cost row
    satisfied at s = 1 (margin_k + change_k <= rtol * (|margin_k| + |change_k|)) is pushed past its linearised
    threshold. The tolerance is relative to the row's scale: a QP solution on a row has margin + change of rounding
    size and either sign, and such a row stops the step there (s = 1) instead of being crossed."""
    s = float(np.sqrt(max_kl / kl))
    rising = cost_change > 0
    held = margins + cost_change <= rtol * (np.abs(margins) + np.abs(cost_change))
    caps = -margins[rising & held] / cost_change[rising & held]
    if caps.size:
        s = min(s, float(caps.min()))
    return max(1.0, s)


def finish_step(
    plan: dual_qp.QPPlan,
    rows: torch.Tensor,
    solutions: torch.Tensor,
    fisher_vp: FisherVP,
    damping: float,
    max_kl: float,
    n_obj: int,
    gram: np.ndarray,
    cg: Any,
    margins: np.ndarray | None = None,
) -> AggregateResult:
    """Assemble x = coefficients @ H^-1 rows, measure its quadratic KL with one FVP and shrink onto the region
    (or, given the cost `margins`, extend it to the region: see `aggregate(extend_to_boundary=...)`)."""
    coeffs = torch.as_tensor(plan.coefficients, dtype=solutions.dtype, device=solutions.device)
    step = coeffs @ solutions
    kl = 0.0
    if bool(step.abs().max() > 0):
        hx = as_block_fvp(fisher_vp)(step.unsqueeze(0))[0] + damping * step
        kl = 0.5 * float(step.double() @ hx.double())
    scale = 1.0
    if kl > max_kl:
        scale = float(np.sqrt(max_kl / kl))
        step = step * scale
        kl = max_kl
    elif margins is not None and kl > 0:
        cost_change = (rows[n_obj:].double() @ step.double()).cpu().numpy()
        scale = boundary_scale(kl, max_kl, cost_change, np.asarray(margins, dtype=np.float64),
                               held_tolerance(step.dtype))
        step = step * scale
        kl = kl * scale**2
    change = (rows.double() @ step.double()).cpu().numpy()
    e = np.sqrt(2.0 * max_kl * np.clip(np.diag(gram)[:n_obj], 0.0, None))
    return AggregateResult(
        step=step,
        mode=plan.mode,
        infeasible=plan.infeasible,
        fallback=plan.fallback,
        objective_multipliers=plan.multipliers[:n_obj],
        cost_multipliers=plan.multipliers[n_obj:],
        qp_status=plan.status,
        qp_solve_time=plan.solve_time,
        qp_iterations=plan.iterations,
        cg_residuals=cg.relative_residuals.double().cpu().numpy(),
        cg_iterations=int(cg.iterations),
        max_improvement=e,
        predicted_objective_change=change[:n_obj],
        predicted_cost_change=change[n_obj:],
        kl_quadratic=kl,
        scale=scale,
        relaxation=plan.relaxation,
        dropped_rows=plan.dropped_rows,
    )


def with_original_changes(res: AggregateResult, g: torch.Tensor, b: torch.Tensor) -> AggregateResult:
    """`res` with its predicted changes g_i^T step and b_k^T step recomputed for the original gradients `g`, `b`
    (a step rule that transformed them reports on the same terms as every other rule)."""
    res.predicted_objective_change = (g.double() @ res.step.double()).cpu().numpy()
    res.predicted_cost_change = (b.double() @ res.step.double()).cpu().numpy()
    return res


def _rule(settings: Any, multipliers: torch.Tensor) -> Any:
    return functools.partial(aggregate, extend_to_boundary=settings.extend_to_boundary,
                             extend_recovery=settings.extend_recovery_steps,
                             hold_unweighted=settings.hold_unweighted_objectives,
                             recovery_objectives=settings.recovery_objectives)


ALGORITHMS = (Algorithm("comoga", "CoMOGA: conflict-averse aggregation under linearised cost constraints",
                        trainer="universal", step_rule=_rule),)
