"""front.png and constraints.png from a front.json document (so a plot can be redrawn from the file alone).

Matplotlib with the Agg backend: no display needed; files are written atomically.
"""

from __future__ import annotations

import itertools
import os
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402
import matplotlib.transforms  # noqa: E402
import numpy as np  # noqa: E402

from legged_cmorl.io import atomic_write_with  # noqa: E402

DPI = 110


def _save(fig: plt.Figure, path: str | os.PathLike) -> None:
    atomic_write_with(path, lambda tmp: fig.savefig(tmp, format="png", dpi=DPI, bbox_inches="tight"))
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


def _range_label(w: np.ndarray) -> str:
    """One label for several preferences [k, N]: each weight's range, e.g. (0.00–0.30,1.00–0.70)."""
    lo, hi = w.min(axis=0), w.max(axis=0)
    return "(" + ",".join(f"{a:.2f}" if a == b else f"{a:.2f}–{b:.2f}" for a, b in zip(lo, hi)) + ")"


RING_SIZE = 150  # marker area (points^2) of the ring around CP-front points
LABEL_MERGE_PX = 12.0  # points closer than this on the figure share one label (their rings overlap anyway)
# Where a label may sit around its point (offset in points, alignment), tried in this order, first next to the point,
# then farther out with a thin leader line.
LABEL_SPOTS = ((4, 4, "left", "bottom"), (4, -4, "left", "top"), (-4, 4, "right", "bottom"),
               (-4, -4, "right", "top"), (0, 8, "center", "bottom"), (0, -8, "center", "top"),
               (10, 0, "left", "center"), (-10, 0, "right", "center"))
LABEL_DISTANCES = (1.0, 3.0, 5.0, 8.0, 12.0, 18.0, 26.0)


def _clusters(xy: np.ndarray, radius: float) -> list[list[int]]:
    """Single-linkage groups of the rows of xy [n, 2] closer than `radius`, each in index order."""
    parent = list(range(len(xy)))

    def root(i: int) -> int:
        while parent[i] != i:
            i = parent[i]
        return i

    for i in range(len(xy)):
        for j in range(i + 1, len(xy)):
            if np.hypot(*(xy[i] - xy[j])) < radius:
                parent[root(j)] = root(i)
    groups: dict[int, list[int]] = {}
    for i in range(len(xy)):
        groups.setdefault(root(i), []).append(i)
    return list(groups.values())


def _label_points(ax: plt.Axes, points: np.ndarray, w: np.ndarray) -> None:
    """Label the points [n, 2] of `ax` with their preferences, no label over another, a marker or the legend.

    Points closer than LABEL_MERGE_PX share one label with the range of their preferences; each label takes the
    first spot of LABEL_SPOTS that is free and inside the axes (the first spot if none is)."""
    fig = ax.figure
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    screen = ax.transData.transform(points)
    frame = ax.get_window_extent(renderer)
    half = 0.5 * np.sqrt(RING_SIZE) * fig.dpi / 72.0  # the CP-front ring, the largest marker, in pixels
    blocked = [matplotlib.transforms.Bbox.from_bounds(x - half, y - half, 2 * half, 2 * half) for x, y in screen]
    if ax.get_legend() is not None:
        blocked.append(ax.get_legend().get_window_extent(renderer))
    for members in sorted(_clusters(screen, LABEL_MERGE_PX), key=lambda m: -len(m)):
        text = _preference_label(w[members[0]]) if len(members) == 1 else _range_label(w[members])
        anchor = ax.transData.inverted().transform(screen[members].mean(axis=0))
        obstacles = [b for k, b in enumerate(blocked) if k not in set(members)]
        best = None  # (overlap area, label) of the least bad spot, kept if no spot is free
        for distance in LABEL_DISTANCES:
            for dx, dy, ha, va in LABEL_SPOTS:
                leader = {"arrowstyle": "-", "color": "silver", "lw": 0.5} if distance > 1 else None
                label = ax.annotate(text, anchor, xytext=(dx * distance, dy * distance), textcoords="offset points",
                                    ha=ha, va=va, fontsize=6, color="dimgray", arrowprops=leader)
                box = label.get_window_extent(renderer)
                outside = (max(frame.x0 - box.x0, 0) + max(box.x1 - frame.x1, 0)) * box.height + \
                    (max(frame.y0 - box.y0, 0) + max(box.y1 - frame.y1, 0)) * box.width
                area = outside + sum(_overlap(box, b) for b in obstacles)
                if best is None or area < best[0]:
                    if best is not None:
                        best[1].remove()
                    best = (area, label, box)
                else:
                    label.remove()
                if area == 0:
                    break
            if best[0] == 0:
                break
        blocked.append(best[2])


