"""The live simulation behind the page: a small `legged_cmorl.envs` batch, one env per robot on screen.

Reusing the training env (rather than a loop of its own) means the robot sees exactly the observation function,
action mapping and physics it was trained with; the explorer only freezes the commands (the page sets them), turns
domain randomisation off and makes episodes long, so a robot is not teleported home every 20 s.

Thread model: GUI callbacks (viser's thread pool) change preferences and commands under `lock`; the app's loop
thread calls `step()`. Nothing here touches viser or OpenGL.
"""

from __future__ import annotations

import collections
import threading
import time
from dataclasses import dataclass

import mujoco
import numpy as np

from legged_cmorl.envs import terms
from legged_cmorl.policy import TrainedPolicy

from . import simplex

LIVE_OVERRIDES = {"resample_commands": False, "randomize": False, "episode_length_s": 3600.0}
MAX_LANES = 3


@dataclass
class StepRecord:
    """What one control step produced, for the plots (lane-major arrays)."""

    sim_time: float
    objectives: np.ndarray  # [lanes, N]
    costs: np.ndarray  # [lanes, M]
    contacts: np.ndarray  # [lanes, F] bool
    stance_reference: np.ndarray  # [lanes, F] bool
    command: np.ndarray  # [lanes, 3] the (vx, vy, yaw rate) each robot was told, base frame
    velocity: np.ndarray  # [lanes, 3] the (vx, vy, yaw rate) it did, base frame, after the step
    power: np.ndarray  # [lanes] W, mechanical power sum_j |tau_j qdot_j| of the step


