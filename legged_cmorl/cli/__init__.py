"""The `legged-cmorl` command line.

Each sub-command lives in its own module that defines ``add_arguments(parser)`` and ``main(args) -> int``; this
package maps names to modules (``tasks``, the one command without a layer of its own, is ``cli.tasks``). Only the
chosen command's module is imported, so ``legged-cmorl tasks`` does not pay for importing torch and viser. Adding a
command means adding one line to ``COMMANDS`` (or ``BENCHMARKS``); the apps add theirs through entry points
(`legged_cmorl.cli.plugins`), so the package never imports them.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Mapping, Sequence

from legged_cmorl.cli.plugins import BENCHMARK_GROUP, COMMAND_GROUP, Command, Unavailable, discover

COMMANDS: dict[str, Command] = {
    "tasks": Command("legged_cmorl.cli.tasks", "list tasks with their objectives, constraints and thresholds"),
    "train": Command("legged_cmorl.runner.cli", "train a preference-conditioned policy (CoMOGA or a baseline)"),
    "eval": Command("legged_cmorl.evaluate.cli", "evaluate a run on a preference grid: CP front, HV, plots"),
    "export": Command("legged_cmorl.export.cli", "export a policy to ONNX + TorchScript + policy.json"),
    "bench": Command("legged_cmorl.bench", "benchmarks that print JSON"),
}

# Each benchmark module defines add_arguments/main like a command.
BENCHMARKS: dict[str, Command] = {
    "env": Command("legged_cmorl.bench.env", "batched env steps/s against the raw mujoco.rollout limit"),
    "qp": Command("legged_cmorl.bench.qp", "dual QP solve time of the CoMOGA aggregation"),
    "update": Command("legged_cmorl.bench.update", "CoMOGA iteration time split, against stock rsl_rl PPO"),
    "learnability": Command("legged_cmorl.bench.learnability",
                            "stock rsl_rl PPO on velocity tracking alone: does it track?"),
    "learn": Command("legged_cmorl.bench.learn", "train every method on the same budget and compare fronts"),
    "export": Command("legged_cmorl.bench.export", "onnxruntime vs torch inference latency"),
    "scale": Command("legged_cmorl.bench.scale", "data-parallel training throughput at 1..K torchrun ranks"),
    "morl-baselines": Command("legged_cmorl.bench.morl_baselines",
                              "a morl-baselines algorithm (CAPQL) on an MO-Gymnasium env, scored as `eval` scores"),
}


def _with_plugins(builtin: Mapping[str, Command], group: str) -> dict[str, Command | Unavailable]:
    """The built-in commands, then the entry-point group's (a plugin cannot replace a built-in name)."""
    plugins = {name: c for name, c in discover(group).items() if name not in builtin}
    return {**builtin, **plugins}


def _selected(argv: Sequence[str], names: Sequence[str]) -> str | None:
    """The first positional word of argv if it names one of `names` (so only its module gets imported)."""
    for word in argv:
        if not word.startswith("-"):
            return word if word in names else None
    return None


def _add_commands(subparsers: argparse._SubParsersAction, table: Mapping[str, Command | Unavailable],
                  chosen: str | None, prog: str) -> tuple[argparse.ArgumentParser, Command] | None:
    """One sub-parser per command; returns the chosen one's, with its command, to add its arguments to.

    A chosen command whose entry point does not load ends the program here with its one-line reason (exit 2)."""
    selected = None
    for name, command in table.items():
        if isinstance(command, Unavailable):
            if name == chosen:
                sys.stderr.write(f"{prog} {name}: error: {command.message}\n")
                raise SystemExit(2)
            subparsers.add_parser(name, help=f"(unavailable: `{prog} {name}` says why)")
            continue
        sub = subparsers.add_parser(name, help=command.help, description=command.help)
        sub.set_defaults(_module=command.module)
        if name == chosen:
            selected = sub, command
    return selected


def build_parser(argv: Sequence[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="legged-cmorl", description=__doc__.splitlines()[0])
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    commands = _with_plugins(COMMANDS, COMMAND_GROUP)
    chosen = _selected(argv, list(commands))
    selected = _add_commands(subparsers, commands, chosen, parser.prog)
    if selected is not None and chosen == "bench":
        bench_sub = selected[0].add_subparsers(dest="benchmark", required=True, metavar="BENCHMARK")
        rest = list(argv)[list(argv).index("bench") + 1 :]
        benchmarks = _with_plugins(BENCHMARKS, BENCHMARK_GROUP)
        selected = _add_commands(bench_sub, benchmarks, _selected(rest, list(benchmarks)), f"{parser.prog} bench")
    if selected is not None:
        sub, command = selected
        importlib.import_module(command.module).add_arguments(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser(argv).parse_args(argv)
    module = importlib.import_module(args._module)
    try:
        return int(module.main(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        # A missing, unreadable or refused run folder ends any command with one line. (Raised, so its module is
        # loaded; looked up, not imported, so commands that never touch a checkpoint stay free of torch.)
        checkpoint = sys.modules.get("legged_cmorl.checkpoint")
        if checkpoint is not None and isinstance(exc, checkpoint.CheckpointError):
            print(f"error: {exc}", file=sys.stderr)
            return 2
        raise
