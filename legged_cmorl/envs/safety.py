"""`SafetyCostWrapper`: a task in the Safety-Gymnasium step convention, which OmniSafe's environments also follow.

    env = SafetyCostWrapper(gymnasium.make("legged_cmorl/Quadruped-v0"), preference=[0.7, 0.3])
    obs, info = env.reset(seed=0)
    obs, reward, cost, terminated, truncated, info = env.step(action)

`reward` is the scalar w . r of the objective vector at a fixed preference (default uniform); `cost` is the scalar
lambda . c of the M per-step constraint costs (default lambda = ones: their sum). The per-constraint costs stay in
`info["cost"]` and the objective vector in `info["objectives"]`. Like Safety-Gymnasium's own envs it returns six
values, so it goes last, on top of any gymnasium wrappers (TimeLimit, RecordVideo, ...).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np

from legged_cmorl.envs.scalarise import check_cost_weights, check_preference


class SafetyCostWrapper(gymnasium.Wrapper):
    def __init__(self, env: gymnasium.Env, preference: Sequence[float] | None = None,
                 cost_weights: Sequence[float] | None = None) -> None:
        super().__init__(env)
        base = env.unwrapped
        self.preference = check_preference(preference, int(base.reward_dim))
        self.cost_weights = check_cost_weights(cost_weights, int(base.cost_space.shape[0]))

    def step(self, action: Any) -> tuple[np.ndarray, float, float, bool, bool, dict[str, Any]]:
        obs, objectives, terminated, truncated, info = self.env.step(action)
        info = {**info, "objectives": np.asarray(objectives)}
        reward = float(np.dot(self.preference, objectives))
        cost = float(np.dot(self.cost_weights, info["cost"]))
        return obs, reward, cost, terminated, truncated, info
