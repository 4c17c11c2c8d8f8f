"""Fisher-vector products and CG on a tiny real UniversalActor, against a dense Fisher built by autograd."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch.func import functional_call

from legged_cmorl.algo.comoga import aggregate
from legged_cmorl.algo.fisher import (
    GaussianFisher,
    KLHessianFisher,
    conjugate_gradient,
    flat_grad,
    flat_params,
    make_fisher_vp,
    num_params,
    set_flat_params,
    solve_many,
)
from legged_cmorl.algo.modules import UniversalActor


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """Tiny tensors: intra-op threads only contend with each other on the shared 2-core machine (40x slower)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def tiny_actor(seed: int = 0, hidden=(6, 5)) -> tuple[UniversalActor, torch.Tensor, torch.Tensor]:
    torch.manual_seed(seed)
    actor = UniversalActor(obs_dim=4, num_objectives=2, action_dim=3, hidden=list(hidden), activation="tanh").double()
    with torch.no_grad():  # a non-trivial point: larger last layer, unequal stds, a non-identity normaliser
        actor.mean_net[-1].weight.normal_(0, 0.5)
        actor.log_std.copy_(torch.tensor([-0.3, 0.1, 0.4]))
        actor.normalizer._mean.fill_(0.2)
        actor.normalizer._std.fill_(1.5)
    obs = torch.randn(64, 4, dtype=torch.float64)  # 64 x 3 mean outputs > D: a full-rank Fisher
    pref = torch.distributions.Dirichlet(torch.ones(2, dtype=torch.float64)).sample((64,))
    return actor, obs, pref


def mean_kl_of_flat(actor, obs, pref):
    """theta -> mean_s sum_a KL(pi_old || pi_theta), pi_old frozen at the actor's current parameters."""
    names = [n for n, _ in actor.named_parameters()]
    shapes = [p.shape for _, p in actor.named_parameters()]
    sizes = [p.numel() for _, p in actor.named_parameters()]
    buffers = dict(actor.named_buffers())
    with torch.no_grad():
        old = actor.distribution(obs, pref)
        old = torch.distributions.Normal(old.mean.clone(), old.stddev.clone())

    def kl(theta: torch.Tensor) -> torch.Tensor:
        params = {n: t.view(s) for n, t, s in zip(names, torch.split(theta, sizes), shapes)}
        mean = functional_call(actor, {**params, **buffers}, (obs, pref))
        new = torch.distributions.Normal(mean, params["log_std"].exp().expand_as(mean))
        return torch.distributions.kl_divergence(old, new).sum(-1).mean()

    return kl


@pytest.fixture(scope="module")
def setup():
    actor, obs, pref = tiny_actor()
    theta = flat_params(actor)
    kl = mean_kl_of_flat(actor, obs, pref)
    dense = torch.autograd.functional.hessian(kl, theta)
    return actor, obs, pref, theta, kl, dense


@pytest.mark.parametrize("cls", [GaussianFisher, KLHessianFisher])
def test_fvp_equals_dense_fisher(setup, cls):
    actor, obs, pref, theta, _, dense = setup
    fvp = cls(actor, obs, pref)
    v = torch.randn(5, theta.numel(), dtype=torch.float64)
    torch.testing.assert_close(fvp(v), v @ dense, rtol=1e-9, atol=1e-11)
    torch.testing.assert_close(fvp(v[0]), dense @ v[0], rtol=1e-9, atol=1e-11)


def test_generic_torch_func_path_for_non_mlp_actors():
    """An actor whose mean net is not Linear + elementwise (here a LayerNorm inside) uses the torch.func path."""
    actor, obs, pref = tiny_actor(6)
    layers = list(actor.mean_net.children())
    actor.mean_net = torch.nn.Sequential(layers[0], torch.nn.LayerNorm(6).double(), *layers[1:])
    fvp = GaussianFisher(actor, obs, pref)
    assert fvp._layers is None
    v = torch.randn(3, num_params(actor), dtype=torch.float64)
    torch.testing.assert_close(fvp(v), KLHessianFisher(actor, obs, pref)(v), rtol=1e-9, atol=1e-11)


def test_dense_fisher_is_the_gaussian_closed_form(setup):
    """Sanity of the reference itself: the log-std block is 2 I and decoupled from the mean parameters."""
    actor, *_, dense = setup
    idx = [n for n, _ in actor.named_parameters()].index("log_std")
    assert idx == 0  # log_std is registered on the actor itself, so it comes first in named_parameters
    torch.testing.assert_close(dense[:3, :3], 2 * torch.eye(3, dtype=torch.float64))
    assert float(dense[:3, 3:].abs().max()) < 1e-12


def test_fvp_matches_finite_differences_of_kl_gradient(setup):
    actor, obs, pref, theta, kl, _ = setup
    fvp = make_fisher_vp(actor, obs, pref)
    v = torch.randn(theta.numel(), dtype=torch.float64)
    step = 1e-5

    def grad_at(t):
        t = t.clone().requires_grad_(True)
        return torch.autograd.grad(kl(t), t)[0]

    fd = (grad_at(theta + step * v) - grad_at(theta - step * v)) / (2 * step)
    torch.testing.assert_close(fvp(v), fd, rtol=1e-6, atol=1e-8)


