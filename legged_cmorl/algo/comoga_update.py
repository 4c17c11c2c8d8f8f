"""One CoMOGA iteration on a collected rollout: critics, advantages, per-group steps, distillation.

The step for each preference group is `legged_cmorl.algo.comoga.aggregate`; this module prepares what it consumes
(policy-gradient vectors of every objective and constraint, constraint margins, a Fisher-vector product on the group's
states at w_p) and turns its steps into one universal policy by KL distillation.

Choices the paper leaves open, made here **[ours]**:
- A termination (a fall) is an absorbing failure state, as in evaluation (`legged_cmorl.evaluate.bounds`): from
  then on every step scores the objectives' lower bounds (`env.objective_bounds[:, 0]`, else 0) and the cost
  `fall_cost` (1 = the cost's maximum). So the terminal values are lower / (1 - gamma) and fall_cost / (1 - gamma).
  Without this, per-step costs reward falling: a reset puts the robot back in a cheap upright state.
- J_C of a group is the mean, over the group's samples, of the cost lambda-returns (discounted units): the expected
  discounted cost-to-go from the states the policy visits, with falls counted as absorbing. The plain alternatives
  fail here: the batch's mean per-step cost / (1 - gamma) ignores falls (see above), and the cost critic at start
  states sees almost no start state in a 24-step rollout. Thresholds are per step: the margin is J_C - d / (1 - gamma).
- b_k = E[A_Ck grad log pi] / (1 - gamma) (policy-gradient theorem under the batch's state distribution), so the
  linearised constraint J_C + b^T dtheta <= d is in consistent units. Cost advantages are centred, never scaled: a
  scaled b_k would change the constraint's first-order prediction.
- Objective advantages are standardised per objective and per group (a shared std would break scale invariance).
- The Fisher-vector product (`legged_cmorl.algo.fisher`, closed form for the Gaussian actor) runs on a random
  `fisher_fraction` of the group's states (TRPO-style subsampling); gradients use every state.
- With `mirror_augmentation`, the distillation also fits each state's left/right mirror image to the mirror image
  of its target action (`legged_cmorl.envs.mirror`), after the group steps, which use the collected states only.
  With `mirror_steps` as well, each group's step is computed on its samples and their images (`mirrored_group`),
  and the fit takes the stepped policy on the images as their targets.

Every batch statistic goes through a `algo.reduce.Reducer`, and every random subset (the Fisher's states, the
minibatches) is drawn over *global* sample indices, so data-parallel ranks that each hold a block of the envs compute
what one process holding all of them would (`AllReduce`); in one process (`Reducer`) nothing changes.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import torch
from torch import nn

from legged_cmorl.algo.comoga_config import ComogaConfig
from legged_cmorl.algo.gae import gae
from legged_cmorl.algo.modules import UniversalActor
from legged_cmorl.algo.reduce import Reducer
from legged_cmorl.algo.registry import get_algorithm
from legged_cmorl.algo.storage import Rollout, bootstrap_values
from legged_cmorl.envs.mirror import Mirror

AggregateFn = Callable[..., Any]


@dataclass
class GroupData:
    """Flattened samples of one preference group: the data its step is computed on."""

    preference: torch.Tensor  # [N]
    obs: torch.Tensor  # [S, obs_dim] raw
    obs_n: torch.Tensor  # [S, obs_dim] normalised
    actions: torch.Tensor  # [S, action_dim]
    obj_adv: torch.Tensor  # [S, N]
    cost_adv: torch.Tensor  # [S, M]
    mean_costs: torch.Tensor  # [M] per step
    cost_value: torch.Tensor  # [M] J_C estimate (discounted): mean cost lambda-return of the group
    mean_objectives: torch.Tensor  # [N] per step
    # each sample's position [S] among the group's samples on every rank, and their number (default: one process)
    index: torch.Tensor | None = None
    count: int | None = None

    def __post_init__(self) -> None:
        if self.count is None:
            self.count = int(self.obs.shape[0])
        if self.index is None:
            self.index = torch.arange(self.obs.shape[0])


def local_positions(index: torch.Tensor, count: int, chosen: torch.Tensor) -> torch.Tensor:
    """Rows of this rank's samples among `chosen` global positions (in `chosen`'s order); `index` [S] gives each
    local row's global position out of `count`. In one process `index` is arange(count) and this is `chosen`."""
    inverse = torch.full((count,), -1, dtype=torch.long)
    inverse[index] = torch.arange(index.shape[0])
    rows = inverse[chosen]
    return rows[rows >= 0]