def _overlap(a: matplotlib.transforms.Bbox, b: matplotlib.transforms.Bbox) -> float:
    """Area shared by two screen boxes (0 when apart)."""
    return max(0.0, min(a.x1, b.x1) - max(a.x0, b.x0)) * max(0.0, min(a.y1, b.y1) - max(a.y0, b.y0))


def plot_front(report: dict[str, Any], path: str | os.PathLike) -> None:
    """front.png: `front_figure`, written atomically."""
    _save(front_figure(report), path)


def plot_constraints(report: dict[str, Any], path: str | os.PathLike) -> None:
    """constraints.png: `constraints_figure`, written atomically."""
    _save(constraints_figure(report), path)


def front_figure(report: dict[str, Any]) -> plt.Figure:
    """Objective plane(s): feasible points filled, infeasible ones as crosses, coloured by w[0]; the CP front joined
    and ringed; each point labelled with its preference, points on top of each other with one label naming their
    range (`_label_points`). N > 2 objectives: one panel per pair."""
    w, j, _, _, feasible, front = _arrays(report)
    names = report["objective_names"]
    returns = report.get("reference_point") is not None  # MO-Gymnasium: the front is on discounted returns
    if returns:
        j = np.array([p["discounted_objectives"] for p in report["points"]], dtype=np.float64)
    unit = "discounted return" if returns else "mean per step"
    pairs = list(itertools.combinations(range(j.shape[1]), 2)) or [(0, 0)]
    fig, axes = plt.subplots(1, len(pairs), figsize=(6.4 * len(pairs), 5.2), squeeze=False, dpi=DPI)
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
            ax.scatter(j[front, a], j[front, b], s=RING_SIZE, facecolors="none", edgecolors="crimson", linewidths=1.4,
                       label="CP front", zorder=4)
        ax.set_xlabel(f"{names[a]} ({unit})")
        ax.set_ylabel(f"{names[b]} ({unit})")
        ax.margins(0.15)  # room for the preference labels
        ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(5))  # long tick labels of close points overlap
        ax.yaxis.set_major_locator(matplotlib.ticker.MaxNLocator(6))
        ax.grid(alpha=0.3)
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=3, fontsize=8, frameon=False)  # off the points
    colorbar = fig.colorbar(matplotlib.cm.ScalarMappable(norm=norm, cmap="viridis"), ax=axes[0].tolist())
    colorbar.set_label(f"preference w[{names[0]}]")
    for ax, (a, b) in zip(axes[0], pairs):  # after the layout is final: labels are placed in screen space
        _label_points(ax, j[:, [a, b]], w)
    m = report["metrics"]
    hv, sp = m["hypervolume"], m["sparsity"]
    fig.suptitle(f"{report['task']}: front {m['front_size']}/{m['num_points']}, HV {hv:.4f}, "
                 f"SP {'n/a' if sp is None else f'{sp:.4f}'}", fontsize=11)
    return fig


