"""CoMOGA's step against an independent solve of the primal QP with an explicit SPD H, and the step's properties
(docs/algorithm.md).

The reference never sees the dual, the Gram matrix or the row normalisation: it hands the primal problem of Eq. 5/6
(x in R^D, explicit H) to scipy's SLSQP and applies the trust-region scaling itself.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.optimize import linprog, minimize

from legged_cmorl.algo.comoga import aggregate

EPS = 0.01
DAMP = 0.05


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """Tiny tensors: intra-op threads only contend with each other on the shared 2-core machine."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def spd(rng: np.random.Generator, d: int) -> np.ndarray:
    a = rng.normal(size=(d, d))
    return a @ a.T / d + 0.2 * np.eye(d)


def matrix_fvp(h: np.ndarray):
    ht = torch.tensor(h)
    return lambda v: v @ ht  # symmetric, so works row-wise on a [K, D] block too (not declared batched)


class BatchedMatrixFVP:
    batched = True

    def __init__(self, h: np.ndarray) -> None:
        self.h = torch.tensor(h)
        self.calls: list[tuple[int, ...]] = []

    def __call__(self, v: torch.Tensor) -> torch.Tensor:
        self.calls.append(tuple(v.shape))
        return v @ self.h


def primal_reference(h, g, b, m, w, eps=EPS, keep_objectives=False):
    """Eq. 5 (normal) / Eq. 6 (recovery) in the primal with SLSQP, then the shrink onto 1/2 x^T H x <= eps;
    `keep_objectives`: Eq. 5 whatever the margins (the recovery step with the objective rows kept)."""
    d = h.shape[0]
    hinv = np.linalg.inv(h)
    e = np.sqrt(2 * eps * np.einsum("id,de,ie->i", g, hinv, g))
    root = np.sqrt(2 * eps)  # solve for z = x / sqrt(2 eps): the same problem in units where |z| ~ 1
    cons = []
    recovery = np.any(m > 0)
    if not recovery or keep_objectives:
        for i in range(g.shape[0]):
            cons.append({"type": "ineq", "fun": lambda z, i=i: g[i] @ z - w[i] * e[i] / root,
                         "jac": lambda z, i=i: g[i]})
    for k in range(b.shape[0]):
        cons.append({"type": "ineq", "fun": lambda z, k=k: -m[k] / root - b[k] @ z, "jac": lambda z, k=k: -b[k]})
    res = minimize(
        lambda z: 0.5 * z @ h @ z, np.zeros(d), jac=lambda z: h @ z, constraints=cons, method="SLSQP",
        options={"ftol": 1e-13, "maxiter": 1000},
    )
    assert res.success, res.message
    res.x = res.x * root
    x = res.x
    kl = 0.5 * x @ h @ x
    if kl > eps:
        x = x * np.sqrt(eps / kl)
    return x, recovery


def region_norm(h, r):
    """sqrt(2 eps r^T H^-1 r): the most a step inside the region can change r^T x."""
    return float(np.sqrt(2 * EPS * r @ np.linalg.solve(h, r)))


def run(h, g, b, m, w, fvp=None, cg_iters=None, **options):
    d = h.shape[0]
    fvp = fvp or matrix_fvp(h - DAMP * np.eye(d))
    return aggregate(
        torch.tensor(g), torch.tensor(b), torch.tensor(m), torch.tensor(w), fvp, EPS, cg_iters or 3 * d, DAMP,
        **options,
    )


def instance(seed: int, n: int, mcount: int, d: int, margin_scale: float = 0.05):
    rng = np.random.default_rng(seed)
    h = spd(rng, d)
    g = rng.normal(size=(n, d))
    b = rng.normal(size=(mcount, d))
    m = rng.normal(scale=margin_scale, size=mcount)
    w = rng.dirichlet(np.ones(n))
    return h, g, b, m, w


def linear_feasible(h, g, b, m, w, recovery):
    """Is the linearised QP feasible? (primal LP, no trust region), to tell which case an instance exercises."""
    hinv = np.linalg.inv(h)
    e = np.sqrt(2 * EPS * np.einsum("id,de,ie->i", g, hinv, g))
    rows, rhs = [], []
    if not recovery:
        rows += list(-g)
        rhs += list(-w * e)
    rows += list(b)
    rhs += list(-m)
    res = linprog(np.zeros(h.shape[0]), A_ub=np.array(rows), b_ub=np.array(rhs), bounds=[(None, None)] * h.shape[0])
    return res.status == 0


