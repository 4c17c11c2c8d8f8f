"""Ship a trained run inside the package: `python -m legged_cmorl.shipping RUN_DIR`.

A shipped policy is a small run folder under `legged_cmorl/policies/<task>/` that every command finds when it is
given no RUN_DIR (`legged_cmorl.policy.shipped_policy_dir`):

    config.json                 the run's exact training config (as written by `legged-cmorl train`)
    checkpoints/latest.pt       the policy only: the checkpoint without `trainer_state` (critics, optimisers,
                                RNG streams and the 512-env physics state are what make a training checkpoint ~3 MB)
    eval/front.json, front.png, constraints.png, tracking.json, tracking.png
                                the run's full evaluation (`legged-cmorl eval RUN_DIR`)
    eval/tracking_randomized.json, tracking_randomized.png
                                where the run has them (`legged-cmorl eval RUN_DIR --randomize`): the tracking
                                evaluation again with domain randomisation and pushes
    check.json                  a short evaluation (CHECK_SETTINGS) and what it measured; tests/test_shipped_policies
                                re-runs it and requires the same constraint satisfaction
    REPRODUCE.md                the commands that produced all of the above

The folder is assembled in a temporary sibling and swapped in whole, so a failed ship leaves the old one intact.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any

from legged_cmorl.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from legged_cmorl.io import atomic_write_text, default_mode
from legged_cmorl.policy import SHIPPED_POLICIES_DIR
from legged_cmorl.runner.config import changed_settings

# The short evaluation a shipped policy is checked with: a 5-point grid, 3 fixed walking commands and the stand
# command at the task's share (stand_share None), 6 s each.
CHECK_SETTINGS: dict[str, Any] = {"grid": 5, "episodes": 3, "horizon_s": 6.0, "seed": 0, "stand_share": None}
EVAL_FILES = ("front.json", "front.png", "constraints.png", "tracking.json", "tracking.png")
# Shipped too where the run's eval folder has either (both are then required): `legged-cmorl eval RUN_DIR
# --randomize` writes them.
RANDOMIZED_EVAL_FILES = ("tracking_randomized.json", "tracking_randomized.png")


def short_check(run_dir: str | os.PathLike) -> dict[str, Any]:
    """Run CHECK_SETTINGS on a run folder; per grid point: preference, costs, objectives, which constraints hold."""
    from legged_cmorl.evaluate.evaluation import evaluate
    from legged_cmorl.evaluate.rollout import RolloutConfig
    from legged_cmorl.evaluate.subjects import subject_from_run

    s = CHECK_SETTINGS
    subject = subject_from_run(run_dir)
    report = evaluate(subject, grid=s["grid"], config=RolloutConfig(episodes=s["episodes"], horizon_s=s["horizon_s"],
                                                                    seed=s["seed"], stand_share=s["stand_share"]))
    points = [{"preference": p["preference"], "objectives": p["objectives"], "costs": p["costs"],
               "satisfied": [m >= 0 for m in p["margins"]], "fall_rate": p["fall_rate"]}
              for p in report["points"]]
    return {"settings": dict(s), "constraint_names": report["constraint_names"],
            "thresholds": report["thresholds"], "points": points}


def train_command(task: str, config: dict[str, Any], payload: dict[str, Any] | None = None) -> str:
    """The `legged-cmorl train` line that trains this run again: train's own flags plus a `--set` for every setting
    that differs from today's defaults (so it goes stale when a default moves; the shipped-policy tests check it)."""
    run, payload = config.get("run", {}), payload or {}
    sets = "".join(f" --set '{item}'" for item in changed_settings(config))
    return (f"legged-cmorl train --task {task} --algo {run.get('algo', payload.get('algo'))} "
            f"--iterations {run.get('iterations', payload.get('iteration'))} --num-envs {run.get('num_envs')} "
            f"--seed {run.get('seed')}{sets} --run-dir runs/ship-{task}")


def _eval_files(eval_dir: Path, run_dir: Path) -> tuple[str, ...]:
    """The evaluation files to ship from `eval_dir`: EVAL_FILES, and RANDOMIZED_EVAL_FILES where it has one of them;
    CheckpointError naming what is missing."""
    names = EVAL_FILES
    if any((eval_dir / name).exists() for name in RANDOMIZED_EVAL_FILES):
        names += RANDOMIZED_EVAL_FILES
    missing = [name for name in names if not (eval_dir / name).is_file()]
    if missing:
        flag = " --randomize" if set(missing) & set(RANDOMIZED_EVAL_FILES) else ""
        raise CheckpointError(f"{eval_dir}: missing {missing}; run `legged-cmorl eval {run_dir}{flag}` first")
    return names


