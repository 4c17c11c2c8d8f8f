"""Generalised advantage estimation, one column per reward/cost head, with time-out bootstrapping.

Why a separate `next_values` input instead of the usual "add gamma * V(final_obs) to the reward" trick: the trick
folds the bootstrap into the reward, which also leaks it into the GAE accumulation of the *previous* steps with the
wrong lambda weight. Passing V(s_{t+1}) explicitly (the final observation's value where an episode timed out, zero
where it terminated) gives the textbook estimator, and a brute-force reference in the tests checks exactly that.
"""

from __future__ import annotations

import torch


def gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    next_values: torch.Tensor,
    terminated: torch.Tensor,
    truncated: torch.Tensor,
    gamma: float,
    lam: float,
    terminal_values: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Advantages and returns [T, B, K] for rewards/values [T, B, K].

    next_values[t] must be V(s_{t+1}) of the *same* episode: V(obs[t+1]) where the episode goes on, V(final_obs[t])
    where it was truncated (a time-out is not a real end, so it is bootstrapped); rows where it terminated are
    ignored and get `terminal_values` [K] instead (default 0: a real end is worth nothing more; a fall that counts
    as an absorbing failure state costs c_fall / (1 - gamma)). The lambda-accumulation stops at every episode end,
    terminated or truncated, because obs[t+1] belongs to a new episode there.
    """
    if rewards.shape != values.shape or rewards.shape != next_values.shape:
        raise ValueError(f"rewards {tuple(rewards.shape)}, values {tuple(values.shape)} and next_values "
                         f"{tuple(next_values.shape)} must all be [T, B, K]")
    steps = rewards.shape[0]
    term = terminated.to(rewards.dtype).unsqueeze(-1)
    done = (terminated | truncated).to(rewards.dtype).unsqueeze(-1)
    bootstrap = (1.0 - term) * next_values
    if terminal_values is not None:
        bootstrap = bootstrap + term * terminal_values.to(rewards.dtype)
    deltas = rewards + gamma * bootstrap - values
    advantages = torch.zeros_like(rewards)
    running = torch.zeros_like(rewards[0])
    for t in reversed(range(steps)):
        running = deltas[t] + gamma * lam * (1.0 - done[t]) * running
        advantages[t] = running
    return advantages, advantages + values
