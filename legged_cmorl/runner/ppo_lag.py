"""The ppo-lag trainer: stock rsl_rl `OnPolicyRunner` + PPO on w . r - lambda . c with w in the observation.

    from legged_cmorl.runner.ppo_lag import resume, train_ppo_lag
    summary = train_ppo_lag("quadruped", iterations=200, num_envs=512, seed=0, run_dir="runs/ppo-lag")
    summary = resume("runs/ppo-lag", iterations=400)   # continue exactly (`legged-cmorl train --resume`)

The runner and the PPO update are rsl_rl's, untouched; everything Lagrangian lives in the env it trains on
(`PreferenceLagrangianVecEnv`), so this is the field's default baseline and not a re-implementation of it.

Run folder (RUN_DIR), the layout of every algorithm (docs/training.md):
    config.json      this package's config (run / ppo_lag / network), "rsl_rl": the runner's train_cfg (eval rebuilds
                     the actor from it), "env": names and per-step thresholds
    checkpoints/     iter_NNNNNN.pt (N iterations done: every save_interval iterations and the last one) and
                     latest.pt, in the project's checkpoint format (`runner.ppo_lag_checkpoints`: the actor
                     converted to a UniversalActor, rsl_rl's own saved dict, and what resuming needs); the
                     runner's save() points here
    tb/              the runner's log_dir: its TensorBoard events (rsl_rl's own tags)
    metrics.jsonl    one row per iteration: objectives/*, costs/*, multipliers/*, env_steps, time/iteration, ...
    multipliers.json the current multipliers with their names, learning rate and history
    train.log        rsl_rl's console output (kept off stdout so `--json` commands stay parseable)
    summary.json     iterations, env steps, wall time, final multipliers, the last checkpoint
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import sys
import time
from pathlib import Path
from typing import Any, TextIO

from legged_cmorl.io import atomic_write_text, present_entries, remove_entries
from legged_cmorl.runner.config import (
    ConfigError,
    PpoLagConfig,
    load_config_file,
    training_thresholds,
    validate_ppo_lag,
)

FORMAT = "legged-cmorl-baseline/1"
RUN_MARKERS = ("config.json", "metrics.jsonl", "checkpoints", "tb", "multipliers.json", "summary.json", "train.log")
LEGACY_LOG_DIR = "rsl_rl"  # runs written before the common layout: rsl_rl/model_<it>.pt and rsl_rl's events


def _prepare_run_dir(run_dir: Path, force: bool) -> None:
    if run_dir.exists() and not run_dir.is_dir():
        raise ConfigError(f"run_dir: expected a folder for the run, found a file at {run_dir}")
    found = present_entries(run_dir, RUN_MARKERS + (LEGACY_LOG_DIR,))  # none where run_dir does not exist
    if found and not force:
        raise ConfigError(f"run_dir: {run_dir} already holds a run ({', '.join(found)}); pass force=True "
                                  f"(--force) to replace it")
    run_dir.mkdir(parents=True, exist_ok=True)
    remove_entries(run_dir, found)


class _IterationLog:
    """Writes each iteration's row to metrics.jsonl (appended, flushed) and multipliers.json (atomic).

    `resumed`: the iterations a resumed run's checkpoint holds; the rows up to it are kept (atomically; rows of
    iterations trained after that checkpoint, lost with the process, are dropped) and continue the history."""

    def __init__(self, run_dir: Path, names: list[str], lr: float, total: int, console: TextIO | None,
                 resumed: int = 0) -> None:
        self.run_dir, self.names, self.lr, self.total, self.console = run_dir, names, lr, total, console
        kept = _rows_up_to(run_dir / "metrics.jsonl", resumed) if resumed else []
        self.history: list[list[float]] = [[float(row[f"multipliers/{n}"]) for n in names] for row in kept]
        atomic_write_text(run_dir / "metrics.jsonl", "".join(json.dumps(row, sort_keys=True) + "\n" for row in kept))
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


def _rows_up_to(path: Path, iteration: int) -> list[dict[str, Any]]:
    """The rows of iterations 1..`iteration` of a run's metrics.jsonl; CheckpointError when any is missing."""
    from legged_cmorl.checkpoint import CheckpointError

    rows = []
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise CheckpointError(f"{path}: not readable ({exc}); the rows up to the checkpoint's iteration "
                              f"{iteration} are needed to continue the run") from exc
    for line in lines:
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue  # a line cut short when the process died
        if isinstance(row, dict) and isinstance(row.get("iteration"), int) and row["iteration"] <= iteration:
            rows.append(row)
    if [row["iteration"] for row in rows] != list(range(1, iteration + 1)):
        raise CheckpointError(f"{path}: expected one row for each of the iterations 1..{iteration} (the checkpoint's), "
                              f"found {len(rows)} rows up to it")
    return rows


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
    """Train the baseline into a new run folder `run_dir`; returns the summary (also written to RUN_DIR/summary.json).

    `console`: where to print one progress line per iteration (None: silent). rsl_rl's own console output always
    goes to RUN_DIR/train.log.
    """
    from legged_cmorl.envs.mirror import required_mirror

    validate_ppo_lag(config)
    run_dir = Path(run_dir)
    env = _make_env(config)
    if config.ppo_lag.mirror_augmentation:
        required_mirror(env, "ppo_lag.mirror_augmentation")  # refused before anything is written
    _prepare_run_dir(run_dir, force)  # only after the env accepted the task and its overrides
    _write_config(config, env, run_dir)
    return _train(config, _wrap(config, env), run_dir, console)


