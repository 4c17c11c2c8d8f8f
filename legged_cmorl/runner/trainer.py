"""The training loop of a universal policy on any env of the batched-env contract.

`Trainer` owns everything that changes during training (networks, optimisers, RNG streams, the env's state and the
current observation), so `state_dict()` / `load_state_dict()` make resume exact: an interrupted and resumed run
produces bit-identical parameters to an uninterrupted one when the env offers `state_dict()` (docs/training.md,
"Resume").

Under data-parallel training each rank runs a `Trainer` on its block of the global envs (`env.num_envs` per rank,
rank r holding [r B, (r + 1) B)) with the same seeds; the `Reducer` sums the update's statistics over the ranks and
the action noise is drawn for the global batch, so every rank takes the same step (docs/training.md, "Distributed
training").
"""

from __future__ import annotations

import time
from collections import deque
from typing import Any

import numpy as np
import torch

from legged_cmorl.algo.comoga_update import AggregateFn, ComogaUpdater, group_slices
from legged_cmorl.algo.modules import build_actor, build_critic
from legged_cmorl.algo.reduce import Reducer
from legged_cmorl.algo.storage import RolloutStorage
from legged_cmorl.checkpoint import CheckpointError, make_payload
from legged_cmorl.envs.mirror import required_mirror
from legged_cmorl.policy import validate_preference
from legged_cmorl.runner.config import TrainConfig, scheduled_thresholds, training_thresholds

# The parts of the trainer's state that differ between data-parallel ranks (each rank's envs and their episodes)
RANK_LOCAL_STATE = ("env_state", "obs", "episode_length", "episode_objectives", "recent_lengths", "recent_returns")


def learner_device(name: str | torch.device) -> torch.device:
    """The torch device of `--device` (cpu, cuda, cuda:i); ValueError when torch cannot use it here."""
    try:
        device = torch.device(name)
    except RuntimeError as exc:
        raise ValueError(f"--device: expected cpu, cuda or cuda:INDEX, got {name!r}") from exc
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(f"--device {name}: this torch sees no CUDA device (torch.cuda.is_available() is False: "
                             f"no GPU, or a CPU-only torch build); use --device cpu")
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise ValueError(f"--device {name}: only {torch.cuda.device_count()} CUDA device(s) here")
    elif device.type != "cpu":
        raise ValueError(f"--device: expected cpu, cuda or cuda:INDEX, got {name!r}")
    return device


def sample_preferences(rng: np.random.Generator, num_groups: int, num_objectives: int, method: str,
                       alpha: float = 1.0) -> np.ndarray:
    """P preferences on the simplex: Dirichlet(alpha), or 'hybrid' = half one-hot, half Dirichlet (paper D.3)."""
    if num_objectives == 1:
        return np.ones((num_groups, 1), dtype=np.float32)
    w = rng.dirichlet(np.full(num_objectives, alpha), size=num_groups)
    if method == "hybrid":
        hot = num_groups // 2
        idx = (rng.integers(num_objectives) + np.arange(hot)) % num_objectives
        w[:hot] = np.eye(num_objectives)[idx]
    elif method != "dirichlet":
        raise ValueError(f"preference_sampling: expected 'dirichlet' or 'hybrid', got {method!r}")
    return w.astype(np.float32)