@pytest.mark.parametrize("seed", range(24))
def test_matches_primal_reference_on_random_instances(seed):
    n = 1 + seed % 3
    mcount = seed % 4
    d = 5 + seed % 16
    h, g, b, m, w = instance(seed, n, mcount, d)
    recovery = bool(np.any(m > 0))
    if not linear_feasible(h, g, b, m, w, recovery):
        pytest.skip("infeasible linearisation: covered by the fallback tests")
    ref, _ = primal_reference(h, g, b, m, w)
    res = run(h, g, b, m, w)
    assert res.mode == ("recovery" if recovery else "normal")
    assert not res.infeasible and res.fallback == "none"
    np.testing.assert_allclose(res.step.numpy(), ref, atol=2e-5 * max(1.0, np.abs(ref).max()), rtol=1e-3)


def test_random_instances_cover_active_inactive_and_recovery():
    """The parametrised instances above must exercise each case, or the comparison proves less than it seems."""
    seen = {"active_cost": 0, "inactive_cost": 0, "recovery": 0, "scaled": 0, "unscaled": 0, "infeasible": 0}
    for seed in range(24):
        h, g, b, m, w = instance(seed, 1 + seed % 3, seed % 4, 5 + seed % 16)
        recovery = bool(np.any(m > 0))
        if not linear_feasible(h, g, b, m, w, recovery):
            seen["infeasible"] += 1
            continue
        res = run(h, g, b, m, w)
        seen["recovery"] += recovery
        seen["scaled" if res.scale < 1 else "unscaled"] += 1
        unscaled_change = res.predicted_cost_change / res.scale
        if b.shape[0]:
            active = np.isclose(unscaled_change, -m, atol=1e-6)
            seen["active_cost"] += int(active.any())
            seen["inactive_cost"] += int((~active).any())
    assert all(v > 0 for k, v in seen.items() if k != "infeasible"), seen


def test_normal_step_with_active_cost_row_hits_it_exactly():
    rng = np.random.default_rng(3)
    d = 10
    h = spd(rng, d)
    g = rng.normal(size=(2, d))
    b = g[:1] + 0.3 * rng.normal(size=(1, d))  # the cost grows with objective 0: the row binds
    m = np.array([-1e-3])
    res = run(h, g, b, m, np.array([0.8, 0.2]))
    ref, _ = primal_reference(h, g, b, m, np.array([0.8, 0.2]))
    assert res.mode == "normal" and res.cost_multipliers[0] > 0
    assert res.predicted_cost_change[0] == pytest.approx(1e-3 * res.scale, rel=1e-5)
    np.testing.assert_allclose(res.step.numpy(), ref, atol=1e-6)


def test_batched_fvp_gets_one_block_per_cg_iteration():
    h, g, b, m, w = instance(5, 3, 2, 12)
    fvp = BatchedMatrixFVP(h - DAMP * np.eye(12))
    res = run(h, g, b, m, w, fvp=fvp)
    plain = run(h, g, b, m, w)
    np.testing.assert_allclose(res.step.numpy(), plain.step.numpy(), atol=1e-10)
    assert fvp.calls[0] == (5, 12)  # all N + M right-hand sides together
    assert len(fvp.calls) == res.cg_iterations + 1  # + the KL measurement of the final step


# --------------------------------------------------------------------------------------------------------------------
# the step's four properties (docs/algorithm.md)
# --------------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(8))
def test_conflict_averse_before_and_after_scaling(seed):
    rng = np.random.default_rng(100 + seed)
    d, n = 12, 3
    h = spd(rng, d)
    base = rng.normal(size=d)
    g = base + 0.8 * rng.normal(size=(n, d))  # related but conflicting objectives
    w = rng.dirichlet(np.ones(n))
    b = rng.normal(size=(1, d))
    res = run(h, g, b, np.array([-0.5]), w)
    assert res.mode == "normal"
    after = res.predicted_objective_change
    before = after / res.scale
    assert np.all(after >= -1e-9) and np.all(before >= -1e-9)
    if not res.infeasible:  # each objective gets at least its preference share of its own best gain
        assert np.all(before >= w * res.max_improvement - 1e-7)
    assert res.kl_quadratic <= EPS * (1 + 1e-9)