def test_cg_matches_dense_solve_with_true_fisher(setup):
    actor, obs, pref, theta, _, dense = setup
    d = theta.numel()
    damping = 0.05
    rhs = torch.randn(4, d, dtype=torch.float64)
    res = solve_many(make_fisher_vp(actor, obs, pref), rhs, iters=4 * d, damping=damping, rtol=1e-12)
    exact = torch.linalg.solve(dense + damping * torch.eye(d, dtype=torch.float64), rhs.T).T
    torch.testing.assert_close(res.solutions, exact, rtol=1e-7, atol=1e-8)
    assert float(res.relative_residuals.max()) <= 1e-10
    true_resid = rhs - (res.solutions @ dense + damping * res.solutions)
    assert float((true_resid.norm(dim=1) / rhs.norm(dim=1)).max()) < 1e-8


def test_batched_cg_equals_single_solves():
    torch.manual_seed(1)
    a = torch.randn(40, 40, dtype=torch.float64)
    mat = a @ a.T / 40 + 0.01 * torch.eye(40, dtype=torch.float64)
    rhs = torch.randn(5, 40, dtype=torch.float64)
    rhs[2] *= 1e-6  # very different scales must not couple the rows
    calls = []

    def matvec(block):
        calls.append(block.shape[0])
        return block @ mat

    block = conjugate_gradient(matvec, rhs, iters=10)
    assert calls == [5] * 10
    for k in range(5):
        single = conjugate_gradient(lambda b: b @ mat, rhs[k : k + 1], iters=10)
        torch.testing.assert_close(block.solutions[k], single.solutions[0], rtol=1e-12, atol=1e-14)
        torch.testing.assert_close(block.residual_norms[k], single.residual_norms[0], rtol=1e-10, atol=1e-18)


def test_cg_zero_rhs_and_early_stop():
    mat = torch.diag(torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64))
    rhs = torch.tensor([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]], dtype=torch.float64)
    res = conjugate_gradient(lambda b: b @ mat, rhs, iters=50)
    assert res.iterations == 3  # three distinct eigenvalues: exact after 3 steps, then every row has stopped
    torch.testing.assert_close(res.solutions[0], torch.zeros(3, dtype=torch.float64))
    torch.testing.assert_close(res.solutions[1], torch.tensor([1.0, 0.5, 1 / 3], dtype=torch.float64))


def test_flat_param_helpers_roundtrip():
    actor, obs, pref = tiny_actor(2)
    theta = flat_params(actor)
    assert theta.numel() == num_params(actor)
    set_flat_params(actor, theta + 1.0)
    torch.testing.assert_close(flat_params(actor), theta + 1.0)
    with pytest.raises(ValueError, match="flat"):
        set_flat_params(actor, theta[:-1])
    loss = actor(obs, pref).sum()  # does not use log_std: its block must be zeros, not missing
    grad = flat_grad(loss, list(actor.parameters()))
    assert grad.numel() == theta.numel() and float(grad[:3].abs().max()) == 0.0


def test_bad_fvp_inputs():
    actor, obs, pref = tiny_actor(3)
    with pytest.raises(ValueError, match="method"):
        make_fisher_vp(actor, obs, pref, method="exact")
    with pytest.raises(ValueError, match="preference"):
        make_fisher_vp(actor, obs, pref[:, :1])
    fvp = make_fisher_vp(actor, obs, pref[0])  # one preference for the whole batch is fine
    with pytest.raises(ValueError, match="v: expected"):
        fvp(torch.zeros(7, dtype=torch.float64))


def test_aggregate_step_on_real_actor_has_the_predicted_kl():
    """End to end: the quadratic KL aggregate reports matches the true KL of the updated policy for a small eps."""
    actor, obs, pref = tiny_actor(4)
    w = torch.tensor([0.6, 0.4], dtype=torch.float64)
    fvp = make_fisher_vp(actor, obs, w)
    d = num_params(actor)
    # Real policy-gradient surrogates (advantage-weighted log-likelihoods): they lie in the Fisher's range, unlike
    # random vectors, whose H^-1 g blows up along directions the batch cannot see.
    torch.manual_seed(5)
    with torch.no_grad():
        actions = actor.distribution(obs, w.expand(obs.shape[0], -1)).sample()
    logp = actor.distribution(obs, w.expand(obs.shape[0], -1)).log_prob(actions).sum(-1)
    adv = torch.randn(3, obs.shape[0], dtype=torch.float64)
    params = list(actor.parameters())
    rows = torch.stack([flat_grad((a * logp).mean(), params, retain_graph=True) for a in adv])
    g, b = rows[:2], rows[2:]
    damping = 1e-3
    res = aggregate(g, b, [-1e-4], w, fvp, max_kl=1e-6, cg_iters=2 * d, damping=damping)
    x = res.step
    assert res.kl_quadratic == pytest.approx(0.5 * float(x @ fvp(x) + damping * x @ x), rel=1e-9)
    kl = mean_kl_of_flat(actor, obs, w.expand(obs.shape[0], -1))
    true_kl = float(kl(flat_params(actor) + x))
    assert true_kl == pytest.approx(0.5 * float(x @ fvp(x)), rel=0.03)  # the quadratic model errs at third order
    assert res.cg_residuals.max() < 1e-6
    assert np.all(res.predicted_objective_change >= 0)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_solve_many_refuses_a_non_finite_product(bad):
    """One bad entry anywhere in the product block is caught (CG would otherwise stop on the NaN curvature and
    return zeros as if converged)."""
    a = torch.eye(6) * 2.0

    def fvp(block: torch.Tensor) -> torch.Tensor:
        out = block @ a
        out[-1, -1] = bad
        return out

    fvp.batched = True
    with pytest.raises(ValueError, match="fisher_vp: the Fisher-vector product gave NaN or inf"):
        solve_many(fvp, torch.ones(3, 6), iters=3, damping=0.1)
    assert torch.allclose(solve_many(lambda b: b @ a, torch.ones(3, 6), iters=3, damping=0.0).solutions,
                          torch.full((3, 6), 0.5))