def constraints_figure(report: dict[str, Any]) -> plt.Figure:
    """One panel per constraint: mean per-step cost (+- std over episodes) against its threshold, across the grid,
    and the walking commands' cost alone when the evaluation had a stand episode. x is w[0] for two objectives, the
    grid index otherwise. One legend above the panels, with the entries some panel shows."""
    w, _, c, c_std, feasible, _ = _arrays(report)
    names, thresholds = report["constraint_names"], report["thresholds"]
    two = w.shape[1] == 2
    x = w[:, 0] if two else np.arange(len(w), dtype=np.float64)
    stand = report.get("settings", {}).get("stand_share", 0.0)
    walking = (np.array([p["walking_costs"] for p in report["points"]], dtype=np.float64)
               if stand and all(p.get("walking_costs") is not None for p in report["points"]) else None)
    fig, axes = plt.subplots(len(names), 1, figsize=(7.0, 2.3 * len(names)), sharex=True, squeeze=False, dpi=DPI)
    for k, ax in enumerate(axes[:, 0]):
        satisfied = c[:, k] <= thresholds[k]
        elsewhere = ~feasible & satisfied
        ax.errorbar(x, c[:, k], yerr=c_std[:, k], fmt="none", ecolor="gray", elinewidth=0.8, capsize=2,
                    label="± std over episodes")
        # Only what this panel shows gets a legend entry (an empty scatter would still add one).
        if satisfied.any():
            ax.scatter(x[satisfied], c[satisfied, k], color="tab:green", s=22, label="satisfied", zorder=3)
        if (~satisfied).any():
            ax.scatter(x[~satisfied], c[~satisfied, k], color="tab:red", marker="x", s=28, label="violated",
                       zorder=3)
        if elsewhere.any():
            ax.scatter(x[elsewhere], c[elsewhere, k], s=70, facecolors="none", edgecolors="tab:orange",
                       label="satisfied here, violates another constraint", zorder=2)
        ax.axhline(thresholds[k], color="black", ls="--", lw=1.0, label="threshold d")
        ax.annotate(f"d = {thresholds[k]:.3g}", (1.0, thresholds[k]), xycoords=("axes fraction", "data"),
                    xytext=(-3, 3), textcoords="offset points", ha="right", va="bottom", fontsize=7)
        top = max(thresholds[k], float(np.max(c[:, k] + c_std[:, k])))
        if walking is not None:  # the same costs on the walking commands alone (the stand episode left out)
            ax.plot(x, walking[:, k], color="tab:blue", lw=0.9, ls=":", marker=".", ms=4,
                    label="walking commands alone")
            top = max(top, float(np.max(walking[:, k])))
        top = top * 1.15 or 1.0
        ax.set_ylim(-0.04 * top, top)  # costs are >= 0: no empty negative half
        ax.set_ylabel(f"{names[k]}\n(cost per step)")
        ax.grid(alpha=0.3)
    found: dict[str, Any] = {}  # one legend for the figure: every entry that some panel shows, once
    for ax in axes[:, 0]:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            found.setdefault(label, handle)
    order = ["satisfied", "violated", "satisfied here, violates another constraint", "threshold d",
             "walking commands alone", "± std over episodes"]
    entries = {label: found[label] for label in sorted(found, key=order.index)}
    axes[-1, 0].set_xlabel(f"preference w[{report['objective_names'][0]}]" if two else "grid point")
    if not two:
        axes[-1, 0].set_xticks(x, [_preference_label(r) for r in w], rotation=70, fontsize=6)
    ncol = min(len(entries), 4)
    height = fig.get_figheight()  # inches; the title and the legend rows above the panels get fixed inches
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 1.0 - (0.4 + 0.18 * -(-len(entries) // ncol)) / height))
    fig.suptitle(f"{report['task']}: constraints across preferences", fontsize=11, y=1.0 - 0.08 / height,
                 va="top")
    fig.legend(list(entries.values()), list(entries), loc="upper center",
               bbox_to_anchor=(0.5, 1.0 - 0.36 / height), ncol=ncol, fontsize=7, frameon=False)
    return fig
