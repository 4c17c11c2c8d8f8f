"""`legged-cmorl bench env`: batched env steps/s against the raw physics limit and a gymnasium SyncVectorEnv.

Measured in one process, interleaved round by round (medians reported), because the machine is shared and its
speed drifts: a ratio of two figures from the same rounds is what carries across machines.

- env: `LocomotionEnv.step` with the task's defaults (domain randomisation, pushes, resets all on) under random
  actions.
- physics limit: the same model, the same envs' initial states, the same controls and substeps, stepped with no
  Python task code at all, two ways: `mujoco.rollout.Rollout(nthread=T).rollout` (one call per control step, state
  fed back) and `mujoco.batch.Batch(nthread=T).step` (what the env uses); the faster is the limit.
- baseline: `gymnasium.vector.SyncVectorEnv` of single `legged_cmorl/<Task>-v0` envs (a Python loop over envs),
  their vector rewards summed (SyncVectorEnv holds one float per env).

`--physics warp [--device cpu|cuda]` measures the MuJoCo Warp backend instead (`run_warp`; the task's defaults, or
randomize=False with --exact): the env's steps/s against the same Warp worlds stepped with no task code
(`mujoco_warp.step` substeps times), and, apart, the start-up time (building the env and its first step: Warp
compiles its kernels on first use, or loads them from its kernel cache).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

import mujoco
import numpy as np

from legged_cmorl.argtypes import seed as seed_arg


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--task", default="quadruped")
    parser.add_argument("--num-envs", type=int, default=256)
    parser.add_argument("--steps", type=int, default=25, help="control steps per method per timed round")
    parser.add_argument("--rounds", type=int, default=12)
    parser.add_argument("--sync-envs", type=int, default=16, help="envs in the SyncVectorEnv baseline")
    parser.add_argument("--threads", type=int, default=0, help="physics threads (0: the env's default)")
    parser.add_argument("--seed", type=seed_arg, default=0)
    parser.add_argument("--exact", action="store_true", help="domain randomisation off (randomize=False)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--physics", choices=("mujoco", "warp"), default="mujoco",
                        help="physics backend (warp: MuJoCo Warp, needs the warp extra)")
    parser.add_argument("--device", default=None, help="Warp device for --physics warp (cpu, cuda, cuda:1; "
                        "default: Warp's, cuda when present)")


def _scalarised(task: str, overrides: dict):
    """A single gymnasium env whose vector reward is summed: SyncVectorEnv stores one float reward per env."""
    import gymnasium

    from legged_cmorl.envs.gym_env import LeggedGymEnv

    class _Sum(gymnasium.Wrapper):
        def step(self, action):
            obs, reward, terminated, truncated, info = self.env.step(action)
            return obs, float(np.sum(reward)), terminated, truncated, info

    return _Sum(LeggedGymEnv(task, **overrides))


def _timed(fn, steps: int) -> float:
    t0 = time.perf_counter()
    for i in range(steps):
        fn(i)
    return time.perf_counter() - t0


def run(task: str, num_envs: int, steps: int, rounds: int, sync_envs: int, threads: int, seed: int,
        exact: bool = False) -> dict:
    import gymnasium
    from mujoco import batch as mjbatch
    from mujoco import rollout as mjrollout

    from legged_cmorl.envs import make

    overrides: dict = {"num_threads": threads} if threads else {}
    if exact:
        overrides["randomize"] = False
    env = make(task, num_envs=num_envs, seed=seed, **overrides)
    env.reset()
    nthread = env.config.resolved_threads(num_envs)
    substeps, model = env.substeps, env.model
    rng = np.random.default_rng(seed)
    actions = rng.normal(0.0, 0.5, (4 * steps, num_envs, env.action_dim)).astype(np.float32)
    ctrl = env.default_pose + env.robot.action_scale * actions.astype(np.float64)  # [T, B, nu], as the env does

    # Raw physics, started from the env's own reset states.
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS.value
    nstate = mujoco.mj_stateSize(model, spec)
    data = mujoco.MjData(model)
    init = np.empty((num_envs, nstate))
    for i in range(num_envs):  # setup only, outside the timed loops
        env.physics.batch.get_data(i, data)
        mujoco.mj_getState(model, data, init[i], spec)
    roller = mjrollout.Rollout(nthread=nthread)
    datas = [mujoco.MjData(model) for _ in range(max(1, nthread))]
    # Every env's own randomised model (friction, masses), so the raw runs do the env's physics work exactly.
    models = [env.physics.env_model(i) for i in range(num_envs)]
    r_state = init
    r_out = np.empty((num_envs, substeps, nstate))
    r_sens = np.empty((num_envs, substeps, model.nsensordata))
    r_ctrl = np.empty((num_envs, substeps, model.nu))

    def raw_rollout(i):
        r_ctrl[:] = ctrl[i][:, None, :]
        roller.rollout(models, datas, r_state, r_ctrl, control_spec=mujoco.mjtState.mjSTATE_CTRL.value,
                       skip_checks=True, nstep=substeps, initial_warmstart=None, state=r_out, sensordata=r_sens,
                       chunk_size=None)
        r_state[:] = r_out[:, -1]

    raw = mjbatch.Batch(model, nsim=num_envs, nthread=nthread)
    raw.set_models(models)
    raw_ctrl = raw.bind("ctrl")
    raw.state[:] = env.physics.batch.state  # the env's reset states, row for row

    def raw_batch(i):
        raw_ctrl[:] = ctrl[i]
        raw.step(nstep=substeps)

    def env_step(i):
        env.step(actions[i])

    sync = gymnasium.vector.SyncVectorEnv([lambda: _scalarised(task, overrides) for _ in range(sync_envs)])
    sync.reset(seed=seed)
    sync_steps = max(5, steps // 4)
    sync_actions = rng.normal(0.0, 0.5, (sync_steps, sync_envs, env.action_dim)).astype(np.float32)

    def sync_step(i):
        sync.step(sync_actions[i])

    methods = {"env": (env_step, num_envs), "raw_rollout": (raw_rollout, num_envs), "raw_batch": (raw_batch, num_envs),
               "sync": (sync_step, sync_envs)}
    wall: dict[str, list[float]] = {k: [] for k in methods}
    cpu: dict[str, list[float]] = {k: [] for k in methods}
    for fn, _ in methods.values():
        fn(0)  # warm-up (thread pools, caches)
    for r in range(rounds):  # short interleaved rounds: drift of a shared machine hits every method alike
        for name, (fn, width) in methods.items():
            n = sync_steps if name == "sync" else steps
            c0, t0 = time.process_time(), time.perf_counter()
            for i in range(n):
                fn((r * n + i) % len(actions) if name != "sync" else (r * n + i) % sync_steps)
            wall[name].append(width * n / (time.perf_counter() - t0))
            cpu[name].append(width * n / max(time.process_time() - c0, 1e-9))
    sync.close()
    roller.close()

    med = {k: statistics.median(v) for k, v in wall.items()}  # control steps/s summed over envs
    med_cpu = {k: statistics.median(v) for k, v in cpu.items()}  # per CPU-second (all threads)
    limit_ctrl = max(med["raw_rollout"], med["raw_batch"])
    limit_cpu = max(med_cpu["raw_rollout"], med_cpu["raw_batch"])
    # Ratios paired round by round (same minute of machine load), then the median over rounds.
    paired = [e / max(a, b) for e, a, b in zip(wall["env"], wall["raw_rollout"], wall["raw_batch"])]
    paired_sync = [e / s for e, s in zip(wall["env"], wall["sync"])]
    return {
        "benchmark": "env",
        "task": task,
        "num_envs": num_envs,
        "substeps": substeps,
        "threads": nthread,
        "randomize": env.config.randomize,
        "steps_per_round": steps,
        "rounds": rounds,
        "env_steps_per_s": med["env"],
        "env_physics_steps_per_s": med["env"] * substeps,
        "physics_steps_per_s_limit": limit_ctrl * substeps,
        "raw_rollout_physics_steps_per_s": med["raw_rollout"] * substeps,
        "raw_batch_physics_steps_per_s": med["raw_batch"] * substeps,
        "ratio_env_vs_physics_limit": statistics.median(paired),
        "sync_vector_env": {"num_envs": sync_envs, "env_steps_per_s": med["sync"]},
        "ratio_env_vs_sync_vector_env": statistics.median(paired_sync),
        "cpu_ratio_env_vs_physics_limit": med_cpu["env"] / limit_cpu,
        "per_round_steps_per_s": wall,
        "load_average_1min": os.getloadavg()[0],
        "machine": {"cpu_count": os.cpu_count(), "python": platform.python_version(),
                    "mujoco": mujoco.__version__},
    }


def run_warp(task: str, num_envs: int, steps: int, rounds: int, seed: int, device: str | None,
             exact: bool = False) -> dict:
    """The MuJoCo Warp backend: env steps/s and the raw Warp step rate of the same worlds, start-up apart."""
    from legged_cmorl.envs import make
    from legged_cmorl.envs.physics_warp import mjw, wp

    t0 = time.perf_counter()
    overrides = {"randomize": False} if exact else {}
    env = make(task, num_envs=num_envs, seed=seed, physics="warp", device=device, **overrides)
    env.reset()
    make_s = time.perf_counter() - t0
    rng = np.random.default_rng(seed)
    actions = rng.normal(0.0, 0.5, (4 * steps, num_envs, env.action_dim)).astype(np.float32)
    t0 = time.perf_counter()
    env.step(actions[0])
    first_step_s = time.perf_counter() - t0
    phys = env.physics
    substeps = env.substeps

    def env_step(i):
        env.step(actions[i])

    def raw_step(i):
        with wp.ScopedDevice(phys.device):
            for _ in range(substeps):
                mjw.step(phys.wmodel, phys.wdata)
            wp.synchronize_device(phys.device)

    methods = {"env": env_step, "raw_warp": raw_step}
    wall: dict[str, list[float]] = {k: [] for k in methods}
    raw_step(0)
    for r in range(rounds):
        for name, fn in methods.items():
            t0 = time.perf_counter()
            for i in range(steps):
                fn((r * steps + i) % len(actions))
            wall[name].append(num_envs * steps / (time.perf_counter() - t0))
        env.reset()  # the raw steps ran the worlds on without resets: start each round from fresh states
    med = {k: statistics.median(v) for k, v in wall.items()}
    paired = [e / w for e, w in zip(wall["env"], wall["raw_warp"])]
    return {
        "benchmark": "env",
        "physics": "warp",
        "device": str(phys.device),
        "task": task,
        "num_envs": num_envs,
        "substeps": substeps,
        "randomize": env.config.randomize,
        "steps_per_round": steps,
        "rounds": rounds,
        "env_steps_per_s": med["env"],
        "env_physics_steps_per_s": med["env"] * substeps,
        "raw_warp_physics_steps_per_s": med["raw_warp"] * substeps,
        "ratio_env_vs_raw_warp": statistics.median(paired),
        "startup_s": {"make_and_reset": make_s, "first_step": first_step_s},
        "per_round_steps_per_s": wall,
        "load_average_1min": os.getloadavg()[0],
        "machine": {"cpu_count": os.cpu_count(), "python": platform.python_version(),
                    "mujoco": mujoco.__version__, "mujoco_warp": mjw.__version__, "warp": wp.__version__},
    }


def main(args: argparse.Namespace) -> int:
    for name in ("num_envs", "steps", "rounds", "sync_envs"):
        if getattr(args, name) < 1:
            raise SystemExit(f"--{name.replace('_', '-')}: expected a positive integer, got {getattr(args, name)}")
    if args.physics == "warp":
        return _main_warp(args)
    if args.device is not None:
        raise SystemExit("--device: only --physics warp takes a device")
    result = run(args.task, args.num_envs, args.steps, args.rounds, args.sync_envs, args.threads, args.seed,
                 args.exact)
    if args.json:
        print(json.dumps(result))
    else:
        print(f"task {result['task']}, {result['num_envs']} envs x {result['substeps']} substeps, "
              f"{result['threads']} threads")
        print(f"  env                 {result['env_steps_per_s']:10.0f} env steps/s")
        print(f"  physics limit       {result['physics_steps_per_s_limit'] / result['substeps']:10.0f} env steps/s "
              f"(rollout {result['raw_rollout_physics_steps_per_s']:.0f}, batch "
              f"{result['raw_batch_physics_steps_per_s']:.0f} physics steps/s)")
        print(f"  SyncVectorEnv({result['sync_vector_env']['num_envs']})   "
              f"{result['sync_vector_env']['env_steps_per_s']:10.0f} env steps/s")
        print(f"  ratio vs limit {result['ratio_env_vs_physics_limit']:.2f}, "
              f"vs SyncVectorEnv {result['ratio_env_vs_sync_vector_env']:.1f}x")
    return 0


def _main_warp(args: argparse.Namespace) -> int:
    import sys

    try:
        import legged_cmorl.envs.physics_warp  # noqa: F401
    except ImportError as exc:
        print(f"legged-cmorl bench env: error: {exc}", file=sys.stderr)
        return 2
    result = run_warp(args.task, args.num_envs, args.steps, args.rounds, args.seed, args.device, args.exact)
    if args.json:
        print(json.dumps(result))
    else:
        print(f"task {result['task']}, {result['num_envs']} envs x {result['substeps']} substeps, "
              f"MuJoCo Warp on {result['device']}")
        print(f"  env                 {result['env_steps_per_s']:10.0f} env steps/s")
        print(f"  raw warp            {result['raw_warp_physics_steps_per_s'] / result['substeps']:10.0f} env steps/s "
              f"({result['raw_warp_physics_steps_per_s']:.0f} physics steps/s)")
        print(f"  ratio vs raw warp {result['ratio_env_vs_raw_warp']:.2f}; start-up "
              f"{result['startup_s']['make_and_reset']:.1f} s (make, reset) + "
              f"{result['startup_s']['first_step']:.1f} s (first step)")
    return 0
