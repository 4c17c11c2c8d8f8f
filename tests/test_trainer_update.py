"""Pieces of the CoMOGA update: distillation reaches its targets, batched policy gradients match plain autograd."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from legged_cmorl.algo.comoga_update import ComogaUpdater, GroupData, flat_params, gaussian_kl, step_margins
from legged_cmorl.algo.fisher import make_fisher_vp
from legged_cmorl.algo.modules import NetworkConfig, build_actor, build_critic
from legged_cmorl.envs.mirror import Mirror, SignedPermutation
from legged_cmorl.runner.config import ComogaConfig


def _setup(seed: int = 0, obs_dim: int = 6, n: int = 2, m: int = 1, act: int = 3):
    torch.manual_seed(seed)
    actor = build_actor(obs_dim, n, act, NetworkConfig(actor_hidden=[32, 32], init_std=0.5))
    with torch.no_grad():  # a non-trivial mean function (the default last layer is scaled down to ~0)
        actor.mean_net[-1].weight.normal_(0.0, 0.3)
    critic = build_critic(obs_dim, n, m, NetworkConfig(critic_hidden=[16]))
    config = ComogaConfig(distill_epochs=30, distill_minibatches=2, distill_lr=1e-3)
    updater = ComogaUpdater(actor, critic, config, np.zeros(m, np.float32), torch.Generator().manual_seed(seed))
    return actor, updater


def _group(actor, gen, count=256, n=2, m=1, w=None):
    obs = torch.randn(count, actor.obs_dim, generator=gen)
    w = torch.tensor([0.3, 0.7]) if w is None else w
    with torch.no_grad():
        actions = actor.distribution(obs, w.expand(count, -1)).sample()
    return GroupData(preference=w, obs=obs, obs_n=actor.normalize(obs), actions=actions,
                     obj_adv=torch.randn(count, n, generator=gen), cost_adv=torch.randn(count, m, generator=gen),
                     mean_costs=torch.zeros(m), cost_value=torch.zeros(m), mean_objectives=torch.zeros(n))


def test_distillation_fits_every_groups_target():
    actor, updater = _setup()
    gen = torch.Generator().manual_seed(1)
    groups = [_group(actor, gen, w=torch.tensor(w)) for w in ([1.0, 0.0], [0.5, 0.5], [0.1, 0.9])]
    targets = []
    # each target: a different natural-gradient-sized random step of the mean network (the log-std is shared by all
    # preferences, so different log-std targets could not all be met: that part of the KL would be irreducible)
    mask = torch.cat([torch.full((p.numel(),), float(p is not actor.log_std)) for p in flat_params(actor)])
    for group in groups:  # a natural-gradient step of size KL 0.01 on the group's own surrogate, as CoMOGA makes
        g, _ = updater.policy_gradients(group)
        step = (g[0] + g[1]) * mask
        fvp = make_fisher_vp(actor, group.obs, group.preference)
        step *= torch.sqrt(2 * 0.01 / (step @ fvp(step)))
        targets.append(updater.target(group, step))
    out = updater.distill(groups, targets)
    assert out["distill_kl_before"] > 0.005  # theta_old is ~0.01 from every target
    # the three targets are not jointly reachable exactly (one network, one shared log-std); 30 epochs close >60 %
    assert out["distill_kl_after"] < 0.4 * out["distill_kl_before"], out
    for group, (t_mean, t_log_std) in zip(groups, targets):  # no group is sacrificed for the others
        with torch.no_grad():
            mean = actor.mean_from_normalized(group.obs_n, group.preference.expand(len(group.obs), -1))
            kl = gaussian_kl(t_mean, t_log_std, mean, actor.log_std.expand_as(mean)).mean()
        assert kl < 0.6 * out["distill_kl_before"]


def test_distillation_of_one_target_is_nearly_exact():
    actor, updater = _setup()
    gen = torch.Generator().manual_seed(4)
    group = _group(actor, gen)
    g, _ = updater.policy_gradients(group)
    fvp = make_fisher_vp(actor, group.obs, group.preference)
    step = g[0] * torch.sqrt(2 * 0.01 / (g[0] @ fvp(g[0])))
    out = updater.distill([group], [updater.target(group, step)])
    assert out["distill_kl_after"] < 0.1 * out["distill_kl_before"], out


def test_batched_policy_gradients_match_one_autograd_call_per_head():
    actor, updater = _setup()
    group = _group(actor, torch.Generator().manual_seed(2))
    g, b = updater.policy_gradients(group)
    params = flat_params(actor)
    w = group.preference.expand(len(group.obs), -1)
    gamma = updater.config.gamma
    for _k, (weights, expected) in enumerate([(group.obj_adv[:, 0], g[0]), (group.obj_adv[:, 1], g[1]),
                                             (group.cost_adv[:, 0] / (1 - gamma), b[0])]):
        log_prob = actor.distribution(group.obs, w).log_prob(group.actions).sum(-1)
        grads = torch.autograd.grad((log_prob * weights).mean(), params)
        torch.testing.assert_close(expected, torch.cat([x.reshape(-1) for x in grads]), rtol=1e-4, atol=1e-6)


def test_gaussian_kl_matches_torch():
    gen = torch.Generator().manual_seed(3)
    mp, mq = torch.randn(5, 3, generator=gen), torch.randn(5, 3, generator=gen)
    sp, sq = torch.randn(3, generator=gen).expand(5, 3), torch.randn(3, generator=gen).expand(5, 3)
    ref = torch.distributions.kl_divergence(torch.distributions.Normal(mp, sp.exp()),
                                            torch.distributions.Normal(mq, sq.exp())).sum(-1)
    torch.testing.assert_close(gaussian_kl(mp, sp, mq, sq), ref)


def test_kl_check_halves_a_step_whose_true_kl_leaves_the_region_and_keeps_one_inside():
    """The quadratic region can be far off the true KL for a long step; the check halves such a step until the true
    KL (computed independently here with torch.distributions) is within kl_backtrack_ratio * max_kl."""
    actor, updater = _setup()
    c = updater.config
    group = _group(actor, torch.Generator().manual_seed(5))
    g, _ = updater.policy_gradients(group)
    fvp = make_fisher_vp(actor, group.obs, group.preference)
    unit = g[0] * torch.sqrt(2 * c.max_kl / (g[0] @ fvp(g[0])))  # on the quadratic region's boundary

    def true_kl(step: torch.Tensor) -> float:
        mean, log_std = updater.target(group, step)
        w = group.preference.expand(len(group.obs), -1)
        with torch.no_grad():
            old = actor.distribution(group.obs, w)
        new = torch.distributions.Normal(mean, log_std.exp())
        return float(torch.distributions.kl_divergence(old, new).sum(-1).mean())

    small = 0.5 * unit
    _, kept, shrinks, kl = updater.kl_checked_target(group, small)
    assert shrinks == 0 and torch.equal(kept, small)
    assert kl == pytest.approx(true_kl(small), rel=1e-4)

    long = 40.0 * unit
    assert true_kl(long) > 3 * c.kl_backtrack_ratio * c.max_kl  # the model's region says 1600x max_kl anyway
    _, kept, shrinks, kl = updater.kl_checked_target(group, long)
    assert shrinks >= 1 and torch.allclose(kept, long / 2 ** shrinks)
    assert kl == pytest.approx(true_kl(kept), rel=1e-4)
    assert kl <= c.kl_backtrack_ratio * c.max_kl
    assert true_kl(2 * kept) > c.kl_backtrack_ratio * c.max_kl  # one halving fewer would still be outside


@pytest.mark.parametrize("trunk", ["separate", "shared"])
def test_value_scale_moves_its_statistics_without_changing_any_value(trunk):
    """PopArt property: when the return statistics move, the rescaled output layers leave V(s, w) unchanged, for
    every head of either critic layout (objective heads first, then constraint heads)."""
    from legged_cmorl.algo.comoga_update import ValueScale

    torch.manual_seed(0)
    n, m = 2, 3
    critic = build_critic(5, n, m, NetworkConfig(critic_hidden=[16], critic_trunk=trunk))
    scale = ValueScale(n + m, rate=0.5)
    scale.initialise(torch.rand(100, n + m), gamma=0.9)
    obs, w = torch.randn(64, 5), torch.rand(64, n)
    before = scale.value(critic)(obs, w)
    assert before.shape == (64, n + m)
    returns = torch.randn(200, n + m) * torch.tensor([1.0, 5.0, 0.1, 2.0, 30.0]) + 7.0
    mean0, std0 = scale.mean.clone(), scale.std.clone()
    scale.track(returns, critic)
    assert (scale.mean - mean0).abs().min() > 0.1 and (scale.std - std0).abs().min() > 0.01  # every head moved
    torch.testing.assert_close(scale.value(critic)(obs, w), before, rtol=1e-5, atol=1e-4)


def test_critic_trunk_setting_is_checked_and_old_configs_mean_separate_trunks():
    from legged_cmorl.runner.config import ConfigError, TrainConfig, apply_overrides, changed_settings

    with pytest.raises(ConfigError, match="network.critic_trunk"):
        apply_overrides(TrainConfig(), ["network.critic_trunk=wide"])
    old = TrainConfig().to_dict()
    del old["network"]["critic_trunk"]  # a config.json written before the setting existed
    assert TrainConfig.from_dict(old).network.critic_trunk == "separate"
    today_separate = TrainConfig().network.critic_trunk == "separate"
    assert ("network.critic_trunk=separate" in changed_settings(old)) == (not today_separate)


def test_mirror_augmentation_fits_the_symmetrised_target():
    """On a state set closed under the reflection M, the fit's optimum is pi(s) = (t(s) + M t(M s)) / 2 (equal
    stds: the KL is a squared mean error); without the mirror it is t(s)."""
    obs_mirror = SignedPermutation((1, 0, 2, 3, 5, 4), (1.0, 1.0, -1.0, 1.0, -1.0, -1.0))
    act_mirror = SignedPermutation((1, 0, 2), (1.0, 1.0, -1.0))
    gen = torch.Generator().manual_seed(7)
    half = torch.randn(24, 6, generator=gen)
    obs = torch.cat([half, obs_mirror(half)])
    targets = torch.randn(48, 3, generator=gen) * 0.5
    symmetrised = 0.5 * (targets + act_mirror(targets[torch.cat([torch.arange(24, 48), torch.arange(24)])]))
    fits = {}
    for mirror in (None, Mirror(obs_mirror, act_mirror)):
        torch.manual_seed(0)
        actor = build_actor(6, 2, 3, NetworkConfig(actor_hidden=[128, 128], init_std=0.5))
        config = ComogaConfig(distill_epochs=200, distill_minibatches=1, distill_lr=3e-3, max_grad_norm=1e3)
        updater = ComogaUpdater(actor, build_critic(6, 2, 1, NetworkConfig(critic_hidden=[16])), config,
                                np.zeros(1, np.float32), torch.Generator().manual_seed(0), mirror=mirror)
        w = torch.tensor([0.4, 0.6])
        group = GroupData(preference=w, obs=obs, obs_n=actor.normalize(obs), actions=targets,
                          obj_adv=torch.zeros(48, 2), cost_adv=torch.zeros(48, 1), mean_costs=torch.zeros(1),
                          cost_value=torch.zeros(1), mean_objectives=torch.zeros(2))
        out = updater.distill([group], [(targets, actor.log_std.detach().expand(48, -1).clone())])
        with torch.no_grad():
            fits[mirror is not None] = actor(obs, w.expand(48, -1))
        assert ("distill_mirror_kl_after" in out) == (mirror is not None)
    spread = (targets - symmetrised).square().mean()
    assert (fits[True] - symmetrised).square().mean() < 0.02 * spread
    assert (fits[False] - targets).square().mean() < 0.02 * spread  # the control: without it, the plain target


_OBS_MIRROR = SignedPermutation((1, 0, 2, 3, 5, 4), (1.0, 1.0, -1.0, 1.0, -1.0, -1.0))
_ACT_MIRROR = SignedPermutation((1, 0, 2), (1.0, 1.0, -1.0))


def _mirrored_updater(mirror_steps: bool) -> tuple[torch.nn.Module, ComogaUpdater]:
    torch.manual_seed(0)
    actor = build_actor(6, 2, 3, NetworkConfig(actor_hidden=[32, 32], init_std=0.5))
    with torch.no_grad():
        actor.mean_net[-1].weight.normal_(0.0, 0.3)
    config = ComogaConfig(num_groups=1, mirror_augmentation=True, mirror_steps=mirror_steps)
    updater = ComogaUpdater(actor, build_critic(6, 2, 1, NetworkConfig(critic_hidden=[16])), config,
                            np.full(1, 0.5, np.float32), torch.Generator().manual_seed(0),
                            mirror=Mirror(_OBS_MIRROR, _ACT_MIRROR))
    return actor, updater


def test_a_mirrored_groups_gradient_is_the_mean_of_the_samples_and_their_images():
    """Reference: the gradient on the collected samples and, separately, on their hand-reflected copies (M s, M a)
    under the same advantages; the mirrored group's gradient is their mean, for objectives and costs alike."""
    actor, updater = _mirrored_updater(mirror_steps=True)
    group = _group(actor, torch.Generator().manual_seed(3))
    image = GroupData(preference=group.preference, obs=_OBS_MIRROR(group.obs),
                      obs_n=actor.normalize(_OBS_MIRROR(group.obs)), actions=_ACT_MIRROR(group.actions),
                      obj_adv=group.obj_adv, cost_adv=group.cost_adv, mean_costs=group.mean_costs,
                      cost_value=group.cost_value, mean_objectives=group.mean_objectives)
    both = updater.mirrored_group(group)
    assert both.count == 2 * group.count and torch.equal(both.index, torch.arange(2 * group.count))
    for mirrored, collected, reflected in zip(updater.policy_gradients(both), updater.policy_gradients(group),
                                              updater.policy_gradients(image)):
        reference = 0.5 * (collected + reflected)
        assert (mirrored - reference).norm() < 1e-5 * reference.norm()  # float32 sums in another order
    assert (updater.policy_gradients(image)[0] - updater.policy_gradients(group)[0]).norm() > 0.1 * float(
        updater.policy_gradients(group)[0].norm())  # the images add something: the network is not symmetric


