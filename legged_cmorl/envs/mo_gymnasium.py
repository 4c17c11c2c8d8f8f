"""Any registered MO-Gymnasium env as a batched task: `make("mo-gymnasium:ENV_ID", num_envs, seed, **overrides)`.

    env = make("mo-gymnasium:mo-halfcheetah-v5", num_envs=16, seed=0, cost=["velocity"])
    obs = env.reset()
    obs, objectives, costs, terminated, truncated, info = env.step(actions)

N is the env's reward dimension (`env.unwrapped.reward_space`), M the number of cost columns (`mo_costs`). The
batch is gymnasium's own vector env over `mo_gymnasium.make(ENV_ID)` copies (`vectorization="sync"`, one process,
the default, or `"async"`, one process per env), with same-step auto-reset: an ended env is reset inside the step
and its last observation is `info["final_obs"]`. Sync is the default: on the 2-core development CPU (shared with
other jobs) 16 mo-halfcheetah-v5 envs stepped 4.0k-6.3k env steps/s synchronously against 2.5k-2.7k
asynchronously, 64 envs 5.5k-6.8k against 1.7k-2.1k (the processes' pipes cost more than they parallelise there).

Contract (docs/contracts.md, "Batched env"): float32 obs [B, obs_dim], objectives [B, N], costs [B, M], bool
terminated / truncated (time limit), `info["time_outs"]` = truncated, `info["invalid_action"]` (rows with NaN/inf,
stepped with zeros instead); numeric per-env entries of the env's own info (`x_velocity`, ...) pass through.
Actions are clipped to the env's action box (gymnasium's ClipAction), so the control cost scores the applied action.
Env i is seeded with seed + i at every `reset()`. There is no `state_dict`: a resumed run restarts fresh episodes.

A termination (Hopper falling, say) ends the episode: the trainer gives it no terminal penalty (the env has no
`objective_bounds`, and the task's training recipe sets `fall_cost=0`), as in MO-Gymnasium and
Safety-Gymnasium, where nothing is earned or paid after the end. Observations are raw: the actor's running
normaliser standardises them, as MO-Gymnasium's NormalizeObservation wrapper would.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np

from legged_cmorl.envs.mo_costs import DEFAULT_THRESHOLD, CostTerm, build_cost_terms, env_family

PREFIX = "mo-gymnasium:"
OVERRIDE_KEYS = ("cost", "cost_thresholds", "vectorization", "clip_actions", "env_kwargs")
# What the task trains with unless flags say otherwise (runner.task_defaults): no preference warm-up on the first
# objective, and no absorbing cost after a termination.
TRAINING: dict[str, Any] = {"warmup_iterations": 0, "fall_cost": 0.0}
# Objective names by family, in the env's reward order (MO-Gymnasium's docstrings); others get objective_k.
OBJECTIVE_NAMES: dict[str, tuple[str, ...]] = {
    "mo-halfcheetah": ("forward_velocity", "energy"),
    "mo-hopper": ("forward_velocity", "jump_height", "energy"),
    "mo-hopper-2obj": ("forward_velocity", "jump_height"),
    "mo-hopper-2d": ("forward_velocity", "jump_height"),
    "mo-walker2d": ("forward_velocity", "energy"),
    "mo-swimmer": ("forward_velocity", "energy"),
    "mo-humanoid": ("forward_velocity", "energy"),
    "mo-ant": ("x_velocity", "y_velocity", "energy"),
    "mo-ant-2obj": ("x_velocity", "y_velocity"),
    "mo-ant-2d": ("x_velocity", "y_velocity"),
}
# The hypervolume reference point morl-baselines evaluates these families with: -100 per objective, on discounted
# (gamma 0.99) vector returns (its CAPQL, MORL/D and MOPAC MuJoCo examples and its CAPQL training script).
REFERENCE_POINTS: dict[str, float] = {family: -100.0 for family in OBJECTIVE_NAMES}


def is_mo_gymnasium_task(task: str) -> bool:
    return isinstance(task, str) and task.startswith(PREFIX)


def env_id_of(task: str) -> str:
    env_id = task[len(PREFIX):] if is_mo_gymnasium_task(task) else ""
    if not env_id:
        raise ValueError(f"task: expected {PREFIX}ENV_ID (a registered MO-Gymnasium id), got {task!r}")
    return env_id


def reference_point(task: str, num_objectives: int) -> np.ndarray | None:
    """morl-baselines' hypervolume reference point [N] for the task's family, None where it states none."""
    value = REFERENCE_POINTS.get(env_family(env_id_of(task)))
    return None if value is None else np.full(num_objectives, value, dtype=np.float64)


def _import_mo_gymnasium() -> Any:
    try:
        import mo_gymnasium
    except ImportError as exc:
        raise ValueError("task: mo-gymnasium tasks need the mo-gymnasium package (pip install "
                         "'legged-cmorl[mo-gymnasium]')") from exc
    return mo_gymnasium


def registered_ids() -> list[str]:
    """The gymnasium ids MO-Gymnasium registers."""
    _import_mo_gymnasium()
    return sorted(i for i, spec in gymnasium.registry.items()
                  if str(getattr(spec, "entry_point", "")).startswith("mo_gymnasium"))


def make_single(env_id: str, env_kwargs: dict[str, Any], cost_terms: Sequence[CostTerm], clip: bool) -> Any:
    """One env of the batch: `mo_gymnasium.make(env_id)` with its vector reward and costs carried in the info."""
    mo_gymnasium = _import_mo_gymnasium()
    return VectorRewardInInfo(mo_gymnasium.make(env_id, **env_kwargs), cost_terms, clip)


class VectorRewardInInfo(gymnasium.Wrapper):
    """Scalar-reward facade of an MO env (reward 0), its vector reward in `info["objectives"]` and its costs in
    `info["costs"]`: gymnasium's vector envs batch a scalar reward only, and they batch info entries of any shape."""

    def __init__(self, env: gymnasium.Env, cost_terms: Sequence[CostTerm], clip: bool) -> None:
        super().__init__(env)
        self.cost_terms, self.clip = tuple(cost_terms), bool(clip)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        if self.clip:
            action = np.clip(action, self.action_space.low, self.action_space.high)
        obs, reward, terminated, truncated, info = self.env.step(action)
        costs = [c for term in self.cost_terms for c in term.fn(info)]
        info = {**info, "objectives": np.asarray(reward, dtype=np.float32),
                "costs": np.asarray(costs, dtype=np.float32)}
        return obs, 0.0, terminated, truncated, info


