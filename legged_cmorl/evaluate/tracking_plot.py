"""tracking.png from a tracking document: achieved against commanded velocity per preference, and power / CoT.

Panels: forward/backward speed (vx) on the commands that move only along x, lateral speed (vy) on the lateral
commands, yaw rate on the turning-in-place commands, each against the identity line (perfect tracking); then the
mean joint power, the cost of transport and the steps per foot and second (solid; touchdowns, which count bounces
too, dotted; against the gait reference's 1 / period) on the forward commands. One colour per preference, from the
first objective's end (dark) to the last's (light).
"""

from __future__ import annotations

import os
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from legged_cmorl.evaluate.tracking import forward_rows  # noqa: E402
from legged_cmorl.io import atomic_write_with  # noqa: E402

# (title, axis index of the velocity, predicate on the command (vx, vy, yaw) selecting the rows of the panel)
_PANELS = (
    ("forward / backward", 0, lambda c: c[1] == 0 and c[2] == 0),
    ("lateral", 1, lambda c: c[0] == 0 and c[2] == 0),
    ("yaw in place", 2, lambda c: c[0] == 0 and c[1] == 0),
)
_UNITS = ("vx (m/s)", "vy (m/s)", "yaw rate (rad/s)")


def plot_tracking(doc: dict[str, Any], path: str | os.PathLike) -> None:
    commands = np.array([c["command"] for c in doc["commands"]], dtype=np.float64)
    points = doc["points"]
    colours = plt.cm.viridis(np.linspace(0.0, 0.9, max(len(points), 2)))
    fig, axes = plt.subplots(1, 6, figsize=(22.5, 3.9))
    for ax, (title, axis, selects) in zip(axes, _PANELS):
        rows = [i for i, c in enumerate(commands) if selects(c)]
        wanted = commands[rows, axis] if rows else np.zeros(0)
        lim = max(float(np.abs(wanted).max()) if rows else 0.5, 0.1) * 1.25
        ax.plot([-lim, lim], [-lim, lim], color="0.6", lw=1, ls="--", label="command")
        for point, colour in zip(points, colours):
            got = [_value(point["commands"][i]["achieved"][axis]) for i in rows]
            fell = [point["commands"][i]["fell"] > 0 for i in rows]
            ax.plot(wanted, got, "-o", color=colour, ms=4, lw=1.2, label=_label(point["preference"]))
            for x, y, f in zip(wanted, got, fell):
                if f:
                    ax.plot(x, y, "x", color="red", ms=9, mew=2)
        ax.set(title=title, xlabel=f"commanded {_UNITS[axis]}", ylabel=f"achieved {_UNITS[axis]}",
               xlim=(-lim, lim), ylim=(-lim, lim))
        ax.grid(alpha=0.3)
    forward = forward_rows(doc)
    speeds = commands[forward, 0]
    panels = ((axes[3], lambda row: row["power_w"], "mean joint power (W)"),
              (axes[4], lambda row: row["cot"], "cost of transport"),
              (axes[5], lambda row: row["gait"]["step_hz"], "steps per foot (Hz)"))
    for ax, value, label in panels:
        for point, colour in zip(points, colours):
            ax.plot(speeds, [_value(value(point["commands"][i])) for i in forward], "-o", color=colour, ms=4,
                    lw=1.2)
        ax.set(title=f"{label.split(' (')[0]}, forward", xlabel="commanded vx (m/s)", ylabel=label)
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
    for point, colour in zip(points, colours):  # every touchdown, bounces included
        axes[5].plot(speeds, [_value(point["commands"][i]["gait"]["touchdown_hz"]) for i in forward], ":",
                     color=colour, lw=1.0)
    reference = 1.0 / doc["gait_period_s"]
    axes[5].axhline(reference, color="0.6", lw=1, ls="--")
    axes[5].annotate("gait reference; dotted: touchdowns", (0.02, reference), xycoords=("axes fraction", "data"),
                     xytext=(0, 3), textcoords="offset points", fontsize=8, color="0.4")
    axes[5].set_ylim(0, max(2.0 * reference, axes[5].get_ylim()[1]))
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=8, title="preference w")
    randomized = " (domain randomisation and pushes)" if doc["config"].get("randomize") else ""
    fig.suptitle(f"achieved vs commanded velocity per preference{randomized}; red x: a robot fell", fontsize=11)
    fig.tight_layout()
    atomic_write_with(path, lambda tmp: fig.savefig(tmp, format="png", dpi=100, bbox_inches="tight"))
    plt.close(fig)


def _value(x: float | None) -> float:
    return np.nan if x is None else float(x)


def _label(w: list[float]) -> str:
    return "(" + ", ".join(f"{x:.1f}" for x in w) + ")"