def test_one_hot_without_conflict_is_the_trpo_step():
    rng = np.random.default_rng(7)
    d = 15
    h = spd(rng, d)
    g0 = rng.normal(size=d)
    g1 = h @ rng.normal(size=d)
    g1 = g1 - (g1 @ np.linalg.solve(h, g0)) / (g0 @ np.linalg.solve(h, g0)) * g0 + 0.2 * g0  # g1^T H^-1 g0 > 0
    g = np.stack([g0, g1])
    b = rng.normal(size=(1, d))
    res = run(h, g, b, np.array([-10.0]), np.array([1.0, 0.0]))  # far from the threshold: the cost row is inactive
    nat = np.linalg.solve(h, g0)
    trpo = np.sqrt(2 * EPS / (g0 @ nat)) * nat
    np.testing.assert_allclose(res.step.numpy(), trpo, rtol=1e-6, atol=1e-9)
    assert res.kl_quadratic == pytest.approx(EPS, rel=1e-6)
    assert res.predicted_objective_change[1] > 0


def conflicting_pair(d: int = 10):
    """(rng, H, [g0; g1], g0's TRPO step) with g1 conflicting with g0 in the H^-1 metric; rng goes on drawing."""
    rng = np.random.default_rng(8)
    h = spd(rng, d)
    g0 = rng.normal(size=d)
    g1 = -0.5 * g0 + 0.5 * rng.normal(size=d)
    assert g1 @ np.linalg.solve(h, g0) < 0
    nat = np.linalg.solve(h, g0)
    return rng, h, np.stack([g0, g1]), np.sqrt(2 * EPS / (g0 @ nat)) * nat


def test_one_hot_rows_with_zero_weight_still_forbid_hurting_that_objective():
    _, h, g, trpo = conflicting_pair()
    res = run(h, g, np.zeros((0, 10)), np.zeros(0), np.array([1.0, 0.0]))
    assert res.predicted_objective_change[1] >= -1e-10
    assert not np.allclose(res.step.numpy(), trpo)  # so it is not plain TRPO


def test_without_holding_unweighted_objectives_a_one_hot_step_is_that_objectives_trpo_step_under_the_costs():
    """The conflicting objective of the test above, its row left out: the natural gradient of g0 alone, to the
    region's boundary; with an active cost row, the primal reference of the QP without the weight-0 row."""
    d = 10
    rng, h, g, trpo = conflicting_pair(d)
    fvp = matrix_fvp(h - DAMP * np.eye(d))

    def step(b, m, hold):
        return aggregate(torch.tensor(g), torch.tensor(b), torch.tensor(m), torch.tensor([1.0, 0.0]), fvp, EPS,
                         3 * d, DAMP, hold_unweighted=hold)

    res = step(np.zeros((0, d)), np.zeros(0), False)
    np.testing.assert_allclose(res.step.numpy(), trpo, rtol=1e-6, atol=1e-9)
    assert res.predicted_objective_change[1] < 0  # g1 is hurt: nothing holds it now
    assert 1 in res.dropped_rows
    b = (g[0] + 0.5 * rng.normal(size=d))[None]  # the cost rises along g0's natural gradient
    assert b[0] @ trpo > 0
    m = np.array([-0.3 * region_norm(h, b[0])])
    reference, _ = primal_reference(h, g[:1], b, m, np.array([1.0]))
    held = step(b, m, True)
    free = step(b, m, False)
    np.testing.assert_allclose(free.step.numpy(), reference, rtol=1e-4, atol=1e-7)
    assert free.predicted_cost_change[0] <= -m[0] + 1e-9
    assert not np.allclose(free.step.numpy(), res.step.numpy(), atol=1e-6)  # the cost row shaped it
    assert held.predicted_objective_change[1] >= -1e-10 and not np.allclose(held.step.numpy(), reference, atol=1e-6)


@pytest.mark.parametrize("scales", [(1e3, 1.0, 1.0), (1.0, 1e-4, 7.0), (0.01, 50.0, 1e5)])
def test_scale_invariance(scales):
    h, g, b, m, w = instance(11, 3, 2, 14)
    m = np.array([-0.02, -0.3])
    res = run(h, g, b, m, w)
    scaled = run(h, g * np.asarray(scales)[:, None], b, m, w)
    np.testing.assert_allclose(scaled.step.numpy(), res.step.numpy(), rtol=1e-5, atol=1e-9)
    assert res.mode == scaled.mode == "normal"


