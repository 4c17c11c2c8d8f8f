"""CAGrad + Lagrangian (`--algo cagrad-lag`).

CAGrad on the preference-weighted gradients h_i = w_i g_i (w_i > 0), with inner products in the Fisher metric
<u, v> = u^T H^-1 v: alpha* = argmin_{alpha in simplex} g_alpha^T H^-1 g_0 + c |g_0| |g_alpha|, g_0 = sum_i h_i,
d = g_0 + c |g_0| / |g_alpha| g_alpha (Liu et al. 2021, with the sum instead of the mean of the tasks, which changes
neither alpha* nor d's direction); then the Lagrangian direction u = d - sum_k lambda_k b_k and the natural step
sqrt(2 eps / u^T H^-1 u) H^-1 u (the trust-region boundary, as TRPO). With H = I this is CAGrad's definition; c = 0
gives plain scalarised Lagrangian TRPO. The trainer owns and updates the multipliers (`Algorithm.lagrangian`).
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
import torch
from scipy.optimize import minimize

from legged_cmorl.algo import dual_qp
from legged_cmorl.algo.comoga import AggregateResult, finish_step, validate_inputs
from legged_cmorl.algo.fisher import FisherVP, solve_many
from legged_cmorl.algo.multipliers import checked_multipliers
from legged_cmorl.algo.registry import Algorithm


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
    lam = checked_multipliers(multipliers, b.shape[0])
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


def _rule(settings: Any, multipliers: torch.Tensor) -> Any:
    return functools.partial(cagrad_step, multipliers=multipliers)


ALGORITHMS = (Algorithm("cagrad-lag", "CAGrad (Fisher metric) with Lagrangian constraints", trainer="universal",
                        step_rule=_rule, lagrangian=True),)
