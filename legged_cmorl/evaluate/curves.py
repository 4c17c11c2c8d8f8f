"""Learning curves from run folders: RUN_DIR/metrics.jsonl (CoMOGA trainer and baselines write the same keys:
"iteration", "objectives/<name>", "costs/<name>") against env steps, mean +- std over seeds, one panel per
objective and per constraint (thresholds dashed)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from legged_cmorl.io import atomic_write_with


def load_curve(run_dir: str | Path) -> dict[str, np.ndarray]:
    """{"env_steps": [T], "<metric key>": [T], ...} from RUN_DIR/metrics.jsonl.

    Env steps come from the row's "env_steps" when it has one, else iteration x run.num_envs x run.steps_per_env of
    RUN_DIR/config.json. Rows cut short by a crash are skipped; a key missing in a row reads NaN.
    """
    run_dir = Path(run_dir)
    rows = []
    for line in (run_dir / "metrics.jsonl").read_text().splitlines():
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(row, dict) and "iteration" in row:
            rows.append(row)
    per_iteration = None
    try:
        run = json.loads((run_dir / "config.json").read_text())["run"]
        per_iteration = int(run["num_envs"]) * int(run["steps_per_env"])
    except (OSError, ValueError, KeyError, TypeError):
        pass
    steps = []
    for row in rows:
        if "env_steps" in row:
            steps.append(float(row["env_steps"]))
        elif per_iteration is not None:
            steps.append(float(row["iteration"]) * per_iteration)
        else:
            raise ValueError(f"{run_dir}: metrics rows have no env_steps and config.json has no run.num_envs / "
                             f"run.steps_per_env to compute them")
    keys = sorted({k for row in rows for k, v in row.items() if isinstance(v, (int, float)) or v is None})
    curve = {"env_steps": np.asarray(steps, dtype=np.float64)}
    for key in keys:
        curve[key] = np.asarray([np.nan if row.get(key) is None else float(row[key]) for row in rows])
    return curve


def _mean_std(curves: Sequence[dict[str, np.ndarray]], key: str) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    usable = [c for c in curves if key in c and len(c[key])]
    if not usable:
        return None
    length = min(len(c[key]) for c in usable)  # seeds may stop at different iterations: the common prefix
    values = np.stack([c[key][:length] for c in usable])
    return usable[0]["env_steps"][:length], np.nanmean(values, axis=0), np.nanstd(values, axis=0)


def plot_learning_curves(curves: dict[str, list[dict[str, np.ndarray]]], objective_names: Sequence[str],
                         constraint_names: Sequence[str], thresholds: Sequence[float], path: str | Path,
                         title: str = "") -> Path:
    """One PNG: a panel per objective and per constraint, a line (mean over seeds) and band (+- std) per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels: list[tuple[str, str, Any]] = [(f"objectives/{n}", n, None) for n in objective_names]
    panels += [(f"costs/{n}", f"{n} (cost)", float(d)) for n, d in zip(constraint_names, thresholds)]
    fig, axes = plt.subplots(1, len(panels), figsize=(3.6 * len(panels), 3.2), squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, (key, label, threshold) in zip(axes[0], panels):
        for i, (method, runs) in enumerate(curves.items()):
            stats = _mean_std(runs, key)
            if stats is None:
                continue
            x, mean, std = stats
            color = colors[i % len(colors)]
            ax.plot(x, mean, color=color, label=f"{method} (n={len(runs)})", marker="." if len(x) < 20 else None)
            ax.fill_between(x, mean - std, mean + std, color=color, alpha=0.2, linewidth=0)
        if threshold is not None:
            ax.axhline(threshold, color="black", linestyle="--", linewidth=1, label="threshold")
        ax.set_title(label, fontsize=10)
        ax.set_xlabel("env steps")
        ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 3))
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("mean per step")
    handles, labels = axes[0][-1].get_legend_handles_labels()
    for ax in axes[0]:
        h, lab = ax.get_legend_handles_labels()
        if len(h) > len(handles):
            handles, labels = h, lab
    fig.legend(handles, labels, loc="upper center", ncol=max(1, len(labels)), fontsize=8, frameon=False)
    if title:
        fig.suptitle(title, y=0.02, fontsize=9)
    fig.tight_layout(rect=(0, 0.04, 1, 0.9))
    path = Path(path)
    atomic_write_with(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110))
    plt.close(fig)
    return path