def sample_index(steps: int, part: slice, group: slice) -> torch.Tensor:
    """Global positions of the samples [steps, part] (flattened time-major) among those of `group` [steps, group]:
    `part` is this rank's share of the group's global envs."""
    width = group.stop - group.start
    envs = torch.arange(part.start, part.stop) - group.start
    return (torch.arange(steps)[:, None] * width + envs[None, :]).reshape(-1)


@dataclass
class UpdateTimings:
    critic: float = 0.0
    gradients: float = 0.0
    fisher_cg: float = 0.0
    qp: float = 0.0
    distillation: float = 0.0
    other: float = 0.0


@dataclass
class UpdateResult:
    metrics: dict[str, float] = field(default_factory=dict)
    timings: UpdateTimings = field(default_factory=UpdateTimings)


def flat_params(module: nn.Module) -> list[nn.Parameter]:
    return [p for p in module.parameters() if p.requires_grad]


def group_slices(num_envs: int, num_groups: int) -> list[slice]:
    """Contiguous env blocks, as equal as possible: env i always belongs to the same group across iterations."""
    bounds = np.linspace(0, num_envs, num_groups + 1).round().astype(int)
    return [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:])]


def gaussian_kl(mean_p: torch.Tensor, log_std_p: torch.Tensor, mean_q: torch.Tensor,
                log_std_q: torch.Tensor) -> torch.Tensor:
    """KL(p || q) per sample for diagonal Gaussians, summed over action dims."""
    var_p, var_q = (2 * log_std_p).exp(), (2 * log_std_q).exp()
    return (log_std_q - log_std_p + (var_p + (mean_p - mean_q).square()) / (2 * var_q) - 0.5).sum(-1)


class ValueScale:
    """Per-head affine output scale of a critic, V = mean + std * net(s, w), kept in step with the returns.

    Returns are ~1/(1 - gamma) times the per-step terms (x100 at gamma 0.99), far from a fresh network's outputs;
    fitting them raw takes thousands of Adam steps on the last bias, during which J_C and the advantages are wrong.
    So the network predicts normalised values, the statistics follow the returns (an exponential average), and
    when they move the last layer is rescaled so V itself does not change (PopArt, van Hasselt et al. 2016). The
    first statistics are the per-step means / (1 - gamma): a stationary guess that is right from iteration one.
    Per head, so each objective keeps its own scale (scale invariance).
    """

    def __init__(self, heads: int, rate: float = 0.1, device: torch.device | str = "cpu") -> None:
        self.mean = torch.zeros(heads, device=device)
        self.std = torch.ones(heads, device=device)
        self.initialised = False
        self.rate = rate

    def value(self, critic: nn.Module) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
        return lambda obs_n, w: self.mean + self.std * critic(obs_n, w)

    def initialise(self, per_step: torch.Tensor, gamma: float, reducer: Reducer | None = None) -> None:
        reducer = reducer or Reducer()
        flat = per_step.reshape(-1, per_step.shape[-1])
        self.mean = reducer.mean(flat) / (1.0 - gamma)
        self.std = (reducer.std(flat) / (1.0 - gamma)).clamp_min(1e-2)
        self.initialised = True

    @torch.no_grad()
    def track(self, returns: torch.Tensor, critic: nn.Module, reducer: Reducer | None = None) -> None:
        """Move the statistics towards `returns` [..., heads]; `critic.output_layers()` names the layers to rescale."""
        reducer = reducer or Reducer()
        flat = returns.reshape(-1, returns.shape[-1])
        new_mean = (1 - self.rate) * self.mean + self.rate * reducer.mean(flat)
        new_std = ((1 - self.rate) * self.std + self.rate * reducer.std(flat)).clamp_min(1e-2)
        for last, heads in critic.output_layers():
            old_s, old_m, new_s, new_m = self.std[heads], self.mean[heads], new_std[heads], new_mean[heads]
            last.weight.mul_((old_s / new_s)[:, None])
            last.bias.copy_((old_s * last.bias + old_m - new_m) / new_s)
        self.mean, self.std = new_mean, new_std

    def normalise(self, returns: torch.Tensor) -> torch.Tensor:
        return (returns - self.mean) / self.std

    def state_dict(self) -> dict[str, Any]:
        return {"mean": self.mean.clone(), "std": self.std.clone(), "initialised": self.initialised}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        device = self.mean.device
        self.mean, self.std = state["mean"].to(device, copy=True), state["std"].to(device, copy=True)
        self.initialised = bool(state["initialised"])


