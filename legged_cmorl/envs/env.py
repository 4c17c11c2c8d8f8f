"""`LocomotionEnv`: B batched legged-robot envs on flat ground, with a task's N objectives and M constraint costs.

The env is a thin coordinator: `BatchPhysics` steps MuJoCo for all envs in one C call, the task's declared terms
(`envs.tasks`, registered in `terms`) compute objectives, costs and references as numpy functions of batched
state, in the declared order, and `ObservationBuilder` makes the observation. Nothing in
`step` loops over envs in Python. All randomness comes from one numpy Generator seeded at construction (or by
`reset(seed=...)`), consumed in the same order on every run (or, with `env_index_offset`, one Generator per env
seeded from (seed, offset + env index): `envs.streams`), and the physics batch is bit-identical at any thread
count, so a seed fixes every episode. `state_dict()` / `load_state_dict()` carry everything that decides the
future steps, so a training run resumes bit-exactly.
"""

from __future__ import annotations

from functools import cached_property
from typing import Any

import numpy as np

from legged_cmorl.envs import terms
from legged_cmorl.envs.config import TaskConfig, field_defaults, settled_overrides
from legged_cmorl.envs.mirror import Mirror, mirror_maps
from legged_cmorl.envs.observation import ObservationBuilder, ObsTerm, make_layout
from legged_cmorl.envs.physics import BatchPhysics, build_task_model, check_array, check_keys
from legged_cmorl.envs.streams import make_streams
from legged_cmorl.envs.tasks import TaskSpec
from legged_cmorl.robots.spec import RobotSpec

# Version of the `state_dict()` layout; load_state_dict refuses any other.
STATE_FORMAT = 1
_STATE_KEYS = {"format", "task", "num_envs", "config", "seed", "rng", "needs_reset", "episode_step", "commands",
               "last_action", "physics"}
_CADENCE_KEYS = {"gait_phase"}  # with `cadence_span` > 0 the clock is state of its own
_FADE_KEYS = {"batch_steps"}  # with `swing_fade` the swing share depends on how many steps the batch has taken
_NO_EFFECT = ("num_threads",)  # config fields a restored env may change: they do not alter any result
PHYSICS_BACKENDS = ("mujoco", "warp")  # `mujoco.batch` (physics.py) and MuJoCo Warp (physics_warp.py)
_DEFAULTS = field_defaults()  # what a saved config that lacks a newer field ran with


def _yaw_quat(yaw: np.ndarray) -> np.ndarray:
    out = np.zeros((len(yaw), 4))
    out[:, 0] = np.cos(yaw / 2)
    out[:, 3] = np.sin(yaw / 2)
    return out


