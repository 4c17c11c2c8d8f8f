"""One evaluation end to end: subject + grid + rollout settings -> front.json document -> RUN_DIR/eval/ files."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from legged_cmorl.envs.mo_gymnasium import is_mo_gymnasium_task
from legged_cmorl.envs.mo_gymnasium import reference_point as mo_reference_point
from legged_cmorl.evaluate.bounds import task_bounds
from legged_cmorl.evaluate.grid import preference_grid
from legged_cmorl.evaluate.report import build_report
from legged_cmorl.evaluate.rollout import RolloutConfig, rollout_grid
from legged_cmorl.evaluate.subjects import EvalSubject
from legged_cmorl.evaluate.tracking import TrackingConfig, evaluate_tracking
from legged_cmorl.io import atomic_write_text

# Points per simplex edge when none is asked for: 11 w's for two objectives, 21 for three.
DEFAULT_GRID = {1: 2, 2: 11, 3: 6}


def default_grid(num_objectives: int) -> int:
    return DEFAULT_GRID.get(num_objectives, 4)


def evaluate(subject: EvalSubject, grid: int | None = None, config: RolloutConfig | None = None,
             reference_point: np.ndarray | None = None) -> dict[str, Any]:
    """Roll the subject out on the preference grid and return the front.json document.

    A legged task is scored on its fixed per-step bounds (`evaluate.bounds`). An MO-Gymnasium task is scored as
    morl-baselines scores it: discounted returns over whole episodes, hypervolume above `reference_point` (default
    `envs.mo_gymnasium.reference_point`, morl-baselines' for the env's family; ValueError where it has none)."""
    config = config or RolloutConfig()
    config.validate()
    k = default_grid(subject.num_objectives) if grid is None else grid
    preferences = preference_grid(subject.num_objectives, k)
    mo = is_mo_gymnasium_task(subject.task)
    base = {} if mo else None  # MO-Gymnasium tasks have no commands or randomisation to switch off
    # A one-env probe tells names, thresholds and bounds before the batch is built.
    probe = subject.make_env(num_envs=1, seed=config.seed, **config.env_overrides)
    names, constraints = tuple(probe.objective_names), tuple(probe.constraint_names)
    thresholds = np.asarray(probe.constraint_thresholds, dtype=np.float64)
    if mo:
        lower = upper = None
        fallen, cost_max = np.zeros(len(names)), np.asarray(probe.cost_bounds, dtype=np.float64)[:, 1]
        if reference_point is None:
            reference_point = mo_reference_point(probe.task, len(names))
        if reference_point is None:
            raise ValueError(f"reference point: morl-baselines states none for {probe.task}; pass --ref-point")
        reference_point = np.asarray(reference_point, dtype=np.float64)
        why = "none: MO-Gymnasium rewards are unbounded; the metrics use discounted returns above reference_point"
        fallen_costs = np.zeros(len(constraints))
    else:
        lower, upper, cost_max, why = task_bounds(probe.task, names, constraints)
        fallen, fallen_costs, reference_point = lower, cost_max, None
    if hasattr(probe, "close"):
        probe.close()
    del probe
    rollout = rollout_grid(subject.policy, subject.make_env, preferences, fallen, fallen_costs, config, base)
    return build_report(
        rollout, task=subject.task, objective_names=names, constraint_names=constraints, thresholds=thresholds,
        objective_min=lower, objective_max=upper, cost_max=cost_max, bounds_source=why, grid=k, seed=config.seed,
        subject={"algo": subject.algo, "source": subject.source, "iteration": subject.iteration,
                 "run_dir": None if subject.run_dir is None else str(subject.run_dir)},
        reference_point=reference_point,
    )


def evaluate_tracking_grid(subject: EvalSubject, grid: int | None = None,
                           config: TrackingConfig | None = None) -> dict[str, Any]:
    """The tracking document (`legged_cmorl.evaluate.tracking`) of the subject on the same preference grid."""
    k = default_grid(subject.num_objectives) if grid is None else grid
    doc = evaluate_tracking(subject.policy, subject.make_env, preference_grid(subject.num_objectives, k), config)
    doc["subject"] = {"algo": subject.algo, "source": subject.source, "iteration": subject.iteration}
    return doc


def write_tracking(doc: dict[str, Any], out_dir: str | os.PathLike, stem: str = "tracking") -> dict[str, Path]:
    """STEM.json and STEM.png in `out_dir`, each written atomically."""
    from legged_cmorl.evaluate.tracking_plot import plot_tracking  # matplotlib only when plotting

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {f"{stem}.json": out_dir / f"{stem}.json", f"{stem}.png": out_dir / f"{stem}.png"}
    atomic_write_text(paths[f"{stem}.json"], json.dumps(doc, indent=2) + "\n")
    plot_tracking(doc, paths[f"{stem}.png"])
    return paths


def write_outputs(report: dict[str, Any], out_dir: str | os.PathLike) -> dict[str, Path]:
    """front.json, front.png and constraints.png (a task with constraints) in `out_dir`, each written atomically."""
    from legged_cmorl.evaluate.plots import plot_constraints, plot_front  # matplotlib only when plotting

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {"front.json": out_dir / "front.json", "front.png": out_dir / "front.png"}
    atomic_write_text(paths["front.json"], json.dumps(report, indent=2) + "\n")
    plot_front(report, paths["front.png"])
    if report["constraint_names"]:
        paths["constraints.png"] = out_dir / "constraints.png"
        plot_constraints(report, paths["constraints.png"])
    return paths
