"""front.png and constraints.png from a front.json document (so a plot can be redrawn from the file alone).

Matplotlib with the Agg backend: no display needed; files are written atomically.
"""

from __future__ import annotations

import itertools
import os
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.ticker  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from legged_cmorl.io import atomic_write_with  # noqa: E402


def _save(fig: "plt.Figure", path: str | os.PathLike) -> None:
    atomic_write_with(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight"))
    plt.close(fig)


def _arrays(report: dict[str, Any]) -> tuple[np.ndarray, ...]:
    points = report["points"]
    w = np.array([p["preference"] for p in points], dtype=np.float64)
    j = np.array([p["objectives"] for p in points], dtype=np.float64)
    c = np.array([p["costs"] for p in points], dtype=np.float64)
    c_std = np.array([p.get("costs_std", [0.0] * c.shape[1]) for p in points], dtype=np.float64)
    feasible = np.array([p["feasible"] for p in points], dtype=bool)
    front = np.array([p["on_front"] for p in points], dtype=bool)
    return w, j, c, c_std, feasible, front


def _preference_label(w: np.ndarray) -> str:
    return "(" + ",".join(f"{x:.2f}" for x in w) + ")"


def plot_front(report: dict[str, Any], path: str | os.PathLike) -> None:
    """Objective plane(s): feasible points filled, infeasible ones as crosses, coloured by w[0]; the CP front joined
    and ringed; each point labelled with its preference. N > 2 objectives: one panel per pair."""
    w, j, _, _, feasible, front = _arrays(report)
    names = report["objective_names"]
    pairs = list(itertools.combinations(range(j.shape[1]), 2)) or [(0, 0)]
    fig, axes = plt.subplots(1, len(pairs), figsize=(6.4 * len(pairs), 5.2), squeeze=False)
    norm = matplotlib.colors.Normalize(0.0, 1.0)
    for ax, (a, b) in zip(axes[0], pairs):
        if feasible.any():
            ax.scatter(j[feasible, a], j[feasible, b], c=w[feasible, 0], cmap="viridis", norm=norm, s=46,
                       edgecolors="black", linewidths=0.6, label="feasible", zorder=3)
        if (~feasible).any():
            ax.scatter(j[~feasible, a], j[~feasible, b], c=w[~feasible, 0], cmap="viridis", norm=norm, s=46,
                       marker="x", linewidths=1.6, label="infeasible", zorder=3)
        if front.any() and j.shape[1] == 2:  # in projections of N > 2 objectives a joining line would mislead
            order = np.argsort(j[front, a])
            ax.plot(j[front, a][order], j[front, b][order], color="crimson", lw=1.2, zorder=2)
        if front.any():
            ax.scatter(j[front, a], j[front, b], s=150, facecolors="none", edgecolors="crimson", linewidths=1.4,
                       label="CP front", zorder=4)
        for i in range(len(w)):
            ax.annotate(_preference_label(w[i]), (j[i, a], j[i, b]), xytext=(4, 4), textcoords="offset points",
                        fontsize=6, color="dimgray")
        ax.set_xlabel(f"{names[a]} (mean per step)")
        ax.set_ylabel(f"{names[b]} (mean per step)")
        ax.margins(0.15)  # room for the preference labels
        ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(5))  # long tick labels of close points overlap
        ax.yaxis.set_major_locator(matplotlib.ticker.MaxNLocator(6))
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    colorbar = fig.colorbar(matplotlib.cm.ScalarMappable(norm=norm, cmap="viridis"), ax=axes[0].tolist())
    colorbar.set_label(f"preference w[{names[0]}]")
    m = report["metrics"]
    hv, sp = m["hypervolume"], m["sparsity"]
    fig.suptitle(f"{report['task']}: front {m['front_size']}/{m['num_points']}, HV {hv:.4f}, "
                 f"SP {'n/a' if sp is None else f'{sp:.4f}'}", fontsize=11)
    _save(fig, path)


def plot_constraints(report: dict[str, Any], path: str | os.PathLike) -> None:
    """One panel per constraint: mean per-step cost (+- std over episodes) against its threshold, across the grid,
    and the walking commands' cost alone when the evaluation had a stand episode. x is w[0] for two objectives, the
    grid index otherwise."""
    w, _, c, c_std, feasible, _ = _arrays(report)
    names, thresholds = report["constraint_names"], report["thresholds"]
    two = w.shape[1] == 2
    x = w[:, 0] if two else np.arange(len(w), dtype=np.float64)
    stand = report.get("settings", {}).get("stand_share", 0.0)
    walking = (np.array([p["walking_costs"] for p in report["points"]], dtype=np.float64)
               if stand and all(p.get("walking_costs") is not None for p in report["points"]) else None)
    fig, axes = plt.subplots(len(names), 1, figsize=(7.0, 2.3 * len(names)), sharex=True, squeeze=False)
    for k, ax in enumerate(axes[:, 0]):
        satisfied = c[:, k] <= thresholds[k]
        ax.errorbar(x, c[:, k], yerr=c_std[:, k], fmt="none", ecolor="gray", elinewidth=0.8, capsize=2)
        ax.scatter(x[satisfied], c[satisfied, k], color="tab:green", s=22, label="satisfied", zorder=3)
        ax.scatter(x[~satisfied], c[~satisfied, k], color="tab:red", marker="x", s=28, label="violated", zorder=3)
        ax.scatter(x[~feasible & satisfied], c[~feasible & satisfied, k], s=70, facecolors="none",
                   edgecolors="tab:orange", label="point infeasible elsewhere", zorder=2)
        ax.axhline(thresholds[k], color="black", ls="--", lw=1.0, label=f"threshold {thresholds[k]:.3g}")
        top = max(thresholds[k], float(np.max(c[:, k] + c_std[:, k])))
        if walking is not None:  # the same costs on the walking commands alone (the stand episode left out)
            ax.plot(x, walking[:, k], color="tab:blue", lw=0.9, ls=":", marker=".", ms=4, label="walking commands")
            top = max(top, float(np.max(walking[:, k])))
        top = top * 1.15 or 1.0
        ax.set_ylim(-0.04 * top, top)  # costs are >= 0: no empty negative half
        ax.set_ylabel(f"{names[k]}\n(cost per step)")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=7)
    axes[-1, 0].set_xlabel(f"preference w[{report['objective_names'][0]}]" if two else "grid point")
    if not two:
        axes[-1, 0].set_xticks(x, [_preference_label(r) for r in w], rotation=70, fontsize=6)
    fig.suptitle(f"{report['task']}: constraints across preferences", fontsize=11)
    _save(fig, path)