class Trainer:
    """CoMOGA on one batched env. Call `train_iteration()` repeatedly; each returns that iteration's metrics."""

    def __init__(self, config: TrainConfig, env: Any, aggregate_fn: AggregateFn | None = None,
                 reducer: Reducer | None = None, device: str | torch.device = "cpu") -> None:
        """`reducer`: the data-parallel ranks' reductions (default one process, `algo.reduce`); `device`: where
        the networks, the rollout storage and the update live (the env stays numpy on the CPU)."""
        self.config, self.env = config, env
        self.device = learner_device(device)
        self.reducer = reducer or Reducer()
        run, c = config.run, config.comoga
        if env.num_envs != run.num_envs:
            raise ValueError(f"env has {env.num_envs} envs, config run.num_envs is {run.num_envs}")
        self.num_objectives = int(env.num_objectives)
        self.num_constraints = int(env.num_constraints)
        torch.manual_seed(run.seed)  # network initialisation only; everything later uses the generators below
        self.actor = build_actor(env.obs_dim, self.num_objectives, env.action_dim, config.network)
        self.critic = build_critic(env.obs_dim, self.num_objectives, self.num_constraints, config.network)
        self.actor.to(self.device)  # initialised on the CPU, so the initial weights do not depend on the device
        self.critic.to(self.device)
        self.generator = torch.Generator().manual_seed(run.seed + 1)
        self.np_rng = np.random.default_rng(run.seed + 2)
        bounds = getattr(env, "objective_bounds", None)  # [N, 2] per-step (min, max): a fallen robot scores min
        floor = None if bounds is None else np.asarray(bounds, dtype=np.float64)[:, 0]
        self.trained_thresholds = training_thresholds(env.constraint_thresholds, c.cost_margin)
        mirror = required_mirror(env, "comoga.mirror_augmentation") if c.mirror_augmentation else None
        self.updater = ComogaUpdater(self.actor, self.critic, c, self._thresholds_at(0), self.generator,
                                     aggregate_fn, floor, run.algo, self.reducer, mirror)
        self.storage = RolloutStorage(run.steps_per_env, env.num_envs, env.obs_dim, env.action_dim,
                                      self.num_objectives, self.num_constraints, self.device)
        self.global_envs = env.num_envs * self.reducer.world_size
        offset = self.reducer.env_offset(env.num_envs)
        self.local_envs = slice(offset, offset + env.num_envs)  # this rank's block of the global envs
        self.slices = group_slices(self.global_envs, c.num_groups)  # groups of global envs
        self.fixed_preferences = self._preference_block(c.fixed_preferences, "comoga.fixed_preferences")
        warmup = c.warmup_preferences or [np.eye(self.num_objectives)[0].tolist()]  # default: primary objective
        self.warmup_preferences = self._preference_block(warmup, "comoga.warmup_preferences")
        self.iteration = 0
        self.obs = np.asarray(env.reset(), dtype=np.float32)
        self.episode_length = np.zeros(env.num_envs, dtype=np.int64)
        self.episode_objectives = np.zeros((env.num_envs, self.num_objectives), dtype=np.float64)
        self.recent_lengths: deque[float] = deque(maxlen=200)
        self.recent_returns: deque[np.ndarray] = deque(maxlen=200)

    # ---------------------------------------------------------------- rollout
    @torch.no_grad()
    def collect(self, preferences: np.ndarray) -> tuple[Any, dict[str, float]]:
        env, storage = self.env, self.storage
        w_all = torch.zeros(self.global_envs, self.num_objectives, device=self.device)
        for p, part in enumerate(self.slices):
            w_all[part] = torch.as_tensor(preferences[p])
        w_env = w_all[self.local_envs]
        storage.start(self.obs, w_env)
        std = self.actor.log_std.exp()
        t_env = t_policy = 0.0
        falls = ended = 0
        info_sums: dict[str, float] = {}
        for _ in range(self.config.run.steps_per_env):
            t0 = time.perf_counter()
            obs_t = torch.from_numpy(self.obs).to(self.device)
            mean = self.actor(obs_t, w_env)
            # drawn for every global env, so the generator stays in step across ranks and env i's noise is the same
            noise = torch.randn((self.global_envs, mean.shape[1]), generator=self.generator)[self.local_envs]
            noise = noise.to(self.device)  # drawn on the CPU generator: the same noise on every device
            actions = mean + std * noise
            log_probs = torch.distributions.Normal(mean, std).log_prob(actions).sum(-1)
            t1 = time.perf_counter()
            obs, objectives, costs, terminated, truncated, info = env.step(actions.cpu().numpy())
            t2 = time.perf_counter()
            final_obs = info.get("final_obs", obs)
            storage.add(actions, log_probs, obs, objectives, costs, terminated, truncated, final_obs)
            self.obs = np.asarray(obs, dtype=np.float32)
            done = np.asarray(terminated) | np.asarray(truncated)
            self.episode_length += 1
            self.episode_objectives += objectives
            if done.any():
                falls += int(np.sum(np.asarray(terminated) & ~np.asarray(truncated)))
                ended += int(done.sum())
                self.recent_lengths.extend(self.episode_length[done].tolist())
                self.recent_returns.extend(list(self.episode_objectives[done]))
                self.episode_length[done] = 0
                self.episode_objectives[done] = 0.0
            for key, value in info.items():
                if key in ("final_obs", "time_outs") or not isinstance(value, np.ndarray):
                    continue
                if value.shape == (env.num_envs,) and value.dtype.kind in "fbiu":
                    info_sums[key] = info_sums.get(key, 0.0) + float(value.mean())
            t_policy += t1 - t0
            t_env += t2 - t1
        steps = self.config.run.steps_per_env
        counts = self.reducer.sum_(torch.tensor([float(falls), float(ended)], dtype=torch.float64,
                                                device=self.reducer.device)).tolist()
        stats = {"time/env_step": t_env, "time/policy_inference": t_policy, "episodes/falls": counts[0],
                 "episodes/ended": counts[1]}
        keys = list(info_sums)  # the same keys in the same order on every rank (the env's info)
        shares = self.reducer.sum_(torch.tensor([info_sums[k] for k in keys], dtype=torch.float64,
                                                device=self.reducer.device)).tolist()
        for key, total in zip(keys, shares):
            stats[f"env/{key}"] = total / self.reducer.world_size / steps
        return storage.rollout(), stats

    def _preference_block(self, rows: list[list[float]], key: str) -> np.ndarray | None:
        """Validated preferences cycled over the groups, [P, N]; None for an empty list."""
        if not rows:
            return None
        try:
            prefs = validate_preference(np.asarray(rows, dtype=np.float32), self.num_objectives)
        except ValueError as exc:
            raise ValueError(f"{key}: {exc} (objectives: {list(self.env.objective_names)})") from exc
        return prefs[np.arange(len(self.slices)) % len(prefs)]

    def _thresholds_at(self, iteration: int) -> np.ndarray:
        """The per-step thresholds the update enforces at `iteration` (`comoga.warmup_thresholds`)."""
        c = self.config.comoga
        return scheduled_thresholds(self.trained_thresholds, list(self.env.constraint_names), c.warmup_thresholds,
                                    c.warmup_iterations, c.threshold_anneal_iterations, iteration)

    # ---------------------------------------------------------------- one iteration
    def train_iteration(self) -> dict[str, float]:
        c, run = self.config.comoga, self.config.run
        t_start = time.perf_counter()
        if self.warmup_preferences is not None and self.iteration < c.warmup_iterations:
            preferences = self.warmup_preferences
        elif self.fixed_preferences is not None:
            preferences = self.fixed_preferences
        else:
            preferences = sample_preferences(self.np_rng, len(self.slices), self.num_objectives,
                                             c.preference_sampling, c.dirichlet_alpha)
        if c.warmup_thresholds:
            self.updater.set_thresholds(self._thresholds_at(self.iteration))
        rollout, stats = self.collect(preferences)
        t_rollout = time.perf_counter() - t_start
        result = self.updater.update(rollout, torch.as_tensor(preferences).to(self.device), self.slices)
        # The normaliser moves only between iterations, so every update sees the behaviour policy exactly. (rsl_rl's
        # EmpiricalNormalization sums its batch statistics over the ranks itself when torch.distributed is initialised.)
        self.actor.normalizer.update(rollout.obs[: run.steps_per_env].reshape(-1, rollout.obs.shape[-1]))
        self.iteration += 1
        t_total = time.perf_counter() - t_start

        metrics: dict[str, float] = {"iteration": float(self.iteration)}
        mean_obj = self.reducer.mean(rollout.objectives.reshape(-1, self.num_objectives))
        mean_cost = self.reducer.mean(rollout.costs.reshape(-1, max(1, rollout.costs.shape[-1])))
        names_o = list(self.env.objective_names)
        names_c = list(self.env.constraint_names)
        for i, name in enumerate(names_o):
            metrics[f"objectives/{name}"] = float(mean_obj[i])
        scale = 1.0 / (1.0 - c.gamma)
        for k, name in enumerate(names_c):
            metrics[f"costs/{name}"] = float(mean_cost[k])
            metrics[f"costs_discounted/{name}"] = float(mean_cost[k]) * scale
            metrics[f"thresholds_discounted/{name}"] = float(self.env.constraint_thresholds[k]) * scale
            metrics[f"costs_violation/{name}"] = float(mean_cost[k] > self.env.constraint_thresholds[k])
            metrics[f"thresholds_enforced/{name}"] = float(self.updater.thresholds[k])  # d (1 - cost_margin)
        if self.recent_lengths:
            metrics["episodes/length"] = float(np.mean(self.recent_lengths))
            ret = np.mean(np.stack(list(self.recent_returns)), axis=0)
            for i, name in enumerate(names_o):
                metrics[f"episodes/return_{name}"] = float(ret[i])
        metrics.update(stats)
        metrics.update(result.metrics)
        tm = result.timings
        metrics.update({"time/rollout": t_rollout, "time/critic": tm.critic, "time/gradients": tm.gradients,
                        "time/fisher_cg": tm.fisher_cg, "time/qp": tm.qp, "time/distillation": tm.distillation,
                        "time/update_other": tm.other, "time/iteration": t_total,
                        "perf/env_steps_per_s": self.global_envs * run.steps_per_env / max(t_rollout, 1e-9)})
        return metrics

    # ---------------------------------------------------------------- state
    def state_dict(self) -> dict[str, Any]:
        env_state = self.env.state_dict() if hasattr(self.env, "state_dict") else None
        return {
            "iteration": self.iteration,
            "config": self.config.to_dict(),
            "critic": self.critic.state_dict(),
            "updater": self.updater.state_dict(),
            "generator": self.generator.get_state(),
            "np_rng": self.np_rng.bit_generator.state,
            "torch_rng": torch.get_rng_state(),
            "env_state": env_state,
            "obs": self.obs.copy(),
            "episode_length": self.episode_length.copy(),
            "episode_objectives": self.episode_objectives.copy(),
            "recent_lengths": list(self.recent_lengths),
            "recent_returns": [r.tolist() for r in self.recent_returns],
        }

    def rank_state(self) -> dict[str, Any]:
        """This rank's part of `state_dict()` (`RANK_LOCAL_STATE`); a data-parallel checkpoint holds every rank's
        under "ranks"."""
        state = self.state_dict()
        return {key: state[key] for key in RANK_LOCAL_STATE}

    def load_state_dict(self, state: dict[str, Any], actor_state: dict[str, Any]) -> bool:
        """Restore everything; returns True when the env's own state was restored (exact resume)."""
        if state.get("ranks") is not None:  # data-parallel: this rank's envs (check_resumable checked the count)
            state = {**state, **state["ranks"][self.reducer.rank]}
        self.actor.load_state_dict(actor_state)
        self.critic.load_state_dict(state["critic"])
        self.updater.load_state_dict(state["updater"])
        self.generator.set_state(state["generator"])
        self.np_rng.bit_generator.state = state["np_rng"]
        torch.set_rng_state(state["torch_rng"])
        self.iteration = int(state["iteration"])
        self.recent_lengths = deque(state["recent_lengths"], maxlen=200)
        self.recent_returns = deque([np.asarray(r) for r in state["recent_returns"]], maxlen=200)
        exact = state.get("env_state") is not None and hasattr(self.env, "load_state_dict")
        if exact:
            self.env.load_state_dict(state["env_state"])
            self.obs = np.asarray(state["obs"], dtype=np.float32)
            self.episode_length = np.asarray(state["episode_length"]).copy()
            self.episode_objectives = np.asarray(state["episode_objectives"]).copy()
        # else: the env was freshly reset by the caller (seeded from seed + iteration)
        return exact

    def checkpoint_payload(self, run_id: str) -> dict[str, Any]:
        env = self.env
        overrides = getattr(env, "overrides", None)
        if overrides is None:
            overrides = dict(self.config.run.env_overrides)
        return make_payload(
            run_id=run_id, iteration=self.iteration, algo=self.config.run.algo,
            task=getattr(env, "task", self.config.run.task), task_overrides=dict(overrides),
            obs_dim=int(env.obs_dim), action_dim=int(env.action_dim), objective_names=list(env.objective_names),
            constraint_names=list(env.constraint_names),
            constraint_thresholds=[float(x) for x in env.constraint_thresholds], gamma=self.config.comoga.gamma,
            network=self.config.network.to_dict(), actor=self.actor.state_dict(), trainer_state=self.state_dict())