def step_margins(cost_value: torch.Tensor, thresholds: torch.Tensor, tolerance: float) -> torch.Tensor:
    """The margins J_C - d the step rule sees (> 0: violated, a recovery step). A cost above its threshold by at
    most `tolerance` of the threshold gets margin 0: the step is a normal one whose row J_C + b^T dtheta <= J_C
    keeps that cost from rising, to first order, instead of a recovery step that ignores the objectives. With
    tolerance 0 the margins are J_C - d exactly."""
    margins = cost_value - thresholds
    if tolerance > 0:
        within = (margins > 0) & (margins <= tolerance * thresholds)
        margins = torch.where(within, torch.zeros_like(margins), margins)
    return margins


class ComogaUpdater:
    """Owns the optimisers; `update(rollout, preferences, slices)` runs one iteration in place."""

    def __init__(self, actor: UniversalActor, critic: nn.Module, config: ComogaConfig, thresholds: np.ndarray,
                 generator: torch.Generator, aggregate_fn: AggregateFn | None = None,
                 objective_floor: np.ndarray | None = None, algo: str = "comoga",
                 reducer: Reducer | None = None, mirror: Mirror | None = None) -> None:
        """`critic(obs_n, w)` gives [..., N + M] normalised values, objectives first (`modules.build_critic`);
        `reducer` sums the statistics over data-parallel ranks (default: one process); with `mirror` (the env's
        left/right reflection) the distillation fits every state's mirror image too; `config.mirror_steps` needs it."""
        if config.mirror_steps and mirror is None:
            raise ValueError("comoga.mirror_steps: needs comoga.mirror_augmentation=true (the fit of the images)")
        self.reducer = reducer or Reducer()
        self.mirror = mirror
        self.actor, self.critic = actor, critic
        self.config = config
        self.device = actor.log_std.device  # the learner's device: the networks', every buffer's here
        self.set_thresholds(thresholds)
        num_objectives = actor.num_objectives
        floor = np.zeros(num_objectives) if objective_floor is None else np.asarray(objective_floor, np.float64)
        scale = 1.0 / (1.0 - config.gamma)
        self.terminal_objective_values = torch.as_tensor(floor * scale, dtype=torch.float32).to(self.device)
        self.terminal_cost_values = torch.full((len(self.thresholds),), config.fall_cost * scale, device=self.device)
        self.generator = generator
        self.aggregate_fn = aggregate_fn
        self.algorithm = get_algorithm(algo)
        if self.algorithm.step_rule is None:
            raise ValueError(f"algo: {algo!r} is not a step rule of this updater (trainer {self.algorithm.trainer!r})")
        self.algo = algo
        # Lagrange multipliers of the Lagrangian baselines: projected dual ascent on the per-step cost excess
        self.multipliers = torch.full((len(self.thresholds),), float(config.multiplier_init), device=self.device)
        self.value_scale = ValueScale(num_objectives + len(self.thresholds), device=self.device)
        self.actor_optimizer = torch.optim.Adam(flat_params(actor), lr=config.distill_lr)
        self.critic_optimizer = torch.optim.Adam(critic.parameters(), lr=config.critic_lr)

    def set_thresholds(self, thresholds: np.ndarray) -> None:
        """The per-step thresholds [M] every later update enforces (a schedule may move them between updates)."""
        self.thresholds = torch.as_tensor(np.asarray(thresholds, dtype=np.float32)).to(self.device)

    # ---------------------------------------------------------------- state
    def state_dict(self) -> dict[str, Any]:
        return {"actor_optimizer": self.actor_optimizer.state_dict(),
                "critic_optimizer": self.critic_optimizer.state_dict(),
                "value_scale": self.value_scale.state_dict(), "multipliers": self.multipliers.clone()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.actor_optimizer.load_state_dict(state["actor_optimizer"])
        self.critic_optimizer.load_state_dict(state["critic_optimizer"])
        self.value_scale.load_state_dict(state["value_scale"])
        self.multipliers = state["multipliers"].to(self.device, copy=True)

    # ---------------------------------------------------------------- pieces
    @torch.no_grad()
    def advantages(self, rollout: Rollout) -> dict[str, torch.Tensor]:
        """GAE per objective head and per constraint head (time-outs bootstrapped from the final observation)."""
        c = self.config
        n = self.actor.num_objectives
        if not self.value_scale.initialised:
            self.value_scale.initialise(torch.cat([rollout.objectives, rollout.costs], dim=-1), c.gamma,
                                        self.reducer)
        values, next_values = bootstrap_values(self.value_scale.value(self.critic), self.actor.normalize, rollout)
        v_r, v_c, nv_r, nv_c = values[..., :n], values[..., n:], next_values[..., :n], next_values[..., n:]
        adv_r, ret_r = gae(rollout.objectives, v_r, nv_r, rollout.terminated, rollout.truncated, c.gamma, c.lam,
                           self.terminal_objective_values)
        adv_c, ret_c = gae(rollout.costs, v_c, nv_c, rollout.terminated, rollout.truncated, c.gamma, c.lam,
                           self.terminal_cost_values[: rollout.costs.shape[-1]])
        return {"adv_r": adv_r, "ret_r": ret_r, "adv_c": adv_c, "ret_c": ret_c, "v_r": v_r, "v_c": v_c}

    def group_data(self, rollout: Rollout, adv: dict[str, torch.Tensor], group: slice,
                   preference: torch.Tensor) -> GroupData:
        """The samples of the group of global envs `group` that this rank holds, with the group's statistics."""
        steps, red = rollout.num_steps, self.reducer
        offset = red.env_offset(rollout.num_envs)
        start = min(max(group.start, offset), offset + rollout.num_envs)
        stop = max(min(group.stop, offset + rollout.num_envs), start)
        part = slice(start - offset, stop - offset)
        with torch.no_grad():
            obs = rollout.obs[:steps, part].reshape(-1, rollout.obs.shape[-1])
            obs_n = self.actor.normalize(obs)
        obj_adv = adv["adv_r"][:, part].reshape(-1, adv["adv_r"].shape[-1])
        obj_adv = (obj_adv - red.mean(obj_adv)) / (red.std(obj_adv) + 1e-8)
        cost_adv = adv["adv_c"][:, part].flatten(0, 1)  # flatten, not reshape(-1, M): M may be 0
        cost_adv = cost_adv - red.mean(cost_adv)
        return GroupData(
            preference=preference, obs=obs, obs_n=obs_n,
            actions=rollout.actions[:, part].reshape(-1, rollout.actions.shape[-1]),
            obj_adv=obj_adv, cost_adv=cost_adv,
            mean_costs=red.mean(rollout.costs[:, part].flatten(0, 1)),
            cost_value=red.mean(adv["ret_c"][:, part].flatten(0, 1)),
            mean_objectives=red.mean(rollout.objectives[:, part].reshape(-1, rollout.objectives.shape[-1])),
            index=sample_index(steps, slice(start, stop), group), count=steps * (group.stop - group.start),
        )

    def policy_gradients(self, group: GroupData) -> tuple[torch.Tensor, torch.Tensor]:
        """g [N, D] = grad E[A_i log pi] and b [M, D] = grad E[A_Ck log pi] / (1 - gamma), at theta_old."""
        params = flat_params(self.actor)
        n = group.obj_adv.shape[1]
        if group.obs_n.shape[0] == 0:  # a rank that holds none of the group's envs adds nothing
            flat = self.reducer.sum_(torch.zeros(n + group.cost_adv.shape[1], sum(p.numel() for p in params),
                                                 device=self.device))
            return flat[:n], flat[n:]
        w = group.preference.expand(group.obs_n.shape[0], -1)
        with torch.enable_grad():
            mean = self.actor.mean_from_normalized(group.obs_n, w)
            dist = torch.distributions.Normal(mean, self.actor.log_std.exp().expand_as(mean))
            log_prob = dist.log_prob(group.actions).sum(-1)
            weights = torch.cat([group.obj_adv, group.cost_adv / (1.0 - self.config.gamma)], dim=1)
            grads = torch.autograd.grad(log_prob, params, grad_outputs=(weights / group.count).T.contiguous(),
                                        is_grads_batched=True)
        flat = self.reducer.sum_(torch.cat([g.reshape(g.shape[0], -1) for g in grads], dim=1))
        return flat[:n], flat[n:]

    def fisher_states(self, group: GroupData) -> tuple[torch.Tensor, int]:
        """This rank's raw observations for the Fisher (the FVP's actor normalises them itself), drawn over the
        group's global samples, and how many were drawn on every rank."""
        count = group.count
        keep = max(1, int(round(self.config.fisher_fraction * count)))
        if keep >= count:
            return group.obs, count
        idx = torch.randperm(count, generator=self.generator)[:keep]
        return group.obs[local_positions(group.index, count, idx)], keep

    @torch.no_grad()
    def target(self, group: GroupData, step: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and log-std of pi_{theta + step}(. | s, w_p) on the group's states."""
        params = dict(self.actor.named_parameters())
        names = [n for n, p in params.items() if p.requires_grad]
        new, start = {}, 0
        for name in names:
            p = params[name]
            new[name] = p + step[start:start + p.numel()].view_as(p)
            start += p.numel()
        w = group.preference.expand(group.obs_n.shape[0], -1)
        mean_params = {k[len("mean_net."):]: v for k, v in new.items() if k.startswith("mean_net.")}
        mean = torch.func.functional_call(self.actor.mean_net, mean_params, (torch.cat([group.obs_n, w], -1),))
        return mean, new["log_std"].expand_as(mean).clone()

    @torch.no_grad()
    def kl_checked_target(self, group: GroupData, step: torch.Tensor
                          ) -> tuple[tuple[torch.Tensor, torch.Tensor], torch.Tensor, int, float]:
        """The group's target, with the step halved until its true mean KL from pi_old is within the region.

        The region is the quadratic model 1/2 dtheta^T H dtheta <= max_kl; far from theta_old that model can be
        badly wrong, with true KLs many times the region's and the universal policy jumping with them. TRPO
        checks the true KL after its step for this reason; here a step whose true KL exceeds
        `kl_backtrack_ratio * max_kl` is halved, at most `kl_backtrack_steps` times (the last halving is kept even
        if still over). Returns (target, step, halvings, true KL).
        """
        c = self.config
        w = group.preference.expand(group.obs_n.shape[0], -1)
        old_mean = self.actor.mean_from_normalized(group.obs_n, w)
        old_log_std = self.actor.log_std.expand_as(old_mean)
        limit = c.kl_backtrack_ratio * c.max_kl
        shrinks = 0
        while True:
            mean, log_std = self.target(group, step)
            kl = float(self.reducer.mean(gaussian_kl(old_mean, old_log_std, mean, log_std)))
            if kl <= limit or shrinks >= c.kl_backtrack_steps or not np.isfinite(kl):
                return (mean, log_std), step, shrinks, kl
            step = 0.5 * step
            shrinks += 1

    def fit_critics(self, rollout: Rollout, adv: dict[str, torch.Tensor]) -> dict[str, float]:
        """MSE to GAE returns in each head's normalised units (`ValueScale`), so no objective's scale dominates."""
        c = self.config
        steps, envs = rollout.num_steps, rollout.num_envs
        with torch.no_grad():
            obs_n = self.actor.normalize(rollout.obs[:steps].reshape(steps * envs, -1))
        w = rollout.preferences.repeat(steps, 1)
        returns = torch.cat([adv["ret_r"], adv["ret_c"]], dim=-1)
        red = self.reducer
        self.value_scale.track(returns, self.critic, red)
        target = self.value_scale.normalise(returns.reshape(steps * envs, -1))
        params = list(self.critic.parameters())
        total_envs = envs * red.world_size
        total = steps * total_envs
        index = sample_index(steps, slice(red.env_offset(envs), red.env_offset(envs) + envs), slice(0, total_envs))
        losses = []
        for _ in range(c.critic_epochs):
            perm = torch.randperm(total, generator=self.generator)
            for chosen in perm.chunk(c.critic_minibatches):
                idx = local_positions(index, total, chosen)
                loss = red.batch_mean((self.critic(obs_n[idx], w[idx]) - target[idx]).square(), len(chosen)).sum()
                self.critic_optimizer.zero_grad(set_to_none=True)
                loss.backward()
                loss_value = red.sum_grads(params, loss)
                nn.utils.clip_grad_norm_(params, c.max_grad_norm)
                self.critic_optimizer.step()
                losses.append(loss_value)
        with torch.no_grad():
            ev = 1 - red.var(self.critic(obs_n, w) - target) / red.var(target).clamp_min(1e-8)
        n = self.actor.num_objectives
        out = {"critic_loss": float(np.mean(losses)) if losses else float("nan")}
        for i, value in enumerate(ev[:n].tolist()):
            out[f"critic_explained_variance/{i}"] = value
        for k, value in enumerate(ev[n:].tolist()):
            out[f"cost_critic_explained_variance/{k}"] = value
        return out

    def distill(self, groups: list[GroupData], targets: list[tuple[torch.Tensor, torch.Tensor]],
                steps: list[torch.Tensor] | None = None,
                reflected_targets: list[tuple[torch.Tensor, torch.Tensor]] | None = None) -> dict[str, float]:
        """Minimise sum_p E_s KL(target_p || pi_theta(. | s, w_p)) with Adam.

        With `distill_init="mean_step"` (the default, **[ours]**) the fit starts at theta_old plus the mean of the P
        steps: the objective's minimiser in its quadratic model when the groups' Fishers agree; `"old"` starts at
        theta_old, as the paper does. With `distill_log_std=False`
        the shared log-std takes the mean step and is not fitted: Adam's sign-like updates would move it at ~lr per
        step whatever the size of its gradient. With a mirror the fit covers the reflected states too
        (`with_reflections`); `kl_old_new` stays on the collected states.
        """
        c = self.config
        collected = sum(g.obs_n.shape[0] for g in groups)
        if self.mirror is not None:
            groups, targets = self.with_reflections(groups, targets, reflected_targets)
        obs_n = torch.cat([g.obs_n for g in groups])
        w = torch.cat([g.preference.expand(g.obs_n.shape[0], -1) for g in groups])
        with torch.no_grad():
            old_mean = self.actor.mean_from_normalized(obs_n[:collected], w[:collected])
            old_log_std = self.actor.log_std.detach().clone()
        whole_step = c.distill_init == "mean_step"
        if steps and (whole_step or not c.distill_log_std):
            with torch.no_grad():
                mean_step = torch.stack(steps).mean(0)
                start = 0
                for p in flat_params(self.actor):
                    if whole_step or p is self.actor.log_std:
                        p.add_(mean_step[start:start + p.numel()].view_as(p))
                    start += p.numel()
                if not c.distill_log_std:
                    self.actor.log_std.clamp_(min=float(np.log(c.min_std)))
        t_mean = torch.cat([t[0] for t in targets])
        t_log_std = torch.cat([t[1] for t in targets])
        red = self.reducer
        starts = np.cumsum([0] + [g.count for g in groups])
        index = torch.cat([g.index + int(start) for g, start in zip(groups, starts)])
        total = int(starts[-1])

        def kls(idx: torch.Tensor | slice) -> torch.Tensor:
            mean = self.actor.mean_from_normalized(obs_n[idx], w[idx])
            log_std = self.actor.log_std if c.distill_log_std else self.actor.log_std.detach()
            return gaussian_kl(t_mean[idx], t_log_std[idx], mean, log_std.expand_as(mean))

        with torch.no_grad():
            kl_before = float(red.mean(kls(slice(None))))
        params = flat_params(self.actor)
        # Groups that share one preference have nothing to reconcile: the mean step is the fit (in the quadratic
        # model), and Adam would only add its own noise.
        prefs = torch.stack([g.preference for g in groups])
        # (Not so for reflected states, unless the steps were computed on them too.)
        one_preference = (bool(steps) and whole_step and bool(torch.all(prefs == prefs[0]))
                          and (self.mirror is None or reflected_targets is not None))
        for _ in range(0 if one_preference else c.distill_epochs):
            perm = torch.randperm(total, generator=self.generator)
            for chosen in perm.chunk(c.distill_minibatches):
                loss = red.batch_mean(kls(local_positions(index, total, chosen)), len(chosen))
                self.actor_optimizer.zero_grad(set_to_none=True)
                loss.backward()
                red.sum_grads(params, loss)
                nn.utils.clip_grad_norm_(params, c.max_grad_norm)
                self.actor_optimizer.step()
                with torch.no_grad():
                    self.actor.log_std.clamp_(min=float(np.log(c.min_std)))
        with torch.no_grad():
            self.actor.log_std.clamp_(min=float(np.log(c.min_std)))  # also when no Adam step ran
            kl_after = float(red.mean(kls(slice(None))))
            mean = self.actor.mean_from_normalized(obs_n[:collected], w[:collected])
            kl_old_new = float(red.mean(gaussian_kl(old_mean, old_log_std.expand_as(mean), mean,
                                                    self.actor.log_std.expand_as(mean))))
            out = {"distill_kl_before": kl_before, "distill_kl_after": kl_after, "kl_old_new": kl_old_new,
                   "policy_std": float(self.actor.log_std.detach().exp().mean())}
            if self.mirror is not None:  # how far the fitted policy is from its own mirror image
                out["distill_mirror_kl_after"] = float(red.mean(kls(slice(collected, None))))
        return out

    @torch.no_grad()
    def with_reflections(self, groups: list[GroupData], targets: list[tuple[torch.Tensor, torch.Tensor]],
                         reflected_targets: list[tuple[torch.Tensor, torch.Tensor]] | None = None
                         ) -> tuple[list[GroupData], list[tuple[torch.Tensor, torch.Tensor]]]:
        """The groups and targets followed by their left/right mirror images (`envs.mirror`): the reflected state
        of each sample, with the reflected target action, so the fit makes pi(M s) = M pi(s) as well. A step
        computed on the reflected states too (`mirror_steps`) brings its own targets there (`reflected_targets`)."""
        mirror = self.mirror
        assert mirror is not None
        reflected = [self.reflected_group(g) for g in groups]
        if reflected_targets is None:
            perm = list(mirror.action.index)
            reflected_targets = [(mirror.action(mean), log_std[..., perm]) for mean, log_std in targets]
        return groups + reflected, targets + reflected_targets

    @torch.no_grad()
    def reflected_group(self, group: GroupData) -> GroupData:
        """Each sample's mirror image (M s, M a), with the sample's advantages and statistics."""
        mirror = self.mirror
        assert mirror is not None
        obs = mirror.obs(group.obs)
        return replace(group, obs=obs, obs_n=self.actor.normalize(obs), actions=mirror.action(group.actions))

    @torch.no_grad()
    def mirrored_group(self, group: GroupData) -> GroupData:
        """The group with its mirror image (`reflected_group`) appended, numbered after the group's `count`
        samples. Its policy gradient is the mean of the sample's and the image's, which for a mirror-symmetric
        pi_old is the symmetrised gradient: a step along it keeps pi(M s) = M pi(s) to first order."""
        assert group.index is not None and group.count is not None
        image = self.reflected_group(group)
        return replace(group, obs=torch.cat([group.obs, image.obs]), obs_n=torch.cat([group.obs_n, image.obs_n]),
                       actions=torch.cat([group.actions, image.actions]),
                       obj_adv=torch.cat([group.obj_adv, group.obj_adv]),
                       cost_adv=torch.cat([group.cost_adv, group.cost_adv]),
                       index=torch.cat([group.index, group.index + group.count]), count=2 * group.count)

    # ---------------------------------------------------------------- the iteration
    def update(self, rollout: Rollout, preferences: torch.Tensor, slices: list[slice]) -> UpdateResult:
        c = self.config
        aggregate = self.aggregate_fn or self.algorithm.step_rule(c, self.multipliers.clone())
        result = UpdateResult()
        tm = result.timings
        t0 = time.perf_counter()
        adv = self.advantages(rollout)
        groups = [self.group_data(rollout, adv, part, preferences[p]) for p, part in enumerate(slices)]
        tm.other += time.perf_counter() - t0

        targets, steps, modes = [], [], {"normal": 0, "recovery": 0, "infeasible": 0}
        diag_rows: list[dict[str, float]] = []
        mirror_steps = c.mirror_steps  # the constructor checked that a mirror is set
        reflected_targets: list[tuple[torch.Tensor, torch.Tensor]] = []
        for data in groups:
            t0 = time.perf_counter()
            group = self.mirrored_group(data) if mirror_steps else data
            g, b = self.policy_gradients(group)
            tm.gradients += time.perf_counter() - t0
            t0 = time.perf_counter()
            states, count = self.fisher_states(group)
            fvp = self.reducer.fisher_vp(self.actor, states, count, group.preference)
            margins = step_margins(group.cost_value, self.thresholds / (1.0 - c.gamma), c.recovery_tolerance)
            res = aggregate(g, b, margins, group.preference, fvp, max_kl=c.max_kl, cg_iters=c.cg_iters,
                            damping=c.damping)
            elapsed = time.perf_counter() - t0
            row = _diagnostics(res)
            qp_time = float(getattr(res, "qp_solve_time", 0.0))
            tm.qp += qp_time
            tm.fisher_cg += max(0.0, elapsed - qp_time)
            step = res.step.detach().to(torch.float32)
            if not torch.all(torch.isfinite(step)):
                step = torch.zeros_like(step)
                row["nonfinite_step"] = 1.0
            row["step_norm"] = float(step.norm())
            modes[str(res.mode)] = modes.get(str(res.mode), 0) + 1
            if bool(getattr(res, "infeasible", False)):
                modes["infeasible"] += 1
            diag_rows.append(row)
            t0 = time.perf_counter()
            target, step, shrinks, kl = self.kl_checked_target(group, step)
            row["kl_actual"] = kl
            row["kl_backtracks"] = float(shrinks)
            if mirror_steps:  # the target on the collected states, then on their images
                n = data.obs.shape[0]
                reflected_targets.append((target[0][n:], target[1][n:]))
                target = (target[0][:n], target[1][:n])
            targets.append(target)
            steps.append(step)
            tm.other += time.perf_counter() - t0

        t0 = time.perf_counter()
        result.metrics.update(self.distill(groups, targets, steps, reflected_targets if mirror_steps else None))
        tm.distillation += time.perf_counter() - t0
        t0 = time.perf_counter()
        result.metrics.update(self.fit_critics(rollout, adv))
        tm.critic += time.perf_counter() - t0

        m = result.metrics
        for mode, count in modes.items():
            m[f"modes/{mode}"] = float(count)
        keys = sorted({k for row in diag_rows for k in row})
        for key in keys:
            vals = [row[key] for row in diag_rows if key in row]
            m[f"step/{key}"] = float(np.mean(vals))
            if key.startswith(("cg_residual", "qp_solve_time", "kl_quadratic")):
                m[f"step/{key}_max"] = float(np.max(vals))
        m["trust_region"] = c.max_kl
        if self.algorithm.lagrangian:  # after this update's steps: the new value applies from the next one
            excess = self.reducer.mean(rollout.costs.flatten(0, 1)) - self.thresholds
            self.multipliers = (self.multipliers + c.multiplier_lr * excess).clamp_min(0.0)
            for k, value in enumerate(self.multipliers.tolist()):
                m[f"multipliers/{k}"] = value
        cost_values = torch.stack([g.cost_value for g in groups]).mean(0)
        for k, value in enumerate(cost_values.tolist()):
            m[f"cost_estimate/{k}"] = value
        return result


def _diagnostics(res: Any) -> dict[str, float]:
    """Scalars of an `AggregateResult` for the iteration log (averaged over groups by the caller)."""
    out: dict[str, float] = {}
    if hasattr(res, "log_dict"):
        out.update({k.split("/", 1)[-1]: float(v) for k, v in res.log_dict(prefix="").items()})
    for name in ("qp_iterations", "cg_iterations"):
        if hasattr(res, name):
            out[name] = float(getattr(res, name))
    if hasattr(res, "qp_status"):
        out[f"qp_status/{res.qp_status}"] = 1.0
    if hasattr(res, "fallback") and res.fallback != "none":
        out[f"fallback/{res.fallback}"] = 1.0
    if hasattr(res, "predicted_objective_change"):
        out["min_predicted_objective_change"] = float(np.min(res.predicted_objective_change))
    return out
