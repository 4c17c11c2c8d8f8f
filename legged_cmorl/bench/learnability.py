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
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from legged_cmorl.argtypes import int_in_range
from legged_cmorl.argtypes import seed as seed_arg

LIN_TOLERANCE = {"quadruped": 0.1, "biped": 0.15}  # m/s per linear axis (the locomotion targets)
YAW_TOLERANCE = 0.15  # rad/s
POLICY_FOLDER_ENTRIES = ("checkpoints", "learnability.json")  # what --run-dir writes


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
    parser.add_argument("--run-dir", type=Path, default=None,
                        help="keep the trained policy: RUN_DIR/checkpoints/latest.pt (for `legged-cmorl eval` and "
                             "`explore`) and RUN_DIR/learnability.json; an empty or new folder")
    parser.add_argument("--force", action="store_true", help="with --run-dir: replace this command's earlier result")


@dataclass
class TrackingPpo:
    """What `train_tracking_ppo` leaves: the inference policy on numpy (obs, w), the env it trained on, the ppo-lag
    config it was configured from, rsl_rl's train_cfg and its saved dict (`alg.save()`) after the last iteration."""

    policy: Callable[[np.ndarray, np.ndarray], np.ndarray]
    env: Any
    config: Any
    train_cfg: dict[str, Any]
    rsl_rl_state: dict[str, Any]

    @property
    def iterations(self) -> int:
        return int(self.config.run.iterations)


def train_tracking_ppo(task: str, iterations: int | None, num_envs: int, steps: int, seed: int,
                       overrides: list[str], progress: bool = False) -> TrackingPpo:
    """Stock PPO on velocity tracking alone; `iterations` None: the task's default training length. `progress`: a
    bar of iterations on stderr."""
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
    state = runner.alg.save()
    state["iter"], state["infos"] = runner.current_learning_iteration, None  # as the runner's own save() has them

    def policy(obs: np.ndarray, w: np.ndarray) -> np.ndarray:
        full = torch.from_numpy(np.concatenate([obs, w], axis=1).astype(np.float32))
        with torch.no_grad():
            return inference(TensorDict({"policy": full}, batch_size=[len(full)])).numpy()

    return TrackingPpo(policy, env, config, train_cfg, state)


def save_policy_folder(run_dir: Path, trained: TrackingPpo, result: dict[str, Any]) -> Path:
    """RUN_DIR/checkpoints/latest.pt (+ iter_N.pt): the trained actor in the project's checkpoint format, algo
    "ppo", policy-only, so `legged-cmorl eval RUN_DIR` and `legged-cmorl explore RUN_DIR` read it; and
    RUN_DIR/learnability.json, this command's result. There is no config.json: the folder is not a run that
    `legged-cmorl train --resume` could continue."""
    from legged_cmorl.io import atomic_write_text
    from legged_cmorl.runner.ppo_lag_checkpoints import save_ppo_lag_checkpoint

    checkpoint = save_ppo_lag_checkpoint(run_dir / "checkpoints", trained.env, trained.config.network,
                                         trained.config.ppo_lag.gamma, run_dir.name, trained.rsl_rl_state,
                                         algo="ppo")
    atomic_write_text(run_dir / "learnability.json", json.dumps(result, indent=2) + "\n")
    return checkpoint


def prepare_policy_folder(run_dir: Path, force: bool) -> Path:
    """`run_dir` resolved and created, checked before anything trains: a new or empty folder, or with `force` one
    that holds this command's result alone (which is then removed). Anything else is refused, nothing deleted."""
    from legged_cmorl.io import remove_entries

    run_dir = run_dir.expanduser().resolve()
    if run_dir.exists() and not run_dir.is_dir():
        raise SystemExit(f"--run-dir: {run_dir} is a file; expected a folder")
    found = sorted(p.name for p in run_dir.iterdir()) if run_dir.is_dir() else []
    if found:
        ours = set(found) <= set(POLICY_FOLDER_ENTRIES)
        if not (force and ours):
            hint = "; --force replaces this command's earlier result" if ours else ""
            raise SystemExit(f"--run-dir: {run_dir} is not empty ({', '.join(found)}){hint}")
        remove_entries(run_dir, found)
    run_dir.mkdir(parents=True, exist_ok=True)
    return run_dir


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

    run_dir = prepare_policy_folder(args.run_dir, args.force) if args.run_dir is not None else None
    start = time.perf_counter()
    trained = train_tracking_ppo(args.task, args.iterations, args.num_envs, args.steps, args.seed,
                                 list(args.overrides), progress=not args.no_progress)
    train_s = time.perf_counter() - start
    policy, env, train_cfg, iterations = trained.policy, trained.env, trained.train_cfg, trained.iterations
    w = np.eye(env.num_objectives)[:1]
    task_overrides = dict(trained.config.run.env_overrides)
    scored_on = env.overrides  # the training env's config after the last iteration (a swing fade settled)

    def make_env(num_envs: int, seed: int = 0, **overrides: Any):
        """The env PPO trained on, as it ended, with the evaluation's own settings on top."""
        return make(args.task, num_envs=num_envs, seed=seed, **{**scored_on, **overrides})

    tolerance = LIN_TOLERANCE.get(args.task, 0.1)
    result: dict[str, Any] = {"task": args.task, "iterations": iterations, "num_envs": args.num_envs,
                              "steps_per_env": args.steps, "seed": args.seed, "train_s": train_s,
                              "task_overrides": task_overrides, "scored_on": scored_on, "ppo_train_cfg": train_cfg}
    for name, randomize in (("deterministic", False), ("randomized", True)):
        doc = evaluate_tracking(policy, make_env, w, TrackingConfig(robots=8 if randomize else 1,
                                                                    randomize=randomize, seed=args.seed))
        result[name] = {"verdict": verdict(doc["points"][0], tolerance), "tracking": doc}
    passed = all(result[k]["verdict"]["tracks_every_command"] for k in ("deterministic", "randomized"))
    result["verdict"] = "PPO tracks every command" if passed else "PPO does not track every command"
    if run_dir is not None:
        result["run_dir"] = str(run_dir)
        save_policy_folder(run_dir, trained, result)
    if args.json:
        print(json.dumps(result))
    else:
        print(format_tracking(result["deterministic"]["tracking"]))
        for name in ("deterministic", "randomized"):
            v = result[name]["verdict"]
            print(f"{name}: max error {v['max_lin_error']} m/s (tolerance {tolerance}), {v['max_yaw_error']} rad/s "
                  f"(tolerance {YAW_TOLERANCE}), fell {v['fell']:.0%}")
        print(f"verdict: {result['verdict']} after {iterations} iterations ({train_s:.0f} s of training)")
        print(f"next: legged-cmorl explore {run_dir}" if run_dir is not None
              else f"next: legged-cmorl train --task {args.task}")
    return 0 if passed else 1

