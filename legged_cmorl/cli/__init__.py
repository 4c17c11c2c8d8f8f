"""The `legged-cmorl` command line.

Each sub-command lives in its own module that defines ``add_arguments(parser)`` and ``main(args) -> int``; this
package maps names to modules (``tasks``, the one command without a layer of its own, is ``cli.tasks``). Only the
chosen command's module is imported, so ``legged-cmorl tasks`` does not pay for importing torch and viser. Adding a
command means adding one line to ``COMMANDS`` (or ``BENCHMARKS``).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import Sequence

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "tasks": ("legged_cmorl.cli.tasks", "list tasks with their objectives, constraints and thresholds"),
    "train": ("legged_cmorl.runner.cli", "train a preference-conditioned policy (CoMOGA or a baseline)"),
    "eval": ("legged_cmorl.evaluate.cli", "evaluate a run on a preference grid: CP front, HV, plots"),
    "explore": ("apps.explorer.cli", "open the viser preference explorer in a browser"),
    "export": ("legged_cmorl.export.cli", "export a policy to ONNX + TorchScript + policy.json"),
    "play-onnx": ("apps.deploy_sim", "drive the MuJoCo robot from an exported policy.onnx (sim-to-sim check)"),
    "bench": ("legged_cmorl.bench", "benchmarks that print JSON"),
}

# bench name -> (module, one-line help); each module defines add_arguments/main like a command.
BENCHMARKS: dict[str, tuple[str, str]] = {
    "env": ("legged_cmorl.bench.env", "batched env steps/s against the raw mujoco.rollout limit"),
    "qp": ("legged_cmorl.bench.qp", "dual QP solve time of the CoMOGA aggregation"),
    "update": ("legged_cmorl.bench.update", "CoMOGA iteration time split, against stock rsl_rl PPO"),
    "learnability": ("legged_cmorl.bench.learnability", "stock rsl_rl PPO on velocity tracking alone: does it track?"),
    "learn": ("legged_cmorl.bench.learn", "train every method on the same budget and compare fronts"),
    "export": ("legged_cmorl.bench.export", "onnxruntime vs torch inference latency"),
    "explore": ("legged_cmorl.bench.explore", "explorer live-loop and headless render rates"),
}


def _selected(argv: Sequence[str], names: Sequence[str]) -> str | None:
    """The first positional word of argv if it names one of `names` (so only its module gets imported)."""
    for word in argv:
        if not word.startswith("-"):
            return word if word in names else None
    return None


def _add_module_commands(
    subparsers: argparse._SubParsersAction, table: dict[str, tuple[str, str]], chosen: str | None
) -> None:
    for name, (module_name, help_text) in table.items():
        sub = subparsers.add_parser(name, help=help_text, description=help_text)
        sub.set_defaults(_module=module_name)
        if name == chosen:
            importlib.import_module(module_name).add_arguments(sub)


def build_parser(argv: Sequence[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="legged-cmorl", description=__doc__.splitlines()[0])
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    chosen = _selected(argv, list(COMMANDS))
    for name, (module_name, help_text) in COMMANDS.items():
        sub = subparsers.add_parser(name, help=help_text, description=help_text)
        sub.set_defaults(_module=module_name)
        if name != chosen:
            continue
        if name == "bench":
            bench_sub = sub.add_subparsers(dest="benchmark", required=True, metavar="BENCHMARK")
            rest = list(argv)[list(argv).index("bench") + 1 :]
            _add_module_commands(bench_sub, BENCHMARKS, _selected(rest, list(BENCHMARKS)))
        else:
            importlib.import_module(module_name).add_arguments(sub)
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
