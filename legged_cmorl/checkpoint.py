"""Checkpoint files: one format shared by the trainer, evaluation, export and the explorer.

A checkpoint is a `torch.save`d dict. The keys below are the contract; `trainer_state` is private to the trainer
(critics, optimisers, RNG streams) and may be absent in policy-only files.

A checkpoint holds only tensors and plain values (dicts, lists, strings, numbers, None), so it loads with
`torch.load(weights_only=True)`: a file cannot run code when it is read. numpy arrays in the payload (the env's state)
are stored as `{"__numpy__": tensor}` and come back as the same arrays, dtype and shape included. Files written before
that kept numpy arrays pickled; they load through a scoped allow-list of exactly the numpy array constructors.
Anything else a file would need unpickled is refused (docs/security.md).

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
import pickle
import re
from pathlib import Path
from typing import Any

import numpy as np
import torch

from legged_cmorl.io import atomic_write_bytes

CHECKPOINT_FORMAT = "legged-cmorl-checkpoint/1"
REQUIRED_KEYS = (
    "format", "run_id", "iteration", "algo", "task", "task_overrides", "obs_dim", "action_dim",
    "num_objectives", "num_constraints", "objective_names", "constraint_names", "network", "actor",
)


NUMPY_TAG = "__numpy__"
# What unpickling a numpy array calls: the array and dtype constructors, nothing that runs other code (numpy 1.x
# wrote the constructor's module as numpy.core, numpy 2 as numpy._core).
_RECONSTRUCT = (getattr(np, "_core", None) or np.core).multiarray._reconstruct
_PLAIN_DTYPES = [type(np.dtype(name)) for name in ("bool", "int8", "int16", "int32", "int64", "uint8", "uint16",
                                                  "uint32", "uint64", "float16", "float32", "float64")]
_NUMPY_ARRAY_GLOBALS = [np.ndarray, np.dtype, _RECONSTRUCT, (_RECONSTRUCT, "numpy.core.multiarray._reconstruct"),
                        *_PLAIN_DTYPES]


class CheckpointError(ValueError):
    """A checkpoint or run folder that cannot be used; the message names the file and what was expected."""


def env_record(env: Any) -> dict[str, Any]:
    """The checkpoint keys that describe the env a policy acts in, read from an env of the batched-env contract."""
    return {"task": env.task, "task_overrides": dict(env.overrides), "obs_dim": int(env.obs_dim),
            "action_dim": int(env.action_dim), "objective_names": list(env.objective_names),
            "constraint_names": list(env.constraint_names),
            "constraint_thresholds": [float(x) for x in env.constraint_thresholds]}


def make_payload(*, run_id: str, iteration: int, algo: str, task: str, task_overrides: dict[str, Any], obs_dim: int,
                 action_dim: int, objective_names: list[str], constraint_names: list[str], network: dict[str, Any],
                 actor: dict[str, Any], **extra: Any) -> dict[str, Any]:
    """A checkpoint dict with every `REQUIRED_KEYS` entry (the counts follow from the names), plus `extra` keys
    (e.g. constraint_thresholds, gamma, trainer_state): the one place that builds one."""
    return {"format": CHECKPOINT_FORMAT, "run_id": run_id, "iteration": int(iteration), "algo": algo, "task": task,
            "task_overrides": dict(task_overrides), "obs_dim": int(obs_dim), "action_dim": int(action_dim),
            "num_objectives": len(objective_names), "num_constraints": len(constraint_names),
            "objective_names": list(objective_names), "constraint_names": list(constraint_names),
            "network": network, "actor": actor, **extra}


def to_storable(value: Any, where: str = "payload") -> Any:
    """`value` with every numpy array as `{NUMPY_TAG: tensor}` and numpy scalars as Python numbers: what
    `torch.load(weights_only=True)` reads back. Raises CheckpointError for an object array (it would need pickling)."""
    if isinstance(value, np.ndarray):
        if value.dtype.hasobject:
            raise CheckpointError(f"{where}: a numpy array of Python objects cannot be stored safely")
        return {NUMPY_TAG: torch.from_numpy(np.array(value, order="C", copy=True))}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {k: to_storable(v, f"{where}.{k}") for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(to_storable(v, f"{where}[{i}]") for i, v in enumerate(value))
    return value


def from_storable(value: Any) -> Any:
    """The inverse of `to_storable`: `{NUMPY_TAG: tensor}` back to the numpy array."""
    if isinstance(value, dict):
        if set(value) == {NUMPY_TAG} and isinstance(value[NUMPY_TAG], torch.Tensor):
            return value[NUMPY_TAG].numpy()
        return {k: from_storable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(from_storable(v) for v in value)
    return value


def save_checkpoint(path: str | os.PathLike, payload: dict[str, Any]) -> None:
    """Write atomically: a crash mid-write leaves the previous file (or none), never a truncated one."""
    missing = [k for k in REQUIRED_KEYS if k not in payload]
    if missing:
        raise CheckpointError(f"checkpoint payload is missing keys {missing}")
    buffer = io.BytesIO()
    torch.save(to_storable(payload), buffer)
    atomic_write_bytes(path, buffer.getvalue())


def safe_torch_load(file: Path) -> Any:
    """`torch.load(weights_only=True)` (tensors and plain values; legacy numpy arrays through a scoped allow-list).

    A file that needs anything else unpickled is refused with a CheckpointError naming what it asked for: loading
    it could run code it carries. Unreadable files (truncated, not a torch file) are a CheckpointError too.
    """
    try:
        with torch.serialization.safe_globals(_NUMPY_ARRAY_GLOBALS):
            return torch.load(file, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        found = re.search(r"Unsupported global: GLOBAL (\S+)|Can only build .* but got (.+)", str(exc))
        if found is None:  # not a refusal of what the file asks for: a file that is not a checkpoint at all
            reason = str(exc).split("WeightsUnpickler error:")[-1].split("\n\nCheck the documentation")[0].strip()
            raise CheckpointError(f"{file}: not a readable checkpoint (UnpicklingError: {reason})") from None
        wanted = f"the Python global {found.group(1)!r}" if found.group(1) else f"an object of {found.group(2)}"
        raise CheckpointError(f"{file}: refused: it needs {wanted} unpickled, which could run code from the file; "
                              f"checkpoints are loaded with torch.load(weights_only=True) and hold only tensors, "
                              f"numpy arrays and plain values (docs/security.md)") from None
    except Exception as exc:  # torch raises several types for truncated/garbage files
        raise CheckpointError(f"{file}: not a readable checkpoint ({type(exc).__name__}: {exc})") from exc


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


def check_finite_weights(state: dict[str, Any], where: str) -> None:
    """Refuse a state dict holding NaN/inf in a floating-point tensor: such a policy only ever outputs garbage."""
    for name, tensor in state.items():
        if isinstance(tensor, torch.Tensor) and tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
            raise CheckpointError(f"{where}.{name} holds NaN/inf values; refusing a corrupt policy")


def load_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """Load and validate a checkpoint (file or run folder). Raises CheckpointError with a precise reason."""
    file = resolve_checkpoint(path)
    payload = from_storable(safe_torch_load(file))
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
