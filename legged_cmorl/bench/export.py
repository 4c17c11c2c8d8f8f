"""`legged-cmorl bench export`: batch-1 inference latency of the exported policy, onnxruntime vs torch.

What a robot's control loop pays per step: numpy observation in, numpy joint targets out, one thread, batch 1. The
same `DeployablePolicy` function is timed three ways in this process: torch eager (the baseline), TorchScript
(`policy.pt`) and onnxruntime (`policy.onnx`). Backends are interleaved in rounds so that a slow spell of the machine
hits all of them alike; the figures are the median and p99 of single calls.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from legged_cmorl.algo.modules import NetworkConfig, UniversalActor
from legged_cmorl.export.graph import DeployablePolicy, onnx_bytes, onnx_session, torchscript_bytes
from legged_cmorl.export.synthetic import random_actor

# When no run is given and no policy is shipped: a random actor of this task's shape (default network); latency
# depends on the shape, not on the weights.
SYNTHETIC_TASK = "quadruped"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", nargs="?", help="run folder or checkpoint (default: the shipped policy, else a "
                                                   "random actor of the quadruped's shape)")
    parser.add_argument("--calls", type=int, default=3000, help="timed calls per backend (default 3000)")
    parser.add_argument("--rounds", type=int, default=5, help="interleaved rounds the calls are split into")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _load_actor(run_dir: str | None) -> tuple[UniversalActor, str]:
    from legged_cmorl.checkpoint import CheckpointError
    from legged_cmorl.policy import load_policy, shipped_policy_dir

    if run_dir is not None:
        return load_policy(run_dir).actor, str(run_dir)
    try:
        return load_policy(shipped_policy_dir()).actor, "shipped"
    except CheckpointError:
        from legged_cmorl.envs import make

        env = make(SYNTHETIC_TASK, num_envs=1)
        actor = random_actor(env.obs_dim, env.num_objectives, env.action_dim, NetworkConfig())
        return actor, f"synthetic ({SYNTHETIC_TASK} shape, random weights)"


def _time_calls(fn: Callable[[], object], calls: int) -> list[int]:
    samples = []
    for _ in range(calls):
        start = time.perf_counter_ns()
        fn()
        samples.append(time.perf_counter_ns() - start)
    return samples


def _summary(samples_ns: list[int]) -> dict[str, float]:
    us = np.asarray(samples_ns, dtype=np.float64) / 1e3
    return {"median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99)), "mean_us": float(us.mean())}


def run(run_dir: str | None = None, calls: int = 3000, rounds: int = 5) -> dict:
    torch.set_num_threads(1)
    actor, source = _load_actor(run_dir)
    policy = DeployablePolicy(actor, [0.0] * actor.action_dim, 0.25)
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(1, actor.obs_dim)).astype(np.float32)
    preference = np.full((1, actor.num_objectives), 1.0 / actor.num_objectives, dtype=np.float32)

    with tempfile.TemporaryDirectory() as tmp:
        started = time.perf_counter()
        onnx_path = Path(tmp) / "policy.onnx"
        onnx_path.write_bytes(onnx_bytes(policy))
        export_s = {"onnx": time.perf_counter() - started}
        started = time.perf_counter()
        pt_path = Path(tmp) / "policy.pt"
        pt_path.write_bytes(torchscript_bytes(policy))
        export_s["torchscript"] = time.perf_counter() - started
        session = onnx_session(onnx_path, threads=1)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            scripted = torch.jit.load(str(pt_path))

    feeds = {"obs": obs, "preference": preference}

    def eager() -> np.ndarray:
        with torch.inference_mode():
            return policy(torch.from_numpy(obs), torch.from_numpy(preference))[1].numpy()

    def torchscript() -> np.ndarray:
        with torch.inference_mode():
            return scripted(torch.from_numpy(obs), torch.from_numpy(preference))[1].numpy()

    def onnxruntime() -> np.ndarray:
        return session.run(["joint_targets"], feeds)[0]

    backends = {"torch_eager": eager, "torchscript": torchscript, "onnxruntime": onnxruntime}
    reference = eager()
    for name, fn in backends.items():  # warm-up: TorchScript's profiling executor optimises after a few calls
        for _ in range(300):
            out = fn()
        if np.abs(out - reference).max() > 1e-5:
            raise RuntimeError(f"{name}: output differs from torch eager by {np.abs(out - reference).max():.2e}")
    samples: dict[str, list[int]] = {name: [] for name in backends}
    per_round = max(1, calls // rounds)
    for _ in range(rounds):
        for name, fn in backends.items():
            samples[name] += _time_calls(fn, per_round)

    stats = {name: _summary(s) for name, s in samples.items()}
    onnx_median = stats["onnxruntime"]["median_us"]
    return {
        "benchmark": "export",
        "policy": source,
        "shape": {"obs_dim": actor.obs_dim, "num_objectives": actor.num_objectives, "action_dim": actor.action_dim,
                  "hidden": [m.out_features for m in actor.mean_net if isinstance(m, torch.nn.Linear)][:-1]},
        "batch": 1,
        "threads": 1,
        "calls_per_backend": per_round * rounds,
        "latency": stats,
        "ratios": {
            "onnxruntime_vs_torch_eager_median": onnx_median / stats["torch_eager"]["median_us"],
            "onnxruntime_vs_torchscript_median": onnx_median / stats["torchscript"]["median_us"],
        },
        "export_seconds": export_s,  # the first ONNX export in a process includes importing onnxscript
        "target": {"onnxruntime_median_below_us": 50.0, "met": onnx_median < 50.0
                   and onnx_median <= stats["torchscript"]["median_us"]},
        "versions": {"torch": torch.__version__, "onnxruntime": _ort_version(), "python": platform.python_version()},
    }


def _ort_version() -> str:
    import onnxruntime

    return onnxruntime.__version__


def main(args: argparse.Namespace) -> int:
    from legged_cmorl.export.extra import missing_extra_message

    missing = missing_extra_message("legged-cmorl bench export")
    if missing is not None:
        print(missing, file=sys.stderr)
        return 2
    result = run(args.run_dir, calls=args.calls, rounds=args.rounds)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"batch-1 latency, one thread ({result['policy']} policy, {result['calls_per_backend']} calls each):")
    for name, s in result["latency"].items():
        print(f"  {name:12s} median {s['median_us']:7.1f} us   p99 {s['p99_us']:7.1f} us")
    r = result["ratios"]
    print(f"  onnxruntime / eager {r['onnxruntime_vs_torch_eager_median']:.2f}, "
          f"onnxruntime / torchscript {r['onnxruntime_vs_torchscript_median']:.2f}")
    return 0
