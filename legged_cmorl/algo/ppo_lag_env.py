"""The VecEnv stock rsl_rl PPO trains the PPO-Lagrangian baseline on: one preference per env, Lagrangian reward.

Differences from `legged_cmorl.envs.rsl_rl_env.RslRlVecEnv` (which scalarises with one fixed w and fixed cost
weights), and why:

* each env carries its own preference w ~ Dirichlet(alpha) (alpha = 1: uniform on the simplex), drawn again whenever
  that env starts an episode, and appended to its observation: one network then learns every trade-off, the same
  "universal policy" input layout [obs, w] CoMOGA's actor reads, so evaluation treats both alike;
* reward = w . objectives - lambda . costs with lambda the Lagrange multipliers (`LagrangeMultipliers`), updated
  once per iteration (every `steps_per_iteration` env steps, i.e. after each rsl_rl rollout) from the rollout's
  mean per-step costs;
* a fall (termination that is not a time-out) is an absorbing failure state, as in the CoMOGA trainer and the
  evaluation: every later step would cost `fall_cost` per constraint and earn each objective's lower bound (0), so
  the falling step's reward also carries the absorbing state's discounted value, -gamma / (1 - gamma) * fall_cost *
  sum(lambda). Without it, ending an episode would be a way to stop paying costs.

Per-iteration statistics (mean objectives, costs, multipliers, falls) are handed to `on_iteration`, which the
ppo-lag runner (`legged_cmorl.runner.ppo_lag`) writes to metrics.jsonl.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from legged_cmorl.algo.multipliers import LagrangeMultipliers
from legged_cmorl.envs.env import LocomotionEnv
from legged_cmorl.envs.rsl_rl_env import RslRlVecEnv

IterationHook = Callable[[dict[str, Any]], None]


class PreferenceLagrangianVecEnv(RslRlVecEnv):
    def __init__(
        self,
        env: LocomotionEnv,
        multipliers: LagrangeMultipliers,
        steps_per_iteration: int,
        seed: int = 0,
        dirichlet_alpha: float = 1.0,
        gamma: float = 0.99,
        fall_cost: float = 1.0,
        on_iteration: IterationHook | None = None,
        device: str = "cpu",
    ) -> None:
        if multipliers.thresholds.shape != (env.num_constraints,):
            raise ValueError(f"multipliers: expected {env.num_constraints} thresholds (one per constraint), got "
                             f"{multipliers.thresholds.shape[0]}")
        if steps_per_iteration < 1:
            raise ValueError(f"steps_per_iteration: expected an integer >= 1, got {steps_per_iteration}")
        if not (np.isfinite(dirichlet_alpha) and dirichlet_alpha > 0):
            raise ValueError(f"dirichlet_alpha: expected a number > 0, got {dirichlet_alpha!r}")
        if not 0.0 < gamma < 1.0:
            raise ValueError(f"gamma: expected a number in (0, 1), got {gamma!r}")
        if not (np.isfinite(fall_cost) and fall_cost >= 0):
            raise ValueError(f"fall_cost: expected a number >= 0, got {fall_cost!r}")
        super().__init__(env, preference=None, cost_weights=np.zeros(env.num_constraints), device=device)
        self.multipliers = multipliers
        self.steps_per_iteration = int(steps_per_iteration)
        self.dirichlet_alpha = float(dirichlet_alpha)
        self.gamma = float(gamma)
        self.fall_cost = float(fall_cost)
        self.on_iteration = on_iteration
        self.rng = np.random.default_rng(seed)
        n = env.num_objectives
        # per-env preferences replace the parent's fixed, broadcast one (its `preference` is unused here)
        self._pref_block = self._sample(self.num_envs)
        raw = self._obs["policy"][:, : env.obs_dim].cpu().numpy()
        self._obs = self._with_preference(raw)
        self.cfg = {"task": env.task, "overrides": env.overrides,
                    "preference": f"per env, Dirichlet({dirichlet_alpha})",
                    "multipliers": "Lagrangian, updated per iteration"}
        self.iteration = 0
        self._step_in_iteration = 0
        self._sums = {"objectives": np.zeros(n), "costs": np.zeros(env.num_constraints), "falls": 0, "ended": 0}
        self._last_time = time.perf_counter()

    def state_dict(self) -> dict[str, Any]:
        """Everything that decides the next rollouts, between two iterations: the env's own state
        (`LocomotionEnv.state_dict`), the observation the runner reads next, each env's preference, the preference
        generator, the iteration count and the multipliers. A fresh wrapper of the same env that loads it steps exactly
        as this one would (`runner.ppo_lag` resumes a run with it)."""
        if self._step_in_iteration:
            raise RuntimeError(f"state_dict: {self._step_in_iteration} steps into a rollout; a resumable state exists "
                               f"only between iterations")
        return {"env": self.env.state_dict(), "obs": self._obs["policy"][:, : self.env.obs_dim].cpu().numpy().copy(),
                "preferences": self._pref_block.copy(), "rng": self.rng.bit_generator.state,
                "iteration": self.iteration, "multipliers": self.multipliers.values.copy()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore `state_dict()`; ValueError naming a field of the wrong kind or shape (checked before anything
        changes but the env, whose own load checks its fields first)."""
        keys = {"env", "obs", "preferences", "rng", "iteration", "multipliers"}
        if not isinstance(state, dict) or set(state) != keys:
            found = sorted(state) if isinstance(state, dict) else type(state).__name__
            raise ValueError(f"ppo_lag_state.vec: expected the keys {sorted(keys)}, got {found}")
        shapes = {"obs": (self.num_envs, self.env.obs_dim), "preferences": (self.num_envs, self.env.num_objectives),
                  "multipliers": (self.env.num_constraints,)}
        arrays = {}
        for name, shape in shapes.items():
            value = state[name]
            if not isinstance(value, np.ndarray) or value.shape != shape or not np.all(np.isfinite(value)):
                got = value.shape if isinstance(value, np.ndarray) else type(value).__name__
                raise ValueError(f"ppo_lag_state.vec.{name}: expected a finite array of shape {shape}, got {got}")
            arrays[name] = value
        if np.any(arrays["multipliers"] < 0):
            raise ValueError("ppo_lag_state.vec.multipliers: expected values >= 0")
        iteration = state["iteration"]
        if isinstance(iteration, bool) or not isinstance(iteration, int) or iteration < 0:
            raise ValueError(f"ppo_lag_state.vec.iteration: expected an integer >= 0, got {iteration!r}")
        rng = np.random.default_rng()
        try:
            rng.bit_generator.state = state["rng"]
        except (TypeError, ValueError, KeyError) as exc:
            raise ValueError(f"ppo_lag_state.vec.rng: not a {type(rng.bit_generator).__name__} state ({exc})") from exc
        self.env.load_state_dict(state["env"])
        self.rng = rng
        self._pref_block = arrays["preferences"].astype(np.float32)
        self._obs = self._with_preference(arrays["obs"].astype(np.float32))
        self.multipliers.values = arrays["multipliers"].astype(np.float64)
        self.iteration = iteration

    @property
    def preferences(self) -> np.ndarray:
        """The preference of each env's current episode [B, N] (a copy)."""
        return self._pref_block.copy()

    def _sample(self, count: int) -> np.ndarray:
        alpha = np.full(self.env.num_objectives, self.dirichlet_alpha)
        return self.rng.dirichlet(alpha, size=count).astype(np.float32)

    def fall_penalty(self) -> float:
        """Discounted value of the absorbing failure state under the current multipliers (>= 0)."""
        return self.gamma / (1.0 - self.gamma) * self.fall_cost * float(self.multipliers.values.sum())

    def step(self, actions: torch.Tensor):
        a = actions.detach().to("cpu", torch.float32).numpy()
        obs, objectives, costs, terminated, truncated, info = self.env.step(a)
        lam = self.multipliers.values.astype(np.float32)
        reward = np.sum(objectives * self._pref_block, axis=1) - costs @ lam
        fell = terminated & ~truncated
        reward = reward - fell.astype(np.float32) * np.float32(self.fall_penalty())
        done = terminated | truncated
        if done.any():  # a new episode starts in these envs: a new preference, visible in the returned obs
            self._pref_block[done] = self._sample(int(done.sum()))
        self._obs = self._with_preference(obs)
        self._sums["objectives"] += objectives.mean(axis=0)
        self._sums["costs"] += costs.mean(axis=0)
        self._sums["falls"] += int(fell.sum())
        self._sums["ended"] += int(done.sum())
        extras = {
            "time_outs": torch.from_numpy(truncated).to(self.device),
            "log": {f"/objective/{k}": float(objectives[:, i].mean()) for i, k in enumerate(self.env.objective_names)}
            | {f"/cost/{k}": float(costs[:, i].mean()) for i, k in enumerate(self.env.constraint_names)}
            | {f"/multiplier/{k}": float(lam[i]) for i, k in enumerate(self.env.constraint_names)},
        }
        self._step_in_iteration += 1
        if self._step_in_iteration == self.steps_per_iteration:
            self._end_iteration()
        return self._obs, torch.from_numpy(reward.astype(np.float32)).to(self.device), \
            torch.from_numpy(done).to(self.device, torch.long), extras

    def _end_iteration(self) -> None:
        """The rollout is complete: update the multipliers from its mean per-step costs and report it."""
        steps = self._step_in_iteration
        mean_obj = self._sums["objectives"] / steps
        mean_cost = self._sums["costs"] / steps
        used = self.multipliers.values.copy()
        new = self.multipliers.update(mean_cost)
        self.iteration += 1
        now = time.perf_counter()
        stats: dict[str, Any] = {
            "iteration": self.iteration,
            "env_steps": self.iteration * self.steps_per_iteration * self.num_envs,
            "time/iteration": now - self._last_time,
            "episodes/falls": float(self._sums["falls"]),
            "episodes/ended": float(self._sums["ended"]),
        }
        d = self.env.constraint_thresholds  # the task's own; the multipliers may chase tighter ones (cost_margin)
        for i, name in enumerate(self.env.objective_names):
            stats[f"objectives/{name}"] = float(mean_obj[i])
        for k, name in enumerate(self.env.constraint_names):
            stats[f"costs/{name}"] = float(mean_cost[k])
            stats[f"costs_violation/{name}"] = float(mean_cost[k] > d[k])
            stats[f"multipliers/{name}"] = float(new[k])
            stats[f"multipliers_used/{name}"] = float(used[k])
        self._last_time = now
        self._step_in_iteration = 0
        self._sums = {"objectives": np.zeros_like(mean_obj), "costs": np.zeros_like(mean_cost), "falls": 0, "ended": 0}
        if self.on_iteration is not None:
            self.on_iteration(stats)
