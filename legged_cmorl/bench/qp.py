"""`legged-cmorl bench qp`: what the CoMOGA step costs, and its dual QP against a primal solve with scipy.

Setting: the quadruped's shapes by default (obs 47, N = 2 objectives, M = 3 costs, 12 actions, [128, 128] actor,
D ~ 24k parameters), a batch of states for the Fisher, and real policy-gradient vectors (advantage-weighted
log-likelihood gradients of sampled actions, so they live where the Fisher can see them). Both a normal case (every
margin < 0) and a recovery case (one cost violated) are timed. Figures, all measured in this process:

* ``qp_piqp_s``: piqp's setup + solve of the (N + M)-dimensional dual, the only part the paper's QP adds;
* ``plan_s``: `dual_qp.plan_step` whole (normalisation, eigen-clip, piqp, back-substitution);
* ``aggregate_s``: the whole `comoga.aggregate` (block CG with one batched FVP per iteration + plan + the KL check);
* ``primal_scipy_s``: the same QP solved in the primal, x in R^D, with ``scipy.optimize.minimize(method=
  "trust-constr")`` given the damped FVP as ``hessp`` and the N + M rows as a LinearConstraint (H cannot be formed:
  D^2 doubles is several GB). Its step is compared with aggregate's (relative difference), then shrunk the same way.
* ``fvp_block_s``: one [N + M, D] Fisher-vector product, closed form vs double back-propagation.

Ratios are against ``aggregate_s`` of the same case. Medians over ``--repeats``.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from collections.abc import Callable

import numpy as np
import torch
from scipy.optimize import LinearConstraint, minimize

from legged_cmorl.algo import dual_qp
from legged_cmorl.algo.comoga import aggregate
from legged_cmorl.algo.fisher import flat_grad, make_fisher_vp, num_params, solve_many
from legged_cmorl.algo.modules import UniversalActor
from legged_cmorl.argtypes import seed as seed_arg
from legged_cmorl.envs.observation import make_layout
from legged_cmorl.robots import load_robot


def _quadruped_shapes() -> tuple[int, int]:
    """(observation size, action size) of the quadruped: the bench's default shapes."""
    joints = len(load_robot("quadruped").joint_names)
    return make_layout(joints)[-1].stop, joints


def add_arguments(parser: argparse.ArgumentParser) -> None:
    obs_dim, action_dim = _quadruped_shapes()
    parser.add_argument("--obs-dim", type=int, default=obs_dim, help=f"observation size (default: the quadruped's "
                        f"{obs_dim})")
    parser.add_argument("--objectives", type=int, default=2, help="N (default 2)")
    parser.add_argument("--constraints", type=int, default=3, help="M (default 3)")
    parser.add_argument("--action-dim", type=int, default=action_dim, help=f"action size (default: the quadruped's "
                        f"{action_dim})")
    parser.add_argument("--hidden", type=int, nargs="+", default=[128, 128], help="actor hidden sizes")
    parser.add_argument("--states", type=int, default=1024, help="states in the Fisher batch (default 1024)")
    parser.add_argument("--cg-iters", type=int, default=10)
    parser.add_argument("--damping", type=float, default=0.1)
    parser.add_argument("--max-kl", type=float, default=0.01)
    parser.add_argument("--repeats", type=int, default=5, help="timed repeats per figure (median reported)")
    parser.add_argument("--primal-repeats", type=int, default=1, help="repeats of the slow scipy primal solve")
    parser.add_argument("--threads", type=int, default=None, help="torch intra-op threads (default: torch's)")
    parser.add_argument("--seed", type=seed_arg, default=0)
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _median_time(fn: Callable[[], object], repeats: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), out


def _problem(args: argparse.Namespace):
    torch.manual_seed(args.seed)
    actor = UniversalActor(args.obs_dim, args.objectives, args.action_dim, args.hidden)
    with torch.no_grad():  # a trained-looking last layer, not the near-zero init
        actor.mean_net[-1].weight.normal_(0.0, 0.05)
    obs = torch.randn(args.states, args.obs_dim)
    w = torch.distributions.Dirichlet(torch.ones(args.objectives)).sample()
    dist = actor.distribution(obs, w.expand(args.states, -1))
    actions = dist.sample()
    logp = dist.log_prob(actions).sum(-1)
    params = list(actor.parameters())
    adv = torch.randn(args.objectives + args.constraints, args.states)
    rows = torch.stack([flat_grad((a * logp).mean(), params, retain_graph=True) for a in adv]).detach()
    return actor, obs, w, rows


def _primal_scipy(rows: torch.Tensor, heads: int, margins: np.ndarray, w: np.ndarray, fvp, damping: float,
                  max_kl: float, e: np.ndarray, recovery: bool) -> tuple[np.ndarray, dict]:
    """Eq. 5/6 in R^D with trust-constr and an FVP Hessian; returns the unscaled step and solver info."""
    r = rows.double().numpy()
    d = r.shape[1]
    root = np.sqrt(2 * max_kl)  # solve for z = x / sqrt(2 eps) so the numbers are O(1)

    def hvp(z: np.ndarray) -> np.ndarray:
        v = torch.as_tensor(z, dtype=torch.float32)
        return (fvp(v) + damping * v).double().numpy()

    lower = np.r_[w * e / root, np.full(len(margins), -np.inf)]
    upper = np.r_[np.full(heads, np.inf), -margins / root]
    keep = np.ones(len(lower), bool)
    if recovery:
        keep[:heads] = False
    res = minimize(
        lambda z: 0.5 * z @ hvp(z),
        np.zeros(d),
        jac=hvp,
        hessp=lambda z, p: hvp(p),
        constraints=[LinearConstraint(r[keep], lower[keep], upper[keep])],
        method="trust-constr",
        options={"maxiter": 300, "gtol": 1e-8, "xtol": 1e-10},
    )
    return res.x * root, {"status": int(res.status), "iterations": int(res.nit), "fvp_calls": int(res.nhev),
                          "constraint_violation": float(res.constr_violation)}


