"""Baseline step rules (LS, Lag, CAGrad) against their definitions, with an explicit SPD H."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from test_comoga import DAMP, EPS, matrix_fvp, one_thread, primal_reference, spd  # noqa: F401 (fixture)

from legged_cmorl.algo.cagrad_lag import cagrad_step
from legged_cmorl.algo.comoga import aggregate
from legged_cmorl.algo.lag import lag_step
from legged_cmorl.algo.ls import ls_step
from legged_cmorl.algo.registry import algorithm_names, get_algorithm


def args(h, g, b, m, w):
    d = h.shape[0]
    return (torch.tensor(g), torch.tensor(b), torch.tensor(m), torch.tensor(w), matrix_fvp(h - DAMP * np.eye(d)), EPS,
            3 * d, DAMP)


def problem(seed, n=3, mcount=2, d=10):
    rng = np.random.default_rng(seed)
    return spd(rng, d), rng.normal(size=(n, d)), rng.normal(size=(mcount, d)), rng.dirichlet(np.ones(n)), rng


def test_ls_without_binding_cost_is_trpo_on_the_scalarised_gradient():
    h, g, b, w, _ = problem(0)
    res = ls_step(*args(h, g, b, np.array([-50.0, -50.0]), w))
    gw = w @ g
    nat = np.linalg.solve(h, gw)
    np.testing.assert_allclose(res.step.numpy(), np.sqrt(2 * EPS / (gw @ nat)) * nat, rtol=1e-6)
    np.testing.assert_allclose(res.predicted_objective_change, g @ res.step.numpy(), rtol=1e-10)
    assert res.predicted_objective_change.shape == (3,)


def test_ls_with_costs_matches_primal_reference():
    h, g, b, w, _ = problem(1)
    for m in (np.array([-0.01, -0.02]), np.array([0.05, -0.01])):
        res = ls_step(*args(h, g, b, m, w))
        ref, recovery = primal_reference(h, (w @ g)[None], b, m, np.array([1.0]))
        assert res.mode == ("recovery" if recovery else "normal")
        np.testing.assert_allclose(res.step.numpy(), ref, atol=2e-6)


def test_ls_is_not_scale_invariant_but_comoga_is():
    h, g, b, w, _ = problem(2)
    m = np.array([-1.0, -1.0])
    scaled = g * np.array([[100.0], [1.0], [1.0]])
    ls_a, ls_b = ls_step(*args(h, g, b, m, w)), ls_step(*args(h, scaled, b, m, w))
    co_a, co_b = aggregate(*args(h, g, b, m, w)), aggregate(*args(h, scaled, b, m, w))
    assert not np.allclose(ls_a.step.numpy(), ls_b.step.numpy(), atol=1e-4)
    np.testing.assert_allclose(co_a.step.numpy(), co_b.step.numpy(), rtol=1e-5, atol=1e-9)


def test_lag_is_comoga_on_penalised_gradients():
    h, g, b, w, _ = problem(3)
    lam = np.array([0.7, 2.0])
    res = lag_step(*args(h, g, b, np.array([0.3, -0.1]), w), multipliers=lam)  # margins do not switch modes
    ref, _ = primal_reference(h, g - lam @ b, np.zeros((0, h.shape[0])), np.zeros(0), w)
    assert res.mode == "normal"
    np.testing.assert_allclose(res.step.numpy(), ref, atol=2e-6)
    np.testing.assert_allclose(res.predicted_cost_change, b @ res.step.numpy(), rtol=1e-10)


def test_lag_larger_multiplier_lowers_the_cost():
    h, g, b, w, _ = problem(4, mcount=1)
    changes = [lag_step(*args(h, g, b, np.array([0.1]), w), multipliers=[lam]).predicted_cost_change[0]
               for lam in (0.0, 1.0, 10.0)]
    assert changes[0] > changes[1] > changes[2]


def _cagrad_reference(h_tasks: np.ndarray, c: float, grid: int = 400) -> np.ndarray:
    """Euclidean CAGrad by brute force over a simplex grid (3 tasks): d = g0 + c |g0| g_a / |g_a|."""
    g0 = h_tasks.sum(0)
    i, j = np.meshgrid(np.arange(grid + 1), np.arange(grid + 1), indexing="ij")
    keep = i + j <= grid
    alphas = np.stack([i[keep], j[keep], grid - i[keep] - j[keep]], axis=1) / grid
    ga = alphas @ h_tasks
    vals = ga @ g0 + c * np.linalg.norm(g0) * np.linalg.norm(ga, axis=1)
    best = ga[np.argmin(vals)]
    return g0 + c * np.linalg.norm(g0) * best / np.linalg.norm(best)


@pytest.mark.parametrize("c", [0.0, 0.5, 0.9])
def test_cagrad_matches_brute_force_definition_with_identity_metric(c):
    rng = np.random.default_rng(5)
    d = 6
    base = rng.normal(size=d)
    g = base + 1.2 * rng.normal(size=(3, d))  # conflicting tasks, so c matters
    b = rng.normal(size=(1, d))
    w = np.array([0.2, 0.3, 0.5])
    lam = np.array([0.4])
    eye = np.eye(d)
    res = cagrad_step(torch.tensor(g), torch.tensor(b), [0.0], torch.tensor(w), matrix_fvp(eye), EPS, 3 * d, 0.0,
                      multipliers=lam, c=c)
    u = _cagrad_reference(w[:, None] * g, c) - lam @ b
    expected = np.sqrt(2 * EPS / (u @ u)) * u
    cos = res.step.numpy() @ expected / (np.linalg.norm(res.step.numpy()) * np.linalg.norm(expected))
    assert cos > 1 - 1e-5
    assert res.kl_quadratic == pytest.approx(EPS, rel=1e-6)


def test_cagrad_c0_is_the_natural_lagrangian_step_and_skips_zero_weights():
    h, g, b, _, _ = problem(6)
    w = np.array([0.0, 0.4, 0.6])
    lam = np.array([0.3, 0.0])
    res = cagrad_step(*args(h, g, b, np.zeros(2), w), multipliers=lam, c=0.0)
    u = w @ g - lam @ b
    nat = np.linalg.solve(h, u)
    np.testing.assert_allclose(res.step.numpy(), np.sqrt(2 * EPS / (u @ nat)) * nat, rtol=1e-6)


def test_rules_registry_and_multiplier_validation():
    assert set(algorithm_names("universal")) >= {"comoga", "cagrad-lag", "lag", "ls"}
    assert [get_algorithm(n).lagrangian for n in ("comoga", "cagrad-lag", "lag", "ls")] == [False, True, True, False]
    h, g, b, w, _ = problem(7)
    with pytest.raises(ValueError, match="multipliers"):
        lag_step(*args(h, g, b, np.zeros(2), w), multipliers=[1.0])
    with pytest.raises(ValueError, match="multipliers"):
        cagrad_step(*args(h, g, b, np.zeros(2), w), multipliers=[1.0, -1.0])
    with pytest.raises(ValueError, match="preference"):
        ls_step(*args(h, g, b, np.zeros(2), np.array([0.5, 0.5, 0.5])))
