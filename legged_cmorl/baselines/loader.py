"""Evaluation of baseline run folders: recognise one and turn it into an `EvalSubject`.

`legged-cmorl eval` calls `is_baseline_run(path)` first and, when true, `subject_from_baseline_run(path)` instead of
`subject_from_run`; the rollouts and metrics are then the same code as for CoMOGA runs.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
from pathlib import Path
from typing import Any

from legged_cmorl.checkpoint import CheckpointError

BASELINE_ALGOS = ("ppo-lag",)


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


def is_baseline_run(path: str | os.PathLike) -> bool:
    """True for a baseline run folder (config.json with run.algo a baseline and an "rsl_rl" train_cfg) or a
    checkpoint inside one."""
    data = _config(_run_folder(Path(path)))
    if data is None:
        return False
    run = data.get("run")
    return isinstance(run, dict) and run.get("algo") in BASELINE_ALGOS and isinstance(data.get("rsl_rl"), dict)


def subject_from_baseline_run(path: str | os.PathLike):
    """An `EvalSubject` for a baseline run folder (its checkpoints/latest.pt) or one of its checkpoint files
    (checkpoints/iter_N.pt; the old layout's rsl_rl/model_N.pt)."""
    from legged_cmorl.baselines.ppo_lag import latest_checkpoint
    from legged_cmorl.evaluate.subjects import subject_from_rsl_rl

    path = Path(path)
    run_dir = _run_folder(path)
    if not is_baseline_run(path):
        raise CheckpointError(f"{path}: not a baseline run folder (expected config.json with run.algo in "
                              f"{list(BASELINE_ALGOS)} and an 'rsl_rl' train_cfg)")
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
    gamma = (data.get("ppo_lag") or {}).get("gamma")
    subject.gamma = float(gamma) if isinstance(gamma, (int, float)) else None
    return subject
