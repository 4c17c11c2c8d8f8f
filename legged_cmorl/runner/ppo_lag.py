"""The ppo-lag trainer: stock rsl_rl `OnPolicyRunner` + PPO on w . r - lambda . c with w in the observation.

    from legged_cmorl.runner.ppo_lag import train_ppo_lag
    summary = train_ppo_lag("quadruped", iterations=200, num_envs=512, seed=0, run_dir="runs/ppo-lag")

The runner and the PPO update are rsl_rl's, untouched; everything Lagrangian lives in the env it trains on
(`PreferenceLagrangianVecEnv`), so this is the field's default baseline and not a re-implementation of it.

Run folder (RUN_DIR), the layout of every algorithm (docs/training.md):
    config.json      this package's config (run / ppo_lag / network), "rsl_rl": the runner's train_cfg (eval rebuilds
                     the actor from it), "env": names and per-step thresholds
    checkpoints/     iter_NNNNNN.pt (N iterations done: every save_interval iterations and the last one) and
                     latest.pt, in the project's checkpoint format (`runner.ppo_lag_checkpoints`: the actor
                     converted to a UniversalActor, plus rsl_rl's own saved dict); the runner's save() points here
    tb/              the runner's log_dir: its TensorBoard events (rsl_rl's own tags)
    metrics.jsonl    one row per iteration: objectives/*, costs/*, multipliers/*, env_steps, time/iteration, ...
    multipliers.json the current multipliers with their names, learning rate and history
    train.log        rsl_rl's console output (kept off stdout so `--json` commands stay parseable)
    summary.json     iterations, env steps, wall time, final multipliers, the last checkpoint
"""

from __future__ import annotations

import contextlib
import copy
import json
import shutil
import sys
import time
from pathlib import Path
from typing import Any, TextIO

from legged_cmorl.io import atomic_write_text
from legged_cmorl.runner.config import ConfigError, PpoLagConfig, training_thresholds, validate_ppo_lag

FORMAT = "legged-cmorl-baseline/1"
RUN_MARKERS = ("config.json", "metrics.jsonl", "checkpoints", "tb", "multipliers.json", "summary.json", "train.log")
LEGACY_LOG_DIR = "rsl_rl"  # runs written before the common layout: rsl_rl/model_<it>.pt and rsl_rl's events


def _prepare_run_dir(run_dir: Path, force: bool) -> None:
    if run_dir.exists() and not run_dir.is_dir():
        raise ConfigError(f"run_dir: expected a folder for the run, found a file at {run_dir}")
    found = [name for name in RUN_MARKERS + (LEGACY_LOG_DIR,) if (run_dir / name).exists()]
    if found and not force:
        raise ConfigError(f"run_dir: {run_dir} already holds a run ({', '.join(found)}); pass force=True "
                                  f"(--force) to replace it")
    run_dir.mkdir(parents=True, exist_ok=True)
    for name in found:
        path = run_dir / name
        shutil.rmtree(path) if path.is_dir() else path.unlink()


class _IterationLog:
    """Writes each iteration's row to metrics.jsonl (appended, flushed) and multipliers.json (atomic)."""

    def __init__(self, run_dir: Path, names: list[str], lr: float, total: int, console: TextIO | None) -> None:
        self.run_dir, self.names, self.lr, self.total, self.console = run_dir, names, lr, total, console
        self.history: list[list[float]] = []
        atomic_write_text(run_dir / "metrics.jsonl", "")
        self._file = open(run_dir / "metrics.jsonl", "a", encoding="utf-8")
        self.last: dict[str, Any] = {}

    def __call__(self, stats: dict[str, Any]) -> None:
        self._file.write(json.dumps(stats, sort_keys=True) + "\n")
        self._file.flush()
        values = [stats[f"multipliers/{n}"] for n in self.names]
        self.history.append(values)
        atomic_write_text(self.run_dir / "multipliers.json", json.dumps(
            {"names": self.names, "values": values, "lr": self.lr, "iteration": stats["iteration"],
             "history": self.history}, indent=1) + "\n")
        self.last = stats
        if self.console is not None:
            objectives = " ".join(f"{k.split('/', 1)[1][:10]}={v:.3f}" for k, v in stats.items()
                                  if k.startswith("objectives/"))
            lam = " ".join(f"{v:.3f}" for v in values)
            print(f"ppo-lag {stats['iteration']}/{self.total} {objectives} lambda=[{lam}] "
                  f"{stats['time/iteration']:.1f}s", file=self.console, flush=True)

    def close(self) -> None:
        self._file.close()