def _case(args, actor, obs, w, rows, margins: np.ndarray) -> dict:
    heads = args.objectives
    fvp = make_fisher_vp(actor, obs, w)
    agg_s, res = _median_time(
        lambda: aggregate(rows[:heads], rows[heads:], margins, w, fvp, args.max_kl, args.cg_iters, args.damping),
        args.repeats,
    )
    cg = solve_many(fvp, rows, args.cg_iters, args.damping)
    gram = (rows.double() @ cg.solutions.double().T).numpy()
    plan_s, plan = _median_time(lambda: dual_qp.plan_step(gram, heads, margins, w.numpy(), args.max_kl), args.repeats)
    piqp_times = [dual_qp.plan_step(gram, heads, margins, w.numpy(), args.max_kl).solve_time
                  for _ in range(args.repeats)]
    e = np.sqrt(2 * args.max_kl * np.clip(np.diag(gram)[:heads], 0, None))
    primal_times, primal_step, info = [], None, {}
    for _ in range(args.primal_repeats):
        start = time.perf_counter()
        primal_step, info = _primal_scipy(rows, heads, margins, w.numpy(), fvp, args.damping, args.max_kl, e,
                                          bool(np.any(margins > 0)))
        primal_times.append(time.perf_counter() - start)
    primal_s = statistics.median(primal_times)
    x = torch.as_tensor(primal_step, dtype=torch.float32)
    kl = 0.5 * float(x @ (fvp(x) + args.damping * x))
    if kl > args.max_kl:
        x = x * float(np.sqrt(args.max_kl / kl))
    step = res.step.float()
    return {
        "mode": res.mode,
        "fallback": res.fallback,
        "qp_status": res.qp_status,
        "qp_piqp_s": statistics.median(piqp_times),
        "plan_s": plan_s,
        "aggregate_s": agg_s,
        "primal_scipy_s": primal_s,
        "primal_scipy": info,
        "ratio_primal_scipy_over_aggregate": primal_s / agg_s,
        "ratio_aggregate_over_qp_piqp": agg_s / statistics.median(piqp_times),
        "qp_share_of_aggregate": statistics.median(piqp_times) / agg_s,
        "step_rel_diff_primal_vs_dual": float((step - x).norm() / step.norm().clamp_min(1e-30)),
        "cg_residual_max": float(np.max(res.cg_residuals)),
        "kl_quadratic": res.kl_quadratic,
        "plan_kl_estimate": plan.kl_estimate,
    }


def run(args: argparse.Namespace) -> dict:
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    actor, obs, w, rows = _problem(args)
    heads, k = args.objectives, args.objectives + args.constraints
    # Margins in the units of the linearisation: a fraction of what the full region could change each cost.
    fvp = make_fisher_vp(actor, obs, w)
    cg = solve_many(fvp, rows, args.cg_iters, args.damping)
    reach = np.sqrt(2 * args.max_kl * np.einsum("kd,kd->k", rows.double().numpy(), cg.solutions.double().numpy()))
    normal = -0.3 * reach[heads:]
    recovery = normal.copy()
    recovery[0] = 0.5 * reach[heads]
    block = rows.clone()
    fvp_times = {}
    for method in ("closed_form", "double_backprop"):
        f = make_fisher_vp(actor, obs, w, method)
        f(block)  # warm-up
        fvp_times[method], _ = _median_time(lambda: f(block), args.repeats)
    out = {
        "benchmark": "qp",
        "setting": {"D": num_params(actor), "N": heads, "M": k - heads, "obs_dim": args.obs_dim,
                    "action_dim": args.action_dim, "states": args.states,
                    "cg_iters": args.cg_iters, "damping": args.damping, "max_kl": args.max_kl,
                    "torch_threads": torch.get_num_threads(), "repeats": args.repeats,
                    "machine": platform.processor() or platform.machine()},
        "fvp_block_s": fvp_times,
        "ratio_fvp_double_backprop_over_closed_form": fvp_times["double_backprop"] / fvp_times["closed_form"],
        "normal": _case(args, actor, obs, w, rows, normal),
        "recovery": _case(args, actor, obs, w, rows, recovery),
    }
    return out


def main(args: argparse.Namespace) -> int:
    out = run(args)
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        s = out["setting"]
        print(f"D={s['D']} N={s['N']} M={s['M']} states={s['states']} threads={s['torch_threads']}")
        for case in ("normal", "recovery"):
            c = out[case]
            print(f"{case:9s} piqp {c['qp_piqp_s'] * 1e3:8.3f} ms  plan {c['plan_s'] * 1e3:8.3f} ms  "
                  f"aggregate {c['aggregate_s'] * 1e3:8.1f} ms  scipy primal {c['primal_scipy_s']:.2f} s "
                  f"(x{c['ratio_primal_scipy_over_aggregate']:.0f}; step diff {c['step_rel_diff_primal_vs_dual']:.1e})")
        f = out["fvp_block_s"]
        print(f"FVP [K, D] block: closed form {f['closed_form'] * 1e3:.1f} ms, double backprop "
              f"{f['double_backprop'] * 1e3:.1f} ms")
    return 0