def resume(run_dir: str | Path, iterations: int | None = None, console: TextIO | None = sys.stderr,
           messages: TextIO | None = None) -> dict[str, Any]:
    """Continue the run in `run_dir` from its latest checkpoint up to `iterations` in all (default: its own total),
    exactly: the checkpoint holds rsl_rl's saved dict, the env's and the wrapper's state and torch's generator, so the
    run goes on as if it had never stopped (metrics and checkpoints bit for bit those of an uninterrupted run).
    ConfigError / CheckpointError name what does not fit; nothing is written before everything was checked.
    `messages`: where to say which iteration it resumes at (None: nowhere)."""
    import torch

    from legged_cmorl.checkpoint import CheckpointError, load_checkpoint

    run_dir = Path(run_dir)
    if not (run_dir / "config.json").is_file():
        raise ConfigError(f"{run_dir}: not a run folder to resume (expected {run_dir / 'config.json'})")
    config = load_config_file(run_dir / "config.json")
    if not isinstance(config, PpoLagConfig):
        raise ConfigError(f"{run_dir}: a {config.run.algo} run; `legged-cmorl train --resume` continues it")
    payload = load_checkpoint(run_dir)
    where = payload.get("_path", run_dir)
    state = payload.get("ppo_lag_state")
    if not isinstance(state, dict) or set(state) != {"vec", "torch_rng"}:
        raise CheckpointError(f"{where}: ppo_lag_state: expected the run's state between iterations (a checkpoint "
                              f"written before ppo-lag runs could be resumed, or a policy-only one, cannot be)")
    done = int(payload["iteration"])
    rsl_rl_state = payload.get("rsl_rl_state")
    if not isinstance(rsl_rl_state, dict) or rsl_rl_state.get("iter") != done - 1:
        raise CheckpointError(f"{where}: rsl_rl_state.iter: expected {done - 1} (the checkpoint's iteration "
                              f"{done}, 0-based)")
    if iterations is not None:
        config.run.iterations = int(iterations)
    validate_ppo_lag(config)
    if config.run.iterations <= done:
        raise ConfigError(f"--iterations {config.run.iterations}: the checkpoint holds {done} iterations already; "
                          f"expected a larger total")
    if not isinstance(state["torch_rng"], torch.Tensor) or state["torch_rng"].dtype != torch.uint8:
        raise CheckpointError(f"{where}: ppo_lag_state.torch_rng: expected torch's generator state (uint8 tensor)")
    env = _make_env(config)
    for key, value in {"algo": "ppo-lag", "task": env.task, "obs_dim": env.obs_dim, "action_dim": env.action_dim,
                       "network": config.network.to_dict()}.items():
        if payload.get(key) != value:
            raise CheckpointError(f"{where}: {key}: expected {value!r} (this run), got {payload.get(key)!r}")
    _rows_up_to(run_dir / "metrics.jsonl", done)
    vec = _wrap(config, env)
    vec.load_state_dict(state["vec"])  # every field checked here, before anything is written
    _check_rsl_rl_state(config, vec, rsl_rl_state, where)
    if messages is not None:
        print(f"resuming {run_dir} at iteration {done}", file=messages)
    _write_config(config, env, run_dir)
    return _train(config, vec, run_dir, console, (payload, done))


