"""`legged-cmorl bench learnability`: can stock PPO learn to follow commands on this task?

Stock rsl_rl PPO (`OnPolicyRunner`, untouched, configured as the `ppo-lag` baseline: same networks and PPO settings,
the task's recipe included, e.g. the quadruped's mirror augmentation through rsl_rl's symmetry extension) trains on
velocity tracking alone: the env's rsl_rl adapter with the one-hot preference of the first objective and no cost,
the task's default domain randomisation on, for the default run's budget. The deterministic policy is then scored
by the tracking evaluation (`legged_cmorl.evaluate.tracking`) on the task's command grid, without and with
randomisation and pushes. A task that PPO cannot learn to track is a broken learning problem, whatever the
multi-objective trainer on top of it does; this is the check.

Verdict: every command tracked within the task's tolerance per linear axis (0.1 m/s quadruped, 0.15 m/s biped) and
0.15 rad/s yaw, and no falls. `--iterations 2` is the smoke test of the suite.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import io
import json
import sys
import time
from typing import Any

import numpy as np

from legged_cmorl.argtypes import int_in_range
from legged_cmorl.argtypes import seed as seed_arg

LIN_TOLERANCE = {"quadruped": 0.1, "biped": 0.15}  # m/s per linear axis (the locomotion targets)
YAW_TOLERANCE = 0.15  # rad/s


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--task", default="quadruped")
    parser.add_argument("--iterations", type=int_in_range(1), default=None,
                        help="PPO iterations (default: the task's default training length)")
    parser.add_argument("--num-envs", type=int_in_range(1), default=512)
    parser.add_argument("--steps", type=int_in_range(1), default=24, help="steps per env per iteration")
    parser.add_argument("--seed", type=seed_arg, default=0)
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="a ppo-lag config override (as `legged-cmorl train --algo ppo-lag --set`), repeatable")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar (it goes to stderr)")


def train_tracking_ppo(task: str, iterations: int | None, num_envs: int, steps: int, seed: int,
                       overrides: list[str], progress: bool = False) -> tuple[Any, Any, dict[str, Any], int]:
    """(inference policy on numpy (obs, w), the env, the rsl_rl train_cfg, iterations) after training; `iterations`
    None: the task's default training length. `progress`: a bar of iterations on stderr."""
    import torch
    from rsl_rl.runners import OnPolicyRunner
    from tensordict import TensorDict

    from legged_cmorl.envs import make
    from legged_cmorl.envs.rsl_rl_env import RslRlVecEnv
    from legged_cmorl.runner.ppo_lag import ppo_lag_config

    config = ppo_lag_config(task, iterations, num_envs, seed, overrides + [f"run.steps_per_env={steps}"])
    env = make(task, num_envs=num_envs, seed=seed, **config.run.env_overrides)
    one_hot = np.eye(env.num_objectives)[0]
    vec = RslRlVecEnv(env, preference=one_hot, cost_weights=np.zeros(env.num_constraints))
    train_cfg = {**config.train_cfg(), "save_interval": 10**9, "check_for_nan": True}
    torch.manual_seed(seed)
    torch.set_num_threads(config.run.torch_threads)
    bar = _count_iterations(vec, steps, config.run.iterations, f"ppo {task}") if progress else contextlib.nullcontext()
    with bar, contextlib.redirect_stdout(io.StringIO()):  # rsl_rl prints a block per iteration
        runner = OnPolicyRunner(vec, copy.deepcopy(train_cfg), log_dir=None, device="cpu")
        runner.learn(num_learning_iterations=config.run.iterations)
    inference = runner.get_inference_policy()

    def policy(obs: np.ndarray, w: np.ndarray) -> np.ndarray:
        full = torch.from_numpy(np.concatenate([obs, w], axis=1).astype(np.float32))
        with torch.no_grad():
            return inference(TensorDict({"policy": full}, batch_size=[len(full)])).numpy()

    return policy, env, train_cfg, config.run.iterations


def _count_iterations(vec: Any, steps: int, iterations: int, desc: str) -> Any:
    """A tqdm bar on stderr that advances once per `steps` calls of `vec.step` (one rsl_rl rollout, i.e. one
    iteration); counting only, the training is the same with or without it."""
    from tqdm import tqdm

    bar = tqdm(total=iterations, desc=desc, unit="it", mininterval=1.0, dynamic_ncols=True, file=sys.stderr)
    step, calls = vec.step, [0]

    def counted(actions: Any) -> Any:
        out = step(actions)
        calls[0] += 1
        if calls[0] % steps == 0:
            bar.update(1)
        return out

    vec.step = counted
    return bar


def verdict(point: dict[str, Any], lin_tolerance: float) -> dict[str, Any]:
    lin, yaw = point["max_lin_error"], point["max_yaw_error"]
    ok = lin is not None and yaw is not None and lin <= lin_tolerance and yaw <= YAW_TOLERANCE and point["fell"] == 0
    return {"tracks_every_command": bool(ok), "max_lin_error": lin, "max_yaw_error": yaw, "fell": point["fell"],
            "lin_tolerance": lin_tolerance, "yaw_tolerance": YAW_TOLERANCE}


def main(args: argparse.Namespace) -> int:
    from legged_cmorl.envs import make
    from legged_cmorl.evaluate.tracking import TrackingConfig, evaluate_tracking, format_tracking

    start = time.perf_counter()
    policy, env, train_cfg, iterations = train_tracking_ppo(args.task, args.iterations, args.num_envs, args.steps,
                                                            args.seed, list(args.overrides),
                                                            progress=not args.no_progress)
    train_s = time.perf_counter() - start
    w = np.eye(env.num_objectives)[:1]

    def make_env(num_envs: int, seed: int = 0, **overrides: Any):
        return make(args.task, num_envs=num_envs, seed=seed, **overrides)

    tolerance = LIN_TOLERANCE.get(args.task, 0.1)
    result: dict[str, Any] = {"task": args.task, "iterations": iterations, "num_envs": args.num_envs,
                              "steps_per_env": args.steps, "seed": args.seed, "train_s": train_s,
                              "ppo_train_cfg": train_cfg}
    for name, randomize in (("deterministic", False), ("randomized", True)):
        doc = evaluate_tracking(policy, make_env, w, TrackingConfig(robots=8 if randomize else 1,
                                                                    randomize=randomize, seed=args.seed))
        result[name] = {"verdict": verdict(doc["points"][0], tolerance), "tracking": doc}
    passed = all(result[k]["verdict"]["tracks_every_command"] for k in ("deterministic", "randomized"))
    result["verdict"] = "PPO tracks every command" if passed else "PPO does not track every command"
    if args.json:
        print(json.dumps(result))
    else:
        print(format_tracking(result["deterministic"]["tracking"]))
        for name in ("deterministic", "randomized"):
            v = result[name]["verdict"]
            print(f"{name}: max error {v['max_lin_error']} m/s (tolerance {tolerance}), {v['max_yaw_error']} rad/s "
                  f"(tolerance {YAW_TOLERANCE}), fell {v['fell']:.0%}")
        print(f"verdict: {result['verdict']} after {iterations} iterations ({train_s:.0f} s of training)")
        print(f"next: legged-cmorl train --task {args.task}")
    return 0 if passed else 1