@pytest.mark.parametrize("seed", range(6))
def test_recovery_decreases_every_violated_cost(seed):
    rng = np.random.default_rng(200 + seed)
    d = 12
    h = spd(rng, d)
    g = rng.normal(size=(2, d))
    b = rng.normal(size=(3, d))
    m = np.array([0.05, -0.01, 0.2]) * (seed + 1)
    res = run(h, g, b, m, np.array([0.5, 0.5]))
    assert res.mode == "recovery"
    assert np.all(res.predicted_cost_change[m > 0] < 0)
    assert res.objective_multipliers.tolist() == [0.0, 0.0]  # objectives play no part in recovery


# --------------------------------------------------------------------------------------------------------------------
# Recovery with the objective rows kept (comoga.recovery_objectives)
# --------------------------------------------------------------------------------------------------------------------
def largest_target_share(h, g, b, m, w):
    """Brute-force reference: max t in [0, 1] such that some x with 1/2 x^T H x <= eps meets g_i^T x >= t w_i e_i
    and b_k^T x <= -m_k (SLSQP over (z, t), x = sqrt(2 eps) z)."""
    d = h.shape[0]
    e = np.array([region_norm(h, gi) for gi in g])
    root = np.sqrt(2 * EPS)
    cons = [{"type": "ineq", "fun": lambda v: 1.0 - v[:d] @ h @ v[:d]}]
    cons += [{"type": "ineq", "fun": lambda v, i=i: g[i] @ v[:d] - v[d] * w[i] * e[i] / root} for i in range(len(g))]
    cons += [{"type": "ineq", "fun": lambda v, k=k: -m[k] / root - b[k] @ v[:d]} for k in range(len(b))]
    res = minimize(lambda v: -v[d], np.zeros(d + 1), constraints=cons, bounds=[(None, None)] * d + [(0.0, 1.0)],
                   method="SLSQP", options={"ftol": 1e-13, "maxiter": 2000})
    assert res.success, res.message
    return float(res.x[d])


def recovery_instance(seed: int, share: float):
    """Two objectives, a cost violated by `share` of what the region can lower it by, one satisfied cost."""
    rng = np.random.default_rng(300 + seed)
    d = 12
    h = spd(rng, d)
    g = rng.normal(size=(2, d))
    b = rng.normal(size=(2, d))
    b[0] -= 0.5 * g[0]  # lowering the violated cost helps objective 0 a little, so the rows are not orthogonal
    m = np.array([share * region_norm(h, b[0]), -0.5 * region_norm(h, b[1])])
    return h, g, b, m, np.array([0.7, 0.3])


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("share", [0.05, 0.3, 0.7])
def test_recovery_keeping_objectives_gives_them_what_the_region_has_left(seed, share):
    """A violated cost with the objectives kept: the largest share t of the objectives' targets that fits the
    region beside restoring every cost row (brute-force reference), and the minimum-norm step there (primal
    reference); the violated cost falls back to its threshold, to first order, and every objective rises."""
    h, g, b, m, w = recovery_instance(seed, share)
    t = largest_target_share(h, g, b, m, w)
    reference, recovery = primal_reference(h, g, b, m, t * w, keep_objectives=True)
    res = run(h, g, b, m, w, recovery_objectives=True)
    assert recovery and res.mode == "recovery" and not res.infeasible and res.fallback == "none"
    assert res.relaxation == pytest.approx(t, abs=1e-5)
    np.testing.assert_allclose(res.step.numpy(), reference, atol=1e-4 * np.abs(reference).max(), rtol=1e-3)
    assert res.predicted_cost_change[0] <= -m[0] * (1 - 1e-6)
    assert np.all(res.predicted_objective_change > 0)
    if t < 1 - 1e-4:
        assert res.kl_quadratic == pytest.approx(EPS, rel=1e-5)  # the region is used up
    paper = run(h, g, b, m, w)
    assert paper.objective_multipliers.tolist() == [0.0, 0.0]
    assert not np.allclose(paper.step.numpy(), res.step.numpy(), atol=1e-6)


def test_recovery_keeping_objectives_cases_cover_full_partial_and_no_share():
    """The instances above take every branch of the bisection, or the comparison proves less than it seems."""
    shares = {largest_target_share(*recovery_instance(seed, share)) for seed in range(4) for share in (0.05, 0.7)}
    assert max(shares) == pytest.approx(1.0) and any(0.01 < t < 0.99 for t in shares), shares


