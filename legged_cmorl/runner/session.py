"""A training session in a run folder: new run or exact resume, the loop, checkpoints, clean Ctrl-C.

Everything that can be refused (bad config, occupied folder, unreadable or mismatched checkpoint, unknown task) is
checked *before* anything is written, so a refused command leaves the folder as it was.

Data-parallel (a `reducer` of torchrun's ranks, `runner.distributed`): every rank builds its session and trains;
only rank 0 checks and writes the folder (config, metrics, TensorBoard, checkpoints), and a checkpoint holds every
rank's envs (trainer_state["ranks"]), after the ranks' parameters were compared.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from legged_cmorl.algo.reduce import Reducer
from legged_cmorl.checkpoint import load_checkpoint, save_checkpoint
from legged_cmorl.io import atomic_write_text, present_entries, remove_entries, remove_stale_temporaries
from legged_cmorl.runner.config import TrainConfig, load_config_file
from legged_cmorl.runner.logger import MetricsLogger
from legged_cmorl.runner.stop_flag import StopFlag
from legged_cmorl.runner.trainer import Trainer, check_resumable

EnvFactory = Callable[[TrainConfig, int], Any]
RUN_MARKERS = ("config.json", "metrics.jsonl", "checkpoints", "tb")
# per-step env flags (the env's info) whose share of the steps a run reports when it ends
STEP_FAULTS = {"env/physics_reset": "the physics blew up and was reset",
               "env/invalid_action": "the policy gave NaN/inf actions"}


class RunDirError(ValueError):
    """A run folder that cannot be used as asked (already holds a run, or holds none to resume)."""


def make_task_env(config: TrainConfig, seed: int, env_index_offset: int | None = None) -> Any:
    """The legged env of the config (legged_cmorl.envs.make); `env_index_offset`: per-env random streams from that
    global index on (data-parallel ranks), None: one stream for the batch."""
    from legged_cmorl.envs import make

    return make(config.run.task, num_envs=config.run.num_envs, seed=seed, env_index_offset=env_index_offset,
                **config.run.env_overrides)


def default_run_dir(config: TrainConfig) -> Path:
    return Path("runs") / f"{config.run.task}-{config.run.algo}-{time.strftime('%Y%m%d-%H%M%S')}"


def holds_run(run_dir: Path) -> list[str]:
    return present_entries(run_dir, RUN_MARKERS)


def remove_run_temporaries(run_dir: Path) -> list[Path]:
    """The half-written files (config.json, checkpoints) that killed trainers left in the run folder, removed."""
    return remove_stale_temporaries(run_dir) + remove_stale_temporaries(run_dir / "checkpoints")


class Session:
    """Prepare with `Session.new(...)` or `Session.resume(...)`, then `run()`."""

    def __init__(self, config: TrainConfig, run_dir: Path, trainer: Trainer, resumed_from: int | None,
                 exact_resume: bool, removed_temporaries: list[Path] | None = None) -> None:
        self.config, self.run_dir, self.trainer = config, run_dir, trainer
        self.reducer = trainer.reducer
        self.main = self.reducer.rank == 0  # the one rank that writes the run folder
        self.check_every_iteration = False  # data-parallel: compare the ranks' parameters after every iteration
        self.resumed_from, self.exact_resume = resumed_from, exact_resume
        self.removed_temporaries = list(removed_temporaries or [])
        self.interrupted = False
        self.fault_sums = {key: 0.0 for key in STEP_FAULTS}  # sum over this session's iterations of each share
        self.iterations_run = 0

    # ---------------------------------------------------------------- construction
    @classmethod
    def new(cls, config: TrainConfig, run_dir: Path | None = None, force: bool = False,
            env_factory: EnvFactory = make_task_env, aggregate_fn: Any = None,
            reducer: Reducer | None = None, device: str = "cpu") -> Session:
        reducer = reducer or Reducer()
        run_dir = Path(run_dir) if run_dir is not None else default_run_dir(config)
        found: list[str] = []
        if reducer.rank == 0:
            if run_dir.exists() and not run_dir.is_dir():
                raise RunDirError(f"{run_dir}: expected a folder for the run, found a file")
            found = holds_run(run_dir)  # nothing in a folder that does not exist yet
            if found and not force:
                raise RunDirError(f"{run_dir}: already holds a run ({', '.join(found)}); use --resume {run_dir} to "
                                  f"continue it or --force to replace it")
        env = env_factory(config, config.run.seed)
        trainer = Trainer(config, env, aggregate_fn, reducer, device)
        if reducer.rank != 0:
            return cls(config, run_dir, trainer, None, True)
        # nothing was written up to here
        run_dir.mkdir(parents=True, exist_ok=True)
        remove_entries(run_dir, found)
        removed = remove_run_temporaries(run_dir)
        atomic_write_text(run_dir / "config.json", json.dumps(config.to_dict(), indent=2) + "\n")
        return cls(config, run_dir, trainer, None, True, removed)

    @classmethod
    def resume(cls, run_dir: Path, iterations: int | None = None, env_factory: EnvFactory = make_task_env,
               aggregate_fn: Any = None, reducer: Reducer | None = None, device: str = "cpu") -> Session:
        run_dir = Path(run_dir)
        if not (run_dir / "config.json").is_file():
            raise RunDirError(f"{run_dir}: not a run folder to resume (expected {run_dir / 'config.json'})")
        config = load_config_file(run_dir / "config.json")
        if not isinstance(config, TrainConfig):
            raise RunDirError(f"{run_dir}: a {config.run.algo} run, which rsl_rl's runner continues "
                              f"(legged_cmorl.runner.ppo_lag.resume; `legged-cmorl train --resume` picks it)")
        payload = load_checkpoint(run_dir)
        if iterations is not None:
            config.run.iterations = int(iterations)
        state = payload.get("trainer_state")
        has_env_state = isinstance(state, dict) and state.get("env_state") is not None
        # Without the env's own state the env restarts from fresh episodes, seeded apart from the original ones.
        seed = config.run.seed if has_env_state else config.run.seed + 7919 * int(payload["iteration"])
        env = env_factory(config, seed)
        trainer = Trainer(config, env, aggregate_fn, reducer, device)
        check_resumable(payload, trainer)
        exact = trainer.load_state_dict(payload["trainer_state"], payload["actor"])
        if trainer.reducer.rank != 0:
            return cls(config, run_dir, trainer, int(payload["iteration"]), exact)
        removed = remove_run_temporaries(run_dir)  # everything was checked: the folder is ours to tidy
        if iterations is not None:
            atomic_write_text(run_dir / "config.json", json.dumps(config.to_dict(), indent=2) + "\n")
        return cls(config, run_dir, trainer, int(payload["iteration"]), exact, removed)

    # ---------------------------------------------------------------- the loop
    def save(self) -> Path:
        """Write a checkpoint (data-parallel: a collective, after the ranks' parameters were compared; rank 0
        writes every rank's envs)."""
        trainer = self.trainer
        folder = self.run_dir / "checkpoints"
        path = folder / f"iter_{trainer.iteration:06d}.pt"
        ranks = None
        if self.reducer.distributed:
            from legged_cmorl.runner.distributed import check_in_sync, gather_rank_states

            check_in_sync(self.reducer, trainer)
            ranks = gather_rank_states(self.reducer, trainer)
        if not self.main:
            return path
        payload = trainer.checkpoint_payload(self.run_dir.name)
        if ranks is not None:
            payload["trainer_state"]["ranks"] = ranks
        save_checkpoint(path, payload)
        save_checkpoint(folder / "latest.pt", payload)
        return path

    def run(self, progress: bool = True, on_iteration: Callable[[dict[str, float]], None] | None = None) -> int:
        """Train up to config.run.iterations; returns the iteration reached."""
        import torch

        trainer, run = self.trainer, self.config.run
        torch.set_num_threads(run.torch_threads)
        logger = MetricsLogger(self.run_dir, self.resumed_from) if self.main else None
        bar = None
        if progress and self.main:
            from tqdm import tqdm

            bar = tqdm(total=run.iterations, initial=trainer.iteration, desc=run.task, unit="it", mininterval=1.0,
                       dynamic_ncols=True, file=sys.stderr)
        last_saved = trainer.iteration if self.resumed_from is not None else -1
        finished = False  # an exception mid-iteration leaves the trainer half-updated: never checkpoint that
        try:
            with StopFlag() as flag:
                while trainer.iteration < run.iterations:
                    metrics = trainer.train_iteration()
                    if self.check_every_iteration:
                        from legged_cmorl.runner.distributed import check_in_sync

                        check_in_sync(self.reducer, trainer)
                    if logger is not None:
                        logger.log(metrics)
                    self._count_faults(metrics)
                    if trainer.iteration % run.save_interval == 0:
                        self.save()
                        last_saved = trainer.iteration
                    if bar is not None:
                        bar.update(1)
                        bar.set_postfix(_summary(metrics, trainer), refresh=False)
                    if on_iteration is not None:
                        on_iteration(metrics)
                    if self._stop_requested(flag.stop):
                        self.interrupted = True
                        break
            finished = True
        finally:
            if finished and trainer.iteration != last_saved:
                self.save()
            if bar is not None:
                bar.close()
            if logger is not None:
                logger.close()
        return trainer.iteration

    def _stop_requested(self, local: bool) -> bool:
        """Ctrl-C / SIGTERM seen here, or (data-parallel) on any rank: all ranks stop after the same iteration."""
        if not self.reducer.distributed:
            return local
        from legged_cmorl.runner.distributed import any_rank

        return any_rank(self.reducer, local)

    def _count_faults(self, metrics: dict[str, float]) -> None:
        self.iterations_run += 1
        for key in STEP_FAULTS:
            self.fault_sums[key] += float(metrics.get(key, 0.0))

    def fault_shares(self) -> dict[str, float]:
        """Share of the env steps of this session's iterations that each `STEP_FAULTS` flag marked."""
        return {key: total / max(1, self.iterations_run) for key, total in self.fault_sums.items()}


def _summary(metrics: dict[str, float], trainer: Trainer) -> dict[str, str]:
    out: dict[str, str] = {}
    for name in list(trainer.env.objective_names)[:3]:
        out[name[:10]] = f"{metrics.get(f'objectives/{name}', float('nan')):.3g}"
    ratios = [metrics.get(f"costs/{n}", 0.0) / max(float(d), 1e-9)
              for n, d in zip(trainer.env.constraint_names, trainer.env.constraint_thresholds)]
    if ratios:
        out["cost/d max"] = f"{max(ratios):.2f}"
    if "episodes/length" in metrics:
        out["ep_len"] = f"{metrics['episodes/length']:.0f}"
    out["kl"] = f"{metrics.get('kl_old_new', float('nan')):.4f}"
    out["fps"] = f"{metrics.get('perf/env_steps_per_s', 0):.0f}"
    return out
