"""The CoMOGA quadratic program on reduced quantities: the Gram matrix of the gradients in the Fisher metric.

Everything here is small dense numpy (K = N + M rows), a pure function of

    gram[i, j] = r_i^T H^-1 r_j,   r = [g_1 .. g_N ; b_1 .. b_M]  (objective then cost gradients, unsigned),

the cost margins, the preference and eps. That is what data-parallel ranks all-reduce before solving, so every rank
computes the same step. The plan returned is a coefficient vector `a` with step = sum_j a_j H^-1 r_j.

Formulation (docs/algorithm.md, the QP and its dual), primal in dtheta = x:

    min 1/2 x^T H x   s.t.  g_i^T x >= w_i e_i  (normal mode only),   b_k^T x <= -m_k  (m_k = J_Ck - d_k),

with e_i = sqrt(2 eps g_i^T H^-1 g_i). Each row is divided by its H^-1 norm n_j and x = sqrt(2 eps) y, which leaves
the feasible set unchanged but makes the problem dimensionless: objective rows read  g^_i^T y >= w_i  and the Gram
matrix of the normalised rows has a unit diagonal. This is why the step is exactly scale invariant (multiplying g_i
by c > 0 changes nothing the solver sees) and why piqp sees a well-conditioned problem whatever the reward scales.

With rows B y <= h (objective rows negated), the dual is  min_{lam >= 0} 1/2 lam^T Q lam + h^T lam,  Q = B H^-1 B^T,
and y = -H^-1 B^T lam. Rows whose gradient is exactly zero are dropped (g_i^T x >= 0 holds trivially; a violated
cost with zero gradient cannot be fixed by the linearisation and marks the plan infeasible).

When the linearised problem is infeasible (piqp reports it, or the returned point violates a row, confirmed by an
LP over the row space):
* normal mode (objectives conflict beyond what the region allows, or with the cost rows): shrink every objective's
  target by the same factor t in [0, 1] to the largest feasible t* (an LP), i.e. the largest uniform fraction of the
  preference-proportional improvement that is still conflict-averse and safe, and solve there ("relaxed_objectives").
  t* = 0 means no direction improves every objective: a Pareto-stationary point, zero step ("pareto_stationary").
* recovery mode: CPO-style. Take the min-norm point of the convex hull of the violated costs' normalised gradients
  (MGDA in the H^-1 metric); its negative decreases every violated cost to first order; step along it to the region
  boundary ("min_norm_costs"). If that point is (numerically) zero no direction decreases all violated costs
  (Gordan), so descend the sum of squared violations, each in units of what the region can change that cost
  ("violation_sum").

With `recovery_objectives` a violated cost keeps the objectives (`_recovery_with_objectives`): every cost row as
posed, so each violated cost returns to its threshold to first order, and the objective rows at targets t w_i with
the largest t in [0, 1] (bisection) whose minimum-norm solution still fits the region (nu^T Q nu <= 1, i.e.
1/2 x^T H x <= eps): the recovery takes what it needs of the region and the objectives get the rest. Where even
t = 0 does not fit, the step is the paper's recovery step ("costs_only").
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np
import piqp
from scipy.optimize import linprog

_FEAS_TOL = 1e-6  # relative row violation accepted from the solver (rows are unit-normalised)
_ZERO_T = 1e-9  # t* below this: no conflict-averse direction exists
_BISECTIONS = 30  # halvings of t in a recovery step that keeps the objectives: t to within 1e-9


@dataclass
class QPPlan:
    """Step coefficients and diagnostics; step = sum_j coefficients[j] * H^-1 r_j (before trust-region scaling)."""

    coefficients: np.ndarray  # [K]
    # [K] in the original units: the dual solution (Lagrange multipliers) when the QP was solved as posed; on a
    # fallback path, the step's weights on the rows (not multipliers of any QP).
    multipliers: np.ndarray
    mode: str  # "normal" | "recovery"
    infeasible: bool
    # "none" | "relaxed_objectives" | "pareto_stationary" | "costs_only" | "min_norm_costs" | "violation_sum" | "zero"
    fallback: str
    status: str  # piqp status of the dual solve (or of the fallback's QP)
    solve_time: float  # seconds in piqp (setup + solve), summed over the solves made
    iterations: int
    # t used for the objective targets (1.0 unless relaxed); a recovery step with `recovery_objectives`: the share
    # of the targets the region holds beside the recovery (0.0 for the paper's step)
    relaxation: float
    kl_estimate: float  # 1/2 x^T H x of the unscaled step, from the Gram matrix
    dropped_rows: list[int] = field(default_factory=list)


def _piqp_solve(
    P: np.ndarray,
    c: np.ndarray,
    *,
    A: np.ndarray | None = None,
    b: np.ndarray | None = None,
    G: np.ndarray | None = None,
    h_u: np.ndarray | None = None,
    x_l: np.ndarray | None = None,
) -> tuple[np.ndarray, str, float, int]:
    solver = piqp.DenseSolver()
    solver.settings.verbose = False
    solver.settings.eps_abs = 1e-10
    solver.settings.eps_rel = 1e-10
    solver.settings.max_iter = 200
    start = time.perf_counter()
    solver.setup(
        np.asfortranarray(P),
        c,
        None if A is None else np.asfortranarray(A),
        b,
        None if G is None else np.asfortranarray(G),
        None,
        h_u,
        x_l,
        None,
    )
    status = solver.solve()
    elapsed = time.perf_counter() - start
    status_name = str(status).split(".")[-1]
    return np.array(solver.result.x, dtype=np.float64), status_name, elapsed, int(solver.result.info.iter)


def _psd(matrix: np.ndarray) -> np.ndarray:
    """Symmetrise and clip negative eigenvalues: CG makes the Gram matrix only approximately symmetric PSD."""
    sym = 0.5 * (matrix + matrix.T)
    vals, vecs = np.linalg.eigh(sym)
    return (vecs * np.clip(vals, 0.0, None)) @ vecs.T


def _max_relaxation(Q: np.ndarray, h_fixed: np.ndarray, relax: np.ndarray) -> tuple[float, np.ndarray]:
    """Largest t in [0, 1] with some nu:  -Q nu <= h_fixed - t * relax  (rows of B y for y in the row space).

    Every achievable B y is -Q nu for some nu (y's component H-orthogonal to the rows does not change B y), so this
    LP decides feasibility exactly. Returns (t*, nu at t*)."""
    k = Q.shape[0]
    # variables [nu (k, free), t]; minimise -t;  -Q nu + t * relax <= h_fixed
    A_ub = np.hstack([-Q, relax[:, None]])
    res = linprog(
        c=np.r_[np.zeros(k), -1.0],
        A_ub=A_ub,
        b_ub=h_fixed,
        bounds=[(None, None)] * k + [(0.0, 1.0)],
        method="highs",
    )
    if res.status != 0:  # t = 0, nu = 0 is feasible whenever h_fixed >= 0, so this only fails numerically
        return 0.0, np.zeros(k)
    return float(res.x[-1]), np.asarray(res.x[:k])


def _violation(Q: np.ndarray, nu: np.ndarray, h: np.ndarray) -> float:
    return float(np.max(-Q @ nu - h, initial=0.0))


def _solve_rows(Q: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, str, float, int, bool]:
    """Dual solve; returns (lam, status, time, iters, ok) where ok means the recovered primal point is feasible."""
    k = Q.shape[0]
    lam, status, elapsed, iters = _piqp_solve(Q, h, x_l=np.zeros(k))
    ok = status == "PIQP_SOLVED" and np.all(np.isfinite(lam))
    if ok:
        lam = np.clip(lam, 0.0, None)
        ok = _violation(Q, lam, h) <= _FEAS_TOL * max(1.0, float(np.max(np.abs(h), initial=0.0)))
    return lam, status, elapsed, iters, ok


def _solve_reduced_primal(Q: np.ndarray, h: np.ndarray, start: np.ndarray) -> tuple[np.ndarray, str, float, int]:
    """min 1/2 nu^T Q nu s.t. -Q nu <= h over nu (y = -H^-1 B^T nu): the primal restricted to the row space, used
    when the dual is degenerate (e.g. at the relaxed target t*, whose feasible set has an empty interior)."""
    nu, status, elapsed, iters = _piqp_solve(Q, np.zeros(Q.shape[0]), G=-Q, h_u=h)
    if status != "PIQP_SOLVED" or not np.all(np.isfinite(nu)):
        nu = start  # the LP's feasible point: not the min-norm one, but safe and conflict-averse
    if _violation(Q, nu, h) > _violation(Q, start, h) + _FEAS_TOL:
        nu = start
    return nu, status, elapsed, iters


def _min_norm_point(Q: np.ndarray) -> tuple[np.ndarray, str, float, int]:
    """argmin over the simplex of alpha^T Q alpha: the min-norm point of the convex hull of the rows."""
    k = Q.shape[0]
    alpha, status, elapsed, iters = _piqp_solve(
        Q, np.zeros(k), A=np.ones((1, k)), b=np.ones(1), x_l=np.zeros(k)
    )
    if status != "PIQP_SOLVED" or not np.all(np.isfinite(alpha)):
        alpha = np.full(k, 1.0 / k)
    alpha = np.clip(alpha, 0.0, None)
    return alpha / max(alpha.sum(), 1e-300), status, elapsed, iters


def validate_reduced(gram: np.ndarray, num_objectives: int, con_margins: np.ndarray, preference: np.ndarray) -> None:
    k = num_objectives + con_margins.shape[0]
    if gram.shape != (k, k):
        raise ValueError(f"gram: expected [{k}, {k}] (N + M rows), got {gram.shape}")
    if not np.all(np.isfinite(gram)):
        raise ValueError("gram: contains NaN or inf")
    if preference.shape != (num_objectives,):
        raise ValueError(f"preference: expected {num_objectives} entries, got shape {preference.shape}")


def plan_step(
    gram: np.ndarray,
    num_objectives: int,
    con_margins: np.ndarray,
    preference: np.ndarray,
    max_kl: float,
    hold_unweighted: bool = True,
    recovery_objectives: bool = False,
) -> QPPlan:
    """Solve the CoMOGA QP for one preference from the Gram matrix (see the module docstring). Objectives with
    w_i = 0 keep their rows g_i^T x >= 0 (a step may not hurt any objective, the paper's QP); with
    `hold_unweighted` False those rows are left out (listed in `dropped_rows`), so the step ignores them. With
    `recovery_objectives` a violated cost keeps the objectives' rows, at the share of their targets that the region
    has left after the recovery (`relaxation`)."""
    gram = np.asarray(gram, dtype=np.float64)
    margins = np.asarray(con_margins, dtype=np.float64).reshape(-1)
    w = np.asarray(preference, dtype=np.float64).reshape(-1)
    validate_reduced(gram, num_objectives, margins, w)
    if recovery_objectives and np.any(margins > 0):
        return _recovery_with_objectives(gram, num_objectives, margins, w, max_kl, hold_unweighted)
    n_obj, k = num_objectives, gram.shape[0]
    root = np.sqrt(2.0 * max_kl)
    norms = np.sqrt(np.clip(np.diag(gram), 0.0, None))
    is_obj = np.arange(k) < n_obj
    recovery = bool(np.any(margins > 0))
    mode = "recovery" if recovery else "normal"

    # Rows that take part: non-zero gradient, in recovery mode only the costs, and without hold_unweighted only
    # the objectives with weight > 0.
    used = _rows_used(norms, n_obj, w, hold_unweighted)
    if recovery:
        used &= ~is_obj
    dropped = [j for j in range(k) if not used[j] and not (recovery and is_obj[j])]
    infeasible = any(j >= n_obj and margins[j - n_obj] > 0 for j in dropped)  # violated cost, zero gradient

    idx, signs, Q, targets, cost_h = _normalised_rows(gram, norms, used, n_obj, margins, w, root)
    cost_rows = ~is_obj[idx]
    h = np.where(cost_rows, cost_h, -targets)

    total_time, total_iters, status = 0.0, 0, "PIQP_SOLVED"
    fallback, relaxation = "none", 1.0
    nu = np.zeros(idx.size)  # y = -H^-1 B^T nu
    if idx.size:
        lam, status, elapsed, iters, ok = _solve_rows(Q, h)
        total_time += elapsed
        total_iters += iters
        if ok:
            nu = lam
        else:
            relax = targets
            if recovery:
                violated = cost_rows & (h < 0)
                relax = np.where(violated, -h, 0.0)
            h_fixed = h + relax  # the rows' targets at t = 0
            t_star, nu_lp = _max_relaxation(Q, h_fixed, relax)
            if t_star >= 1.0 - 1e-7:  # feasible after all: the dual solve was numerically unhappy
                nu, status, elapsed, iters = _solve_reduced_primal(Q, h, nu_lp)
                total_time += elapsed
                total_iters += iters
            elif not recovery:
                infeasible = True
                if t_star <= _ZERO_T:
                    fallback, relaxation = "pareto_stationary", 0.0
                else:
                    fallback, relaxation = "relaxed_objectives", t_star
                    nu, status, elapsed, iters = _solve_reduced_primal(Q, h_fixed - t_star * relax, nu_lp)
                    total_time += elapsed
                    total_iters += iters
            else:
                infeasible = True
                nu, fallback, status, elapsed, iters = _recovery_fallback(Q, h, cost_rows & (h < 0))
                total_time += elapsed
                total_iters += iters

    coefficients, multipliers = _original_units(nu, idx, signs, norms, root, k)
    kl_estimate = float(max_kl * nu @ Q @ nu)
    return QPPlan(
        coefficients=coefficients,
        multipliers=multipliers,
        mode=mode,
        infeasible=bool(infeasible),
        fallback=fallback,
        status=status,
        solve_time=total_time,
        iterations=total_iters,
        relaxation=relaxation,
        kl_estimate=kl_estimate,
        dropped_rows=dropped,
    )


def _rows_used(norms: np.ndarray, n_obj: int, w: np.ndarray, hold_unweighted: bool) -> np.ndarray:
    """[K] bool: rows with a non-zero gradient, and without `hold_unweighted` only the objectives with w_i > 0."""
    used = norms > 0
    if not hold_unweighted:
        used[:n_obj] &= w != 0.0
    return used


def _normalised_rows(gram: np.ndarray, norms: np.ndarray, used: np.ndarray, n_obj: int, margins: np.ndarray,
                     w: np.ndarray, root: float) -> tuple[np.ndarray, ...]:
    """The rows `used` in the dimensionless form B y <= h (module docstring): (idx, signs, Q = B H^-1 B^T, the
    objective rows' targets w_i (0 on cost rows), the cost rows' h_k = -m_k / (n_k sqrt(2 eps)) (0 on objective
    rows)); an objective row's h is -target."""
    idx = np.flatnonzero(used)
    objective_rows = idx < n_obj
    signs = np.where(objective_rows, -1.0, 1.0)  # B rows: -g_i (so g_i^T x >= ... becomes <=) and +b_k
    unit = gram[np.ix_(idx, idx)] / np.outer(norms[idx], norms[idx])
    Q = _psd(signs[:, None] * unit * signs[None, :])
    targets = np.where(objective_rows, w[np.minimum(idx, n_obj - 1)], 0.0)
    cost_h = np.zeros(idx.size)
    cost_h[~objective_rows] = -margins[idx[~objective_rows] - n_obj] / (norms[idx[~objective_rows]] * root)
    return idx, signs, Q, targets, cost_h


def _original_units(nu: np.ndarray, idx: np.ndarray, signs: np.ndarray, norms: np.ndarray, root: float,
                    k: int) -> tuple[np.ndarray, np.ndarray]:
    """(coefficients, multipliers) [K] of the dual point `nu` on the rows `idx`: y = -sum_j nu_j H^-1 B_j,
    x = sqrt(2 eps) y, B_j = sign_j r_j / n_j."""
    coefficients = np.zeros(k)
    multipliers = np.zeros(k)
    coefficients[idx] = -root * signs * nu / norms[idx]
    multipliers[idx] = root * nu / norms[idx]
    return coefficients, multipliers


def _recovery_with_objectives(gram: np.ndarray, n_obj: int, margins: np.ndarray, w: np.ndarray, max_kl: float,
                              hold_unweighted: bool) -> QPPlan:
    """A recovery step that keeps the objectives (module docstring): the largest t in [0, 1] whose problem, every
    cost row with the objective rows at targets t w_i, has a minimum-norm solution inside the region; the paper's
    recovery step where t = 0 does not fit, or where that step itself falls back (violated costs that no direction
    lowers together)."""
    costs_only = plan_step(gram, n_obj, margins, w, max_kl, hold_unweighted)
    k = gram.shape[0]
    root = np.sqrt(2.0 * max_kl)
    norms = np.sqrt(np.clip(np.diag(gram), 0.0, None))
    used = _rows_used(norms, n_obj, w, hold_unweighted)
    if costs_only.fallback != "none" or not used.any():
        return costs_only
    idx, signs, Q, targets, cost_h = _normalised_rows(gram, norms, used, n_obj, margins, w, root)
    spent = {"time": costs_only.solve_time, "iters": costs_only.iterations, "status": costs_only.status}

    def fitting(t: float) -> np.ndarray | None:
        """The dual point at targets t w, if it solved and its step fits the region; else None."""
        lam, status, elapsed, iters, ok = _solve_rows(Q, cost_h - t * targets)  # objective rows: -t w_i
        spent["time"] += elapsed
        spent["iters"] += iters
        if not (ok and float(lam @ Q @ lam) <= 1.0 + _FEAS_TOL):
            return None
        spent["status"] = status  # the status of the solve the step comes from
        return lam

    nu = fitting(0.0)
    if nu is None:
        return dataclasses.replace(costs_only, fallback="costs_only" if costs_only.fallback == "none"
                                   else costs_only.fallback, relaxation=0.0, solve_time=spent["time"],
                                   iterations=spent["iters"])
    t = 1.0
    full = fitting(1.0)
    if full is not None:
        nu = full
    else:
        low, high = 0.0, 1.0
        for _ in range(_BISECTIONS):  # the minimum norm grows with t: the targets only tighten the rows
            mid = 0.5 * (low + high)
            candidate = fitting(mid)
            if candidate is None:
                high = mid
            else:
                low, nu = mid, candidate
        t = low
    coefficients, multipliers = _original_units(nu, idx, signs, norms, root, k)
    return QPPlan(
        coefficients=coefficients,
        multipliers=multipliers,
        mode="recovery",
        infeasible=costs_only.infeasible,  # a violated cost without gradient, as in the paper's step
        fallback="none",
        status=spent["status"],
        solve_time=spent["time"],
        iterations=spent["iters"],
        relaxation=t,
        kl_estimate=float(max_kl * nu @ Q @ nu),
        dropped_rows=[j for j in range(k) if not used[j]],
    )


def _recovery_fallback(Q: np.ndarray, h: np.ndarray, violated: np.ndarray) -> tuple[np.ndarray, str, str, float, int]:
    """CPO-style step for infeasible recovery: nu such that y = -H^-1 B^T nu has y^T H y = 1 (region boundary) and
    decreases every violated cost (min-norm point), else the margin-weighted total violation."""
    nu = np.zeros(Q.shape[0])
    rows = np.flatnonzero(violated)
    if rows.size == 0:
        return nu, "zero", "PIQP_SOLVED", 0.0, 0
    sub = Q[np.ix_(rows, rows)]
    alpha, status, elapsed, iters = _min_norm_point(sub)
    along = sub @ alpha  # optimality: along_j >= |point|^2 for every j, i.e. every violated cost decreases
    sq = float(alpha @ along)
    fallback = "min_norm_costs"
    # The rows are unit vectors, so sq is in [0, 1]. Below 1e-8 (a hull point of norm 1e-4) the solver's own error
    # decides the direction; and a point that fails the optimality test would not decrease every violated cost.
    if sq <= 1e-8 or float(np.min(along)) < 0.5 * sq:
        # -h = m / (n sqrt(2 eps)): each violation in units of what the region can change that cost; this direction
        # descends 1/2 sum of their squares, which is scale invariant per cost (unlike sum m_k b_k).
        alpha = -h[rows]
        sq = float(alpha @ sub @ alpha)
        fallback = "violation_sum"
        if sq <= 1e-20:
            return nu, "zero", status, elapsed, iters
    nu[rows] = alpha / np.sqrt(sq)
    return nu, fallback, status, elapsed, iters
