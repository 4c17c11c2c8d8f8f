"""What to run after training: the lines `legged-cmorl train` ends with, for every algorithm's run folder."""

from __future__ import annotations

import shlex
from pathlib import Path


def next_commands(run_dir: str | Path) -> list[tuple[str, str]]:
    """(command, what it gives) for a finished run in `run_dir`: eval, explore, export, tensorboard."""
    run = Path(run_dir)
    q = shlex.quote
    return [
        (f"legged-cmorl eval {q(str(run))}", f"CP front, hypervolume and plots in {run / 'eval'}"),
        (f"legged-cmorl explore {q(str(run))}", "drag the preference in a browser and watch the robot"),
        (f"legged-cmorl export {q(str(run))} --out {q(str(run / 'export'))}", "policy.onnx, policy.pt, policy.json"),
        (f"tensorboard --logdir {q(str(run / 'tb'))}", "the training curves"),
    ]


def next_commands_text(run_dir: str | Path) -> str:
    """The block printed after "done: ...": one command a line, each with what it gives."""
    rows = next_commands(run_dir)
    width = max(len(command) for command, _ in rows)
    return "next:\n" + "\n".join(f"  {command:<{width}}  # {what}" for command, what in rows)
