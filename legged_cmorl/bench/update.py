"""`legged-cmorl bench update`: one CoMOGA iteration split into its parts, against stock rsl_rl PPO on the same env.

Both algorithms run in this process on the same task, batch (num_envs x steps_per_env) and networks (the config's
`network` section: [128, 128] ELU, initial std 0.5), with the same torch thread count. Iterations are interleaved
(CoMOGA, PPO, CoMOGA, ...) so a load change on a shared machine hits both alike; medians are reported. PPO is rsl_rl's
`OnPolicyRunner.learn` untouched, configured exactly as the `ppo-lag` baseline trains it
(`legged_cmorl.algo.ppo_lag.rsl_rl_train_cfg`, recorded in the JSON as `ppo_train_cfg`), on the env's rsl_rl
adapter (`legged_cmorl.envs.rsl_rl_env.RslRlVecEnv`, scalarised reward); its collection and learning times are the
ones the runner itself measures. The rollout's cost depends on how the robots move (contacts, falls and resets), so
the two policies must start from the same action noise: PPO with rsl_rl's default std 1.0 collected about 9 % faster
than CoMOGA at 0.5 on the same env, and the ratio then compared exploration settings as much as algorithms. Targets
(docs/results.md): CoMOGA iteration <= 1.5x PPO's, QP < 2 % of it.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import platform
import statistics
import sys
import time
from typing import Any

from legged_cmorl.argtypes import seed as seed_arg

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

PARTS = ("rollout", "critic", "gradients", "fisher_cg", "qp", "distillation", "update_other")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--task", default="quadruped")
    parser.add_argument("--num-envs", type=int, default=512)
    parser.add_argument("--steps", type=int, default=24, help="steps per env per iteration")
    parser.add_argument("--iterations", type=int, default=4, help="timed iterations of each algorithm")
    parser.add_argument("--warmup", type=int, default=1, help="untimed iterations of each first")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (the trainer's default is 1)")
    parser.add_argument("--seed", type=seed_arg, default=0)
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="a CoMOGA config override (as `legged-cmorl train --set`), repeatable; PPO takes only the "
                             "network.* ones (both keep the same networks)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _ppo_runner(env: Any, steps: int, network: Any):
    """Stock rsl_rl PPO exactly as the `ppo-lag` baseline configures it (`rsl_rl_train_cfg`: same networks, initial
    std and PPO settings), on this batch; only logging and checkpointing are switched off."""
    from rsl_rl.runners import OnPolicyRunner

    from legged_cmorl.envs.rsl_rl_env import RslRlVecEnv
    from legged_cmorl.runner.config import PpoLagConfig

    baseline = PpoLagConfig(network=network)
    baseline.run.num_envs, baseline.run.steps_per_env = env.num_envs, steps
    cfg = {**baseline.train_cfg(), "save_interval": 10**9, "multi_gpu": None, "experiment_name": "bench",
           "run_name": "", "check_for_nan": True}
    vec = RslRlVecEnv(env)
    import contextlib
    import io

    with contextlib.redirect_stdout(io.StringIO()):  # rsl_rl prints its models
        runner = OnPolicyRunner(vec, copy.deepcopy(cfg), log_dir=None, device="cpu")
    times: list[tuple[float, float]] = []
    original = runner.logger.log

    def record(*args: Any, **kwargs: Any) -> None:
        times.append((kwargs["collect_time"], kwargs["learn_time"]))
        with contextlib.redirect_stdout(io.StringIO()):
            original(*args, **kwargs)

    runner.logger.log = record
    return runner, times, cfg


def measure(args: argparse.Namespace) -> dict[str, Any]:
    import torch

    from legged_cmorl.envs import make
    from legged_cmorl.runner.config import TrainConfig, apply_overrides
    from legged_cmorl.runner.trainer import Trainer

    torch.set_num_threads(args.threads)
    config = apply_overrides(TrainConfig(), [f"run.task={args.task}", f"run.num_envs={args.num_envs}",
                                             f"run.steps_per_env={args.steps}", f"run.seed={args.seed}",
                                             # time the universal phase: warm-up iterations skip distillation
                                             "comoga.warmup_iterations=0", *args.overrides])
    trainer = Trainer(config, make(args.task, num_envs=args.num_envs, seed=args.seed))
    ppo_env = make(args.task, num_envs=args.num_envs, seed=args.seed + 1)
    runner, ppo_times, ppo_cfg = _ppo_runner(ppo_env, args.steps, config.network)
    comoga_rows: list[dict[str, float]] = []
    ppo_iter: list[float] = []
    for i in range(args.warmup + args.iterations):
        metrics = trainer.train_iteration()
        start = time.perf_counter()
        runner.learn(1)
        wall = time.perf_counter() - start
        if i >= args.warmup:
            comoga_rows.append(metrics)
            ppo_iter.append(wall)
    timed_ppo = ppo_times[args.warmup:]

    def med(values: list[float]) -> float:
        return float(statistics.median(values))

    comoga = {part: med([r[f"time/{part}"] for r in comoga_rows]) for part in PARTS}
    comoga["iteration"] = med([r["time/iteration"] for r in comoga_rows])
    comoga["update"] = comoga["iteration"] - comoga["rollout"]
    ppo = {"rollout": med([c for c, _ in timed_ppo]), "update": med([u for _, u in timed_ppo])}
    ppo["iteration"] = ppo["rollout"] + ppo["update"]
    ppo["iteration_wall"] = med(ppo_iter)
    batch = args.num_envs * args.steps
    return {
        "benchmark": "update", "task": args.task, "num_envs": args.num_envs, "steps_per_env": args.steps,
        "batch": batch, "iterations": args.iterations, "torch_threads": args.threads,
        "num_groups": config.comoga.num_groups, "fisher_fraction": config.comoga.fisher_fraction,
        "cg_iters": config.comoga.cg_iters, "overrides": list(args.overrides), "ppo_train_cfg": ppo_cfg,
        "machine": f"{platform.machine()} {os.cpu_count()} cpu",
        "load_average_1min": os.getloadavg()[0],
        "comoga_s": comoga, "ppo_s": ppo,
        "ratio_iteration_comoga_over_ppo": comoga["iteration"] / ppo["iteration"],
        "ratio_update_comoga_over_ppo": comoga["update"] / ppo["update"],
        "qp_fraction_of_iteration": comoga["qp"] / comoga["iteration"],
        "targets": {"ratio_iteration_max": 1.5, "qp_fraction_max": 0.02},
        "meets_targets": bool(comoga["iteration"] / ppo["iteration"] <= 1.5
                              and comoga["qp"] / comoga["iteration"] < 0.02),
        "comoga_env_steps_per_s": batch / comoga["rollout"], "ppo_env_steps_per_s": batch / ppo["rollout"],
    }


def main(args: argparse.Namespace) -> int:
    from legged_cmorl.runner.config import ConfigError

    try:
        result = measure(args)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        c, p = result["comoga_s"], result["ppo_s"]
        print(f"{args.task}: batch {result['batch']}, {args.threads} torch thread(s), "
              f"load {result['load_average_1min']:.1f}")
        print("  CoMOGA  " + "  ".join(f"{k} {c[k]:.3f}s" for k in (*PARTS, "iteration")))
        print(f"  PPO     rollout {p['rollout']:.3f}s  update {p['update']:.3f}s  iteration {p['iteration']:.3f}s")
        print(f"  ratio {result['ratio_iteration_comoga_over_ppo']:.2f}x (target <= 1.5), "
              f"QP {100 * result['qp_fraction_of_iteration']:.2f}% (target < 2%)", file=sys.stdout)
    return 0
