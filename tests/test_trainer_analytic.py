"""The trainer, unchanged, learns the constrained-Pareto front of the analytic problem in tests/analytic_env.py."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from analytic_env import COST_THRESHOLD, AnalyticEnv, front_point, objectives_of

from legged_cmorl.runner.config import TrainConfig, apply_overrides
from legged_cmorl.runner.trainer import Trainer

GRID = np.linspace(0.0, 1.0, 6)
FRONT_X = np.linspace(-1.0, 1.0, 2001)
FRONT_RANGE = 4.0  # each objective spans 4 along the front (x from -1 to 1)


def analytic_config(*overrides: str) -> TrainConfig:
    """Small networks and batch; gamma 0.9 because 5-step episodes make a 100-step horizon's values slow to learn.
    Hybrid preference sampling so the simplex's vertices (w one-hot), where the grid's ends are, are trained too.
    The paper's distillation (Adam from theta_old, log-std fitted too) and no warm-up: the trainer's defaults keep
    the log-std out of Adam's reach for the legged tasks, and the natural-gradient steps alone shrink it slowly;
    the clipped one-step actions here need a small std to reach the front's ends in 40 iterations (measured with
    the log-std out of distillation: a_x spans -0.61..0.61 from the mean step, -0.64..0.68 from theta_old, against
    -0.96..0.98 here; feasible and within 0.1 of the front in between either way). No cost margin: the front is the
    one of the threshold itself (the margin has its own test below)."""
    config = TrainConfig()
    apply_overrides(config, [
        "run.task=analytic", "run.num_envs=128", "run.steps_per_env=10", "run.iterations=40",
        "comoga.num_groups=4", "comoga.fisher_fraction=0.25", "comoga.max_kl=0.03", "comoga.gamma=0.9",
        "comoga.preference_sampling=hybrid", "comoga.warmup_iterations=0",
        "comoga.distill_init=old", "comoga.distill_log_std=true", "comoga.cost_margin=0",
        "network.actor_hidden=[32,32]", "network.critic_hidden=[32,32]", *overrides,
    ])
    return config


def train_analytic(config: TrainConfig, scales=(1.0, 1.0)) -> tuple[Trainer, dict]:
    torch.set_num_threads(1)
    env = AnalyticEnv(config.run.num_envs, seed=config.run.seed, scales=scales)
    trainer = Trainer(config, env)
    for _ in range(config.run.iterations):
        metrics = trainer.train_iteration()
    return trainer, metrics


def policy_actions(trainer: Trainer) -> np.ndarray:
    """Deterministic actions a(w) [len(GRID), 2] for w = (x, 1 - x); the context input is a distractor."""
    w = torch.tensor(np.stack([GRID, 1 - GRID], 1), dtype=torch.float32)
    with torch.no_grad():
        return trainer.actor(torch.zeros(len(GRID), 2), w).numpy()


@pytest.mark.parametrize("scales", [(1.0, 1.0), (1.0, 30.0)], ids=["equal-scales", "objective-2-x30"])
def test_universal_policy_reaches_the_constrained_pareto_front(scales):
    trainer, metrics = train_analytic(analytic_config(), scales)
    actions = policy_actions(trainer)
    x, y = actions[:, 0], actions[:, 1]
    # Feasible: every preference's action respects a_y <= 0.5 up to the estimator's noise (~0.03 per group).
    assert np.all(y <= COST_THRESHOLD + 0.06), y
    # Near the true front: distance in objective space, each objective divided by its range along the front.
    points = objectives_of(actions, scales) / np.array(scales) / FRONT_RANGE
    front = front_point(FRONT_X) / FRONT_RANGE
    gaps = np.min(np.linalg.norm(points[:, None, :] - front[None], axis=-1), axis=1)
    assert np.all(gaps < 0.1), gaps
    # The preference sweeps the front: more weight on objective 1 moves a_x towards its target (1, 1).
    assert np.all(np.diff(x) > 0), x
    assert x[0] < -0.8 and x[-1] > 0.8, x
    assert metrics["costs/height"] <= COST_THRESHOLD + 0.06


def test_cost_margin_moves_the_learned_front_inside_the_threshold():
    """With comoga.cost_margin m the trainer enforces d (1 - m): the front's a_y = d becomes a_y = 0.3 for m = 0.4,
    still active (a_y pushed up to it, since both objectives want a_y = 1), and the threshold itself is untouched."""
    config = analytic_config("comoga.cost_margin=0.4")
    trainer, _ = train_analytic(config)
    y = policy_actions(trainer)[:, 1]
    target = COST_THRESHOLD * 0.6
    assert np.all(y <= target + 0.06), y
    assert np.all(y >= target - 0.1), y  # the constraint binds at the tightened threshold, not far below it
    assert float(trainer.env.constraint_thresholds[0]) == COST_THRESHOLD
