"""`aggregate(extend_to_boundary=True)`: the QP solution taken as a direction and lengthened to the trust region.

Checked against the independent primal solve of tests/test_comoga.py: same direction, quadratic KL on the boundary
unless a linearised cost row stops it first, and then exactly on that row; every QP constraint still holds.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from test_comoga import (
    DAMP,
    EPS,
    config_rule_on_a_recovery,
    instance,
    linear_feasible,
    matrix_fvp,
    primal_reference,
    recovery_instance,
    run,
)

from legged_cmorl.algo.comoga import aggregate, boundary_scale


def run_extended(h, g, b, m, w):
    d = h.shape[0]
    return aggregate(torch.tensor(g), torch.tensor(b), torch.tensor(m), torch.tensor(w),
                     matrix_fvp(h - DAMP * np.eye(d)), EPS, 3 * d, DAMP, extend_to_boundary=True)


@pytest.mark.parametrize("seed", range(16))
def test_extended_step_is_the_qp_direction_on_the_boundary_and_still_feasible(seed):
    n, mcount, d = 1 + seed % 3, seed % 4, 6 + seed % 10
    h, g, b, m, w = instance(seed, n, mcount, d)
    recovery = bool(np.any(m > 0))
    if not linear_feasible(h, g, b, m, w, recovery):
        pytest.skip("infeasible linearisation: the fallbacks are covered in tests/test_comoga.py")
    ref, _ = primal_reference(h, g, b, m, w)
    step = run_extended(h, g, b, m, w).step.numpy()

    cosine = step @ ref / (np.linalg.norm(step) * np.linalg.norm(ref))
    assert cosine == pytest.approx(1.0, abs=1e-6)
    assert np.linalg.norm(step) >= np.linalg.norm(ref) * (1 - 1e-6)  # never shorter than the QP's own step

    kl = 0.5 * step @ h @ step
    assert kl <= EPS * (1 + 1e-6)
    cost_after = m + b @ step
    satisfied_before = m + b @ ref <= 1e-9
    assert np.all(cost_after[satisfied_before] <= 1e-7)  # no linearised cost row pushed past its threshold
    if kl < EPS * (1 - 1e-6):  # stopped early: only a cost row that became tight may be the reason
        assert np.any(np.isclose(cost_after[satisfied_before], 0.0, atol=1e-7))
    if not recovery:
        assert np.all(g @ step >= -1e-9)  # conflict-averse
        if 0.5 * ref @ h @ ref < EPS * (1 - 1e-9):  # the QP's own step fitted the region: its shares still hold
            e = np.sqrt(2 * EPS * np.einsum("id,de,ie->i", g, np.linalg.inv(h), g))
            assert np.all(g @ step >= w * e - 1e-7)


def test_spread_preference_step_reaches_the_region_that_the_bare_qp_step_leaves_unused():
    """Two aligned objectives at w = (0.5, 0.5): the minimum-norm step uses a quarter of the region, the extended
    one all of it, in the same direction."""
    rng = np.random.default_rng(0)
    d = 8
    h = np.eye(d)
    g = np.stack([np.ones(d), np.ones(d)]) + 0.01 * rng.normal(size=(2, d))
    b = np.zeros((0, d))
    m = np.zeros(0)
    w = np.array([0.5, 0.5])
    bare = aggregate(torch.tensor(g), torch.tensor(b), torch.tensor(m), torch.tensor(w),
                     matrix_fvp(h - DAMP * np.eye(d)), EPS, 3 * d, DAMP)
    extended = run_extended(h, g, b, m, w)
    assert bare.kl_quadratic == pytest.approx(0.25 * EPS, rel=0.05)
    assert extended.kl_quadratic == pytest.approx(EPS, rel=1e-6)
    assert extended.scale == pytest.approx(np.sqrt(EPS / bare.kl_quadratic), rel=1e-6)


@pytest.mark.parametrize("offset", [-4e-12, -1e-13, 0.0, 1e-13, 1e-12, 4e-12])
def test_a_row_on_its_limit_up_to_rounding_stops_the_step(offset):
    """margin + change = rounding noise of either sign: the row is held, so the step stops on it (s = 1 up to that
    noise) instead of being lengthened to the region boundary (s = sqrt(2) here)."""
    for unit in (1.0, 1e-6):  # the tolerance is relative to the row's own scale
        s = boundary_scale(0.005, 0.01, np.array([unit * (0.1 + offset)]), np.array([-unit * 0.1]))
        assert s == pytest.approx(1.0, abs=1e-10)


def test_rows_off_their_limit_keep_their_meaning():
    full = np.sqrt(2.0)  # kl 0.005 of a 0.01 region
    assert boundary_scale(0.005, 0.01, np.array([0.05]), np.array([-0.1])) == pytest.approx(full)  # slack: cap 2
    assert boundary_scale(0.005, 0.01, np.array([0.08]), np.array([-0.1])) == pytest.approx(1.25)  # cap 1.25
    # violated at s = 1 by a real amount (the QP could not hold it): it does not stop the step, as before
    assert boundary_scale(0.005, 0.01, np.array([0.11]), np.array([-0.1])) == pytest.approx(full)
    assert boundary_scale(0.005, 0.01, np.array([-0.3]), np.array([-0.1])) == pytest.approx(full)  # falling cost


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_a_qp_step_that_ends_on_a_cost_row_is_never_lengthened_across_it(dtype):
    """Random normal-mode problems whose QP step lies on a cost row (a positive cost multiplier): the extended step
    keeps every such row within rounding of its threshold (before the tolerance, a third of them crossed it)."""
    rtol = 1e-9 if dtype == torch.float64 else 1e-4
    on_a_row = 0
    for seed in range(150):
        n, mcount, d = 1 + seed % 3, 1 + seed % 4, 6 + seed % 10
        h, g, b, m, w = instance(seed, n, mcount, d)
        m = -np.abs(m)
        args = (torch.tensor(g).to(dtype), torch.tensor(b).to(dtype), torch.tensor(m), torch.tensor(w),
                matrix_fvp(torch.tensor(h - DAMP * np.eye(d)).to(dtype).numpy()), EPS, 3 * d, DAMP)
        bare = aggregate(*args)
        if bare.infeasible or bare.scale != 1.0 or not np.any(bare.cost_multipliers > 1e-9):
            continue
        on_a_row += 1
        active = bare.cost_multipliers > 1e-9
        extended = aggregate(*args, extend_to_boundary=True).step.double().numpy()
        after = (m + b @ extended)[active]
        scale = np.maximum(np.abs(m), np.abs(b @ bare.step.double().numpy()))[active]
        assert np.all(after <= rtol * scale), (seed, after / scale)
    assert on_a_row >= 30  # the property was exercised


# --------------------------------------------------------------------------------------------------------------------
# Recovery steps kept at the QP's minimum-norm solution (comoga.extend_recovery_steps = false)
# --------------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("share", [0.05, 0.3, 0.7])
def test_an_unextended_recovery_step_is_the_papers_step_and_stops_at_the_threshold(seed, share):
    """A violated cost with extension on for normal steps only: the step is the paper's recovery step, the QP's
    minimum-norm solution (primal reference), the violated cost falls to its threshold to first order and no
    further, and the step stays inside the region; the extended recovery step has the same direction, is
    lengthened until the region's boundary or the satisfied cost's row stops it, and lowers the violated cost
    further."""
    h, g, b, m, w = recovery_instance(seed, share)
    reference, recovery = primal_reference(h, g, b, m, w)
    plain = run(h, g, b, m, w, extend_to_boundary=True, extend_recovery=False)
    extended = run(h, g, b, m, w, extend_to_boundary=True)
    assert recovery and plain.mode == extended.mode == "recovery" and not plain.infeasible
    np.testing.assert_allclose(plain.step.numpy(), reference, atol=1e-4 * np.abs(reference).max(), rtol=1e-3)
    assert plain.predicted_cost_change[0] == pytest.approx(-m[0], rel=1e-6)
    assert plain.scale == 1.0 and plain.kl_quadratic == pytest.approx(share**2 * EPS, rel=1e-3)
    assert extended.scale > 1.0 and extended.predicted_cost_change[0] < -m[0] * (1 + 1e-3)
    on_boundary = extended.kl_quadratic == pytest.approx(EPS, rel=1e-6)
    assert on_boundary or m[1] + extended.predicted_cost_change[1] == pytest.approx(0.0, abs=1e-9)
    cosine = plain.step.numpy() @ extended.step.numpy() / (plain.step.norm() * extended.step.norm()).item()
    assert cosine == pytest.approx(1.0, abs=1e-9)


def test_unextended_recovery_leaves_normal_steps_as_they_are():
    """Without a violated cost the setting changes nothing, bit for bit."""
    for seed in range(24):
        n, mcount, d = 1 + seed % 3, seed % 4, 6 + seed % 10
        h, g, b, m, w = instance(seed, n, mcount, d)
        m = -np.abs(m)
        plain = run(h, g, b, m, w, extend_to_boundary=True, extend_recovery=False)
        extended = run(h, g, b, m, w, extend_to_boundary=True)
        assert plain.mode == "normal" and torch.equal(plain.step, extended.step)


def test_the_trainers_step_rule_takes_extend_recovery_steps_from_the_config():
    for extend in (True, False):
        res = config_rule_on_a_recovery(extend_recovery_steps=extend)
        assert res.mode == "recovery" and (res.scale > 1.0) is extend