def test_recovery_keeping_objectives_is_the_papers_step_where_the_recovery_needs_the_whole_region():
    """A violation larger than the region can undo: no room for the objectives, so the paper's recovery step."""
    h, g, b, m, w = recovery_instance(0, 1.5)
    res = run(h, g, b, m, w, recovery_objectives=True)
    paper = run(h, g, b, m, w)
    assert res.mode == paper.mode == "recovery" and paper.fallback == "none"
    assert res.fallback == "costs_only" and res.relaxation == 0.0 and not res.infeasible
    np.testing.assert_allclose(res.step.numpy(), paper.step.numpy(), rtol=1e-9, atol=1e-12)
    assert res.predicted_cost_change[0] < 0


def test_recovery_keeping_objectives_holds_the_invariants_on_degenerate_instances():
    """Whatever path: finite and inside the region; where the objectives were kept (fallback "none") no objective
    falls and every cost row with a gradient holds (each violated cost back to its threshold, to first order);
    otherwise the paper's step or its fallbacks."""
    seen = set()
    for seed in range(150):
        h, g, b, m, w = _degenerate_instance(seed)
        if not np.any(m > 0):
            continue
        res = run(h, g, b, m, w, recovery_objectives=True)
        paper = run(h, g, b, m, w)
        x = res.step.numpy()
        seen.add(res.fallback)
        assert res.mode == "recovery" and 0.0 <= res.relaxation <= 1.0, seed
        assert np.all(np.isfinite(x)) and 0.5 * x @ h @ x <= EPS * (1 + 1e-6), seed
        if res.fallback == "none":
            has_gradient = np.abs(b).sum(1) > 0
            # relative to the step, and to the most the region can change each objective (e_i): a step of
            # rounding size (t = 0 at a Pareto-stationary point) points anywhere
            tol = 1e-8 * (np.linalg.norm(g, axis=1) * np.linalg.norm(x) + [region_norm(h, gi) for gi in g]) + 1e-12
            assert np.all(g @ x >= -tol), seed
            bound = -m + 1e-6 * (1 + np.abs(m))
            assert np.all((b @ x)[has_gradient] <= bound[has_gradient]), seed
        else:
            np.testing.assert_allclose(x, paper.step.numpy(), rtol=1e-9, atol=1e-12)
    assert {"none", "costs_only"} <= seen, seen


# --------------------------------------------------------------------------------------------------------------------
# Infeasible linearisations
# --------------------------------------------------------------------------------------------------------------------
def test_recovery_infeasible_uses_min_norm_step_that_decreases_violated_costs():
    rng = np.random.default_rng(21)
    d = 10
    h = spd(rng, d)
    g = rng.normal(size=(2, d))
    b0 = rng.normal(size=d)
    b1 = rng.normal(size=d)
    b2 = -(b0 + b1)  # a satisfied cost that the others' decrease pushes up by as much
    b = np.stack([b0, b1, 5 * b2])
    m = np.array([0.5, 0.4, -1e-4])
    assert not linear_feasible(h, g, b, m, None, True)
    res = run(h, g, b, m, np.array([0.5, 0.5]))
    assert res.mode == "recovery" and res.infeasible and res.fallback == "min_norm_costs"
    assert np.all(res.predicted_cost_change[:2] < 0)
    assert res.kl_quadratic == pytest.approx(EPS, rel=1e-6)  # CPO-style: all the way to the region boundary
    # the direction is the min-norm point of the normalised violated gradients' hull (brute force on the simplex)
    hinv = np.linalg.inv(h)
    unit = b[:2] / np.sqrt(np.einsum("id,de,ie->i", b[:2], hinv, b[:2]))[:, None]
    ts = np.linspace(0, 1, 20001)
    pts = ts[:, None] * unit[0] + (1 - ts[:, None]) * unit[1]
    best = pts[np.argmin(np.einsum("td,de,te->t", pts, hinv, pts))]
    direction = -hinv @ best
    step = res.step.numpy()
    cos = step @ h @ direction / np.sqrt((step @ h @ step) * (direction @ h @ direction))
    assert cos > 1 - 1e-6


def test_recovery_with_opposed_violated_costs_decreases_total_violation():
    rng = np.random.default_rng(22)
    d = 8
    h = spd(rng, d)
    b0 = rng.normal(size=d)
    b = np.stack([b0, -2.0 * b0])  # no direction decreases both
    m = np.array([0.3, 0.1])
    res = run(h, rng.normal(size=(1, d)), b, m, np.array([1.0]))
    assert res.infeasible and res.fallback == "violation_sum"
    # it descends 1/2 sum_k (m_k / n_k)^2, the violations in units of the cost's H^-1 gradient norm n_k
    n2 = np.einsum("id,de,ie->i", b, np.linalg.inv(h), b)
    assert (m / n2) @ res.predicted_cost_change < 0
    assert res.kl_quadratic == pytest.approx(EPS, rel=1e-6)


