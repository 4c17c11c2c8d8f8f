"""`legged-cmorl train`: start a run in a run folder, or continue one exactly with --resume.

Under torchrun (`torchrun --nproc-per-node K -m legged_cmorl train ...`) the run is data-parallel over K ranks,
each stepping --num-envs envs (`runner.distributed`, docs/training.md "Distributed training").
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

# Idle OpenMP workers sleep instead of spinning: the physics thread pool shares the same cores (set before torch loads).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from legged_cmorl.argtypes import int_in_range, seed
from legged_cmorl.checkpoint import CheckpointError
from legged_cmorl.runner.config import ConfigError, PpoLagConfig, TrainConfig, make_config


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--task", default=None, help="task name (legged-cmorl tasks lists them); default quadruped")
    parser.add_argument("--algo", default=None, help="the algorithm, default comoga: " + algorithms_help())
    parser.add_argument("--iterations", type=int_in_range(0), default=None,
                        help="total training iterations (also on --resume); default the task's (the quadruped 700, the "
                             "biped 500: their declarations in legged_cmorl/envs/tasks.py; else 350)")
    parser.add_argument("--num-envs", type=int_in_range(1), default=None, help="parallel environments")
    parser.add_argument("--seed", type=seed, default=None, help="random seed, in [0, 2^32 - 1]")
    parser.add_argument("--run-dir", default=None, help="run folder (default runs/<task>-<algo>-<time>)")
    parser.add_argument("--resume", default=None, metavar="RUN_DIR", help="continue the run in RUN_DIR exactly")
    parser.add_argument("--force", action="store_true", help="replace a run already in --run-dir")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="config override, e.g. --set comoga.max_kl=0.02 (repeatable)")
    parser.add_argument("--cost", action="append", default=[], metavar="NAME",
                        help="a constraint of an mo-gymnasium:ENV_ID task, repeatable: velocity (Safety-Gymnasium's "
                             "velocity limit) or info (the env's info['cost']); the same as "
                             "--set 'run.env_overrides.cost=[NAME, ...]'")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--device", default="cpu",
                        help="the learner's torch device: cpu (default), cuda or cuda:INDEX (networks, rollout "
                             "storage and the update; the envs step on the CPU). Not saved with the run: pass it "
                             "again with --resume. Under torchrun, cuda means cuda:LOCAL_RANK")
    parser.add_argument("--check-sync", action="store_true",
                        help="under torchrun: compare the ranks' parameters after every iteration (always done at "
                             "each checkpoint)")
    parser.add_argument("--dist-timeout", type=float, default=None, metavar="SECONDS",
                        help="under torchrun: a collective waiting longer than this (a dead or stuck rank) ends the "
                             "run with an error (default 300)")


def algorithms_help() -> str:
    """Every registered algorithm with its one-line summary (`legged_cmorl.algo.registry`)."""
    from legged_cmorl.algo.registry import algorithm_names, get_algorithm

    return "; ".join(f"{name}: {get_algorithm(name).summary}" for name in algorithm_names())


def build_config(args: argparse.Namespace) -> TrainConfig | PpoLagConfig:
    """The algorithm's defaults, then the task's own (`runner.task_defaults`), then the flags and `--set` items."""
    flat = []
    for key, value in (("task", args.task), ("algo", args.algo), ("iterations", args.iterations),
                       ("num_envs", args.num_envs), ("seed", args.seed)):
        if value is not None:
            flat.append(f"run.{key}={value}")
    return make_config(flat + list(args.overrides))


def cost_overrides(costs: list[str]) -> list[str]:
    """`--cost NAME ...` as the one `--set` item it stands for (the names are checked by the task's env)."""
    return [f"run.env_overrides.cost={json.dumps(list(costs))}"] if costs else []


def main(args: argparse.Namespace) -> int:
    from legged_cmorl.algo.registry import get_algorithm
    from legged_cmorl.runner.session import RunDirError

    if args.cost and args.resume is not None:
        print("error: --resume continues a run with its own config.json; --cost cannot be changed", file=sys.stderr)
        return 2
    args.overrides = cost_overrides(args.cost) + list(args.overrides)
    # --resume: the run's own algorithm decides who continues it (one its config.json does not name, or names
    # wrongly, goes to the trainer's resume, which says what is wrong with the folder)
    algo = args.algo if args.resume is None or args.algo is not None else _algo_of_run(args.resume)
    try:
        rsl_rl = algo is not None and get_algorithm(algo).trainer == "rsl_rl"
    except ValueError as exc:
        if args.algo is None:
            rsl_rl = False
        else:
            print(f"error: --algo: {exc}", file=sys.stderr)
            return 2
    if rsl_rl:  # rsl_rl's own runner trains it (legged_cmorl.runner.ppo_lag)
        if args.device != "cpu":
            print(f"error: --device {args.device}: --algo {algo} (rsl_rl's runner) trains on the CPU here",
                  file=sys.stderr)
            return 2
        if int(os.environ.get("WORLD_SIZE", "1")) > 1:
            print(f"error: --algo {algo}: data-parallel training is not supported for rsl_rl's runner here: "
                  f"rsl_rl 6's multi-GPU mode initialises nccl on cuda:LOCAL_RANK only (no gloo, no CPU), and the "
                  f"ppo-lag env's Lagrange multipliers would differ between ranks; run it as one process",
                  file=sys.stderr)
            return 2
        from legged_cmorl.runner.ppo_lag import main_from_train_args

        return int(main_from_train_args(args))
    from legged_cmorl.runner.distributed import launched_by_torchrun

    if launched_by_torchrun():
        return main_distributed(args)
    try:
        session = prepare_session(args)
    except (ConfigError, CheckpointError, RunDirError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return finish(session, session.run(progress=not args.no_progress))


def check_resume_flags(args: argparse.Namespace) -> None:
    """ConfigError naming the flags `--resume` cannot take: the run's own config.json fixes them (every algorithm's
    resume calls this)."""
    fixed = {"--task": args.task, "--algo": args.algo, "--num-envs": args.num_envs, "--seed": args.seed,
             "--run-dir": args.run_dir}
    given = [name for name, value in fixed.items() if value is not None]
    given += ["--set"] * bool(args.overrides) + ["--force"] * bool(args.force)
    if given:
        raise ConfigError(f"--resume continues a run with its own config.json; {', '.join(given)} cannot be "
                          f"changed (only --iterations may raise the total)")


def _algo_of_run(run_dir: str) -> str | None:
    """The `run.algo` a run folder's config.json names; None when it is unreadable or names none."""
    try:
        config = json.loads((Path(run_dir) / "config.json").read_text(encoding="utf-8"))
        algo = config["run"]["algo"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return algo if isinstance(algo, str) else None


def prepare_session(args: argparse.Namespace, reducer: Any = None, env_factory: Any = None,
                    device: str | None = None) -> Any:
    """The run's `Session`, new or resumed (raises ConfigError, CheckpointError, RunDirError, ValueError).
    `reducer` / `env_factory` / `device`: the data-parallel rank's (default one process, the task env,
    --device)."""
    from legged_cmorl.runner.session import Session, make_task_env

    device = device or args.device
    factory = env_factory or make_task_env
    main = reducer is None or reducer.rank == 0
    if args.resume is not None:
        check_resume_flags(args)
        session = Session.resume(args.resume, iterations=args.iterations, env_factory=factory, reducer=reducer,
                                 device=device)
        note = "" if session.exact_resume else " (the env has no state_dict: fresh episodes, not bit-exact)"
        if main:
            print(f"resuming {session.run_dir} at iteration {session.resumed_from}{note}", file=sys.stderr)
    else:
        config = build_config(args)
        if not isinstance(config, TrainConfig):
            raise ConfigError(f"run.algo={config.run.algo} trains with rsl_rl's runner: pass "
                              f"--algo {config.run.algo}")
        session = Session.new(config, args.run_dir, force=args.force, env_factory=factory, reducer=reducer,
                              device=device)
        if main:
            print(f"training {config.run.task} with {config.run.algo} in {session.run_dir}", file=sys.stderr)
    if session.removed_temporaries:
        print(f"removed {len(session.removed_temporaries)} temporary file(s) of an interrupted write: "
              f"{', '.join(p.name for p in session.removed_temporaries)}", file=sys.stderr)
    return session


def finish(session: Any, reached: int) -> int:
    """The closing messages of a run (on rank 0 only when data-parallel) and train's exit status."""
    from legged_cmorl.runner.next_steps import next_commands_text

    if not session.main:
        return 130 if session.interrupted else 0
    where = session.run_dir / "checkpoints" / "latest.pt"
    if session.interrupted:
        print(f"stopped at iteration {reached}; checkpoint {where}; continue with "
              f"legged-cmorl train --resume {session.run_dir}", file=sys.stderr)
        return 130
    if report_faults(session.fault_shares(), where):
        return 1
    print(f"done: {reached} iterations; checkpoint {where}", file=sys.stderr)
    print(next_commands_text(session.run_dir), file=sys.stderr)
    return 0


def main_distributed(args: argparse.Namespace) -> int:
    """One torchrun rank: join the group, prepare the session (every rank must succeed, else all end with an
    error), train; a failed collective (a rank that died, or the timeout) ends this rank with an error."""
    from legged_cmorl.runner import distributed
    from legged_cmorl.runner.session import RunDirError

    device = distributed.rank_device(args.device)
    reducer = distributed.init_process_group(device, args.dist_timeout or distributed.DEFAULT_TIMEOUT_S)
    tag = f"rank {reducer.rank}/{reducer.world_size}"
    session, problem = None, None
    try:
        session = prepare_session(args, reducer, distributed.rank_env_factory(reducer), device)
        session.check_every_iteration = bool(args.check_sync)
    except (ConfigError, CheckpointError, RunDirError, ValueError, OSError) as exc:
        problem = exc
        print(f"error: {tag}: {exc}", file=sys.stderr)
    if distributed.any_rank(reducer, problem is not None):
        distributed.destroy_process_group()
        return 2
    try:
        reached = session.run(progress=not args.no_progress and reducer.rank == 0)
    except distributed.DesyncError as exc:
        print(f"error: {tag}: {exc}", file=sys.stderr)
        return 1
    except distributed.collective_errors() as exc:  # a peer closed the connection, or the timeout passed
        print(f"error: {tag}: a collective failed (another rank died or did not answer within the timeout): "
              f"{exc}", file=sys.stderr)
        return 1
    status = finish(session, reached)
    distributed.destroy_process_group()
    return status


def report_faults(shares: dict[str, float], where: object) -> bool:
    """Print the share of env steps each `STEP_FAULTS` flag marked; True (an error) when one marked every step:
    such a run learned nothing, whatever its checkpoint says."""
    from legged_cmorl.runner.session import STEP_FAULTS

    every = [STEP_FAULTS[key] for key, share in shares.items() if share >= 1.0]
    if every:
        print(f"error: on every env step of this run {' and '.join(every)}, so it learned nothing (check the "
              f"settings, e.g. run.env_overrides); checkpoint {where}", file=sys.stderr)
        return True
    for key, share in shares.items():
        if share > 0:
            print(f"warning: on {100 * share:.2g}% of the env steps {STEP_FAULTS[key]}", file=sys.stderr)
    return False