class LocomotionEnv:
    """See docs/contracts.md ("Batched env") and docs/tasks.md for the definitions of every term."""

    def __init__(self, spec: TaskSpec, robot: RobotSpec, config: TaskConfig, num_envs: int, seed: int = 0,
                 env_index_offset: int | None = None, physics: str = "mujoco", device: str | None = None):
        """`env_index_offset` None: one random stream for the batch; an int: env i draws from its own stream,
        seeded from (seed, env_index_offset + i), so a batch split across processes steps as one (`envs.streams`).

        `physics`: "mujoco" (`mujoco.batch`, the default) or "warp" (MuJoCo Warp on `device`, Warp's default when
        None; needs the `warp` extra: docs/tasks.md, "Physics backends")."""
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs: expected a positive integer, got {num_envs!r}")
        if physics not in PHYSICS_BACKENDS:
            raise ValueError(f"physics: expected one of {list(PHYSICS_BACKENDS)}, got {physics!r}")
        if physics == "mujoco" and device is not None:
            raise ValueError(f"device: only physics='warp' takes a device, got {device!r}")
        self.task_spec = spec
        self.task = spec.name
        self.robot = robot
        self.config = config
        self.num_envs = int(num_envs)

        self.model, foot_adr, term_adr = build_task_model(robot)
        self.physics_dt = float(self.model.opt.timestep)
        self.control_dt = float(robot.control_dt)
        self.substeps = int(round(self.control_dt / self.physics_dt))
        self.max_episode_steps = int(round(config.episode_length_s / self.control_dt))
        self.physics_backend = physics
        if physics == "warp":
            from legged_cmorl.envs.physics_warp import WarpBatchPhysics  # optional dependency, imported on use

            self.physics = WarpBatchPhysics(self.model, robot, self.num_envs, self.substeps, foot_adr, term_adr,
                                            device=device)
        else:
            self.physics = BatchPhysics(self.model, robot, self.num_envs, self.substeps,
                                        config.resolved_threads(self.num_envs), foot_adr, term_adr)

        m = self.model
        joints = [m.joint(j) for j in robot.joint_names]
        self._qadr = np.array([int(j.qposadr[0]) for j in joints])
        self._vadr = np.array([int(j.dofadr[0]) for j in joints])
        self._jnt_range = np.array([j.range for j in joints], dtype=np.float64)
        self._jnt_limited = np.array([bool(m.jnt_limited[j.id]) for j in joints])
        self.default_pose = np.asarray(robot.default_pose, dtype=np.float64)
        self.num_joints = len(robot.joint_names)
        # With `cadence_span` > 0 the last action sets the gait clock's rate (`_advance_clock`).
        self._cadence_span = float(config.cadence_span)
        self.action_dim = self.num_joints + (1 if self._cadence_span > 0 else 0)
        self.obs_layout: tuple[ObsTerm, ...] = make_layout(self.num_joints, self.action_dim)
        self._obs = ObservationBuilder(self.obs_layout, self._qadr, self._vadr, self.default_pose)
        self.obs_dim = self._obs.dim

        self.objective_names: tuple[str, ...] = tuple(config.objectives)
        self._objective_terms = [terms.OBJECTIVES[n] for n in self.objective_names]
        self.num_objectives = len(self.objective_names)
        self.constraint_names: tuple[str, ...] = spec.constraint_names
        self._constraint_terms = [terms.CONSTRAINTS[n] for n in self.constraint_names]
        self.num_constraints = len(self.constraint_names)
        self.constraint_thresholds = np.array([spec.constraints[n] for n in self.constraint_names], dtype=np.float32)
        self.objective_bounds = np.array([t.bounds for t in self._objective_terms],
                                         dtype=np.float32)  # [N, 2] per-step (min, max)
        self.cost_bounds = np.array([t.bounds for t in self._constraint_terms], dtype=np.float32)  # [M, 2]

        # Initial state template: the "home" keyframe if there is one, else qpos0 with the default pose.
        qpos0 = m.key("home").qpos.copy() if self.physics.home_key >= 0 else m.qpos0.copy()
        qpos0[self._qadr] = self.default_pose
        self._qpos0 = qpos0
        self._phase_offsets = np.asarray(robot.gait.phase_offsets, dtype=np.float64)
        if config.swing_reference and not robot.gait.swing_pose:
            raise ValueError(f"swing_reference: robot {robot.name!r} declares no gait.swing_pose; expected 0")
        if config.swing_fade is not None and not config.swing_reference:
            raise ValueError("swing_fade: the swing reference is off (swing_reference 0); expected None")
        self._swing_pose = np.asarray(robot.gait.swing_pose, dtype=np.float64)  # [F, nu]; read only when on
        self.batch_steps = 0  # env.step calls since the env was made (times the swing fade)
        self._foot_geoms = np.array([m.geom(g).id for g in robot.foot_geoms])
        base = m.body(robot.base_body).id
        self._base_body = base
        self._robot_bodies = np.array([b for b in range(1, m.nbody) if m.body_rootid[b] == m.body_rootid[base]])
        self._nominal_mass = m.body_mass[self._robot_bodies].copy()
        self._nominal_inertia = m.body_inertia[self._robot_bodies].copy()
        self._friction0 = m.geom_friction[self._foot_geoms, 0].copy()

        cmd = spec.commands.overridden_by(config)
        self._cmd_ranges = np.array([cmd.lin_vel_x, cmd.lin_vel_y, cmd.yaw_rate], dtype=np.float64)
        self._stand_fraction = cmd.stand_fraction
        self._axis_zero_fraction = cmd.axis_zero_fraction
        self._resample_steps = max(1, int(round(cmd.resample_s / self.control_dt)))
        self._push_steps = int(round(config.push_interval_s / self.control_dt)) if config.push_interval_s > 0 else 0
        self._cos_fall = np.cos(np.radians(config.fall_tilt_deg))

        B = self.num_envs
        self.episode_step = np.zeros(B, dtype=np.int64)
        self._phase = np.zeros(B)  # the gait clock when the policy sets its rate; unused otherwise
        self._commands = np.zeros((B, 3))
        self._last_action = np.zeros((B, self.action_dim))
        self._all = np.arange(B)
        self._seed = seed
        self.streams = make_streams(seed, self.num_envs, env_index_offset)
        # Until reset(): every env in the un-noised initial pose, so state access works before the first episode.
        self.physics.reset(self._all.astype(np.int32), np.tile(self._qpos0, (B, 1)), np.zeros((B, m.nv)),
                           np.tile(self.default_pose, (B, 1)))
        self._needs_reset = True

    @property
    def rng(self) -> np.random.Generator:
        """The batch's one Generator (the default streams; per-env streams keep theirs in `streams.rngs`)."""
        if self.streams.per_env:
            raise AttributeError("rng: this env draws from per-env streams (env.streams.rngs)")
        return self.streams.rng

    # -- contract attributes ----------------------------------------------------------------------------------
    @property
    def qpos(self) -> np.ndarray:
        view = self.physics.qpos.view()
        view.flags.writeable = False
        return view

    @property
    def qvel(self) -> np.ndarray:
        view = self.physics.qvel.view()
        view.flags.writeable = False
        return view

    @property
    def commands(self) -> np.ndarray:
        return self._commands.astype(np.float32)

    @property
    def command_ranges(self) -> np.ndarray:
        """(low, high) of vx, vy and yaw rate that commands are sampled from, [3, 2]: the config's, else the task's."""
        return self._cmd_ranges.copy()

    @property
    def robot_mass(self) -> float:
        """Nominal mass of the robot (every body of the base's kinematic tree, before randomisation), kg."""
        return float(self._nominal_mass.sum())

    @property
    def stand_fraction(self) -> float:
        """Share of sampled commands that are stand commands (0, 0, 0): the task's, unless the config overrides it."""
        return float(self._stand_fraction)

    @cached_property
    def mirror(self) -> Mirror | None:
        """The left/right reflection of observation and action (None for a robot that is not its own mirror image),
        derived from the model on first use: only mirror-augmented training asks for it."""
        return mirror_maps(self.model, self.robot, self.obs_layout, self._qpos0,
                           extra_actions=self.action_dim - self.num_joints)

    @property
    def gait_phase(self) -> np.ndarray:
        if self._cadence_span > 0:
            return self._phase.copy()
        return terms.gait_phase(self.episode_step * self.control_dt, self.robot.gait.period_s)

    def _advance_clock(self, actions: np.ndarray) -> None:
        """With `cadence_span` s > 0: one control step of the clock at the rate the last action sets,
        (1 + s * clip(a, -1, 1)) / period."""
        if self._cadence_span > 0:
            rate = 1.0 + self._cadence_span * np.clip(actions[:, self.num_joints], -1.0, 1.0)
            self._phase = np.mod(self._phase + rate * self.control_dt / self.robot.gait.period_s, 1.0)

    @property
    def standing(self) -> np.ndarray:
        return self.is_stand_command(self._commands)

    def is_stand_command(self, commands: np.ndarray) -> np.ndarray:
        """Which (vx, vy, yaw_rate) rows [B, 3] this task treats as stand commands (all-stance reference), bool [B]."""
        return terms.is_standing(np.asarray(commands, dtype=np.float64), self.config.stand_threshold)

    @property
    def stance_reference(self) -> np.ndarray:
        return terms.stance_reference(self.gait_phase, self._phase_offsets, self.robot.gait.duty, self.standing)

    @property
    def overrides(self) -> dict[str, Any]:
        """The task config this env runs under now, as `make` overrides: `config.to_dict()`, with a swing fade
        replaced by the share it has reached (`settled_overrides`)."""
        return settled_overrides(self.config.to_dict(), self.batch_steps)

    @property
    def swing_share(self) -> float:
        """The share of gait.swing_pose the next step adds: swing_reference, faded along `swing_fade` if set."""
        return terms.faded_share(self.config.swing_reference, self.config.swing_fade, self.batch_steps)

    def joint_targets(self, actions: np.ndarray) -> np.ndarray:
        """Position targets [B, nu] for clipped float64 actions [B, nu] at the current clock: default pose +
        action_scale * action, plus the swing reference where the task turns it on."""
        targets = self.default_pose + self.robot.action_scale * actions[:, :self.num_joints]
        share = self.swing_share
        if share:
            lift = terms.swing_lift(self.gait_phase, self._phase_offsets, self.robot.gait.duty, self.standing)
            targets = targets + share * (lift @ self._swing_pose)
        return targets

    @property
    def foot_contacts(self) -> np.ndarray:
        return self.physics.foot_contacts_now()

    @property
    def last_action(self) -> np.ndarray:
        return self._last_action.astype(np.float32)

    # -- commands ---------------------------------------------------------------------------------------------
    def _sample_commands(self, ids: np.ndarray) -> None:
        low, high = self._cmd_ranges[:, 0], self._cmd_ranges[:, 1]
        cmd = low + (high - low) * self.streams.random(ids, (3,))
        stand = self.streams.random(ids) < self._stand_fraction
        cmd[stand] = 0.0
        if self._axis_zero_fraction > 0.0:  # drawn only when on, so the streams are unchanged with it off
            cmd[self.streams.random(ids, (3,)) < self._axis_zero_fraction] = 0.0
        # Commands too small to walk meaningfully become exact stand commands (all-stance reference).
        cmd[self.is_stand_command(cmd)] = 0.0
        self._commands[ids] = cmd

    def set_commands(self, commands: np.ndarray) -> None:
        """Set (vx, vy, yaw_rate) in the base frame for all envs: [B, 3], or [3] for every env."""
        c = np.asarray(commands, dtype=np.float64)
        if c.shape == (3,):
            c = np.broadcast_to(c, (self.num_envs, 3))
        if c.shape != (self.num_envs, 3) or not np.all(np.isfinite(c)):
            raise ValueError(f"commands: expected finite [{self.num_envs}, 3] or [3] (vx, vy, yaw_rate), "
                             f"got shape {np.shape(commands)}")
        self._commands[:] = c

    # -- state access -----------------------------------------------------------------------------------------
    def set_state(self, qpos: np.ndarray, qvel: np.ndarray, env_ids: np.ndarray | None = None) -> None:
        """Overwrite the simulation state of `env_ids` (all when None); rows of qpos [n, nq], qvel [n, nv]."""
        ids = self._all if env_ids is None else np.unique(np.asarray(env_ids, dtype=np.int64))
        if ids.size and (ids[0] < 0 or ids[-1] >= self.num_envs):
            raise ValueError(f"env_ids: expected indices in [0, {self.num_envs}), got {ids.tolist()}")
        qpos = np.broadcast_to(np.asarray(qpos, dtype=np.float64), (len(ids), self.model.nq))
        qvel = np.broadcast_to(np.asarray(qvel, dtype=np.float64), (len(ids), self.model.nv))
        if not (np.all(np.isfinite(qpos)) and np.all(np.isfinite(qvel))):
            raise ValueError("set_state: expected finite qpos and qvel")
        self.physics.set_state(ids.astype(np.int32), qpos, qvel)
        self._needs_reset = False

    def observe(self) -> np.ndarray:
        """The current observation of every env, float32 [B, obs_dim]."""
        return self._obs(self.physics.qpos, self.physics.qvel, self._commands, self._last_action, self.gait_phase)

    # -- reset ------------------------------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> np.ndarray:
        """Reset every env (re-seeding the generator if `seed` is given); returns obs [B, obs_dim]."""
        if seed is not None:
            self._seed = int(seed)
            self.streams = self.streams.reseeded(self._seed)
        self._reset_envs(self._all, new_commands=True)
        self._needs_reset = False
        return self.observe()

    def _reset_envs(self, ids: np.ndarray, new_commands: bool) -> None:
        n = len(ids)
        if n == 0:
            return
        cfg, rng = self.config, self.streams
        qpos = np.tile(self._qpos0, (n, 1))
        qvel = np.zeros((n, self.model.nv))
        if cfg.randomize:
            noise = rng.uniform(ids, -cfg.init_joint_noise, cfg.init_joint_noise, (self.num_joints,))
            joints = self.default_pose + noise
            lo, hi = self._jnt_range[:, 0], self._jnt_range[:, 1]
            qpos[:, self._qadr] = np.where(self._jnt_limited, np.clip(joints, lo, hi), joints)
            qvel[:, 0:6] = rng.uniform(ids, -cfg.init_vel_noise, cfg.init_vel_noise, (6,))
            if cfg.init_random_yaw:
                qpos[:, 3:7] = _yaw_quat(rng.uniform(ids, -np.pi, np.pi))
            self._randomize_model(ids)
        ctrl = np.tile(self.default_pose, (n, 1))
        self.physics.reset(ids.astype(np.int32), qpos, qvel, ctrl)
        self.episode_step[ids] = 0
        self._phase[ids] = 0.0
        self._last_action[ids] = 0.0
        if new_commands:
            self._sample_commands(ids)

    def _randomize_model(self, ids: np.ndarray) -> None:
        cfg, rng = self.config, self.streams
        ids32 = ids.astype(np.int32)
        mu = rng.uniform(ids, *cfg.friction_range)
        self.physics.set_geom_friction(ids32, self._foot_geoms, mu)
        scale = rng.uniform(ids, *cfg.link_mass_scale, (len(self._robot_bodies),))
        mass = self._nominal_mass * scale
        base_col = int(np.flatnonzero(self._robot_bodies == self._base_body)[0])
        added = rng.uniform(ids, *cfg.base_mass_add_kg)
        mass[:, base_col] = np.maximum(mass[:, base_col] + added, 0.1 * self._nominal_mass[base_col])
        ratio = mass / self._nominal_mass
        inertia = self._nominal_inertia[None] * ratio[:, :, None]  # uniform density change: inertia ~ mass
        self.physics.set_body_mass(ids32, self._robot_bodies, mass, inertia)

    # -- step -------------------------------------------------------------------------------------------------
    def step(self, actions: np.ndarray):
        """Apply actions [B, action_dim] for one control step; see docs/contracts.md for the returned tuple."""
        if self._needs_reset:
            self.reset()
        a = np.asarray(actions)
        if a.shape != (self.num_envs, self.action_dim):
            raise ValueError(f"actions: expected shape ({self.num_envs}, {self.action_dim}), got {a.shape}")
        a = a.astype(np.float64)
        invalid = ~np.isfinite(a).all(axis=1)
        if invalid.any():
            a[invalid] = 0.0
        clip = self.config.action_clip
        np.clip(a, -clip, clip, out=a)

        phys = self.physics
        phys.ctrl[:] = self.joint_targets(a)
        if self._push_steps and self.config.randomize:
            self._push()
        res = phys.step()
        self.episode_step += 1
        self.batch_steps += 1
        self._advance_clock(a)

        qpos, qvel = phys.qpos, phys.qvel
        ctx = terms.StepContext(
            qpos=qpos, qvel=qvel, lin_vel_b=terms.base_lin_vel(qpos, qvel), ang_vel_b=terms.base_ang_vel(qvel),
            commands=self._commands, power=res.power, action=a, last_action=self._last_action,
            foot_contacts=res.foot_contacts, stance_reference=self.stance_reference, config=self.config,
            robot=self.robot)
        objectives = np.empty((self.num_envs, self.num_objectives), dtype=np.float32)
        for i, term in enumerate(self._objective_terms):
            objectives[:, i] = term.fn(ctx)
        costs = np.empty((self.num_envs, self.num_constraints), dtype=np.float32)
        for k, term in enumerate(self._constraint_terms):
            costs[:, k] = term.fn(ctx)

        up_z = -terms.projected_gravity(qpos[:, 3:7])[:, 2]
        fell = res.termination_contact | (up_z < self._cos_fall) | (qpos[:, 2] < self.robot.fall_height)
        unstable = res.unstable
        if unstable.any():  # a blown-up state measures nothing: the worst bound of every objective and cost
            objectives[unstable] = self.objective_bounds[:, 0]
            costs[unstable] = self.cost_bounds[:, 1]
        terminated = fell | invalid | unstable
        truncated = (self.episode_step >= self.max_episode_steps) & ~terminated

        self._last_action = a
        if self.config.resample_commands:
            due = (self.episode_step % self._resample_steps == 0) & ~(terminated | truncated)
            if due.any():
                self._sample_commands(np.flatnonzero(due))

        ended = terminated | truncated
        if unstable.any():
            phys.qpos[unstable] = np.nan_to_num(phys.qpos[unstable], nan=0.0, posinf=0.0, neginf=0.0)
            phys.qvel[unstable] = 0.0
        obs = self.observe()
        final_obs = obs.copy()
        if ended.any():
            ids = np.flatnonzero(ended)
            # Frozen commands (resample_commands=False: evaluation, explorer) survive the automatic reset.
            self._reset_envs(ids, new_commands=self.config.resample_commands)
            obs[ids] = self._obs(phys.qpos[ids], phys.qvel[ids], self._commands[ids], self._last_action[ids],
                                 self.gait_phase[ids])
            if unstable.any():
                final_obs[unstable] = obs[unstable]
        info = {"final_obs": final_obs, "time_outs": truncated.copy(), "invalid_action": invalid,
                "physics_reset": unstable, "power": res.power.astype(np.float32)}
        return obs, objectives, costs, terminated, truncated, info

    def _push(self) -> None:
        due = (self.episode_step > 0) & (self.episode_step % self._push_steps == 0)
        if due.any():
            ids = np.flatnonzero(due)
            kick = self.streams.uniform(ids, -self.config.push_vel, self.config.push_vel, (2,))
            self.physics.qvel[ids, 0:2] += kick

    # -- exact resume -----------------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Everything that decides the future steps, as numpy arrays and JSON-able values (`torch.save` stores it).

        That is the generator, the episode step counters (which also time the gait phase, the command resamples
        and the pushes), the commands, the last actions, and the physics batch (`BatchPhysics.state_dict`: every
        env's MuJoCo state row with its solver warm-start, and the randomised model fields). A fresh env of the same
        task, overrides and num_envs that loads it steps exactly as this one would (docs/training.md).
        """
        return {
            "format": STATE_FORMAT,
            "task": self.task,
            "num_envs": self.num_envs,
            "config": self.config.to_dict(),
            "seed": self._seed,
            "rng": self.streams.state(),
            "needs_reset": self._needs_reset,
            "episode_step": self.episode_step.copy(),
            "commands": self._commands.copy(),
            "last_action": self._last_action.copy(),
            "physics": self.physics.state_dict(),
            **({"gait_phase": self._phase.copy()} if self._cadence_span > 0 else {}),
            **({"batch_steps": self.batch_steps} if self.config.swing_fade is not None else {}),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore `state_dict()` of an env with this task, overrides and num_envs; ValueError naming a bad field.

        Every field is checked before anything changes, so a refused state leaves this env as it was (the one
        check after the change is the physics' bit-for-bit check of the re-derived model constants).
        """
        optional = (_CADENCE_KEYS if self._cadence_span > 0 else set()) | (
            _FADE_KEYS if self.config.swing_fade is not None else set())
        check_keys(state, _STATE_KEYS | optional, "env_state")
        if state["format"] != STATE_FORMAT:
            raise ValueError(f"env_state.format: expected {STATE_FORMAT}, got {state['format']!r}")
        if state["task"] != self.task:
            raise ValueError(f"env_state.task: expected {self.task!r} (this env), got {state['task']!r}")
        if state["num_envs"] != self.num_envs:
            raise ValueError(f"env_state.num_envs: expected {self.num_envs} (this env), got {state['num_envs']!r}")
        mine = self.config.to_dict()
        theirs = state["config"]
        if not isinstance(theirs, dict):
            raise ValueError(f"env_state.config: expected the task config as a dict, got {type(theirs).__name__}")
        for key in sorted(set(mine) | set(theirs)):
            # a field the saved config lacks was added since, and the saved env ran at its default
            if key not in _NO_EFFECT and mine.get(key) != theirs.get(key, _DEFAULTS.get(key)):
                raise ValueError(f"env_state.config.{key}: expected {mine.get(key)!r} (this env), "
                                 f"got {theirs.get(key)!r}")
        streams = self.streams.restored(state["rng"], "env_state.rng")
        if not isinstance(state["needs_reset"], (bool, np.bool_)):
            raise ValueError(f"env_state.needs_reset: expected true or false, got {state['needs_reset']!r}")
        if isinstance(state["seed"], bool) or not isinstance(state["seed"], (int, np.integer)):
            raise ValueError(f"env_state.seed: expected an integer, got {state['seed']!r}")
        B = self.num_envs
        steps = check_array(state["episode_step"], "env_state.episode_step", (B,), np.integer)
        if np.any(steps < 0) or np.any(steps > self.max_episode_steps):
            raise ValueError(f"env_state.episode_step: expected counts in [0, {self.max_episode_steps}]")
        commands = check_array(state["commands"], "env_state.commands", (B, 3), np.floating)
        last_action = check_array(state["last_action"], "env_state.last_action", (B, self.action_dim), np.floating)
        if not (np.all(np.isfinite(commands)) and np.all(np.isfinite(last_action))):
            raise ValueError("env_state.commands / last_action: expected finite values")
        batch_steps = self.batch_steps
        if self.config.swing_fade is not None:
            batch_steps = state["batch_steps"]
            if isinstance(batch_steps, bool) or not isinstance(batch_steps, (int, np.integer)) or batch_steps < 0:
                raise ValueError(f"env_state.batch_steps: expected an integer >= 0, got {batch_steps!r}")
        phase = None
        if self._cadence_span > 0:
            phase = check_array(state["gait_phase"], "env_state.gait_phase", (B,), np.floating)
            if not np.all((phase >= 0.0) & (phase < 1.0)):
                raise ValueError("env_state.gait_phase: expected phases in [0, 1)")

        self.physics.load_state_dict(state["physics"], "env_state.physics")
        self.streams = streams
        self._seed = int(state["seed"])
        self._needs_reset = bool(state["needs_reset"])
        self.episode_step[:] = steps  # in place: wrappers may hold these arrays
        self._commands[:] = commands
        self._last_action = last_action.astype(np.float64)  # step() rebinds it too
        if phase is not None:
            self._phase = phase.astype(np.float64)
        self.batch_steps = int(batch_steps)

    def close(self) -> None:
        self.physics = None  # releases the batch's thread pool