def test_normal_infeasible_relaxes_objective_targets_against_primal_lp():
    rng = np.random.default_rng(23)
    d = 9
    h = spd(rng, d)
    g = rng.normal(size=(2, d))
    w = np.array([0.3, 0.7])
    # Without cost rows the targets are homogeneous (any common ascent direction can be stretched to meet them), so
    # normal-mode infeasibility needs a cost that grows with both objectives and little slack left.
    b = 0.5 * (g[0] + g[1])[None]  # exactly dependent: generic rows in D > 3 would always be feasible
    m = np.array([-0.02])
    assert not linear_feasible(h, g, b, m, w, False)
    res = run(h, g, b, m, w)
    assert res.mode == "normal" and res.infeasible and res.fallback == "relaxed_objectives"
    # independent t*: max t s.t. g_i^T x >= t w_i e_i, b^T x <= -m, as an LP in x
    e = np.sqrt(2 * EPS * np.einsum("id,de,ie->i", g, np.linalg.inv(h), g))
    a_ub = np.vstack([np.c_[-g, (w * e)[:, None]], np.c_[b, np.zeros((1, 1))]])
    lp = linprog(np.r_[np.zeros(d), -1.0], A_ub=a_ub, b_ub=np.r_[0.0, 0.0, -m], bounds=[(None, None)] * d + [(0, 1)])
    assert res.relaxation == pytest.approx(lp.x[-1], rel=1e-5)
    assert 0 < res.relaxation < 1
    # At t* the summed objective rows meet the cost row, so both objective rows hold with equality: the step is the
    # min-H-norm solution of g_i^T x = t* w_i e_i (closed form, no solver).
    target = lp.x[-1] * w * e
    hinv_g = np.linalg.solve(h, g.T)
    ref = hinv_g @ np.linalg.solve(g @ hinv_g, target)
    np.testing.assert_allclose(res.step.numpy(), ref, rtol=1e-4, atol=1e-8)
    assert np.all(res.predicted_objective_change >= -1e-9)  # still conflict-averse


def test_exactly_opposed_objectives_are_pareto_stationary():
    rng = np.random.default_rng(24)
    h = spd(rng, 6)
    g0 = rng.normal(size=6)
    res = run(h, np.stack([g0, -3 * g0]), np.zeros((0, 6)), np.zeros(0), np.array([0.4, 0.6]))
    assert res.fallback == "pareto_stationary" and res.infeasible
    assert float(res.step.abs().max()) == 0.0


# --------------------------------------------------------------------------------------------------------------------
# Degenerate and bad input
# --------------------------------------------------------------------------------------------------------------------
def test_zero_objective_gradient_is_dropped_and_harmless():
    rng = np.random.default_rng(30)
    d = 8
    h = spd(rng, d)
    g = np.stack([rng.normal(size=d), np.zeros(d)])
    res = run(h, g, np.zeros((0, d)), np.zeros(0), np.array([0.5, 0.5]))
    assert res.dropped_rows == [1] and res.max_improvement[1] == 0
    nat = np.linalg.solve(h, g[0])
    expected = 0.5 * np.sqrt(2 * EPS / (g[0] @ nat)) * nat  # one objective, target w_0 e_0: half the TRPO step
    np.testing.assert_allclose(res.step.numpy(), expected, rtol=1e-6)


def test_all_zero_objectives_give_zero_step():
    h = spd(np.random.default_rng(31), 5)
    res = run(h, np.zeros((2, 5)), np.zeros((0, 5)), np.zeros(0), np.array([0.5, 0.5]))
    assert float(res.step.abs().max()) == 0.0 and res.mode == "normal"


def test_preference_with_zero_weight_and_single_objective_and_no_constraints():
    h, g, _, _, _ = instance(32, 1, 0, 7)
    res = aggregate(torch.tensor(g), None, None, [1.0], matrix_fvp(h - DAMP * np.eye(7)), EPS, 21, DAMP)
    nat = np.linalg.solve(h, g[0])
    np.testing.assert_allclose(res.step.numpy(), np.sqrt(2 * EPS / (g[0] @ nat)) * nat, rtol=1e-6)
    assert res.cost_multipliers.shape == (0,) and res.predicted_cost_change.shape == (0,)


