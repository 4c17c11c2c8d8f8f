"""What to run after training: the lines `legged-cmorl train` ends with, for every algorithm's run folder."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

from legged_cmorl.envs.config import sets_own_clock
from legged_cmorl.envs.mo_gymnasium import is_mo_gymnasium_task


def _run_settings(run: Path) -> dict:
    try:
        settings = json.loads((run / "config.json").read_text())["run"]
    except (OSError, ValueError, KeyError, TypeError):
        return {}
    return settings if isinstance(settings, dict) else {}


def next_commands(run_dir: str | Path) -> list[tuple[str, str]]:
    """(command, what it gives) for a finished run in `run_dir`: eval, explore (legged tasks: it shows the robot),
    export (unless the export would refuse the policy), tensorboard."""
    run = Path(run_dir)
    q = shlex.quote
    settings = _run_settings(run)
    task = settings.get("task")
    rows = [(f"legged-cmorl eval {q(str(run))}", f"CP front, hypervolume and plots in {run / 'eval'}")]
    if not is_mo_gymnasium_task(task if isinstance(task, str) else ""):
        rows.append((f"legged-cmorl explore {q(str(run))}", "drag the preference in a browser and watch the robot"))
    if not sets_own_clock(settings.get("env_overrides")):  # the export refuses such a policy
        rows.append((f"legged-cmorl export {q(str(run))} --out {q(str(run / 'export'))}",
                     "policy.onnx, policy.pt, policy.json"))
    rows.append((f"tensorboard --logdir {q(str(run / 'tb'))}", "the training curves"))
    return rows


def next_commands_text(run_dir: str | Path) -> str:
    """The block printed after "done: ...": one command a line, each with what it gives."""
    rows = next_commands(run_dir)
    width = max(len(command) for command, _ in rows)
    return "next:\n" + "\n".join(f"  {command:<{width}}  # {what}" for command, what in rows)
