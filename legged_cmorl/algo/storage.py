"""Rollout storage for one on-policy iteration of a preference-conditioned policy.

Values are *not* computed step by step during the rollout: the critics are evaluated once, batched, on all stored
observations after it (and on the final observations of timed-out episodes), which is several times cheaper on a CPU
than T small forward passes and gives the same numbers because neither critic nor normaliser changes mid-rollout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch


@dataclass
class Rollout:
    """Tensors [T, B, ...] of one rollout; `obs` has T + 1 rows (the last is the observation after the final step)."""

    obs: torch.Tensor  # [T + 1, B, obs_dim], raw (un-normalised)
    final_obs: torch.Tensor  # [T, B, obs_dim], last obs of an episode that ended at step t (= obs[t + 1] elsewhere)
    actions: torch.Tensor  # [T, B, action_dim]
    log_probs: torch.Tensor  # [T, B], behaviour policy
    objectives: torch.Tensor  # [T, B, N]
    costs: torch.Tensor  # [T, B, M]
    terminated: torch.Tensor  # [T, B] bool
    truncated: torch.Tensor  # [T, B] bool
    preferences: torch.Tensor  # [B, N], constant over the rollout (each env acts for its group's w)

    @property
    def num_steps(self) -> int:
        return int(self.actions.shape[0])

    @property
    def num_envs(self) -> int:
        return int(self.actions.shape[1])


class RolloutStorage:
    """Preallocated buffers filled one env step at a time, then frozen into a `Rollout`."""

    def __init__(self, num_steps: int, num_envs: int, obs_dim: int, action_dim: int, num_objectives: int,
                 num_constraints: int, device: torch.device | str = "cpu") -> None:
        """Buffers on the learner's `device`; `add` copies each step's numpy arrays there."""
        self.num_steps, self.num_envs = num_steps, num_envs
        d = torch.device(device)
        self.obs = torch.zeros(num_steps + 1, num_envs, obs_dim, device=d)
        self.final_obs = torch.zeros(num_steps, num_envs, obs_dim, device=d)
        self.actions = torch.zeros(num_steps, num_envs, action_dim, device=d)
        self.log_probs = torch.zeros(num_steps, num_envs, device=d)
        self.objectives = torch.zeros(num_steps, num_envs, num_objectives, device=d)
        self.costs = torch.zeros(num_steps, num_envs, num_constraints, device=d)
        self.terminated = torch.zeros(num_steps, num_envs, dtype=torch.bool, device=d)
        self.truncated = torch.zeros(num_steps, num_envs, dtype=torch.bool, device=d)
        self.preferences = torch.zeros(num_envs, num_objectives, device=d)
        self.step = 0

    def start(self, obs: np.ndarray | torch.Tensor, preferences: torch.Tensor) -> None:
        self.step = 0
        self.obs[0] = torch.as_tensor(obs)
        self.preferences.copy_(preferences)

    def add(self, actions: torch.Tensor, log_probs: torch.Tensor, next_obs: np.ndarray, objectives: np.ndarray,
            costs: np.ndarray, terminated: np.ndarray, truncated: np.ndarray, final_obs: np.ndarray) -> None:
        t = self.step
        if t >= self.num_steps:
            raise RuntimeError(f"rollout storage is full ({self.num_steps} steps); call start() first")
        self.actions[t] = actions
        self.log_probs[t] = log_probs
        self.obs[t + 1] = torch.as_tensor(next_obs)
        self.objectives[t] = torch.as_tensor(objectives)
        self.costs[t] = torch.as_tensor(costs)
        self.terminated[t] = torch.as_tensor(terminated)
        self.truncated[t] = torch.as_tensor(truncated)
        self.final_obs[t] = torch.as_tensor(final_obs)
        self.step += 1

    def rollout(self) -> Rollout:
        if self.step != self.num_steps:
            raise RuntimeError(f"rollout incomplete: {self.step} of {self.num_steps} steps")
        return Rollout(self.obs, self.final_obs, self.actions, self.log_probs, self.objectives, self.costs,
                       self.terminated, self.truncated, self.preferences)


@torch.no_grad()
def bootstrap_values(critic, normalize, rollout: Rollout) -> tuple[torch.Tensor, torch.Tensor]:
    """V(s_t) and V(s_{t+1}) [T, B, K] for one critic, with V(final_obs) where an episode was truncated.

    `normalize` maps raw observations to the critic's input (the actor's normaliser). Rows that terminated get
    V(obs[t+1]) of the new episode here; GAE multiplies them by zero.
    """
    steps, envs = rollout.num_steps, rollout.num_envs
    obs_n = normalize(rollout.obs.reshape((steps + 1) * envs, -1))
    w = rollout.preferences.repeat(steps + 1, 1)
    all_values = critic(obs_n, w).reshape(steps + 1, envs, -1)
    values, next_values = all_values[:-1], all_values[1:].clone()
    t_idx, b_idx = torch.nonzero(rollout.truncated, as_tuple=True)
    if t_idx.numel():
        final_n = normalize(rollout.final_obs[t_idx, b_idx])
        next_values[t_idx, b_idx] = critic(final_n, rollout.preferences[b_idx])
    return values, next_values