def _check_rsl_rl_state(config: PpoLagConfig, vec: Any, state: dict[str, Any], where: Any) -> None:
    """CheckpointError unless rsl_rl's saved dict loads into this run's runner (networks and optimiser): tried on a
    throw-away runner, before anything is written; torch's generator is left as it was."""
    import torch
    from rsl_rl.runners import OnPolicyRunner

    from legged_cmorl.checkpoint import CheckpointError

    rng = torch.get_rng_state()
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            probe = OnPolicyRunner(vec, copy.deepcopy(config.train_cfg()), log_dir=None, device="cpu")
            probe.alg.load(state, None, True)
    except (RuntimeError, KeyError, ValueError, TypeError, AttributeError) as exc:
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(f"{where}: rsl_rl_state: does not load into this run's networks ({reason})") from None
    finally:
        torch.set_rng_state(rng)


def _wrap(config: PpoLagConfig, env: Any) -> Any:
    """The Lagrangian wrapper rsl_rl's runner trains on, with its multipliers at their initial values."""
    from legged_cmorl.algo.multipliers import LagrangeMultipliers
    from legged_cmorl.algo.ppo_lag_env import PreferenceLagrangianVecEnv

    p = config.ppo_lag
    multipliers = LagrangeMultipliers(training_thresholds(env.constraint_thresholds, p.cost_margin),
                                      lr=p.multiplier_lr, initial=p.multiplier_init)
    return PreferenceLagrangianVecEnv(env, multipliers, steps_per_iteration=config.run.steps_per_env,
                                      seed=config.run.seed, dirichlet_alpha=p.dirichlet_alpha, gamma=p.gamma,
                                      fall_cost=p.fall_cost)


def _make_env(config: PpoLagConfig) -> Any:
    from legged_cmorl.envs import make

    run_cfg = config.run
    return make(run_cfg.task, num_envs=run_cfg.num_envs, seed=run_cfg.seed, **run_cfg.env_overrides)


def _write_config(config: PpoLagConfig, env: Any, run_dir: Path) -> None:
    document = {"format": FORMAT, **config.to_dict(), "rsl_rl": copy.deepcopy(config.train_cfg()),
                "env": {"task": env.task, "overrides": env.overrides, "obs_dim": env.obs_dim,
                        "objective_names": list(env.objective_names), "constraint_names": list(env.constraint_names),
                        "thresholds": [float(x) for x in env.constraint_thresholds]}}
    atomic_write_text(run_dir / "config.json", json.dumps(document, indent=2) + "\n")


def _purge_tensorboard(log_dir: Path, after: int) -> None:
    """Tell TensorBoard to drop the events of steps > `after` (rsl_rl's 0-based iterations) written before, so
    the iterations a run trained after its last checkpoint, lost with the process, do not show twice."""
    from torch.utils.tensorboard import SummaryWriter

    SummaryWriter(log_dir=str(log_dir), purge_step=after + 1).close()


class _Stopped(Exception):
    """Raised from the runner's iteration callback after Ctrl-C / SIGTERM: the checkpoint is written, stop."""


class Interrupted(KeyboardInterrupt):
    """Training stopped on Ctrl-C / SIGTERM; `run_dir`'s latest checkpoint holds `iteration` iterations."""

    def __init__(self, run_dir: Path, iteration: int) -> None:
        super().__init__(f"stopped at iteration {iteration}")
        self.run_dir, self.iteration = run_dir, iteration


