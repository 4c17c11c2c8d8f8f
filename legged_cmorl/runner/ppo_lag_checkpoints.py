"""ppo-lag checkpoints in the project's format: every command that loads a run loads a ppo-lag run too.

rsl_rl's actor reads [obs, w] through one `EmpiricalNormalization` of the whole input; the project's
`UniversalActor` normalises obs only and reads w as it is. The two compute the same function once the normalisation
of w is folded into the first layer (x_w = (w - mu_w) / (sigma_w + eps), so W_w x_w + b = (W_w / (sigma_w + eps)) w
+ b - (W_w / (sigma_w + eps)) mu_w): `universal_actor_state` does that, and the file carries the converted actor for
explore and export plus rsl_rl's own saved dict (`rsl_rl_state`, exactly what `OnPolicyRunner.save` writes), from
which `legged-cmorl eval` rebuilds rsl_rl's actor itself.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from legged_cmorl.algo.modules import NetworkConfig, build_actor
from legged_cmorl.checkpoint import env_record, make_payload, save_checkpoint


def universal_actor_state(actor_state: dict[str, torch.Tensor], obs_dim: int, num_objectives: int,
                          action_dim: int, network: NetworkConfig) -> dict[str, torch.Tensor]:
    """The `UniversalActor` state_dict computing what the rsl_rl `MLPModel` actor with `actor_state` computes.

    Called while rsl_rl trains: the template actor is built under a forked torch RNG, since its initialisation
    would otherwise consume the global generator PPO samples from and change the rest of the run."""
    with torch.random.fork_rng(devices=[]):
        actor = build_actor(obs_dim, num_objectives, action_dim, network)
    eps = float(actor.normalizer.eps)
    mean, std = actor_state["obs_normalizer._mean"], actor_state["obs_normalizer._std"]
    state = {k: v.clone() for k, v in actor.state_dict().items()}
    for name in ("_mean", "_var", "_std"):
        state[f"normalizer.{name}"] = actor_state[f"obs_normalizer.{name}"][:, :obs_dim].clone()
    state["normalizer.count"] = actor_state["obs_normalizer.count"].clone()
    layers = sorted({int(k.split(".")[1]) for k in actor_state if k.startswith("mlp.")})
    for i in layers:
        state[f"mean_net.{i}.weight"] = actor_state[f"mlp.{i}.weight"].clone()
        state[f"mean_net.{i}.bias"] = actor_state[f"mlp.{i}.bias"].clone()
    first = actor_state[f"mlp.{layers[0]}.weight"]
    w_cols = first[:, obs_dim:] / (std[0, obs_dim:] + eps)
    state[f"mean_net.{layers[0]}.weight"] = torch.cat([first[:, :obs_dim], w_cols], dim=1)
    state[f"mean_net.{layers[0]}.bias"] = actor_state[f"mlp.{layers[0]}.bias"] - w_cols @ mean[0, obs_dim:]
    if "distribution.std_param" in actor_state:
        state["log_std"] = actor_state["distribution.std_param"].log()
    else:  # GaussianDistribution(std_type="log")
        state["log_std"] = actor_state["distribution.log_std_param"].clone()
    actor.load_state_dict(state)  # refuses a layout this conversion does not know
    return state


def save_ppo_lag_checkpoint(folder: Path, env: Any, network: NetworkConfig, gamma: float, run_id: str,
                            rsl_rl_state: dict[str, Any], resume_state: dict[str, Any] | None = None,
                            algo: str = "ppo-lag") -> Path:
    """checkpoints/iter_NNNNNN.pt and latest.pt from rsl_rl's saved dict (its "iter" is 0-based, N = iter + 1);
    `algo` names the trainer ("ppo": stock PPO of `bench learnability`).

    `resume_state` ({"vec": the Lagrangian wrapper's `state_dict()`, "torch_rng": torch's generator}) is stored as
    `ppo_lag_state`: with it `legged-cmorl train --resume` continues the run exactly."""
    iteration = int(rsl_rl_state["iter"]) + 1
    actor = universal_actor_state(rsl_rl_state["actor_state_dict"], int(env.obs_dim), int(env.num_objectives),
                                  int(env.action_dim), network)
    extra = {} if resume_state is None else {"ppo_lag_state": resume_state}
    payload = make_payload(run_id=run_id, iteration=iteration, algo=algo, **env_record(env),
                           gamma=float(gamma), network=network.to_dict(), actor=actor, rsl_rl_state=rsl_rl_state,
                           **extra)
    path = folder / f"iter_{iteration:06d}.pt"
    save_checkpoint(path, payload)
    save_checkpoint(folder / "latest.pt", payload)
    return path