def test_violated_cost_with_zero_gradient_is_flagged():
    h, g, b, _, _ = instance(33, 2, 2, 7)
    b[1] = 0.0
    res = run(h, g, b, np.array([-0.1, 0.2]), np.array([0.5, 0.5]))
    assert res.mode == "recovery" and res.infeasible and 3 in res.dropped_rows


@pytest.mark.parametrize(
    "field,kwargs,match",
    [
        ("obj_grads", {"obj_grads": torch.tensor([[np.nan, 0.0, 1.0]])}, "obj_grads"),
        ("con_grads", {"con_grads": torch.tensor([[0.0, np.inf, 1.0]])}, "con_grads"),
        ("con_margins", {"con_margins": [np.nan]}, "con_margins"),
        ("con_margins", {"con_margins": [0.1, 0.2]}, "con_margins: expected 1"),
        ("preference", {"preference": [0.5, 0.5]}, "preference: expected 1"),
        ("preference", {"preference": [0.7]}, "simplex"),
        ("preference", {"preference": [np.nan]}, "preference"),
        ("con_grads", {"con_grads": torch.ones(1, 4)}, "con_grads: expected D=3"),
        ("max_kl", {"max_kl": 0.0}, "max_kl"),
        ("cg_iters", {"cg_iters": 0}, "cg_iters"),
        ("damping", {"damping": -1.0}, "damping"),
    ],
)
def test_bad_input_names_the_argument(field, kwargs, match):
    args = {
        "obj_grads": torch.ones(1, 3),
        "con_grads": torch.ones(1, 3),
        "con_margins": [-0.1],
        "preference": [1.0],
        "fisher_vp": lambda v: v,
        "max_kl": 0.01,
        "cg_iters": 5,
        "damping": 0.1,
    }
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        aggregate(**args)


def test_nonfinite_fisher_products_are_reported():
    def bad_fvp(v):
        return v * float("nan")

    with pytest.raises(ValueError, match="fisher_vp"):
        aggregate(torch.ones(1, 3), None, None, [1.0], bad_fvp, 0.01, 5, 0.1)


def test_duplicate_objective_gradients_take_the_larger_share():
    """Identical (or positively scaled) rows make the dual degenerate; the primal answer is max(w) of TRPO's step."""
    rng = np.random.default_rng(40)
    d = 9
    h = spd(rng, d)
    g0 = rng.normal(size=d)
    nat = np.linalg.solve(h, g0)
    trpo = np.sqrt(2 * EPS / (g0 @ nat)) * nat
    for factor in (1.0, 5.0):
        res = run(h, np.stack([g0, factor * g0]), np.zeros((0, d)), np.zeros(0), np.array([0.3, 0.7]))
        assert not res.infeasible
        np.testing.assert_allclose(res.step.numpy(), 0.7 * trpo, rtol=1e-6)


def test_many_objectives_and_constraints_match_primal_reference():
    h, g, b, m, w = instance(41, 5, 8, 20, margin_scale=0.02)
    m = -np.abs(m)
    ref, _ = primal_reference(h, g, b, m, w)
    res = run(h, g, b, m, w)
    assert res.mode == "normal" and not res.infeasible
    np.testing.assert_allclose(res.step.numpy(), ref, atol=2e-5 * np.abs(ref).max())


def test_off_simplex_two_objectives_and_negative_entry():
    with pytest.raises(ValueError, match="preference"):
        aggregate(torch.ones(2, 3), None, None, [1.2, -0.2], lambda v: v, 0.01, 5, 0.1)


def test_plan_step_is_a_function_of_the_gram_matrix_alone():
    """What data-parallel ranks would call after all-reducing: coefficients on H^-1 r_j reproduce aggregate's step."""
    from legged_cmorl.algo.dual_qp import plan_step

    h, g, b, m, w = instance(50, 2, 2, 11)
    m = np.array([-0.05, -0.01])
    rows = np.vstack([g, b])
    hinv_rows = np.linalg.solve(h, rows.T).T
    plan = plan_step(rows @ hinv_rows.T, 2, m, w, EPS)
    step = plan.coefficients @ hinv_rows
    kl = 0.5 * step @ h @ step
    assert plan.kl_estimate == pytest.approx(kl, rel=1e-9)
    step *= min(1.0, np.sqrt(EPS / kl))
    np.testing.assert_allclose(step, run(h, g, b, m, w).step.numpy(), rtol=1e-6, atol=1e-10)
    with pytest.raises(ValueError, match="gram"):
        plan_step(np.eye(3), 2, m, w, EPS)


