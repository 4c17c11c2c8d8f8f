"""The baselines' per-preference step rules, from the same inputs as `comoga.aggregate` (COMOGA.md, "Baselines").

Each rule returns an `AggregateResult` whose ``predicted_objective_change`` [N] and ``predicted_cost_change`` [M] are
g_i^T step and b_k^T step for the *original* gradients, so the evaluation can compare rules on equal terms.

* ``ls``  (CoMOGA+LS): the objectives scalarised to g_w = sum_i w_i g_i, then CoMOGA's QP with that one objective
  row (target e_w = sqrt(2 eps g_w^T H^-1 g_w), so TRPO's step when no cost binds) and the same cost rows, recovery
  and fallbacks. Not scale invariant: that is the point of the ablation. ``objective_multipliers`` and
  ``max_improvement`` refer to the single scalarised row.
* ``lag`` (CoMOGA+Lag): CoMOGA's objective aggregation (rows g_i^T x >= w_i e_i) on Lagrangian gradients
  g_i - sum_k lambda_k b_k, with no cost rows and no recovery; the caller owns and updates the multipliers.
* ``cagrad`` (CAGrad + Lagrangian): CAGrad on the preference-weighted gradients h_i = w_i g_i (w_i > 0), with inner
  products in the Fisher metric <u, v> = u^T H^-1 v: alpha* = argmin_{alpha in simplex} g_alpha^T H^-1 g_0 +
  c |g_0| |g_alpha|, g_0 = sum_i h_i, d = g_0 + c |g_0| / |g_alpha| g_alpha (Liu et al. 2021, with the
  sum instead of the mean of the tasks, which changes neither alpha* nor d's direction); then the Lagrangian
  direction u = d - sum_k lambda_k b_k and the natural step sqrt(2 eps / u^T H^-1 u) H^-1 u (the trust-region
  boundary, as TRPO). With H = I this is CAGrad's definition; c = 0 gives plain scalarised Lagrangian TRPO.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np
import torch
from scipy.optimize import minimize

from legged_cmorl.algo import dual_qp
from legged_cmorl.algo.comoga import AggregateResult, aggregate, finish_step, validate_inputs
from legged_cmorl.algo.fisher import FisherVP, solve_many


def _multipliers(value: Any, count: int) -> np.ndarray:
    lam = np.asarray(
        value.detach().cpu() if isinstance(value, torch.Tensor) else value, dtype=np.float64
    ).reshape(-1)
    if lam.shape != (count,) or not np.all(np.isfinite(lam)) or np.any(lam < 0):
        raise ValueError(f"multipliers: expected {count} finite numbers >= 0 (one per constraint), got {lam.tolist()}")
    return lam


def _with_original_changes(res: AggregateResult, g: torch.Tensor, b: torch.Tensor) -> AggregateResult:
    res.predicted_objective_change = (g.double() @ res.step.double()).cpu().numpy()
    res.predicted_cost_change = (b.double() @ res.step.double()).cpu().numpy()
    return res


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
    return _with_original_changes(res, g, b)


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
    lam = torch.as_tensor(_multipliers(multipliers, b.shape[0]), dtype=g.dtype, device=g.device)
    penalised = g - (lam @ b)[None] if b.shape[0] else g
    res = aggregate(penalised, None, None, w, fisher_vp, max_kl, cg_iters, damping,
                    extend_to_boundary=extend_to_boundary)
    return _with_original_changes(res, g, b)


def cagrad_weights(gram: np.ndarray, c: float) -> np.ndarray:
    """CAGrad's inner problem on the Gram matrix of the task gradients h_i (any inner product):
    argmin_{alpha in simplex}  alpha^T gram 1 + c |g_0| sqrt(alpha^T gram alpha)."""
    k = gram.shape[0]
    g0_norm = float(np.sqrt(max(np.sum(gram), 0.0)))
    lin = gram.sum(axis=1)
    scale = max(float(np.max(np.abs(np.diag(gram)))), 1e-300)  # solve in units where the Gram diagonal is ~1

    def objective(alpha: np.ndarray) -> float:
        return float(alpha @ lin + c * g0_norm * np.sqrt(max(alpha @ gram @ alpha, 1e-300))) / scale

    res = minimize(
        objective,
        np.full(k, 1.0 / k),
        method="SLSQP",
        bounds=[(0.0, 1.0)] * k,
        constraints=[{"type": "eq", "fun": lambda a: np.sum(a) - 1.0}],
        options={"ftol": 1e-12, "maxiter": 200},
    )
    alpha = np.clip(res.x, 0.0, None)
    return alpha / alpha.sum()


def cagrad_step(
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
    c: float = 0.5,
) -> AggregateResult:
    """CAGrad (in the Fisher metric) on w_i g_i, Lagrangian constraints, natural step to the region boundary."""
    g, b, _, w = validate_inputs(obj_grads, con_grads, con_margins, preference, max_kl, cg_iters, damping)
    lam = _multipliers(multipliers, b.shape[0])
    if not (np.isfinite(c) and c >= 0):
        raise ValueError(f"c: expected a number >= 0 (CAGrad's conflict-aversion radius), got {c}")
    n_obj, n_con = g.shape[0], b.shape[0]
    rows = torch.cat([g, b], dim=0)
    cg = solve_many(fisher_vp, rows, int(cg_iters), float(damping))
    gram = (rows.double() @ cg.solutions.double().T).cpu().numpy()
    tasks = np.flatnonzero(w > 0)
    task_gram = gram[np.ix_(tasks, tasks)] * np.outer(w[tasks], w[tasks])  # <w_i g_i, w_j g_j>
    alpha = cagrad_weights(task_gram, c)
    g0_norm = np.sqrt(max(task_gram.sum(), 0.0))
    ga_norm = np.sqrt(max(alpha @ task_gram @ alpha, 0.0))
    # d = g_0 + mix * g_alpha in task coordinates, then the Lagrangian term: u = sum_j coef_j r_j
    mix = c * g0_norm / ga_norm if ga_norm > 0 else 0.0
    coef = np.zeros(n_obj + n_con)
    coef[tasks] = w[tasks] * (1.0 + mix * alpha)
    coef[n_obj:] = -lam
    u_norm_sq = float(coef @ gram @ coef)
    coefficients = coef * np.sqrt(2.0 * max_kl / u_norm_sq) if u_norm_sq > 0 else np.zeros_like(coef)
    plan = dual_qp.QPPlan(
        coefficients=coefficients,
        multipliers=np.r_[np.zeros(n_obj), lam],
        mode="normal",
        infeasible=False,
        fallback="none",
        status="n/a",
        solve_time=0.0,
        iterations=0,
        relaxation=1.0,
        kl_estimate=max_kl if u_norm_sq > 0 else 0.0,
    )
    return finish_step(plan, rows, cg.solutions, fisher_vp, damping, max_kl, n_obj, gram, cg)


StepRule = Callable[..., AggregateResult]

STEP_RULES: dict[str, StepRule] = {"comoga": aggregate, "ls": ls_step, "lag": lag_step, "cagrad": cagrad_step}
"""name -> rule; `lag` and `cagrad` also need ``multipliers=`` (one per constraint, >= 0)."""
