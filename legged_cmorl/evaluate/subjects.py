"""What gets evaluated: a deterministic preference-conditioned policy plus the env it acts in.

Evaluation only needs a callable `policy(obs [B, obs_dim], preference [B, N]) -> actions [B, action_dim]` (numpy
in, numpy out) and a way to make the task's env. Every method — the CoMOGA universal actor, a baseline trained with
stock rsl_rl PPO-Lagrangian on observations with w appended — becomes an `EvalSubject`, and one code path scores
them all, so their fronts are comparable by construction.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from legged_cmorl.checkpoint import CheckpointError, check_finite_weights, resolve_checkpoint, safe_torch_load


class PreferencePolicy(Protocol):
    def __call__(self, obs: np.ndarray, preference: np.ndarray) -> np.ndarray:
        """Deterministic actions [B, action_dim] for observations [B, obs_dim] and preferences [B, N]."""


@dataclass
class EvalSubject:
    policy: PreferencePolicy
    task: str
    num_objectives: int
    task_overrides: dict[str, Any] = field(default_factory=dict)
    algo: str = "unknown"
    source: str = ""  # the checkpoint file, for the record
    iteration: int | None = None
    run_dir: Path | None = None  # the run folder, when there is one; eval/ goes there
    gamma: float | None = None  # the discount it was trained with, when known (for the discounted returns)

    def make_env(self, num_envs: int, seed: int = 0, **overrides: Any):
        """The task's env with the training overrides, then the evaluation's own (which win)."""
        from legged_cmorl.envs import make

        return make(self.task, num_envs=num_envs, seed=seed, **{**self.task_overrides, **overrides})


def run_dir_of(checkpoint: Path) -> Path:
    """The run folder of a checkpoint file: RUN_DIR for RUN_DIR/checkpoints/x.pt, else the file's folder."""
    parent = checkpoint.parent
    return parent.parent if parent.name == "checkpoints" else parent


def checked_run_config(checkpoint: Path, meta: dict[str, Any]) -> Any:
    """The config of the run folder holding `checkpoint`: a `TrainConfig`, or a `PpoLagConfig` for a ppo-lag run
    (None when there is no config.json beside it).

    A config.json that is not a valid training config, or that trained another task than the checkpoint's, is a
    CheckpointError: the folder is not what it claims, so nothing read from it can be trusted to belong together.
    """
    from legged_cmorl.runner.config import load_config_file

    path = run_dir_of(checkpoint) / "config.json"
    if not path.exists():
        return None
    try:
        config = load_config_file(path)
    except (OSError, ValueError) as exc:  # ConfigError and JSONDecodeError are ValueErrors
        raise CheckpointError(f"{path}: not a valid run config ({exc})") from exc
    if config.run.task != meta["task"]:
        raise CheckpointError(f"{checkpoint}: task: the checkpoint is of {meta['task']!r} but the run folder's "
                              f"{path.name} trains {config.run.task!r}")
    return config


def training_discount(config: Any) -> float | None:
    """The discount a run config trained with (CoMOGA's section or ppo-lag's), None without a config."""
    section = getattr(config, "comoga", None) or getattr(config, "ppo_lag", None)
    return None if section is None else float(section.gamma)


def subject_from_run(path: str | os.PathLike) -> EvalSubject:
    """A run folder (its checkpoints/latest.pt) or a checkpoint file of this project's format."""
    from legged_cmorl.policy import load_policy

    checkpoint = resolve_checkpoint(path)
    trained = load_policy(checkpoint)
    meta = trained.meta
    config = checked_run_config(checkpoint, meta)
    return EvalSubject(
        policy=trained.act,
        task=meta["task"],
        num_objectives=int(meta["num_objectives"]),
        task_overrides=dict(meta["task_overrides"]),
        algo=str(meta["algo"]),
        source=str(checkpoint),
        iteration=int(meta["iteration"]),
        run_dir=run_dir_of(checkpoint),
        gamma=training_discount(config),
    )


class PreferenceAppendedPolicy:
    """A network that reads [obs, w] concatenated (an rsl_rl actor trained on the VecEnv adapter with the
    preference appended to the observation), wrapped into the evaluation's `policy(obs, w)` signature.

    `actor` maps a float32 tensor [B, obs_dim + N] to the action mean [B, action_dim]; any observation
    normalisation must happen inside it, as it did during training.
    """

    def __init__(self, actor: Callable[[torch.Tensor], torch.Tensor]) -> None:
        self.actor = actor

    @torch.no_grad()
    def __call__(self, obs: np.ndarray, preference: np.ndarray) -> np.ndarray:
        obs_t = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        w_t = torch.as_tensor(np.asarray(preference, dtype=np.float32))
        if w_t.ndim == 1:
            w_t = w_t.expand(obs_t.shape[0], -1)
        if w_t.shape[0] != obs_t.shape[0]:
            raise ValueError(f"preference: expected {obs_t.shape[0]} rows (one per observation), got {w_t.shape[0]}")
        return self.actor(torch.cat([obs_t, w_t], dim=-1)).detach().cpu().numpy()