def latest_checkpoint(run_dir: str | Path) -> Path | None:
    """RUN_DIR/checkpoints/latest.pt, else (a run of the old layout) the highest-numbered rsl_rl/model_<it>.pt, or
    None."""
    latest = Path(run_dir) / "checkpoints" / "latest.pt"
    if latest.is_file():
        return latest
    found = []
    for path in (Path(run_dir) / LEGACY_LOG_DIR).glob("model_*.pt"):
        try:
            found.append((int(path.stem.split("_", 1)[1]), path))
        except ValueError:
            continue
    return max(found)[1] if found else None


def run(config: PpoLagConfig, run_dir: str | Path, force: bool = False,
        console: TextIO | None = sys.stderr) -> dict[str, Any]:
    """Train the baseline into `run_dir`; returns the summary (also written to RUN_DIR/summary.json).

    `console`: where to print one progress line per iteration (None: silent). rsl_rl's own console output always
    goes to RUN_DIR/train.log.
    """
    import torch
    from rsl_rl.runners import OnPolicyRunner

    from legged_cmorl.algo.multipliers import LagrangeMultipliers
    from legged_cmorl.algo.ppo_lag_env import PreferenceLagrangianVecEnv
    from legged_cmorl.envs import make
    from legged_cmorl.envs.mirror import required_mirror
    from legged_cmorl.runner.ppo_lag_checkpoints import save_ppo_lag_checkpoint

    validate_ppo_lag(config)
    run_cfg, p = config.run, config.ppo_lag
    run_dir = Path(run_dir)
    env = make(run_cfg.task, num_envs=run_cfg.num_envs, seed=run_cfg.seed, **run_cfg.env_overrides)
    if p.mirror_augmentation:
        required_mirror(env, "ppo_lag.mirror_augmentation")  # refused before anything is written
    _prepare_run_dir(run_dir, force)  # only after the env accepted the task and its overrides
    train_cfg = config.train_cfg()
    document = {"format": FORMAT, **config.to_dict(), "rsl_rl": copy.deepcopy(train_cfg),
                "env": {"task": env.task, "overrides": env.overrides, "obs_dim": env.obs_dim,
                        "objective_names": list(env.objective_names), "constraint_names": list(env.constraint_names),
                        "thresholds": [float(x) for x in env.constraint_thresholds]}}
    atomic_write_text(run_dir / "config.json", json.dumps(document, indent=2) + "\n")

    torch.set_num_threads(run_cfg.torch_threads)
    torch.manual_seed(run_cfg.seed)
    names = list(env.constraint_names)
    log = _IterationLog(run_dir, names, p.multiplier_lr, run_cfg.iterations, console)
    multipliers = LagrangeMultipliers(training_thresholds(env.constraint_thresholds, p.cost_margin),
                                      lr=p.multiplier_lr, initial=p.multiplier_init)
    vec = PreferenceLagrangianVecEnv(env, multipliers, steps_per_iteration=run_cfg.steps_per_env, seed=run_cfg.seed,
                                     dirichlet_alpha=p.dirichlet_alpha, gamma=p.gamma, fall_cost=p.fall_cost,
                                     on_iteration=log)
    start = time.perf_counter()
    interrupted = False
    with open(run_dir / "train.log", "w", encoding="utf-8") as out, contextlib.redirect_stdout(out):
        runner = OnPolicyRunner(vec, copy.deepcopy(train_cfg), log_dir=str(run_dir / "tb"), device="cpu")

        def save(path: str, infos: dict | None = None) -> None:
            """OnPolicyRunner.save's dict, as checkpoints/iter_N.pt + latest.pt instead of log_dir/model_N.pt."""
            state = runner.alg.save()
            state["iter"], state["infos"] = runner.current_learning_iteration, infos
            save_ppo_lag_checkpoint(run_dir / "checkpoints", env, config.network, p.gamma, run_dir.name, state)

        runner.save = save  # the runner calls self.save(...) every save_interval iterations and after the last
        try:
            runner.learn(num_learning_iterations=run_cfg.iterations)
        except KeyboardInterrupt:
            interrupted = True
            if runner.current_learning_iteration is not None:
                runner.save("")
            runner.logger.stop_logging_writer()
        finally:
            log.close()
            writer = runner.logger.writer
            if writer is not None and hasattr(writer, "close"):
                writer.close()
    wall = time.perf_counter() - start
    checkpoint = latest_checkpoint(run_dir)
    summary = {
        "algo": "ppo-lag", "task": env.task, "iterations": vec.iteration,
        "env_steps": vec.iteration * run_cfg.num_envs * run_cfg.steps_per_env, "wall_time_s": wall,
        "multipliers": dict(zip(names, multipliers.values.tolist())), "interrupted": interrupted,
        "checkpoint": str(checkpoint.relative_to(run_dir)) if checkpoint else None, "run_dir": str(run_dir),
    }
    atomic_write_text(run_dir / "summary.json", json.dumps(summary, indent=2) + "\n")
    if interrupted:
        raise KeyboardInterrupt
    return summary


