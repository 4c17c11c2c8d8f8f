"""`legged-cmorl train`: start a run in a run folder, or continue one exactly with --resume."""

from __future__ import annotations

import argparse
import os
import sys

# Idle OpenMP workers sleep instead of spinning: the physics thread pool shares the same cores (set before torch loads).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from legged_cmorl.argtypes import int_in_range, seed
from legged_cmorl.checkpoint import CheckpointError
from legged_cmorl.runner.config import ConfigError, PpoLagConfig, TrainConfig, make_config


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--task", default=None, help="task name (legged-cmorl tasks lists them); default quadruped")
    parser.add_argument("--algo", default=None, help="the algorithm, default comoga: " + algorithms_help())
    parser.add_argument("--iterations", type=int_in_range(0), default=None,
                        help="total training iterations (also on --resume); default the task's (350; the biped 500: "
                             "its declaration in legged_cmorl/envs/tasks.py)")
    parser.add_argument("--num-envs", type=int_in_range(1), default=None, help="parallel environments")
    parser.add_argument("--seed", type=seed, default=None, help="random seed, in [0, 2^32 - 1]")
    parser.add_argument("--run-dir", default=None, help="run folder (default runs/<task>-<algo>-<time>)")
    parser.add_argument("--resume", default=None, metavar="RUN_DIR", help="continue the run in RUN_DIR exactly")
    parser.add_argument("--force", action="store_true", help="replace a run already in --run-dir")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="config override, e.g. --set comoga.max_kl=0.02 (repeatable)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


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


def main(args: argparse.Namespace) -> int:
    from legged_cmorl.algo.registry import get_algorithm
    from legged_cmorl.runner.next_steps import next_commands_text
    from legged_cmorl.runner.session import RunDirError, Session

    try:
        rsl_rl = args.algo is not None and get_algorithm(args.algo).trainer == "rsl_rl"
    except ValueError as exc:
        print(f"error: --algo: {exc}", file=sys.stderr)
        return 2
    if rsl_rl:  # rsl_rl's own runner trains it (legged_cmorl.runner.ppo_lag)
        from legged_cmorl.runner.ppo_lag import main_from_train_args

        return int(main_from_train_args(args))
    try:
        if args.resume is not None:
            fixed = {"--task": args.task, "--algo": args.algo, "--num-envs": args.num_envs, "--seed": args.seed,
                     "--run-dir": args.run_dir}
            given = [name for name, value in fixed.items() if value is not None]
            if args.overrides or args.force:
                given += ["--set"] * bool(args.overrides) + ["--force"] * bool(args.force)
            if given:
                raise ConfigError(f"--resume continues a run with its own config.json; {', '.join(given)} cannot be "
                                  f"changed (only --iterations may raise the total)")
            session = Session.resume(args.resume, iterations=args.iterations)
            note = "" if session.exact_resume else " (the env has no state_dict: fresh episodes, not bit-exact)"
            print(f"resuming {session.run_dir} at iteration {session.resumed_from}{note}", file=sys.stderr)
        else:
            config = build_config(args)
            if not isinstance(config, TrainConfig):
                raise ConfigError(f"run.algo={config.run.algo} trains with rsl_rl's runner: pass "
                                  f"--algo {config.run.algo}")
            session = Session.new(config, args.run_dir, force=args.force)
            print(f"training {config.run.task} with {config.run.algo} in {session.run_dir}", file=sys.stderr)
    except (ConfigError, CheckpointError, RunDirError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if session.removed_temporaries:
        print(f"removed {len(session.removed_temporaries)} temporary file(s) of an interrupted write: "
              f"{', '.join(p.name for p in session.removed_temporaries)}", file=sys.stderr)
    reached = session.run(progress=not args.no_progress)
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
