"""GAE against a brute-force reference, including time-out bootstrapping from the final observation."""

from __future__ import annotations

import torch
from torch import nn

from legged_cmorl.algo.gae import gae
from legged_cmorl.algo.storage import Rollout, bootstrap_values


def _brute_force(rewards, value_of, obs, final_obs, terminated, truncated, gamma, lam):
    """A_t = sum_l (gamma lam)^l delta_{t+l} over the rest of the episode, every term computed from scratch."""
    steps, envs, heads = rewards.shape
    adv = torch.zeros(steps, envs, heads, dtype=torch.float64)
    for b in range(envs):
        for t in range(steps):
            total, factor = torch.zeros(heads, dtype=torch.float64), 1.0
            for u in range(t, steps):
                if terminated[u, b]:
                    next_v = torch.zeros(heads, dtype=torch.float64)
                elif truncated[u, b]:
                    next_v = value_of(final_obs[u, b])
                else:
                    next_v = value_of(obs[u + 1, b])
                delta = rewards[u, b].double() + gamma * next_v - value_of(obs[u, b])
                total += factor * delta
                if terminated[u, b] or truncated[u, b]:
                    break
                factor *= gamma * lam
            adv[t, b] = total
    return adv


class _Critic(nn.Module):
    def __init__(self, obs_dim: int, n: int, heads: int) -> None:
        super().__init__()
        self.lin = nn.Linear(obs_dim + n, heads)

    def forward(self, obs_n, w):
        return self.lin(torch.cat([obs_n, w], -1))


def test_gae_matches_brute_force_with_timeouts_and_terminations():
    gen = torch.Generator().manual_seed(0)
    steps, envs, obs_dim, heads, n = 9, 5, 3, 2, 2
    obs = torch.randn(steps + 1, envs, obs_dim, generator=gen)
    final_obs = obs[1:].clone()
    terminated = torch.zeros(steps, envs, dtype=torch.bool)
    truncated = torch.zeros(steps, envs, dtype=torch.bool)
    terminated[2, 0] = terminated[6, 1] = terminated[8, 3] = True
    truncated[4, 0] = truncated[3, 2] = truncated[8, 4] = truncated[5, 3] = True
    for t, b in torch.nonzero(truncated).tolist():  # a timed-out episode's last obs differs from the new episode's
        final_obs[t, b] = torch.randn(obs_dim, generator=gen)
    rewards = torch.randn(steps, envs, heads, generator=gen)
    w = torch.softmax(torch.randn(envs, n, generator=gen), -1)
    critic = _Critic(obs_dim, n, heads)
    rollout = Rollout(obs=obs, final_obs=final_obs, actions=torch.zeros(steps, envs, 1),
                      log_probs=torch.zeros(steps, envs), objectives=rewards, costs=rewards, terminated=terminated,
                      truncated=truncated, preferences=w)
    values, next_values = bootstrap_values(critic, lambda x: x, rollout)
    gamma, lam = 0.97, 0.9
    adv, ret = gae(rewards, values, next_values, terminated, truncated, gamma, lam)
    for b in range(envs):
        value_of = lambda o, b=b: critic(o[None], w[b][None])[0].detach().double()  # noqa: E731
        ref = _brute_force(rewards[:, b:b + 1], value_of, obs[:, b:b + 1], final_obs[:, b:b + 1],
                           terminated[:, b:b + 1], truncated[:, b:b + 1], gamma, lam)
        torch.testing.assert_close(adv[:, b:b + 1].double(), ref, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(ret, adv + values)


def test_time_out_is_bootstrapped_and_termination_is_not():
    """Constant reward 1 with the exact infinite-horizon critic 1/(1-gamma): a time-out is not an end, so every
    advantage is 0; a termination really ends the return, so the step before it has advantage -gamma/(1-gamma)."""
    gamma, lam = 0.9, 0.95
    steps = 6
    rewards = torch.ones(steps, 2, 1)
    values = torch.full((steps, 2, 1), 1 / (1 - gamma))
    next_values = values.clone()
    truncated = torch.zeros(steps, 2, dtype=torch.bool)
    terminated = torch.zeros(steps, 2, dtype=torch.bool)
    truncated[2, 0] = True
    terminated[2, 1] = True
    adv, _ = gae(rewards, values, next_values, terminated, truncated, gamma, lam)
    torch.testing.assert_close(adv[:, 0], torch.zeros(steps, 1))
    assert abs(float(adv[2, 1]) - (1 - 1 / (1 - gamma))) < 1e-5
    # before the termination the deficit propagates back with weight (gamma * lam) per step
    assert abs(float(adv[1, 1]) - gamma * lam * float(adv[2, 1])) < 1e-5
    torch.testing.assert_close(adv[3:, 1], torch.zeros(steps - 3, 1))