def _rollout(actor: torch.nn.Module, steps: int = 6, envs: int = 16):
    from legged_cmorl.algo.storage import Rollout

    gen = torch.Generator().manual_seed(11)
    obs = torch.randn(steps + 1, envs, 6, generator=gen)
    w = torch.tensor([1.0, 0.0]).expand(envs, -1)
    with torch.no_grad():
        dist = actor.distribution(obs[:steps].reshape(-1, 6), w.repeat(steps, 1))
        actions = dist.sample()
        log_probs = dist.log_prob(actions).sum(-1)
    return Rollout(obs=obs, final_obs=obs[1:].clone(), actions=actions.reshape(steps, envs, 3),
                   log_probs=log_probs.reshape(steps, envs), objectives=torch.rand(steps, envs, 2, generator=gen),
                   costs=0.2 * torch.rand(steps, envs, 1, generator=gen),
                   terminated=torch.zeros(steps, envs, dtype=torch.bool),
                   truncated=torch.zeros(steps, envs, dtype=torch.bool), preferences=w.clone())


def test_mirror_steps_give_the_fit_a_target_on_the_images_that_one_step_meets_exactly():
    """One group: with `mirror_steps` the universal policy becomes theta_old + the group's step, which is by
    construction its target on the collected states and on their images (KL 0 on both); the image targets of the
    plain mirror fit, M t(s), are not met by any step of this asymmetric network."""
    kl = {}
    for mirror_steps in (True, False):
        actor, updater = _mirrored_updater(mirror_steps)
        rollout = _rollout(actor)
        result = updater.update(rollout, torch.tensor([[1.0, 0.0]]), [slice(0, 16)])
        m = result.metrics
        assert m["kl_old_new"] > 1e-3  # the policy moved
        kl[mirror_steps] = (m["distill_kl_after"], m["distill_mirror_kl_after"])
    assert max(kl[True]) < 1e-9, kl
    assert kl[False][1] > 1e-3, kl


