"""Networks of the universal policy: pi(a | s, w), V_R(s, w) in R^N and V_C(s, w) in R^M.

The preference w is an input of every network, never part of the observation, so the same task trains and evaluates
any preference. The observation normaliser lives inside the actor (a buffer, not a parameter): the actor then *is* the
deployable function obs, w -> action, and export bakes the normaliser in for free. Critics read the actor's
normalised observation so the two never disagree about scaling.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import torch
from rsl_rl.modules.normalization import EmpiricalNormalization
from torch import nn

ACTIVATIONS: dict[str, type[nn.Module]] = {"elu": nn.ELU, "tanh": nn.Tanh, "relu": nn.ReLU, "silu": nn.SiLU}


@dataclass
class NetworkConfig:
    """The `network` config section: actor and critic sizes (sized for a 2-core CPU by default)."""

    actor_hidden: list[int] = field(default_factory=lambda: [128, 128])
    critic_hidden: list[int] = field(default_factory=lambda: [128, 128])
    activation: str = "elu"
    # rsl_rl's default is 1.0; on these tasks the wider start explores into standing still, so half of it
    init_std: float = 0.5
    # "separate": V_R and V_C on two trunks; "shared": one trunk with N + M heads, which halves the critic fit
    critic_trunk: str = "separate"

    def to_dict(self) -> dict:
        return asdict(self)


def mlp(in_dim: int, hidden: list[int], out_dim: int, activation: str) -> nn.Sequential:
    if activation not in ACTIVATIONS:
        raise ValueError(f"activation: expected one of {sorted(ACTIVATIONS)}, got {activation!r}")
    layers: list[nn.Module] = []
    last = in_dim
    for width in hidden:
        layers += [nn.Linear(last, width), ACTIVATIONS[activation]()]
        last = width
    layers.append(nn.Linear(last, out_dim))
    return nn.Sequential(*layers)


class UniversalActor(nn.Module):
    """Gaussian policy with a state-independent log-std, conditioned on the preference w."""

    def __init__(
        self,
        obs_dim: int,
        num_objectives: int,
        action_dim: int,
        hidden: list[int] | None = None,
        activation: str = "elu",
        init_std: float = 1.0,
    ) -> None:
        super().__init__()
        self.obs_dim, self.num_objectives, self.action_dim = obs_dim, num_objectives, action_dim
        self.normalizer = EmpiricalNormalization(obs_dim)
        self.mean_net = mlp(obs_dim + num_objectives, hidden or [128, 128], action_dim, activation)
        # Small last layer: the initial policy acts near the default pose, so early rollouts do not just fall over.
        with torch.no_grad():
            self.mean_net[-1].weight.mul_(0.01)
            self.mean_net[-1].bias.zero_()
        self.log_std = nn.Parameter(torch.full((action_dim,), float(torch.log(torch.tensor(init_std)))))

    def normalize(self, obs: torch.Tensor) -> torch.Tensor:
        return self.normalizer(obs)

    def mean_from_normalized(self, obs_n: torch.Tensor, preference: torch.Tensor) -> torch.Tensor:
        return self.mean_net(torch.cat([obs_n, preference], dim=-1))

    def forward(self, obs: torch.Tensor, preference: torch.Tensor) -> torch.Tensor:
        """Deterministic action (the mean) for raw observations: the function that gets exported."""
        return self.mean_from_normalized(self.normalize(obs), preference)

    def distribution(self, obs: torch.Tensor, preference: torch.Tensor) -> torch.distributions.Normal:
        mean = self.forward(obs, preference)
        return torch.distributions.Normal(mean, self.log_std.exp().expand_as(mean))


class MultiHeadCritic(nn.Module):
    """V(s, w) with one output head per objective (or per constraint); reads normalised observations."""

    def __init__(self, obs_dim: int, num_objectives: int, num_heads: int, hidden: list[int], activation: str) -> None:
        super().__init__()
        self.num_heads = num_heads
        self.net = mlp(obs_dim + num_objectives, hidden, num_heads, activation)

    def forward(self, obs_n: torch.Tensor, preference: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([obs_n, preference], dim=-1))

    def output_layers(self) -> list[tuple[nn.Linear, slice]]:
        """The last linear layer and the heads it produces (`ValueScale` rescales it when the returns move)."""
        return [(self.net[-1], slice(0, self.num_heads))]


class CriticPair(nn.Module):
    """V_R (N heads) and V_C (M heads) on two separate trunks, read as one critic with N + M outputs."""

    def __init__(self, reward: MultiHeadCritic, cost: MultiHeadCritic) -> None:
        super().__init__()
        self.reward, self.cost = reward, cost
        self.num_heads = reward.num_heads + cost.num_heads

    def forward(self, obs_n: torch.Tensor, preference: torch.Tensor) -> torch.Tensor:
        return torch.cat([self.reward(obs_n, preference), self.cost(obs_n, preference)], dim=-1)

    def output_layers(self) -> list[tuple[nn.Linear, slice]]:
        n = self.reward.num_heads
        return [(self.reward.net[-1], slice(0, n)), (self.cost.net[-1], slice(n, self.num_heads))]


CRITIC_TRUNKS = ("separate", "shared")


def build_critic(obs_dim: int, num_objectives: int, num_constraints: int, config: NetworkConfig) -> nn.Module:
    """The value critic: outputs [..., N + M], the N objective values first, then the M constraint values.

    "shared" fits every head on one trunk (one forward and backward pass per minibatch instead of two); "separate"
    keeps the objective and constraint values apart, as the algorithm was first trained here."""
    hidden, act = config.critic_hidden, config.activation
    if config.critic_trunk == "shared":
        return MultiHeadCritic(obs_dim, num_objectives, num_objectives + num_constraints, hidden, act)
    if config.critic_trunk == "separate":
        return CriticPair(MultiHeadCritic(obs_dim, num_objectives, num_objectives, hidden, act),
                          MultiHeadCritic(obs_dim, num_objectives, num_constraints, hidden, act))
    raise ValueError(f"network.critic_trunk: expected one of {list(CRITIC_TRUNKS)}, got {config.critic_trunk!r}")


def build_actor(obs_dim: int, num_objectives: int, action_dim: int, config: NetworkConfig) -> UniversalActor:
    return UniversalActor(obs_dim, num_objectives, action_dim, config.actor_hidden, config.activation, config.init_std)
