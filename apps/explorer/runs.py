"""Load what the explorer shows: a run's policy and, when evaluated, its CP front (`RUN_DIR/eval/front.json`).

Every problem is found here, at start-up, and reported as one `ExplorerError` that names the folder and what was
expected, so a bad path never turns into a page that half works.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from legged_cmorl.checkpoint import CheckpointError, resolve_checkpoint
from legged_cmorl.evaluate.subjects import checked_run_config
from legged_cmorl.policy import TrainedPolicy, load_policy, shipped_policy_dir


class ExplorerError(ValueError):
    """A run folder, checkpoint or front file the explorer cannot use; the message says which and why."""


@dataclass
class FrontPoint:
    preference: np.ndarray  # [N]
    objectives: np.ndarray  # [N], mean per step
    costs: np.ndarray  # [M], mean per step
    feasible: bool
    on_front: bool


@dataclass
class Front:
    objective_names: list[str]
    constraint_names: list[str]
    thresholds: np.ndarray
    points: list[FrontPoint]
    metrics: dict = field(default_factory=dict)

    def nearest(self, w: np.ndarray) -> int:
        """Index of the evaluated point whose preference is closest to w (the page marks it)."""
        prefs = np.stack([p.preference for p in self.points])
        return int(np.argmin(np.linalg.norm(prefs - np.asarray(w)[None, :], axis=1)))


@dataclass
class LoadedRun:
    name: str
    path: Path  # the run folder, or the checkpoint file as given
    policy: TrainedPolicy
    front: Front | None
    front_note: str  # why there is no front, or where it came from

    @property
    def task(self) -> str:
        return self.policy.task


def _run_folder(path: Path) -> Path | None:
    """The run folder a path belongs to: itself, or for RUN/checkpoints/x.pt the RUN two levels up."""
    if path.is_dir():
        return path
    if path.parent.name == "checkpoints":
        return path.parent.parent
    return None


def read_front(file: Path, num_objectives: int, num_constraints: int) -> Front:
    """Parse front.json using only the keys of docs/contracts.md; a malformed file is an ExplorerError."""
    try:
        raw = json.loads(file.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ExplorerError(f"{file}: not a readable JSON front ({exc})") from exc
    try:
        points = []
        for i, p in enumerate(raw["points"]):
            point = FrontPoint(np.asarray(p["preference"], dtype=np.float64),
                               np.asarray(p["objectives"], dtype=np.float64),
                               np.asarray(p["costs"], dtype=np.float64), bool(p["feasible"]), bool(p["on_front"]))
            if point.preference.shape != (num_objectives,) or point.objectives.shape != (num_objectives,):
                raise ExplorerError(f"{file}: points[{i}]: expected preference and objectives of length "
                                    f"{num_objectives}, got {point.preference.shape} and {point.objectives.shape}")
            if point.costs.shape != (num_constraints,):
                raise ExplorerError(f"{file}: points[{i}].costs: expected length {num_constraints}, "
                                    f"got {point.costs.shape}")
            points.append(point)
        front = Front(list(raw["objective_names"]), list(raw["constraint_names"]),
                      np.asarray(raw["thresholds"], dtype=np.float64), points, dict(raw.get("metrics", {})))
    except (KeyError, TypeError, ValueError) as exc:
        if isinstance(exc, ExplorerError):
            raise
        raise ExplorerError(f"{file}: expected the front.json format of docs/contracts.md ({type(exc).__name__}: "
                            f"{exc})") from exc
    if not points:
        raise ExplorerError(f"{file}: points: expected at least one evaluated preference, got none")
    return front


def load_run(path: str | os.PathLike | None, known_tasks: list[str] | None = None) -> LoadedRun:
    """A run folder or checkpoint (None: the shipped policy). Raises ExplorerError with the reason."""
    try:
        folder = shipped_policy_dir() if path is None else Path(path)
        policy = load_policy(folder)
        checked_run_config(resolve_checkpoint(folder), policy.meta)
    except CheckpointError as exc:
        raise ExplorerError(str(exc)) from exc
    if known_tasks is not None and policy.task not in known_tasks:
        raise ExplorerError(f"{policy.meta.get('_path', folder)}: task: expected one of {known_tasks}, "
                            f"got {policy.task!r}")
    run_folder = _run_folder(Path(folder))
    front, note = None, "no evaluated front (run `legged-cmorl eval RUN_DIR` to make eval/front.json)"
    if run_folder is not None and (run_folder / "eval" / "front.json").is_file():
        front_file = run_folder / "eval" / "front.json"
        front = read_front(front_file, policy.num_objectives, int(policy.meta["num_constraints"]))
        if front.objective_names != list(policy.meta["objective_names"]):
            raise ExplorerError(f"{front_file}: objective_names: expected the checkpoint's "
                                f"{list(policy.meta['objective_names'])}, got {front.objective_names}")
        note = str(front_file)
    name = Path(folder).name if Path(folder).is_dir() else Path(folder).stem
    return LoadedRun(name=name, path=Path(folder), policy=policy, front=front, front_note=note)


def load_runs(paths: list[str] | None, known_tasks: list[str] | None = None) -> list[LoadedRun]:
    runs = [load_run(p, known_tasks) for p in (paths or [None])]
    first = runs[0]
    for run in runs[1:]:  # one page, one set of sliders and command ranges: the runs must share the task
        if run.task != first.task or run.policy.meta["objective_names"] != first.policy.meta["objective_names"]:
            raise ExplorerError(f"{run.path}: task: expected {first.task!r} with objectives "
                                f"{first.policy.meta['objective_names']} like {first.path}, got {run.task!r} with "
                                f"{run.policy.meta['objective_names']}; explore runs of one task at a time")
    names = [r.name for r in runs]
    for i, run in enumerate(runs):  # two runs called "latest" still need different menu entries
        if names.count(run.name) > 1:
            run.name = f"{run.name} ({i + 1})"
    return runs