def test_mirror_augmentation_is_refused_for_an_env_without_a_mirror():
    from analytic_env import AnalyticEnv

    from legged_cmorl.runner.config import TrainConfig, apply_overrides
    from legged_cmorl.runner.trainer import Trainer

    config = TrainConfig()
    apply_overrides(config, ["run.task=analytic", "run.num_envs=8", "comoga.num_groups=2",
                             "comoga.mirror_augmentation=true"])
    with pytest.raises(ValueError, match="mirror_augmentation: this env has no left/right mirror map"):
        Trainer(config, AnalyticEnv(8))
    config = TrainConfig()
    apply_overrides(config, ["run.task=analytic", "run.num_envs=8", "comoga.num_groups=2",
                             "comoga.mirror_steps=true"])
    with pytest.raises(ValueError, match="comoga.mirror_steps: needs comoga.mirror_augmentation=true"):
        Trainer(config, AnalyticEnv(8))


def test_step_margins_count_a_cost_within_the_tolerance_as_held_not_violated():
    """Within `tolerance` of its threshold a cost's margin is 0 (a normal step that keeps it from rising); below
    the threshold and beyond the tolerance the margin is J_C - d; tolerance 0 is J_C - d bit for bit."""
    value = torch.tensor([10.5, 30.0, 5.0, 22.0, 11.5])
    thresholds = torch.tensor([10.0, 20.0, 30.0, 20.0, 10.0])
    margins = step_margins(value, thresholds, 0.1)
    assert margins.tolist() == [0.0, 10.0, -25.0, 0.0, 1.5]  # 0.5 <= 1, 10 > 2, below, 2 <= 2, 1.5 > 1
    assert torch.equal(step_margins(value, thresholds, 0.0), value - thresholds)
    assert step_margins(value, thresholds, 1.0).tolist() == [0.0, 0.0, -25.0, 0.0, 0.0]  # every excess <= d


