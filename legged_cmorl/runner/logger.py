"""Per-iteration metrics: RUN_DIR/metrics.jsonl (one JSON object per line) and TensorBoard events in RUN_DIR/tb.

On resume the JSONL file is cut back to the checkpoint's iteration (atomically) and TensorBoard purges later
steps, so a run that crashed between checkpoints never shows the lost iterations twice.

TensorBoard also gets the rsl_rl-style tags of `rsl_rl_tags` (Loss/, Training/, Model/, Performance/, as rsl_rl
6 names them), so a CoMOGA run reads like the ppo-lag baseline's rsl_rl log beside it (docs/training.md).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from legged_cmorl.io import atomic_write_text


def _clean(value: float) -> float | None:
    return None if not math.isfinite(value) else value


def rsl_rl_tags(metrics: dict[str, Any]) -> dict[str, float]:
    """The iteration's metrics under rsl_rl's TensorBoard tags, for those that have an rsl_rl counterpart."""
    out: dict[str, float] = {}
    for tag, key in (("Loss/value", "critic_loss"), ("Loss/distillation_kl", "distill_kl_after"),
                     ("Model/mean_policy_std", "policy_std"), ("Training/mean_episode_length", "episodes/length"),
                     ("Performance/collection_time", "time/rollout")):
        if isinstance(metrics.get(key), (int, float)):
            out[tag] = float(metrics[key])
    for key, value in metrics.items():
        if key.startswith("episodes/return_") and isinstance(value, (int, float)):
            out[f"Training/mean_return/{key[len('episodes/return_'):]}"] = float(value)
    total, rollout = metrics.get("time/iteration"), metrics.get("time/rollout")
    if isinstance(total, (int, float)) and isinstance(rollout, (int, float)) and total > 0:
        out["Performance/learning_time"] = float(total - rollout)
        if isinstance(metrics.get("perf/env_steps_per_s"), (int, float)):  # env steps / rollout time
            out["Performance/steps_per_second"] = float(metrics["perf/env_steps_per_s"]) * rollout / total
    return out


class MetricsLogger:
    def __init__(self, run_dir: Path, resume_iteration: int | None = None, tensorboard: bool = True) -> None:
        self.path = Path(run_dir) / "metrics.jsonl"
        if resume_iteration is not None and self.path.exists():
            kept = []
            for line in self.path.read_text().splitlines():
                try:
                    row = json.loads(line)
                except json.JSONDecodeError:
                    continue  # a line cut short by a crash
                if isinstance(row, dict) and row.get("iteration", math.inf) <= resume_iteration:
                    kept.append(line)
            atomic_write_text(self.path, "".join(k + "\n" for k in kept))
        elif resume_iteration is None:
            atomic_write_text(self.path, "")
        self._file = open(self.path, "a", encoding="utf-8")
        self.writer = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            purge = None if resume_iteration is None else resume_iteration + 1
            self.writer = SummaryWriter(log_dir=str(Path(run_dir) / "tb"), purge_step=purge)

    def log(self, metrics: dict[str, Any]) -> None:
        step = int(metrics["iteration"])
        row = {k: (_clean(float(v)) if isinstance(v, (int, float)) else v) for k, v in metrics.items()}
        row["iteration"] = step
        self._file.write(json.dumps(row, sort_keys=True) + "\n")
        self._file.flush()
        if self.writer is not None:
            scalars = {k: v for k, v in metrics.items() if isinstance(v, (int, float)) and k != "iteration"}
            for key, value in {**scalars, **rsl_rl_tags(metrics)}.items():
                if math.isfinite(float(value)):
                    self.writer.add_scalar(key, float(value), step)

    def close(self) -> None:
        self._file.close()
        if self.writer is not None:
            self.writer.flush()
            self.writer.close()


def read_metrics(run_dir: str | Path) -> list[dict[str, Any]]:
    path = Path(run_dir) / "metrics.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
