"""An rsl_rl `VecEnv` over a batched task, scalarised so stock `rsl_rl.runners.OnPolicyRunner` + PPO can train it.

reward = preference . objectives - cost_weights . costs (a fixed linear scalarisation with a fixed cost penalty:
the classic baseline CoMOGA is compared against). The preference is appended to every observation, so a policy
trained here has the universal policy's input layout [obs, w].

`mirror_augmentation` is the data-augmentation function of rsl_rl's symmetry extension (`symmetry_cfg`) for these
envs: each mini-batch gains the left/right mirror image of its states and actions (`legged_cmorl.envs.mirror`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from legged_cmorl.envs.env import LocomotionEnv
from legged_cmorl.envs.mirror import required_mirror
from legged_cmorl.envs.scalarise import check_cost_weights, check_preference


class RslRlVecEnv(VecEnv):
    def __init__(self, env: LocomotionEnv, preference: Sequence[float] | None = None,
                 cost_weights: Sequence[float] | None = None, device: str = "cpu"):
        n = env.num_objectives
        self.env = env
        self.preference = check_preference(preference, n)
        self.cost_weights = check_cost_weights(cost_weights, env.num_constraints)
        self.num_envs = env.num_envs
        self.num_actions = env.action_dim
        self.max_episode_length = env.max_episode_steps
        self.device = device
        self.cfg = {"task": env.task, "overrides": env.overrides, "preference": self.preference.tolist(),
                    "cost_weights": self.cost_weights.tolist()}
        self._pref_block = np.broadcast_to(self.preference, (self.num_envs, n))
        self._obs = self._with_preference(env.reset())

    @property
    def episode_length_buf(self) -> torch.Tensor:
        return torch.as_tensor(self.env.episode_step, device=self.device)

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        # OnPolicyRunner.learn(init_at_random_ep_len=True) spreads episode ends this way.
        steps = np.asarray(torch.as_tensor(value).cpu().numpy(), dtype=np.int64).reshape(self.num_envs)
        self.env.episode_step[:] = np.clip(steps, 0, self.max_episode_length - 1)

    def _with_preference(self, obs: np.ndarray) -> TensorDict:
        full = np.concatenate([obs, self._pref_block], axis=1)
        return TensorDict({"policy": torch.from_numpy(full).to(self.device)}, batch_size=[self.num_envs],
                          device=self.device)

    def get_observations(self) -> TensorDict:
        return self._obs

    def step(self, actions: torch.Tensor):
        a = actions.detach().to("cpu", torch.float32).numpy()
        obs, objectives, costs, terminated, truncated, info = self.env.step(a)
        reward = objectives @ self.preference - costs @ self.cost_weights
        self._obs = self._with_preference(obs)
        dones = torch.from_numpy(terminated | truncated).to(self.device, torch.long)
        extras = {
            "time_outs": torch.from_numpy(truncated).to(self.device),
            "log": {f"/objective/{k}": float(objectives[:, i].mean()) for i, k in enumerate(self.env.objective_names)}
            | {f"/cost/{k}": float(costs[:, i].mean()) for i, k in enumerate(self.env.constraint_names)},
        }
        return self._obs, torch.from_numpy(reward.astype(np.float32)).to(self.device), dones, extras


# The rsl_rl symmetry extension's `data_augmentation_func` for these envs (a string in a train_cfg, which stays JSON).
MIRROR_AUGMENTATION = "legged_cmorl.envs.rsl_rl_env:mirror_augmentation"


def mirror_augmentation(env: RslRlVecEnv, obs: TensorDict | None = None, actions: torch.Tensor | None = None
                        ) -> tuple[TensorDict | None, torch.Tensor | None]:
    """rsl_rl's symmetry contract: each given batch followed by its mirror image, [2B, ...] (None where not given).

    The observation's task part is reflected; the appended preference w is not (the objectives and costs of a
    state and of its mirror image are equal, so one w scores both).
    """
    mirror = required_mirror(env.env, "ppo_lag.mirror_augmentation")
    n = len(mirror.obs.index)  # the task observation; the preference follows it
    out_obs = out_actions = None
    if obs is not None:
        reflected = {group: torch.cat([mirror.obs(x[..., :n]), x[..., n:]], dim=-1) for group, x in obs.items()}
        out_obs = torch.cat([obs, TensorDict(reflected, batch_size=obs.batch_size, device=obs.device)], dim=0)
    if actions is not None:
        out_actions = torch.cat([actions, mirror.action(actions)], dim=0)
    return out_obs, out_actions
