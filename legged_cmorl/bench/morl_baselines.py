"""`legged-cmorl bench morl-baselines --env ENV_ID`: a morl-baselines algorithm on an MO-Gymnasium env, scored on
the grid `legged-cmorl eval` scores this package's runs on.

The algorithm is trained through morl-baselines' own entry point (`CAPQL(env, ...).train(total_timesteps, ...)`,
its default hyperparameters, no wandb) for `--steps` env steps, then evaluated with morl-baselines'
`policy_evaluation_mo` at every preference of the evaluation grid (11 points for two objectives, 21 for three):
`--episodes` episodes each, discounted vector returns (gamma 0.99). The front and its metrics are computed as
`legged-cmorl eval` computes them for an MO-Gymnasium run (hypervolume above morl-baselines' reference point for the
env, expected utility on the grid, sparsity), and the hypervolume and expected utility again with morl-baselines'
own `performance_indicators` as a cross-check. Needs the `morl-baselines` extra
(`pip install 'legged-cmorl[morl-baselines]'`).

CAPQL (Lu et al., ICLR 2023) is the universal, preference-conditioned baseline of the CoMOGA paper; it is
off-policy (SAC with one gradient update per env step), so a step costs far more compute than an on-policy step.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from legged_cmorl.argtypes import int_in_range
from legged_cmorl.argtypes import seed as seed_arg

ALGORITHMS = ("capql",)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", required=True, help="an MO-Gymnasium id, e.g. mo-halfcheetah-v5")
    parser.add_argument("--algo", choices=ALGORITHMS, default="capql")
    parser.add_argument("--steps", type=int_in_range(1), default=100_352,
                        help="env steps of training (default 100352: 49 iterations of 64 envs x 32 steps)")
    parser.add_argument("--seed", type=seed_arg, default=0)
    parser.add_argument("--episodes", type=int_in_range(1), default=2, help="evaluation episodes per preference")
    parser.add_argument("--grid", type=int_in_range(2), default=None,
                        help="preference points per simplex edge (default as `legged-cmorl eval`)")
    parser.add_argument("--threads", type=int_in_range(1), default=1, help="torch threads")
    parser.add_argument("--out", type=Path, default=None, help="also write the JSON here (atomically)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _import_morl_baselines() -> tuple[Any, Any, Any, Any]:
    os.environ.setdefault("WANDB_MODE", "disabled")  # never reach for the network, even if logging is switched on
    try:
        from morl_baselines.common.evaluation import policy_evaluation_mo
        from morl_baselines.common.performance_indicators import expected_utility, hypervolume
        from morl_baselines.multi_policy.capql.capql import CAPQL
    except ImportError as exc:
        raise SystemExit("bench morl-baselines: needs the morl-baselines package "
                         "(pip install 'legged-cmorl[morl-baselines]')") from exc
    return CAPQL, policy_evaluation_mo, hypervolume, expected_utility


def score(preferences: np.ndarray, points: np.ndarray, reference_point: np.ndarray
          ) -> tuple[dict[str, Any], np.ndarray]:
    """The metrics `legged-cmorl eval` reports for an MO-Gymnasium run (no constraints: every point feasible), and
    the mask of the points on the front."""
    from legged_cmorl.evaluate.metrics import expected_utility, hypervolume_from, non_dominated_mask, sparsity

    on_front = non_dominated_mask(points)
    front = points[on_front]
    return {"hypervolume": hypervolume_from(front, reference_point),
            "expected_utility": expected_utility(preferences, front), "sparsity": sparsity(front),
            "front_size": int(on_front.sum())}, on_front


def main(args: argparse.Namespace) -> int:
    import torch

    from legged_cmorl.envs.mo_gymnasium import reference_point
    from legged_cmorl.evaluate.evaluation import default_grid
    from legged_cmorl.evaluate.grid import preference_grid
    from legged_cmorl.io import atomic_write_text

    CAPQL, policy_evaluation_mo, mb_hypervolume, mb_expected_utility = _import_morl_baselines()
    import gymnasium
    import mo_gymnasium

    try:
        env, eval_env = mo_gymnasium.make(args.env), mo_gymnasium.make(args.env)
    except Exception as exc:  # gymnasium's NameNotFound / NamespaceNotFound / ...
        raise SystemExit(f"bench morl-baselines: {args.env!r} is not a registered MO-Gymnasium env ({exc})") from exc
    if getattr(env.unwrapped, "reward_space", None) is None or not isinstance(env.action_space, gymnasium.spaces.Box):
        raise SystemExit(f"bench morl-baselines: {args.env} needs a vector reward (reward_space) and Box actions "
                         f"for CAPQL")
    num_objectives = int(env.unwrapped.reward_space.shape[0])
    ref = reference_point(f"mo-gymnasium:{args.env}", num_objectives)
    if ref is None:
        raise SystemExit(f"bench morl-baselines: no morl-baselines reference point is known for {args.env}")
    torch.set_num_threads(args.threads)
    agent = CAPQL(env, log=False, seed=args.seed, device="cpu")
    start = time.perf_counter()
    agent.train(total_timesteps=args.steps, eval_env=eval_env, ref_point=ref, eval_freq=args.steps + 1)
    train_s = time.perf_counter() - start

    preferences = preference_grid(num_objectives, default_grid(num_objectives) if args.grid is None else args.grid)
    start = time.perf_counter()
    returns, discounted = [], []
    for w in preferences:
        eval_env.reset(seed=args.seed)  # every preference sees the same episode seeds
        _, _, vec, disc = policy_evaluation_mo(agent, eval_env, w, rep=args.episodes)
        returns.append(vec)
        discounted.append(disc)
    eval_s = time.perf_counter() - start
    points = np.asarray(discounted, dtype=np.float64)
    metrics, on_front = score(preferences, points, ref)
    front = points[on_front]
    metrics["hypervolume_morl_baselines"] = float(mb_hypervolume(ref, list(front)))
    metrics["expected_utility_morl_baselines"] = float(mb_expected_utility(list(front), list(preferences)))
    result = {
        "algo": args.algo, "env": args.env, "steps": args.steps, "seed": args.seed, "episodes": args.episodes,
        "gamma": float(agent.gamma), "reference_point": ref.tolist(), "train_s": train_s, "eval_s": eval_s,
        "points": [{"preference": w.tolist(), "discounted_objectives": d.tolist(), "objectives": r.tolist(),
                    "on_front": bool(f)}
                   for w, d, r, f in zip(preferences, points, np.asarray(returns, dtype=np.float64), on_front)],
        "metrics": metrics,
        "verdict": f"{args.algo} on {args.env}: HV {metrics['hypervolume']:.0f}, front {metrics['front_size']}/"
                   f"{len(preferences)} points, {train_s:.0f} s of training",
    }
    text = json.dumps(result)
    if args.out is not None:
        atomic_write_text(args.out, text + "\n")
    if args.json:
        print(text)
    else:
        print(result["verdict"])
        print(f"next: compare with `legged-cmorl train --task mo-gymnasium:{args.env}` at {args.steps} env steps")
    return 0