def _reproduce_text(task: str, config: dict[str, Any], payload: dict[str, Any], status: str = "",
                    randomized: bool = False) -> str:
    defaults_note = ("every other setting at its default; config.json holds the complete record and "
                     "`legged-cmorl train --set` can restate any of it")
    return (
        f"# Shipped policy: {task}\n\n"
        f"Run `{payload['run_id']}`, algorithm `{payload['algo']}`, iteration {payload['iteration']}.\n\n"
        "Reproduce (from the repository root, after `make install`):\n\n"
        "```\n"
        f"{train_command(task, config, payload)}\n"
        f"legged-cmorl eval runs/ship-{task}{' --randomize' if randomized else ''}\n"
        f"python -m legged_cmorl.shipping runs/ship-{task}\n"
        "```\n\n"
        f"({defaults_note}.) Training is deterministic for a given machine and library versions; "
        "check.json records the short evaluation the test suite repeats.\n"
        + (f"\n## Status\n\n{status.strip()}\n" if status.strip() else "")
    )


def _name_the_shipped_folder(path: Path, folder: Path) -> None:
    """An evaluation document's `subject` names the shipped folder instead of the training machine's run folder."""
    doc = json.loads(path.read_text())
    subject = doc.get("subject")
    if isinstance(subject, dict):
        where = _repository_relative(folder)
        subject.update(source=f"{where}/checkpoints/latest.pt", run_dir=where)
        atomic_write_text(path, json.dumps(doc, indent=2) + "\n")


def _repository_relative(folder: Path) -> str:
    """`folder` relative to the package's parent (legged_cmorl/policies/<task>), else as given."""
    root = Path(SHIPPED_POLICIES_DIR).resolve().parents[1]
    try:
        return folder.resolve().relative_to(root).as_posix()
    except ValueError:
        return folder.as_posix()


def ship(run_dir: str | os.PathLike, dest_root: str | os.PathLike = SHIPPED_POLICIES_DIR, status: str = "") -> Path:
    """Copy the policy of `run_dir` (with its evaluation) into `dest_root/<task>/`; returns that folder.

    `status` (what the policy does and does not do yet) goes into REPRODUCE.md for whoever picks it up."""
    run_dir = Path(run_dir)
    payload = load_checkpoint(run_dir)
    task = payload["task"]
    config_path = run_dir / "config.json"
    if not config_path.is_file():
        raise CheckpointError(f"{run_dir}: expected the run's config.json beside checkpoints/")
    eval_dir = run_dir / "eval"
    eval_files = _eval_files(eval_dir, run_dir)
    config = json.loads(config_path.read_text())

    dest_root = Path(dest_root)
    dest_root.mkdir(parents=True, exist_ok=True)
    final = dest_root / task
    staging = Path(tempfile.mkdtemp(prefix=f".{task}.", dir=dest_root))
    os.chmod(staging, default_mode(folder=True))  # mkdtemp's 0700 would become the shipped folder's mode
    try:
        policy_only = {k: v for k, v in payload.items() if k not in ("trainer_state", "_path")}
        save_checkpoint(staging / "checkpoints" / "latest.pt", policy_only)
        shutil.copy2(config_path, staging / "config.json")
        (staging / "eval").mkdir()
        for name in eval_files:
            shutil.copy2(eval_dir / name, staging / "eval" / name)
            if name.endswith(".json"):
                _name_the_shipped_folder(staging / "eval" / name, final)
        atomic_write_text(staging / "check.json", json.dumps(short_check(staging), indent=2) + "\n")
        randomized = RANDOMIZED_EVAL_FILES[0] in eval_files
        atomic_write_text(staging / "REPRODUCE.md", _reproduce_text(task, config, payload, status, randomized))
        old = None
        if final.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{task}.old.", dir=dest_root))
            os.replace(final, old / task)
        os.replace(staging, final)
        if old is not None:
            shutil.rmtree(old)
    finally:
        if staging.exists():
            shutil.rmtree(staging)
    return final


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m legged_cmorl.shipping", description=__doc__.split("\n")[0])
    parser.add_argument("run_dir", help="an evaluated run folder (legged-cmorl eval RUN_DIR first)")
    parser.add_argument("--dest", default=str(SHIPPED_POLICIES_DIR), help="policies folder (default: the package's)")
    parser.add_argument("--status", default="", help="what the policy does and does not do yet (for REPRODUCE.md)")
    args = parser.parse_args(argv)
    try:
        folder = ship(args.run_dir, args.dest, args.status)
    except (CheckpointError, ValueError) as exc:
        print(f"shipping: error: {exc}", file=sys.stderr)
        return 2
    print(f"shipped {folder}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