def _degenerate_instance(seed: int):
    """Random sizes with zero rows, duplicated or opposed rows and scales from 1e-6 to 1e6."""
    rng = np.random.default_rng(seed)
    d, n, mcount = int(rng.integers(2, 15)), int(rng.integers(1, 5)), int(rng.integers(0, 5))
    h = spd(rng, d)
    rows = rng.normal(size=(n + mcount, d))
    for j in range(n + mcount):
        r = rng.random()
        if r < 0.1:
            rows[j] = 0
        elif r < 0.25:
            rows[j] = rows[rng.integers(0, n + mcount)] * rng.choice([-1, 1]) * 10 ** rng.uniform(-3, 3)
        elif r < 0.35:
            rows[j] *= 10 ** rng.uniform(-6, 6)
    m = rng.normal(scale=0.1, size=mcount) * (rng.random() < 0.7)
    w = rng.dirichlet(np.ones(n) * 0.5) if rng.random() < 0.7 else np.eye(n)[rng.integers(n)]
    return h, rows[:n], rows[n:], m, w


def test_invariants_hold_on_degenerate_random_instances():
    """Whatever path is taken: finite, inside the region; normal steps conflict-averse and safe to first order;
    recovery steps (as posed or min-norm) decrease every violated cost that has a gradient."""
    seen = set()
    for seed in range(150):
        h, g, b, m, w = _degenerate_instance(seed)
        res = run(h, g, b, m, w)
        x = res.step.numpy()
        seen.add(res.fallback)
        assert np.all(np.isfinite(x)) and 0.5 * x @ h @ x <= EPS * (1 + 1e-6), seed
        if res.mode == "normal":
            tol = 1e-8 * np.linalg.norm(g, axis=1) * np.linalg.norm(x) + 1e-12
            assert np.all(g @ x >= -tol), seed
            assert np.all(b @ x <= -m * res.scale + 1e-7 * (1 + np.abs(m))), seed
        elif res.fallback in ("none", "min_norm_costs"):
            fixable = (m > 0) & (np.abs(b).sum(1) > 0)
            assert np.all(b[fixable] @ x < 0), seed
    assert {"none", "pareto_stationary", "relaxed_objectives", "min_norm_costs"} <= seen, seen


def test_the_trainers_step_rule_takes_hold_unweighted_objectives_from_the_config():
    """`comoga.hold_unweighted_objectives` reaches the step: the registered rule on `conflicting_pair`."""
    from legged_cmorl.algo.comoga_config import ComogaConfig
    from legged_cmorl.algo.registry import get_algorithm

    d = 10
    _, h, g, trpo = conflicting_pair(d)
    fvp = matrix_fvp(h - DAMP * np.eye(d))
    for hold in (True, False):
        rule = get_algorithm("comoga").step_rule(ComogaConfig(hold_unweighted_objectives=hold), torch.zeros(0))
        res = rule(torch.tensor(g), None, None, [1.0, 0.0], fvp, max_kl=EPS, cg_iters=3 * d, damping=DAMP)
        assert np.allclose(res.step.numpy(), trpo, rtol=1e-6, atol=1e-9) is not hold


def config_rule_on_a_recovery(**settings):
    """The trainer's CoMOGA step rule built from `ComogaConfig(**settings)`, on recovery_instance(0, 0.3)."""
    from legged_cmorl.algo.comoga_config import ComogaConfig
    from legged_cmorl.algo.registry import get_algorithm

    h, g, b, m, w = recovery_instance(0, 0.3)
    fvp = matrix_fvp(h - DAMP * np.eye(h.shape[0]))
    rule = get_algorithm("comoga").step_rule(ComogaConfig(**settings), torch.zeros(0))
    return rule(torch.tensor(g), torch.tensor(b), torch.tensor(m), w.tolist(), fvp, max_kl=EPS,
                cg_iters=3 * h.shape[0], damping=DAMP)


def test_the_trainers_step_rule_takes_recovery_objectives_from_the_config():
    """`comoga.recovery_objectives` reaches the step: with a violated cost the objectives get multipliers only
    when it is on."""
    for keep in (True, False):
        res = config_rule_on_a_recovery(recovery_objectives=keep)
        assert res.mode == "recovery" and bool(np.all(res.objective_multipliers > 0)) is keep