def subject_from_rsl_rl(
    checkpoint: str | os.PathLike,
    train_cfg: dict[str, Any],
    task: str,
    task_overrides: dict[str, Any] | None = None,
    algo: str = "ppo-lag",
) -> EvalSubject:
    """A stock rsl_rl `OnPolicyRunner` checkpoint (`model_N.pt`, or a ppo-lag checkpoint holding one as
    `rsl_rl_state`) trained on `legged_cmorl.envs.RslRlVecEnv`.

    rsl_rl rebuilds its actor from the runner's `train_cfg` (the dict it was trained with), so that is needed
    alongside the file. The actor reads the adapter's observation group "policy" = [obs, w]; its deterministic
    output (the distribution's mean, observation normaliser included) is what gets evaluated.
    """
    import copy

    from rsl_rl.runners import OnPolicyRunner
    from tensordict import TensorDict

    from legged_cmorl.envs import make
    from legged_cmorl.envs.rsl_rl_env import RslRlVecEnv

    path = Path(checkpoint)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such rsl_rl checkpoint file")
    loaded = safe_torch_load(path)
    if isinstance(loaded, dict) and "rsl_rl_state" in loaded:  # a ppo-lag checkpoint of the project's format
        loaded = loaded["rsl_rl_state"]
    if not isinstance(loaded, dict) or not isinstance(loaded.get("actor_state_dict"), dict):
        raise CheckpointError(f"{path}: expected an rsl_rl checkpoint with 'actor_state_dict'")
    check_finite_weights(loaded["actor_state_dict"], f"{path}: actor_state_dict")
    overrides = dict(task_overrides or {})
    env = make(task, num_envs=1, **overrides)
    runner = OnPolicyRunner(RslRlVecEnv(env), copy.deepcopy(train_cfg), log_dir=None, device="cpu")
    try:
        runner.alg.load(loaded, {"actor": True}, strict=True)
    except Exception as exc:  # torch raises several types for garbage files and mismatched shapes
        raise CheckpointError(f"{path}: not loadable as this rsl_rl actor ({type(exc).__name__}: {exc})") from exc
    model = runner.get_inference_policy()

    def actor(x: torch.Tensor) -> torch.Tensor:
        return model(TensorDict({"policy": x}, batch_size=[x.shape[0]]))

    return EvalSubject(
        policy=PreferenceAppendedPolicy(actor), task=task, num_objectives=env.num_objectives,
        task_overrides=overrides, algo=algo, source=str(path), iteration=int(loaded.get("iter", 0) or 0),
        run_dir=run_dir_of(path),
    )


def _run_folder(path: Path) -> Path:
    """RUN_DIR for RUN_DIR itself, RUN_DIR/checkpoints/x.pt or (the old layout) RUN_DIR/rsl_rl/model_N.pt."""
    if path.is_file():
        return path.parent.parent if path.parent.name in ("checkpoints", "rsl_rl") else path.parent
    return path


def _config(run_dir: Path) -> dict[str, Any] | None:
    try:
        data = json.loads((run_dir / "config.json").read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def is_rsl_rl_run(path: str | os.PathLike) -> bool:
    """True for the run folder of an algorithm trained by rsl_rl's runner (config.json with such a run.algo and an
    "rsl_rl" train_cfg) or a checkpoint inside one."""
    from legged_cmorl.algo.registry import algorithm_names

    data = _config(_run_folder(Path(path)))
    if data is None:
        return False
    run = data.get("run")
    return (isinstance(run, dict) and run.get("algo") in algorithm_names("rsl_rl")
            and isinstance(data.get("rsl_rl"), dict))


def subject_from_rsl_rl_run(path: str | os.PathLike) -> EvalSubject:
    """An `EvalSubject` for an rsl_rl-trained run folder (its checkpoints/latest.pt) or one of its checkpoint files
    (checkpoints/iter_N.pt; the old layout's rsl_rl/model_N.pt)."""
    from legged_cmorl.envs.config import settled_overrides
    from legged_cmorl.runner.ppo_lag import latest_checkpoint

    path = Path(path)
    run_dir = _run_folder(path)
    if not is_rsl_rl_run(path):
        raise CheckpointError(f"{path}: not an rsl_rl run folder (expected config.json with run.algo one of the "
                              f"rsl_rl-trained algorithms and an 'rsl_rl' train_cfg)")
    data = _config(run_dir)
    assert data is not None
    checkpoint = path if path.is_file() else latest_checkpoint(run_dir)
    if checkpoint is None:
        raise CheckpointError(f"{run_dir}: no checkpoint (checkpoints/latest.pt) yet")
    run = data["run"]
    with contextlib.redirect_stdout(io.StringIO()):  # rsl_rl prints the models it builds; keep stdout clean
        subject = subject_from_rsl_rl(checkpoint, data["rsl_rl"], task=run["task"],
                                      task_overrides=dict(run.get("env_overrides") or {}), algo=run["algo"])
    subject.run_dir = run_dir
    subject.iteration = subject.iteration + 1  # rsl_rl stores the 0-based index of the last iteration done
    # rsl_rl's runner steps the env steps_per_env times an iteration: the env as it stood at this checkpoint
    steps = subject.iteration * int(data["rsl_rl"].get("num_steps_per_env") or 0)
    subject.task_overrides = settled_overrides(subject.task_overrides, steps)
    gamma = (data.get("ppo_lag") or {}).get("gamma")
    subject.gamma = float(gamma) if isinstance(gamma, (int, float)) else None
    return subject