def ppo_lag_config(task: str | None = None, iterations: int | None = None, num_envs: int | None = None,
                   seed: int | None = None, overrides: list[str] | None = None) -> PpoLagConfig:
    """The config `legged-cmorl train --algo ppo-lag` trains: the defaults, then the task's own
    (`runner.task_defaults`: the biped's iterations and cost margin), then these knobs (None: not given) and the
    `--set KEY=VALUE` strings (e.g. "ppo_lag.multiplier_lr=0.1", "run.env_overrides.randomize=false")."""
    from legged_cmorl.runner.config import make_config

    flags = [f"run.{key}={value}" for key, value in (("algo", "ppo-lag"), ("task", task), ("iterations", iterations),
                                                      ("num_envs", num_envs), ("seed", seed)) if value is not None]
    config = make_config(flags + list(overrides or []))
    assert isinstance(config, PpoLagConfig)
    return config


def train_ppo_lag(task: str | None = None, iterations: int | None = None, num_envs: int | None = None,
                  seed: int | None = None, run_dir: str | Path | None = None, overrides: list[str] | None = None,
                  force: bool = False, console: TextIO | None = sys.stderr) -> dict[str, Any]:
    """`run` with the train command's knobs (`ppo_lag_config`; None: the task's default)."""
    config = ppo_lag_config(task, iterations, num_envs, seed, overrides)
    if run_dir is None:
        run_dir = Path("runs") / f"{config.run.task}-ppo-lag-{time.strftime('%Y%m%d-%H%M%S')}"
    return run(config, run_dir, force=force, console=console)


def main_from_train_args(args: Any) -> int:
    """`legged-cmorl train --algo ppo-lag ...`: the runner CLI's parsed arguments (task, iterations, num_envs, seed,
    run_dir, resume, force, overrides, no_progress). Returns the exit status."""
    from legged_cmorl.runner.next_steps import next_commands_text

    if getattr(args, "resume", None) is not None:
        print("error: --resume: the ppo-lag baseline cannot continue a run (rsl_rl's runner restarts its episodes "
              "and logger); start a new one", file=sys.stderr)
        return 2
    try:
        summary = train_ppo_lag(
            task=args.task, iterations=args.iterations, num_envs=args.num_envs, seed=args.seed, run_dir=args.run_dir,
            overrides=list(args.overrides or []), force=bool(args.force),
            console=None if getattr(args, "no_progress", False) else sys.stderr,
        )
    except ValueError as exc:  # ConfigError and the env's unknown task / override errors
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted; the last checkpoint is the run folder's checkpoints/latest.pt", file=sys.stderr)
        return 130
    run_dir = Path(summary["run_dir"])
    where = run_dir / summary["checkpoint"] if summary["checkpoint"] else "none"
    print(f"done: {summary['iterations']} iterations, {summary['env_steps']} env steps in "
          f"{summary['wall_time_s']:.1f} s; checkpoint {where}", file=sys.stderr)
    print(next_commands_text(run_dir), file=sys.stderr)
    return 0
