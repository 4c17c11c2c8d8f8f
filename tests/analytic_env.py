"""A small analytic CMORL problem that follows the batched-env contract, so the trainer can be checked end to end.

Every step the agent picks a point a in R^2 (a context in the observation is a distractor it must learn to ignore):

    objective 1:  r1 = -s1 * |a - (1, 1)|^2        objective 2:  r2 = -s2 * |a - (-1, 1)|^2
    constraint:   c  = a_y,   threshold d = 0.5 per step

The two objectives conflict along x and both pull a_y up to 1, which the constraint forbids. Episodes last
`episode_steps` steps and end by a time-out (bootstrapped), so the trainer's truncation handling is exercised.

The constrained-Pareto front of deterministic actions is the segment a = (x, 0.5), x in [-1, 1]:
    f1 = -s1 * ((x - 1)^2 + 0.25),   f2 = -s2 * ((x + 1)^2 + 0.25)
(any point with a_y < 0.5 is dominated by moving it up to 0.5; any x outside [-1, 1] by moving it inside).
Scales s1, s2 > 0 leave the front's shape unchanged, which tests scale invariance.
"""

from __future__ import annotations

from typing import Any

import numpy as np

TARGETS = np.array([[1.0, 1.0], [-1.0, 1.0]], dtype=np.float32)
COST_THRESHOLD = 0.5


def front_point(x: np.ndarray | float, scales: tuple[float, float] = (1.0, 1.0)) -> np.ndarray:
    """True CP-front objectives [.., 2] at a = (x, 0.5)."""
    x = np.asarray(x, dtype=np.float64)
    f1 = -scales[0] * ((x - 1.0) ** 2 + 0.25)
    f2 = -scales[1] * ((x + 1.0) ** 2 + 0.25)
    return np.stack([f1, f2], axis=-1)


def objectives_of(actions: np.ndarray, scales: tuple[float, float] = (1.0, 1.0)) -> np.ndarray:
    a = np.asarray(actions, dtype=np.float64)
    return np.stack([-scales[i] * np.square(a - TARGETS[i]).sum(-1) for i in range(2)], axis=-1)


class AnalyticEnv:
    """Batched env of the contract in docs/contracts.md, with `state_dict()` for exact resume."""

    objective_names = ("near_a", "near_b")
    constraint_names = ("height",)
    task = "analytic"
    control_dt = 0.02
    physics_dt = 0.02
    model = None

    def __init__(self, num_envs: int, seed: int = 0, episode_steps: int = 5,
                 scales: tuple[float, float] = (1.0, 1.0)) -> None:
        self.num_envs = num_envs
        self.obs_dim, self.action_dim = 2, 2
        self.num_objectives, self.num_constraints = 2, 1
        self.constraint_thresholds = np.array([COST_THRESHOLD], dtype=np.float32)
        self.max_episode_steps = episode_steps
        self.scales = (float(scales[0]), float(scales[1]))
        self.overrides = {"episode_steps": episode_steps, "scales": list(self.scales)}
        self.rng = np.random.default_rng(seed)
        self.t = np.zeros(num_envs, dtype=np.int64)
        self.context = np.zeros((num_envs, 2), dtype=np.float32)

    def _draw(self, count: int) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, size=(count, 2)).astype(np.float32)

    def reset(self) -> np.ndarray:
        self.t[:] = 0
        self.context = self._draw(self.num_envs)
        return self.context.copy()

    def step(self, actions: np.ndarray):
        actions = np.asarray(actions, dtype=np.float32)
        if actions.shape != (self.num_envs, self.action_dim):
            raise ValueError(f"actions: expected shape {(self.num_envs, self.action_dim)}, got {actions.shape}")
        invalid = ~np.all(np.isfinite(actions), axis=1)
        safe = np.where(invalid[:, None], 0.0, actions)
        objectives = objectives_of(safe, self.scales).astype(np.float32)
        costs = safe[:, 1:2].astype(np.float32)
        self.t += 1
        truncated = (self.t >= self.max_episode_steps) & ~invalid
        terminated = invalid.copy()
        done = truncated | terminated
        final_obs = self.context.copy()
        if done.any():
            self.context[done] = self._draw(int(done.sum()))
            self.t[done] = 0
        info = {"final_obs": final_obs, "time_outs": truncated.copy(), "invalid_action": invalid,
                "physics_reset": np.zeros(self.num_envs, dtype=bool)}
        return self.context.copy(), objectives, costs, terminated, truncated, info

    def state_dict(self) -> dict[str, Any]:
        return {"rng": self.rng.bit_generator.state, "t": self.t.copy(), "context": self.context.copy()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.rng.bit_generator.state = state["rng"]
        self.t = np.array(state["t"], dtype=np.int64)
        self.context = np.array(state["context"], dtype=np.float32)
