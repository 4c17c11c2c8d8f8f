"""The evaluated CP front as a picture (matplotlib, Agg), with the current preference's point marked.

viser 1.1's plot elements (uPlot, Plotly) do not report clicks back to the server, so the front is drawn as an image
with numbered points and the page offers those numbers as a menu: choosing one moves the sliders there.
"""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402

from .runs import Front  # noqa: E402


def front_image(front: Front, current: int | None, axes: tuple[int, int] = (0, 1),
                live: np.ndarray | None = None, size: tuple[int, int] = (420, 340)) -> np.ndarray:
    """RGB image [H, W, 3]: every evaluated point (grey: infeasible, blue: feasible, red: on the CP front, numbered),
    `current` (index) ringed, and `live` (this session's measured mean objectives) as a diamond."""
    i, j = axes
    dpi = 100
    fig, ax = plt.subplots(figsize=(size[0] / dpi, size[1] / dpi), dpi=dpi)
    try:
        pts = front.points
        xy = np.array([[p.objectives[i], p.objectives[j]] for p in pts])
        colours = ["tab:red" if p.on_front else ("tab:blue" if p.feasible else "0.7") for p in pts]
        ax.scatter(xy[:, 0], xy[:, 1], c=colours, s=18, zorder=2)
        on = [k for k, p in enumerate(pts) if p.on_front]
        if on:
            order = sorted(on, key=lambda k: xy[k, 0])
            ax.plot(xy[order, 0], xy[order, 1], color="tab:red", lw=1, zorder=1)
        for k in range(len(pts)):
            ax.annotate(str(k), xy[k], fontsize=6, xytext=(2, 2), textcoords="offset points", color="0.3")
        if current is not None:
            ax.scatter([xy[current, 0]], [xy[current, 1]], s=140, facecolors="none", edgecolors="black",
                       linewidths=1.5, zorder=3, label=f"current w (point {current})")
        if live is not None and np.all(np.isfinite(live)):
            ax.scatter([live[i]], [live[j]], marker="D", s=40, color="tab:green", zorder=3, label="live mean")
        ax.set_xlabel(front.objective_names[i], fontsize=8)
        ax.set_ylabel(front.objective_names[j], fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
        if current is not None or live is not None:
            ax.legend(fontsize=6, loc="lower left")
        fig.tight_layout()
        buffer = io.BytesIO()
        fig.savefig(buffer, format="png", dpi=dpi)
    finally:
        plt.close(fig)
    buffer.seek(0)
    return np.asarray(Image.open(buffer).convert("RGB"))
