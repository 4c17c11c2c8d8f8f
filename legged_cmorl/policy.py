"""A trained universal policy, loaded for inference (evaluation, explorer, export).

    policy = load_policy("runs/quadruped-...")         # a run folder or a .pt checkpoint
    env = policy.make_env(num_envs=8, seed=0)           # the task it was trained on, same overrides
    actions = policy.act(obs, preference)               # numpy in, numpy out, deterministic (the mean)
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from legged_cmorl.algo.modules import NetworkConfig, UniversalActor, build_actor
from legged_cmorl.checkpoint import CheckpointError, check_finite_weights, load_checkpoint


def validate_preference(preference: np.ndarray, num_objectives: int, atol: float = 1e-4) -> np.ndarray:
    """Return w as float32 [B, N]; raise ValueError if its length is not N or a row is off the simplex."""
    w = np.asarray(preference, dtype=np.float32)
    if w.ndim == 1:
        w = w[None, :]
    if w.ndim != 2 or w.shape[1] != num_objectives:
        raise ValueError(f"preference: expected length {num_objectives} (one weight per objective), "
                         f"got shape {w.shape}")
    if not np.all(np.isfinite(w)) or np.any(w < -atol) or np.any(np.abs(w.sum(axis=1) - 1.0) > atol):
        raise ValueError(f"preference: expected non-negative weights summing to 1 (the simplex), got {w.tolist()}")
    return w


@dataclass
class TrainedPolicy:
    actor: UniversalActor
    meta: dict[str, Any]  # the checkpoint without its tensors

    @property
    def task(self) -> str:
        return self.meta["task"]

    @property
    def num_objectives(self) -> int:
        return int(self.meta["num_objectives"])

    def make_env(self, num_envs: int, seed: int = 0, **overrides: Any):
        from legged_cmorl.envs import make

        return make(self.task, num_envs=num_envs, seed=seed, **{**self.meta["task_overrides"], **overrides})

    @torch.no_grad()
    def act(self, obs: np.ndarray, preference: np.ndarray) -> np.ndarray:
        w = validate_preference(preference, self.num_objectives)
        obs_t = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        w_t = torch.as_tensor(w).expand(obs_t.shape[0], -1)
        return self.actor(obs_t, w_t).numpy()


def actor_from_checkpoint(payload: dict[str, Any]) -> UniversalActor:
    """The checkpoint's actor in eval mode; CheckpointError for weights that are not finite or do not fit its
    network."""
    check_finite_weights(payload["actor"], f"{payload.get('_path', 'checkpoint')}: actor")
    config = NetworkConfig(**payload["network"])
    actor = build_actor(payload["obs_dim"], payload["num_objectives"], payload["action_dim"], config)
    try:
        actor.load_state_dict(payload["actor"])
    except RuntimeError as exc:
        raise CheckpointError(f"{payload.get('_path', 'checkpoint')}: actor weights do not match its network "
                              f"config ({exc})") from exc
    actor.eval()
    return actor


def load_policy(path: str | os.PathLike, expect_task: str | None = None) -> TrainedPolicy:
    payload = load_checkpoint(path)
    if expect_task is not None and payload["task"] != expect_task:
        raise CheckpointError(f"{payload['_path']}: task: expected {expect_task!r}, got {payload['task']!r}")
    actor = actor_from_checkpoint(payload)
    meta = {k: v for k, v in payload.items() if k not in ("actor", "trainer_state")}
    return TrainedPolicy(actor=actor, meta=meta)


SHIPPED_POLICIES_DIR = Path(__file__).resolve().parent / "policies"


def shipped_policy_dir(task: str = "quadruped") -> Path:
    """The run folder of the policy shipped in the package for `task` (used when a command gets no RUN_DIR)."""
    folder = SHIPPED_POLICIES_DIR / task
    if not (folder / "checkpoints" / "latest.pt").is_file():
        known = sorted(p.name for p in SHIPPED_POLICIES_DIR.glob("*") if (p / "checkpoints" / "latest.pt").is_file())
        raise CheckpointError(f"no shipped policy for task {task!r} (shipped: {known or 'none yet'}); pass a RUN_DIR")
    return folder
