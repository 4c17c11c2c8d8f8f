"""The policy observation: a pure function of (qpos, qvel, command, last action, gait phase).

The base's linear velocity is observed (as legged_gym and MuJoCo Playground's joystick tasks do; on hardware a
state estimator provides it): without it a policy must infer its own speed from one step of joint velocities, and
stock PPO on velocity tracking alone then learned one gait whatever the command (docs/tasks.md).

A robot's computer rebuilds it from its own sensors and `policy.json` alone (docs/tasks.md gives each term's
formula): obs = concat(raw_term_1, raw_term_2, ...) * scale, term by term in `obs_layout` order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from legged_cmorl.envs.terms import base_ang_vel, base_lin_vel, projected_gravity


@dataclass(frozen=True)
class ObsTerm:
    name: str
    start: int
    stop: int
    scale: tuple[float, ...]  # one per element, obs[start:stop] = raw * scale


# name, size function (of the number of joints), per-element scale
_TERMS: tuple[tuple[str, str, float | tuple[float, ...]], ...] = (
    ("base_lin_vel", "3", 2.0),  # m/s, base frame
    ("base_ang_vel", "3", 0.25),  # rad/s, body frame (gyro)
    ("projected_gravity", "3", 1.0),  # unit vector, body frame
    ("command", "3", (2.0, 2.0, 0.25)),  # vx, vy (m/s), yaw rate (rad/s)
    ("joint_pos", "J", 1.0),  # rad, q - default_pose
    ("joint_vel", "J", 0.05),  # rad/s
    ("last_action", "A", 1.0),  # the previous (clipped) action
    ("gait_phase", "2", 1.0),  # sin(2 pi phase), cos(2 pi phase)
)


def make_layout(num_joints: int, num_actions: int | None = None) -> tuple[ObsTerm, ...]:
    """The observation's terms for a robot of `num_joints` and a policy of `num_actions` (default: one per joint)."""
    sizes = {"J": num_joints, "A": num_joints if num_actions is None else num_actions}
    layout, start = [], 0
    for name, size_code, scale in _TERMS:
        size = sizes[size_code] if size_code in sizes else int(size_code)
        scales = tuple(float(s) for s in scale) if isinstance(scale, tuple) else (float(scale),) * size
        layout.append(ObsTerm(name, start, start + size, scales))
        start += size
    return tuple(layout)


class ObservationBuilder:
    """Computes the observation of a batch; holds the index arrays and the flat scale vector."""

    def __init__(self, layout: tuple[ObsTerm, ...], qpos_index, qvel_index, default_pose: np.ndarray):
        self.layout = layout
        self.dim = layout[-1].stop
        self.scale = np.concatenate([np.asarray(t.scale) for t in layout])
        self._qpos_index = qpos_index
        self._qvel_index = qvel_index
        self._default = np.asarray(default_pose, dtype=np.float64)

    def __call__(self, qpos: np.ndarray, qvel: np.ndarray, commands: np.ndarray, last_action: np.ndarray,
                 phase: np.ndarray) -> np.ndarray:
        """float32 [B, dim]; the B rows of each input are one env each."""
        n = qpos.shape[0]
        raw = np.empty((n, self.dim), dtype=np.float64)
        angle = 2.0 * np.pi * phase
        parts = (
            base_lin_vel(qpos, qvel),
            base_ang_vel(qvel),
            projected_gravity(qpos[:, 3:7]),
            commands,
            qpos[:, self._qpos_index] - self._default,
            qvel[:, self._qvel_index],
            last_action,
            np.stack([np.sin(angle), np.cos(angle)], axis=1),
        )
        for term, part in zip(self.layout, parts):
            raw[:, term.start:term.stop] = part
        raw *= self.scale
        return raw.astype(np.float32)