def check_resumable(payload: dict[str, Any], trainer: Trainer) -> None:
    """Refuse a checkpoint that does not belong to this run's task/env shape, naming the mismatching field."""
    path = payload.get("_path", "checkpoint")
    env = trainer.env
    expected = {"task": getattr(env, "task", trainer.config.run.task), "algo": trainer.config.run.algo,
                "obs_dim": int(env.obs_dim), "action_dim": int(env.action_dim),
                "num_objectives": trainer.num_objectives, "num_constraints": trainer.num_constraints,
                "network": trainer.config.network.to_dict()}
    for key, value in expected.items():
        if payload.get(key) != value:
            raise CheckpointError(f"{path}: {key}: expected {value!r} (this run), got {payload.get(key)!r}")
    if "trainer_state" not in payload or not isinstance(payload["trainer_state"], dict):
        raise CheckpointError(f"{path}: trainer_state: expected the trainer's state (a policy-only checkpoint "
                              f"cannot be resumed)")
    ranks = payload["trainer_state"].get("ranks")
    world = trainer.reducer.world_size
    if ranks is not None and len(ranks) != world:
        raise CheckpointError(f"{path}: written by {len(ranks)} data-parallel ranks; resume it with the same world "
                              f"size (torchrun --nproc-per-node {len(ranks)}), not {world}")
    if ranks is None and getattr(trainer.reducer, "distributed", False):
        raise CheckpointError(f"{path}: written by a single-process run; resume it with plain legged-cmorl train, "
                              f"not under torchrun")
    state_cfg = payload["trainer_state"].get("config", {})
    if state_cfg.get("run", {}).get("num_envs") != trainer.config.run.num_envs:
        raise CheckpointError(f"{path}: run.num_envs: expected {trainer.config.run.num_envs}, got "
                              f"{state_cfg.get('run', {}).get('num_envs')!r}")
