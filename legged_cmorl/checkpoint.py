"""Checkpoint files: one format shared by the trainer, evaluation, export and the explorer.

A checkpoint is a `torch.save`d dict. The keys below are the contract; `trainer_state` is private to the trainer
(critics, optimisers, RNG streams) and may be absent in policy-only files.

    format            CHECKPOINT_FORMAT
    run_id            str, the run folder's id
    iteration         int, training iterations done
    algo              str, e.g. "comoga"
    task              str, the task name for `legged_cmorl.envs.make`
    task_overrides    dict, the overrides the env was made with
    obs_dim, action_dim, num_objectives, num_constraints    int
    objective_names, constraint_names                        list[str]
    network           dict, `NetworkConfig.to_dict()`
    actor             state_dict of `UniversalActor` (normaliser included)
    trainer_state     dict (optional)

Run folder layout (written by the runner):  RUN_DIR/config.json, RUN_DIR/metrics.jsonl, RUN_DIR/tb/,
RUN_DIR/checkpoints/iter_NNNNNN.pt and RUN_DIR/checkpoints/latest.pt, RUN_DIR/eval/ (from `legged-cmorl eval`).
"""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Any

import torch

from legged_cmorl.io import atomic_write_bytes

CHECKPOINT_FORMAT = "legged-cmorl-checkpoint/1"
REQUIRED_KEYS = (
    "format", "run_id", "iteration", "algo", "task", "task_overrides", "obs_dim", "action_dim",
    "num_objectives", "num_constraints", "objective_names", "constraint_names", "network", "actor",
)


class CheckpointError(ValueError):
    """A checkpoint or run folder that cannot be used; the message names the file and what was expected."""


def save_checkpoint(path: str | os.PathLike, payload: dict[str, Any]) -> None:
    """Write atomically: a crash mid-write leaves the previous file (or none), never a truncated one."""
    missing = [k for k in REQUIRED_KEYS if k not in payload]
    if missing:
        raise CheckpointError(f"checkpoint payload is missing keys {missing}")
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    atomic_write_bytes(path, buffer.getvalue())


def resolve_checkpoint(path: str | os.PathLike) -> Path:
    """A .pt file as given, or a run folder's checkpoints/latest.pt."""
    path = Path(path)
    if path.is_dir():
        candidate = path / "checkpoints" / "latest.pt"
        if not candidate.is_file():
            raise CheckpointError(f"{path}: not a run folder (expected a checkpoint at {candidate})")
        return candidate
    if not path.is_file():
        raise CheckpointError(f"{path}: no such run folder or checkpoint file")
    return path


def load_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """Load and validate a checkpoint (file or run folder). Raises CheckpointError with a precise reason."""
    file = resolve_checkpoint(path)
    try:
        payload = torch.load(file, map_location="cpu", weights_only=False)
    except Exception as exc:  # torch raises several types for truncated/garbage files
        raise CheckpointError(f"{file}: not a readable checkpoint ({type(exc).__name__}: {exc})") from exc
    if not isinstance(payload, dict):
        raise CheckpointError(f"{file}: expected a dict checkpoint, got {type(payload).__name__}")
    if payload.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{file}: format: expected {CHECKPOINT_FORMAT!r}, got {payload.get('format')!r}")
    missing = [k for k in REQUIRED_KEYS if k not in payload]
    if missing:
        raise CheckpointError(f"{file}: missing keys {missing}")
    if len(payload["objective_names"]) != payload["num_objectives"]:
        raise CheckpointError(f"{file}: objective_names has {len(payload['objective_names'])} entries, "
                              f"num_objectives is {payload['num_objectives']}")
    if len(payload["constraint_names"]) != payload["num_constraints"]:
        raise CheckpointError(f"{file}: constraint_names has {len(payload['constraint_names'])} entries, "
                              f"num_constraints is {payload['num_constraints']}")
    payload["_path"] = str(file)
    return payload