def _train(config: PpoLagConfig, vec: Any, run_dir: Path, console: TextIO | None,
           resumed: tuple[dict[str, Any], int] | None = None) -> dict[str, Any]:
    """rsl_rl's runner on the Lagrangian wrapper `vec` (`_wrap`; its state loaded already when resuming), from
    scratch or from `resumed` = (checkpoint, its iteration), up to config.run.iterations; the summary."""
    import torch
    from rsl_rl.runners import OnPolicyRunner

    from legged_cmorl.runner.ppo_lag_checkpoints import save_ppo_lag_checkpoint
    from legged_cmorl.runner.stop_flag import StopFlag

    run_cfg, p, env, multipliers = config.run, config.ppo_lag, vec.env, vec.multipliers
    done = resumed[1] if resumed else 0
    torch.set_num_threads(run_cfg.torch_threads)
    torch.manual_seed(run_cfg.seed)
    names = list(env.constraint_names)
    log = _IterationLog(run_dir, names, p.multiplier_lr, run_cfg.iterations, console, resumed=done)
    vec.on_iteration = log
    start = time.perf_counter()
    interrupted = False
    saved = [done]  # the iterations of each checkpoint written (the resumed one first)
    with open(run_dir / "train.log", "a" if resumed else "w", encoding="utf-8") as out, \
            contextlib.redirect_stdout(out), StopFlag() as flag:
        runner = OnPolicyRunner(vec, copy.deepcopy(config.train_cfg()), log_dir=str(run_dir / "tb"), device="cpu")
        if resumed:
            payload = resumed[0]
            runner.alg.load(payload["rsl_rl_state"], None, True)  # models, optimiser, adaptive learning rate
            runner.current_learning_iteration = done - 1
            torch.set_rng_state(payload["ppo_lag_state"]["torch_rng"])  # after the runner's initialisation drew
            _purge_tensorboard(run_dir / "tb", done - 1)

        def save(path: str = "", infos: dict | None = None) -> None:
            """OnPolicyRunner.save's dict, as checkpoints/iter_N.pt + latest.pt instead of log_dir/model_N.pt, with
            what resuming needs beside it; called between iterations only."""
            state = runner.alg.save()
            state["iter"], state["infos"] = runner.current_learning_iteration, infos
            save_ppo_lag_checkpoint(run_dir / "checkpoints", env, config.network, p.gamma, run_dir.name, state,
                                    {"vec": vec.state_dict(), "torch_rng": torch.get_rng_state()})
            saved.append(vec.iteration)

        def stop_here(runner: Any, it: int, loss: dict, stats: dict) -> None:
            if flag.stop:  # the first Ctrl-C: this iteration is complete, save it and stop
                save()
                raise _Stopped

        runner.save = save  # the runner calls self.save(...) every save_interval iterations and after the last
        runner.iteration_callbacks.append(stop_here)
        try:
            runner.learn(num_learning_iterations=run_cfg.iterations - done)
        except _Stopped:
            interrupted = True
        except KeyboardInterrupt:  # the second Ctrl-C, mid-iteration: the last checkpoint stays
            interrupted = True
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
        "resumed_from": done if resumed else None,
    }
    atomic_write_text(run_dir / "summary.json", json.dumps(summary, indent=2) + "\n")
    if interrupted:
        raise Interrupted(run_dir, saved[-1])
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

    console = None if getattr(args, "no_progress", False) else sys.stderr
    try:
        if getattr(args, "resume", None) is not None:
            from legged_cmorl.runner.cli import check_resume_flags

            check_resume_flags(args)
            summary = resume(args.resume, iterations=args.iterations, console=console, messages=sys.stderr)
        else:
            summary = train_ppo_lag(
                task=args.task, iterations=args.iterations, num_envs=args.num_envs, seed=args.seed,
                run_dir=args.run_dir, overrides=list(args.overrides or []), force=bool(args.force), console=console)
    except ValueError as exc:  # ConfigError, CheckpointError and the env's unknown task / override errors
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except Interrupted as exc:
        print(f"stopped at iteration {exc.iteration}; checkpoint {exc.run_dir / 'checkpoints' / 'latest.pt'}; "
              f"continue with legged-cmorl train --resume {exc.run_dir}", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    run_dir = Path(summary["run_dir"])
    where = run_dir / summary["checkpoint"] if summary["checkpoint"] else "none"
    print(f"done: {summary['iterations']} iterations, {summary['env_steps']} env steps in "
          f"{summary['wall_time_s']:.1f} s; checkpoint {where}", file=sys.stderr)
    print(next_commands_text(run_dir), file=sys.stderr)
    return 0
