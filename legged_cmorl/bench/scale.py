"""`legged-cmorl bench scale`: data-parallel training throughput at 1..K ranks (weak scaling, gloo on CPU).

For each world size the benchmark runs the real thing, `torchrun --standalone --nproc-per-node K -m legged_cmorl
train`, in a temporary run folder, with --num-envs envs *per rank* (so the global batch grows with K) and the
cores split evenly between the ranks' physics threads. It reads rank 0's metrics.jsonl: the median iteration time
and rollout time of the timed iterations (after the warm-up ones). Throughput is global env steps per second of
training (K x num_envs x steps_per_env / iteration time); scaling efficiency at K ranks is that throughput over K
times the 1-rank one (1.0: perfect weak scaling).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from legged_cmorl.argtypes import seed as seed_arg


def _ranks(text: str) -> list[int]:
    try:
        ranks = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected world sizes like 1,2,4, got {text!r}") from None
    if not ranks or any(k < 1 for k in ranks):
        raise argparse.ArgumentTypeError(f"expected positive world sizes, got {text!r}")
    return ranks


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--task", default="quadruped")
    parser.add_argument("--ranks", type=_ranks, default=[1, 2], help="world sizes to run, e.g. 1,2,4,8 (default 1,2)")
    parser.add_argument("--num-envs", type=int, default=64, help="envs per rank")
    parser.add_argument("--steps", type=int, default=24, help="steps per env per iteration")
    parser.add_argument("--iterations", type=int, default=3, help="timed iterations per world size")
    parser.add_argument("--warmup", type=int, default=1, help="untimed iterations first")
    parser.add_argument("--seed", type=seed_arg, default=0)
    parser.add_argument("--timeout", type=float, default=900.0, help="seconds allowed per world size")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def run_world(args: argparse.Namespace, world: int, folder: Path) -> dict[str, Any]:
    """Train at one world size; the medians of rank 0's timed iterations."""
    threads = max(1, (os.cpu_count() or 1) // world)
    run_dir = folder / f"ranks{world}"
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", str(world),
               "-m", "legged_cmorl", "train", "--task", args.task, "--num-envs", str(args.num_envs),
               "--iterations", str(args.warmup + args.iterations), "--seed", str(args.seed), "--run-dir",
               str(run_dir), "--no-progress", "--set", f"run.steps_per_env={args.steps}", "--set",
               f"run.env_overrides.num_threads={threads}", "--set", f"run.save_interval={10**6}"]
    done = subprocess.run(command, capture_output=True, text=True, timeout=args.timeout,
                          env={**os.environ, "OMP_NUM_THREADS": str(threads)})
    if done.returncode != 0:
        raise RuntimeError(f"{world} rank(s): torchrun exited {done.returncode}: {done.stderr[-2000:]}")
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines() if line.strip()]
    timed = rows[args.warmup:]
    iteration = statistics.median(r["time/iteration"] for r in timed)
    rollout = statistics.median(r["time/rollout"] for r in timed)
    batch = world * args.num_envs * args.steps
    return {"ranks": world, "physics_threads_per_rank": threads, "global_envs": world * args.num_envs,
            "iteration_s": iteration, "rollout_s": rollout, "update_s": iteration - rollout,
            "env_steps_per_s": batch / iteration, "rollout_env_steps_per_s": batch / rollout}


def measure(args: argparse.Namespace) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="legged-cmorl-scale-") as tmp:
        results = [run_world(args, world, Path(tmp)) for world in args.ranks]
    base = next((r for r in results if r["ranks"] == 1), None)
    for r in results:
        r["scaling_efficiency"] = None if base is None else r["env_steps_per_s"] / (r["ranks"] *
                                                                                   base["env_steps_per_s"])
    return {"benchmark": "scale", "task": args.task, "num_envs_per_rank": args.num_envs, "steps_per_env": args.steps,
            "iterations": args.iterations, "warmup": args.warmup, "backend": "gloo",
            "machine": f"{platform.machine()} {os.cpu_count()} cpu", "load_average_1min": os.getloadavg()[0],
            "results": results}


def main(args: argparse.Namespace) -> int:
    try:
        result = measure(args)
    except (RuntimeError, subprocess.TimeoutExpired) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"{args.task}: {args.num_envs} envs per rank x {args.steps} steps, load {result['load_average_1min']:.1f}")
    for r in result["results"]:
        eff = "" if r["scaling_efficiency"] is None else f"  efficiency {r['scaling_efficiency']:.2f}"
        print(f"  {r['ranks']} rank(s): iteration {r['iteration_s']:.3f}s  {r['env_steps_per_s']:.0f} env steps/s"
              f"{eff}")
    return 0