def test_a_cost_within_the_tolerance_gets_a_normal_step_that_does_not_raise_it():
    """The step rule on the tolerant margins: a normal step (objectives improve) whose first-order cost change is
    at most 0, where the raw margin would have made it a recovery step that ignores the objectives."""
    from test_comoga import matrix_fvp

    from legged_cmorl.algo.comoga import aggregate

    rng = np.random.default_rng(5)
    d = 10
    h = np.eye(d) + 0.1 * np.diag(rng.uniform(size=d))
    g = rng.normal(size=(2, d))
    b = g[:1] + 0.3 * rng.normal(size=(1, d))  # the cost rises along the first objective
    fvp = matrix_fvp(h)
    args = (torch.tensor(g), torch.tensor(b))
    value, threshold = torch.tensor([10.4]), torch.tensor([10.0])
    tolerant = aggregate(*args, step_margins(value, threshold, 0.05), [0.5, 0.5], fvp, 0.01, 30, 0.0,
                         extend_to_boundary=True)
    strict = aggregate(*args, step_margins(value, threshold, 0.0), [0.5, 0.5], fvp, 0.01, 30, 0.0,
                       extend_to_boundary=True)
    assert strict.mode == "recovery" and np.all(strict.objective_multipliers == 0)
    assert tolerant.mode == "normal" and not tolerant.infeasible
    assert np.all(tolerant.predicted_objective_change > 0)
    assert tolerant.predicted_cost_change[0] <= 1e-9 * np.abs(b).sum()
    assert strict.predicted_cost_change[0] < 0