def _probe(env_id: str, env_kwargs: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
    """(the unwrapped env, the info of one zero-action step); ValueError for an unknown id or a non-MO env."""
    _import_mo_gymnasium()
    try:
        env = gymnasium.make(env_id, disable_env_checker=True, **env_kwargs)
    except gymnasium.error.Error as exc:
        known = ", ".join(registered_ids())
        raise ValueError(f"task: {PREFIX}{env_id}: {exc}; MO-Gymnasium ids: {known}") from exc
    base = env.unwrapped
    if getattr(base, "reward_space", None) is None:
        env.close()
        raise ValueError(f"task: {PREFIX}{env_id} is not a multi-objective env (no reward_space); MO-Gymnasium ids: "
                         f"{', '.join(registered_ids())}")
    spaces = {"action": env.action_space, "observation": env.observation_space}
    discrete = [name for name, space in spaces.items() if not isinstance(space, gymnasium.spaces.Box)]
    if discrete:
        env.close()
        raise ValueError(f"task: {PREFIX}{env_id}: the trainer's Gaussian policy needs Box {' and '.join(discrete)} "
                         f"spaces, got {', '.join(type(spaces[n]).__name__ for n in discrete)}")
    env.reset(seed=0)
    zero = np.clip(np.zeros(env.action_space.shape), env.action_space.low, env.action_space.high)
    _, _, _, _, info = env.step(zero.astype(env.action_space.dtype))
    env.close()
    return base, dict(info)


def _check_overrides(overrides: dict[str, Any]) -> dict[str, Any]:
    unknown = sorted(set(overrides) - set(OVERRIDE_KEYS))
    if unknown:
        raise ValueError(f"unknown override key(s) {unknown} for an MO-Gymnasium task; valid keys: "
                         f"{list(OVERRIDE_KEYS)}")
    out = dict(overrides)
    if isinstance(out.get("cost"), str):
        out["cost"] = [out["cost"]]
    if out.get("vectorization", "sync") not in ("sync", "async"):
        raise ValueError(f"vectorization: expected 'sync' or 'async', got {out['vectorization']!r}")
    if not isinstance(out.get("clip_actions", True), bool):
        raise ValueError(f"clip_actions: expected true or false, got {out['clip_actions']!r}")
    if not isinstance(out.get("env_kwargs", {}), dict):
        raise ValueError(f"env_kwargs: expected a mapping of gymnasium.make keyword arguments, got "
                         f"{out['env_kwargs']!r}")
    return out


class MoGymnasiumEnv:
    """The batched-env contract over `num_envs` copies of an MO-Gymnasium env (see the module docstring).

    `max_episode_steps` is the env's time limit (1000 for an env registered without one: the evaluation's
    horizon)."""

    def __init__(self, task: str, num_envs: int = 1, seed: int = 0, **overrides: Any) -> None:
        from gymnasium.vector import AsyncVectorEnv, AutoresetMode, SyncVectorEnv

        env_id = env_id_of(task)
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs: expected an integer >= 1, got {num_envs!r}")
        o = _check_overrides(overrides)
        env_kwargs = dict(o.get("env_kwargs", {}))
        base, info = _probe(env_id, env_kwargs)
        cost_names = o.get("cost")
        if cost_names is None:  # the env's own cost when it reports one, else none
            cost_names = ["info"] if "cost" in info else []
        terms = build_cost_terms(env_id, list(cost_names), info)
        self.constraint_names = tuple(n for t in terms for n in t.names)
        m = len(self.constraint_names)
        thresholds = o.get("cost_thresholds")
        thresholds = [DEFAULT_THRESHOLD] * m if thresholds is None else list(thresholds)
        if len(thresholds) != m or not all(isinstance(d, (int, float)) and d >= 0 for d in thresholds):
            raise ValueError(f"cost_thresholds: expected {m} per-step thresholds >= 0 (one per cost "
                             f"{list(self.constraint_names)}), got {thresholds!r}")
        self.constraint_thresholds = np.asarray(thresholds, dtype=np.float32)
        self.cost_bounds = np.asarray([b for t in terms for b in t.bounds], dtype=np.float32).reshape(m, 2)

        self.task, self.env_id, self.num_envs, self.seed = task, env_id, int(num_envs), int(seed)
        self.num_objectives = int(np.prod(base.reward_space.shape))
        self.num_constraints = m
        names = OBJECTIVE_NAMES.get(env_family(env_id), ())
        self.objective_names = (names if len(names) == self.num_objectives
                                else tuple(f"objective_{k}" for k in range(self.num_objectives)))
        self.obs_dim = int(np.prod(base.observation_space.shape))
        self.action_dim = int(np.prod(base.action_space.shape))
        self.control_dt = float(getattr(base, "dt", 1.0))
        spec = base.spec
        steps = env_kwargs.get("max_episode_steps", getattr(spec, "max_episode_steps", None))
        self.max_episode_steps = int(steps) if steps else 1000
        clip = bool(o.get("clip_actions", True))
        vectorization = o.get("vectorization", "sync")
        self.overrides = {"cost": list(cost_names), "cost_thresholds": [float(d) for d in thresholds],
                          "vectorization": vectorization, "clip_actions": clip, "env_kwargs": env_kwargs}
        fns = [functools.partial(make_single, env_id, env_kwargs, terms, clip) for _ in range(self.num_envs)]
        kind = SyncVectorEnv if vectorization == "sync" else AsyncVectorEnv
        self.envs = kind(fns, autoreset_mode=AutoresetMode.SAME_STEP)
        self.action_low = np.asarray(self.envs.single_action_space.low, dtype=np.float32).reshape(-1)
        self.action_high = np.asarray(self.envs.single_action_space.high, dtype=np.float32).reshape(-1)

    def reset(self, seed: int | None = None) -> np.ndarray:
        """All envs from fresh episodes, env i seeded with (seed, default the constructor's) + i."""
        start = self.seed if seed is None else int(seed)
        obs, _ = self.envs.reset(seed=[start + i for i in range(self.num_envs)])
        return self._obs(obs)

    def _obs(self, obs: Any) -> np.ndarray:
        return np.asarray(obs, dtype=np.float32).reshape(self.num_envs, self.obs_dim)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                                 dict[str, Any]]:
        a = np.asarray(actions, dtype=np.float32)
        if a.shape != (self.num_envs, self.action_dim):
            raise ValueError(f"actions: expected shape {(self.num_envs, self.action_dim)}, got {a.shape}")
        invalid = ~np.all(np.isfinite(a), axis=1)
        a = np.where(invalid[:, None], 0.0, a).astype(np.float32)
        obs, _, terminated, truncated, info = self.envs.step(a)
        terminated, truncated = np.asarray(terminated, dtype=bool), np.asarray(truncated, dtype=bool)
        ended = terminated | truncated
        final = info.get("final_info", {})
        obs = self._obs(obs)

        def per_env(key: str, shape: tuple[int, ...]) -> np.ndarray:
            """The step's `key` of every env: from the final info where the env ended (its info is the reset's)."""
            out = np.zeros((self.num_envs, *shape), dtype=np.float32)
            for source in (info, final):  # the final info last: it wins where an env ended
                if key in source:
                    mask = source[f"_{key}"]
                    out[mask] = np.asarray(source[key])[mask].reshape(int(mask.sum()), *shape)
            return out

        objectives = per_env("objectives", (self.num_objectives,))
        costs = per_env("costs", (self.num_constraints,))
        final_obs = obs.copy()
        if ended.any():
            last = info["final_obs"][ended]  # an object array of the envs' own observations
            final_obs[ended] = np.stack([np.asarray(x, dtype=np.float32).reshape(-1) for x in last])
        out: dict[str, Any] = {"final_obs": final_obs, "time_outs": truncated.copy(), "invalid_action": invalid}
        for source in (info, final):  # a key every env's step reported may sit in the final info alone
            for key, value in source.items():
                if (key not in out and not key.startswith("_") and key not in ("objectives", "costs", "final_info")
                        and isinstance(value, np.ndarray) and value.shape == (self.num_envs,)
                        and value.dtype.kind in "fiub"):
                    out[key] = per_env(key, ())
        return obs, objectives, costs, terminated, truncated, out

    def close(self) -> None:
        self.envs.close()
