"""The numbers that show the trade-off in a still frame: achieved against commanded velocity, and mechanical power.

`tracking_readout` averages the last second of a robot's steps (a trot's velocity swings within a stride, so one
step's value would flicker); `readout_html` is the table the page shows at the top of the panel, beside the
preference and command sliders. `SECONDS_AXIS` makes the live plots read their x values as seconds of simulated
time (uPlot reads x as Unix time by default and would print "1/1/70 12:01am").
"""

from __future__ import annotations

import html
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

SECONDS_AXIS = {"x": {"time": False}}  # uPlot `scales`: x is a plain number (seconds), not a date
READOUT_SECONDS = 1.0
VELOCITY_ROWS = (("forward vx", "m/s"), ("lateral vy", "m/s"), ("yaw rate", "rad/s"))


@dataclass(frozen=True)
class Readout:
    """One robot over the last `seconds`: base-frame (vx, vy, yaw rate) commanded and achieved, power in W."""

    robot: int  # 0-based lane
    commanded: np.ndarray  # [3]
    achieved: np.ndarray  # [3], mean over the window
    power_w: float  # mean mechanical power sum_j |tau_j qdot_j| over the window
    seconds: float  # simulated time the means cover (less than asked right after a reset)

    @property
    def tracking_error(self) -> np.ndarray:
        return self.achieved - self.commanded


def tracking_readout(history: Sequence, lane: int, control_dt: float,
                     seconds: float = READOUT_SECONDS) -> Readout | None:
    """The readout of robot `lane` from the last `seconds` of `LiveSim.history` records; None before any step."""
    steps = max(1, int(round(seconds / control_dt)))
    recent = list(history)[-steps:]
    if not recent:
        return None
    return Readout(robot=lane, commanded=np.asarray(recent[-1].command[lane], dtype=np.float64),
                   achieved=np.mean([r.velocity[lane] for r in recent], axis=0),
                   power_w=float(np.mean([r.power[lane] for r in recent])), seconds=len(recent) * control_dt)


def readout_html(readout: Readout | None) -> str:
    """A small table: per velocity row commanded / achieved / error, then power. Fixed height, so the sliders below
    it never move while it updates."""
    style = "font-size:0.85em;line-height:1.35em;height:7.4em;overflow:hidden"
    if readout is None:
        return f"<div class='cmorl-readout' style='{style}'>Tracking: waiting for the first steps…</div>"
    cells = "".join(
        f"<tr><td>{html.escape(name)} ({unit})</td><td style='text-align:right' data-key='commanded-{i}'>"
        f"{readout.commanded[i]:+.2f}</td><td style='text-align:right' data-key='achieved-{i}'>"
        f"{readout.achieved[i]:+.2f}</td><td style='text-align:right;color:#666'>{readout.tracking_error[i]:+.2f}"
        f"</td></tr>" for i, (name, unit) in enumerate(VELOCITY_ROWS))
    head = ("<tr><th style='text-align:left'>robot "
            f"{readout.robot + 1}, last {readout.seconds:.1f} s</th><th>commanded</th><th>achieved</th>"
            "<th>error</th></tr>")
    power = (f"<tr><td>mechanical power</td><td></td><td style='text-align:right' data-key='power'>"
             f"{readout.power_w:.0f} W</td><td></td></tr>")
    return (f"<div class='cmorl-readout' style='{style}'><table style='width:100%;border-spacing:4px 0'>"
            f"{head}{cells}{power}</table></div>")
