"""The `comoga` config section: settings of the universal trainer's update, shared by every step rule it drives
(comoga, ls, lag, cagrad-lag). docs/algorithm.md states what each one does; docs/results.md holds the measurements
behind the defaults. Defaults are sized for 512 envs on two CPU cores."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from legged_cmorl.settings import Check


@dataclass
class ComogaConfig:
    """The `comoga` config section (`--set comoga.KEY=VALUE`)."""

    gamma: float = 0.99
    lam: float = 0.95
    # per-step cost of the absorbing state a termination (fall) leads to; 1 = every cost's maximum, as evaluation
    fall_cost: float = 1.0
    # train against thresholds d * (1 - cost_margin) while evaluation judges against d: a constrained update settles
    # on its boundary, and the deterministic policy on fixed commands costs a little more than the stochastic one
    # on the sampled commands it was trained on
    cost_margin: float = 0.15
    # preference groups per update, and how their preferences are drawn: "dirichlet" or "hybrid" (half one-hot,
    # half Dirichlet, the paper's appendix D.3); hybrid trains the slider's ends on every update
    num_groups: int = 4
    preference_sampling: str = "hybrid"
    dirichlet_alpha: float = 1.0
    # train on these preferences only (cycled over the groups) instead of sampling, e.g. [[1, 0]] for a
    # single-objective run; each must have one weight per objective and lie on the simplex
    fixed_preferences: list[list[float]] = field(default_factory=list)
    # the first warmup_iterations train on warmup_preferences only (cycled over the groups; empty: the one-hot of
    # the first objective, the task's primary one), then sampling starts: a gait is learned at the primary
    # objective before the energy-leaning preferences, whose nearest optimum is standing still, pull on it
    warmup_iterations: int = 150
    warmup_preferences: list[list[float]] = field(default_factory=list)
    # constraint name -> per-step threshold enforced during the warm-up instead of d (1 - cost_margin); after it
    # the threshold moves linearly to d (1 - cost_margin) over threshold_anneal_iterations: a curriculum for a
    # constraint the policy can only meet once it moves (empty: every constraint at d (1 - cost_margin) throughout)
    warmup_thresholds: dict[str, float] = field(default_factory=dict)
    threshold_anneal_iterations: int = 0
    # local region 1/2 dtheta^T H dtheta <= max_kl, with the true-KL check below
    max_kl: float = 0.1
    # lengthen each QP step (a direction) to the region boundary, never past a linearised cost constraint
    # (`legged_cmorl.algo.comoga.aggregate`): the minimum-norm step alone sits deep inside the region
    extend_to_boundary: bool = True
    # recovery steps lengthened too, each violated cost lowered as far below its threshold as the region allows;
    # False: a recovery step is the QP's minimum-norm solution (the paper's), the violated costs back to their
    # thresholds to first order and no further
    extend_recovery_steps: bool = True
    # an objective whose weight is 0 keeps its QP row g_i^T dtheta >= 0, so no step lowers it (the paper's QP);
    # False leaves those rows out: the slider's ends then follow their one objective and the costs alone
    hold_unweighted_objectives: bool = True
    # while a constraint is violated the step still brings every violated cost back to its threshold (to first
    # order) and spends what the trust region has left on the objectives; False: the paper's recovery step, the
    # cost rows alone, which ignores the objectives
    recovery_objectives: bool = False
    # a cost estimate above its threshold by at most this share of the threshold still gets a normal step, whose
    # cost row then keeps that cost from rising (margin 0); beyond it, a recovery step. 0: any excess is a
    # violation (the paper's rule)
    recovery_tolerance: float = 0.0
    # a group step whose true mean KL from pi_old exceeds ratio * max_kl is halved, at most this many times
    # (TRPO's check: the quadratic model of the KL underestimates large steps)
    kl_backtrack_ratio: float = 1.5
    kl_backtrack_steps: int = 6
    cg_iters: int = 10
    damping: float = 0.05
    # fraction of each group's states used for Fisher-vector products (TRPO-style subsampling; gradients use all)
    fisher_fraction: float = 0.1
    # distillation of the P targets into the universal policy with Adam
    distill_epochs: int = 5
    distill_minibatches: int = 4
    distill_lr: float = 1e-3
    # where the fit starts: "mean_step" (theta_old + the mean of the P steps, the fit's solution in its quadratic
    # model when the groups' Fishers agree) or "old" (theta_old, the paper's)
    distill_init: str = "mean_step"
    # fit the shared log-std by distillation too; False: it takes the mean of the groups' log-std steps (Adam's
    # sign-like updates would move it at ~lr per step whatever its gradient)
    distill_log_std: bool = False
    # also fit each state's left/right mirror image to the mirror image of its target action (`envs.mirror`;
    # needs an env with a `mirror` map): the universal policy learns one gait and its reflection from each sample
    mirror_augmentation: bool = False
    # compute each group's step on its samples and their mirror images (same advantages), as rsl_rl's symmetry
    # augmentation does for PPO: the step then moves pi(M s) by M times the move of pi(s), to first order, so the
    # mean step the distillation starts from already fits the reflected states (needs mirror_augmentation)
    mirror_steps: bool = False
    # critics: MSE to GAE returns, each head's loss divided by its return variance (keeps objective scales apart)
    critic_epochs: int = 5
    critic_minibatches: int = 4
    critic_lr: float = 1e-3
    max_grad_norm: float = 1.0
    # floor of the policy std after distillation (keeps exploration from collapsing to zero)
    min_std: float = 0.05
    # Lagrangian step rules only (lag, cagrad-lag): lambda <- max(0, lambda + lr * (mean cost - d)) per iteration,
    # per-step units, as ppo-lag; their cost gradients b_k are those CoMOGA gets
    multiplier_lr: float = 0.05
    multiplier_init: float = 0.0


def comoga_checks(c: ComogaConfig, num_envs: int) -> list[Check]:
    """The range of every `comoga.*` setting (a group needs at least one env)."""
    return [
        (c.multiplier_lr >= 0, "comoga.multiplier_lr", "a number >= 0", c.multiplier_lr),
        (c.multiplier_init >= 0, "comoga.multiplier_init", "a number >= 0", c.multiplier_init),
        (0.0 < c.gamma < 1.0, "comoga.gamma", "a number in (0, 1)", c.gamma),
        (0.0 <= c.lam <= 1.0, "comoga.lam", "a number in [0, 1]", c.lam),
        (c.fall_cost >= 0.0, "comoga.fall_cost", "a number >= 0", c.fall_cost),
        (0.0 <= c.cost_margin < 1.0, "comoga.cost_margin", "a share in [0, 1)", c.cost_margin),
        (0.0 <= c.recovery_tolerance <= 1.0, "comoga.recovery_tolerance", "a share in [0, 1]",
         c.recovery_tolerance),
        (1 <= c.num_groups <= num_envs, "comoga.num_groups", f"an integer in [1, run.num_envs={num_envs}]",
         c.num_groups),
        (c.preference_sampling in ("dirichlet", "hybrid"), "comoga.preference_sampling", "'dirichlet' or 'hybrid'",
         c.preference_sampling),
        (c.dirichlet_alpha > 0, "comoga.dirichlet_alpha", "a number > 0", c.dirichlet_alpha),
        (c.max_kl > 0, "comoga.max_kl", "a number > 0", c.max_kl),
        (c.kl_backtrack_ratio >= 1, "comoga.kl_backtrack_ratio", "a number >= 1", c.kl_backtrack_ratio),
        (c.warmup_iterations >= 0, "comoga.warmup_iterations", "an integer >= 0", c.warmup_iterations),
        (all(not isinstance(d, bool) and isinstance(d, (int, float)) and math.isfinite(d) and d >= 0
             for d in c.warmup_thresholds.values()), "comoga.warmup_thresholds",
         "constraint name -> a per-step threshold >= 0", c.warmup_thresholds),
        (c.threshold_anneal_iterations >= 0, "comoga.threshold_anneal_iterations", "an integer >= 0",
         c.threshold_anneal_iterations),
        (c.kl_backtrack_steps >= 0, "comoga.kl_backtrack_steps", "an integer >= 0", c.kl_backtrack_steps),
        (c.cg_iters >= 1, "comoga.cg_iters", "an integer >= 1", c.cg_iters),
        (c.damping >= 0, "comoga.damping", "a number >= 0", c.damping),
        (0.0 < c.fisher_fraction <= 1.0, "comoga.fisher_fraction", "a number in (0, 1]", c.fisher_fraction),
        (c.distill_init in ("mean_step", "old"), "comoga.distill_init", "'mean_step' or 'old'", c.distill_init),
        (c.distill_epochs >= 0, "comoga.distill_epochs", "an integer >= 0", c.distill_epochs),
        (c.distill_minibatches >= 1, "comoga.distill_minibatches", "an integer >= 1", c.distill_minibatches),
        (c.critic_epochs >= 0, "comoga.critic_epochs", "an integer >= 0", c.critic_epochs),
        (c.critic_minibatches >= 1, "comoga.critic_minibatches", "an integer >= 1", c.critic_minibatches),
        (c.distill_lr > 0, "comoga.distill_lr", "a number > 0", c.distill_lr),
        (c.critic_lr > 0, "comoga.critic_lr", "a number > 0", c.critic_lr),
        (c.max_grad_norm > 0, "comoga.max_grad_norm", "a number > 0", c.max_grad_norm),
        (c.min_std > 0, "comoga.min_std", "a number > 0", c.min_std),
    ]