class LiveSim:
    """Robots ("lanes") driven by one policy, each with its own preference, all with the same command."""

    def __init__(self, policy: TrainedPolicy, lanes: int = 1, seed: int = 0, history_steps: int = 500) -> None:
        if not 1 <= lanes <= MAX_LANES:
            raise ValueError(f"lanes: expected 1..{MAX_LANES} robots side by side, got {lanes}")
        self.policy = policy
        self.lanes = lanes
        self.env = policy.make_env(num_envs=lanes, seed=seed, **LIVE_OVERRIDES)
        env = self.env
        if env.obs_dim != policy.actor.obs_dim or env.action_dim != policy.actor.action_dim:
            raise ValueError(f"policy: expected obs_dim {env.obs_dim} and action_dim {env.action_dim} of task "
                             f"{policy.task!r}, the checkpoint has {policy.actor.obs_dim} and "
                             f"{policy.actor.action_dim}")
        self.model: mujoco.MjModel = env.model
        self.num_objectives, self.num_constraints = env.num_objectives, env.num_constraints
        self.objective_names, self.constraint_names = tuple(env.objective_names), tuple(env.constraint_names)
        self.thresholds = np.asarray(env.constraint_thresholds, dtype=np.float64)
        self.control_dt = float(env.control_dt)
        vx, vy, yaw = (tuple(float(v) for v in r) for r in env.command_ranges)
        self.command_ranges = {"vx": vx, "vy": vy, "yaw": yaw}
        self.has_lateral = vy[0] != vy[1]
        self.lock = threading.RLock()
        # Lane k starts at preference corner/centre spread so side-by-side shows a trade-off out of the box.
        spread = [simplex.uniform(self.num_objectives)] + [np.eye(self.num_objectives)[i % self.num_objectives]
                                                           for i in range(MAX_LANES)]
        self.preferences = np.stack([spread[k] for k in range(lanes)])
        self.command = np.zeros(3)
        self.stand = False
        self.history: collections.deque[StepRecord] = collections.deque(maxlen=history_steps)
        self.events: collections.deque[str] = collections.deque(maxlen=20)
        self.resets = 0
        self.steps = 0
        self.version = 0  # changes whenever the robots' state does (step or reset): viewers redraw on change
        self.sim_time = 0.0
        self.datas = [mujoco.MjData(self.model) for _ in range(lanes)]  # kinematics only, for the scene
        self.obs = env.reset()
        self._apply_commands()
        self.last_actions = np.zeros((lanes, env.action_dim), dtype=np.float32)

    # ---- controls (any thread) ----
    def set_preference(self, lane: int, w: np.ndarray) -> np.ndarray:
        w = simplex.normalise(w)
        with self.lock:
            self.preferences[lane] = w
        return w

    def set_command(self, vx: float | None = None, vy: float | None = None, yaw: float | None = None,
                    stand: bool | None = None) -> None:
        with self.lock:
            for i, (value, key) in enumerate(((vx, "vx"), (vy, "vy"), (yaw, "yaw"))):
                if value is not None:
                    low, high = self.command_ranges[key]
                    self.command[i] = float(np.clip(value, low, high))
            if stand is not None:
                self.stand = bool(stand)
            self._apply_commands()

    def _apply_commands(self) -> None:
        command = np.zeros(3) if self.stand else self.command
        self.env.set_commands(np.tile(command.astype(np.float32), (self.lanes, 1)))

    def reset(self, note: str | None = None) -> None:
        with self.lock:
            self.obs = self.env.reset()
            self._apply_commands()
            self.history.clear()
            self.version += 1
            if note:
                self.events.append(note)

    # ---- the loop (one thread) ----
    def action_for(self, obs: np.ndarray, w: np.ndarray) -> np.ndarray:
        """The policy's deterministic action for one observation [obs_dim] at preference w [N]."""
        return self.policy.act(np.asarray(obs, dtype=np.float32)[None, :], np.asarray(w, dtype=np.float32)[None])[0]

    def step(self) -> StepRecord:
        """One control step of every lane. A physics blow-up or a bad action resets that robot and is reported in
        `events`; an exception from the env resets all robots. The loop itself never raises for physics."""
        # The whole step holds the lock: GUI threads that set commands or reset must not touch the env mid-step.
        with self.lock:
            w = self.preferences.astype(np.float32)
            command = np.array(self.env.commands, dtype=np.float64)
            try:
                actions = self.policy.act(self.obs, w)
                obs, objectives, costs, terminated, truncated, info = self.env.step(actions)
                self.obs = obs
            except (FloatingPointError, ValueError, RuntimeError) as exc:
                self.resets += 1
                self.reset(f"t={self.sim_time:.1f}s: simulation error ({type(exc).__name__}: {exc}); robots reset")
                objectives = np.zeros((self.lanes, self.num_objectives), np.float32)
                costs = np.zeros((self.lanes, self.num_constraints), np.float32)
                terminated = np.ones(self.lanes, bool)
                info = {}
                actions = np.zeros_like(self.last_actions)
        self.last_actions = actions
        for flag, what in (("physics_reset", "physics blew up"), ("invalid_action", "policy gave NaN/inf actions")):
            rows = np.flatnonzero(np.asarray(info.get(flag, np.zeros(self.lanes, bool))))
            for k in rows:
                self.resets += 1
                self.events.append(f"t={self.sim_time:.1f}s: robot {k + 1}: {what}; robot reset")
        fell = np.flatnonzero(np.asarray(terminated) & ~np.asarray(info.get("physics_reset", False))
                              & ~np.asarray(info.get("invalid_action", False)))
        for k in fell:
            self.events.append(f"t={self.sim_time:.1f}s: robot {k + 1} fell; reset")
        self.steps += 1
        self.version += 1
        self.sim_time += self.control_dt
        qpos, qvel = np.asarray(self.env.qpos, np.float64), np.asarray(self.env.qvel, np.float64)
        velocity = np.concatenate([terms.base_lin_vel(qpos, qvel)[:, :2], terms.base_ang_vel(qvel)[:, 2:3]], axis=1)
        record = StepRecord(self.sim_time, np.asarray(objectives, np.float64), np.asarray(costs, np.float64),
                            np.asarray(self.env.foot_contacts, bool).copy(),
                            np.asarray(self.env.stance_reference, bool).copy(), command, velocity,
                            np.asarray(info.get("power", np.zeros(self.lanes)), np.float64).copy())
        self.history.append(record)
        return record

    def qpos(self) -> np.ndarray:
        return np.array(self.env.qpos, dtype=np.float64)

    def kinematics(self) -> list[mujoco.MjData]:
        """MjData per lane with body poses of the current state (the scene streams these)."""
        qpos = self.qpos()
        for data, q in zip(self.datas, qpos):
            data.qpos[:] = q
            mujoco.mj_kinematics(self.model, data)
        return self.datas

    def constraint_means(self, seconds: float = 2.0) -> np.ndarray:
        """Mean cost per step over the last `seconds`, [lanes, M] (the thresholds are per-step means too)."""
        n = max(1, int(round(seconds / self.control_dt)))
        recent = list(self.history)[-n:]
        if not recent:
            return np.zeros((self.lanes, self.num_constraints))
        return np.mean([r.costs for r in recent], axis=0)


class Pacer:
    """Real-time pacing: how many control steps are due now at `speed` x real time (catching up at most `burst`)."""

    def __init__(self, control_dt: float, burst: int = 5) -> None:
        self.control_dt, self.burst = control_dt, burst
        self.speed = 1.0
        self._sim_budget = 0.0
        self._last = time.perf_counter()

    def due(self) -> int:
        now = time.perf_counter()
        self._sim_budget = min(self._sim_budget + (now - self._last) * self.speed, self.burst * self.control_dt)
        self._last = now
        steps = int(self._sim_budget / self.control_dt)
        self._sim_budget -= steps * self.control_dt
        return steps

    def wait(self) -> float:
        """Seconds until the next step is due."""
        return max(0.0, (self.control_dt - self._sim_budget) / max(self.speed, 1e-6))
