"""The left/right mirror image of a locomotion state, as signed permutations of observation and action.

Reflecting the world in the robot's sagittal (x-z) plane, y -> -y, maps a state of a left/right symmetric robot
onto another state of the same robot: every left joint takes its right twin's place, and the task (objectives,
constraints, gait reference) scores the two alike. Term by term the observation becomes:

- linear velocity and projected gravity (vectors): y negated;
- angular velocity (a pseudo-vector): x and z negated;
- command (vx, vy, yaw rate): vy and yaw rate negated;
- joint position, joint velocity, last action: each joint's value moves to its twin, negated for a joint whose
  reflected axis is its twin's axis (roll and yaw joints: M R(a, q) M = R(M a, -q)), kept for one whose reflected
  axis points against its twin's (pitch joints);
- gait clock: the reflected state has each foot's twin at the foot's phase, which the one global clock reaches
  shifted by half a period for the trot and the alternating biped gait (sin and cos negated), or unshifted for a
  gait whose twins share a phase.

The maps are derived from the MuJoCo model in its default pose, not listed by hand: a joint's twin is the joint
whose anchor is the reflection of its anchor, with a parallel or anti-parallel reflected axis. A robot, gait or
observation without that structure has no mirror (`mirror_maps` returns None).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from legged_cmorl.envs.observation import ObsTerm
from legged_cmorl.robots.spec import RobotSpec

_REFLECT = np.array([1.0, -1.0, 1.0])
_TOL = 1e-6  # m, unit-vector components, gait phases: the robots are mirrored to float precision (test_robots)
# the reflection of each three-component observation term: (index, sign)
_VECTOR_TERMS = {
    "base_lin_vel": ((0, 1, 2), (1.0, -1.0, 1.0)),  # a vector: y negated
    "base_ang_vel": ((0, 1, 2), (-1.0, 1.0, -1.0)),  # a pseudo-vector: x and z negated
    "projected_gravity": ((0, 1, 2), (1.0, -1.0, 1.0)),
    "command": ((0, 1, 2), (1.0, -1.0, -1.0)),  # vx, vy, yaw rate
}


@dataclass(frozen=True)
class SignedPermutation:
    """y = x[..., index] * sign: a reflection of a vector, the same for numpy arrays and torch tensors."""

    index: tuple[int, ...]
    sign: tuple[float, ...]

    def __post_init__(self) -> None:
        n = len(self.index)
        if len(self.sign) != n or sorted(self.index) != list(range(n)) or any(abs(s) != 1.0 for s in self.sign):
            raise ValueError(f"expected a permutation of range({n}) and signs of +-1, got {self.index}, {self.sign}")

    def __call__(self, x):
        sign = self.sign
        if not isinstance(x, np.ndarray):  # a torch tensor: signs on its device and dtype
            sign = x.new_tensor(sign)
        return x[..., list(self.index)] * sign

    def is_involution(self) -> bool:
        """Reflecting twice gives the identity."""
        return all(self.index[j] == i and self.sign[j] == self.sign[i] for i, j in enumerate(self.index))


@dataclass(frozen=True)
class Mirror:
    """The reflection y -> -y of one task's observation and action vectors."""

    obs: SignedPermutation
    action: SignedPermutation


def required_mirror(env: Any, setting: str) -> Mirror:
    """`env.mirror`, for a `setting` that needs it: ValueError naming the setting for an env without one (a robot
    that is not its own mirror image, or a task with no `mirror` at all, such as an MO-Gymnasium env)."""
    mirror = getattr(env, "mirror", None)
    if mirror is None:
        raise ValueError(f"{setting}: this env has no left/right mirror map (`env.mirror`: a locomotion task on a "
                         "robot that is its own mirror image has one)")
    return mirror


def _posed(model: mujoco.MjModel, qpos: np.ndarray) -> mujoco.MjData:
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    return data


def _twin(points: np.ndarray) -> np.ndarray | None:
    """For each point [n, 3], the index of the point at its reflection; None if one has no twin."""
    twins = []
    for p in points:
        dist = np.linalg.norm(points - p * _REFLECT, axis=1)
        j = int(np.argmin(dist))
        if dist[j] > _TOL:
            return None
        twins.append(j)
    return np.asarray(twins) if sorted(twins) == list(range(len(points))) else None


def joint_mirror(model: mujoco.MjModel, robot: RobotSpec, qpos: np.ndarray) -> SignedPermutation | None:
    """The joints' reflection (action order) in the pose `qpos` (a mirror-symmetric one: the default pose)."""
    return _joint_mirror(model, robot, _posed(model, qpos))


def _joint_mirror(model: mujoco.MjModel, robot: RobotSpec, data: mujoco.MjData) -> SignedPermutation | None:
    ids = [model.joint(name).id for name in robot.joint_names]
    if any(model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE for j in ids):
        return None
    anchors, axes = data.xanchor[ids], data.xaxis[ids]
    twins, signs = [], []
    for anchor, axis in zip(anchors, axes):
        # a joint's twin sits at its reflected anchor (joints may share an anchor: then their axes differ)
        found = [(j, 1.0 if np.allclose(axis * _REFLECT, -axes[j], atol=_TOL) else -1.0)  # M R(a, q) M = R(M a, -q)
                 for j in range(len(ids))
                 if np.allclose(anchors[j], anchor * _REFLECT, atol=_TOL)
                 and abs(abs(float(np.dot(axis * _REFLECT, axes[j]))) - 1.0) < _TOL]
        if len(found) != 1:
            return None
        twins.append(found[0][0])
        signs.append(found[0][1])
    if sorted(twins) != list(range(len(ids))):
        return None
    pose = data.qpos[[model.jnt_qposadr[j] for j in ids]]
    if not np.allclose(pose, np.asarray(signs) * pose[twins], atol=_TOL):
        return None  # the pose is not its own reflection
    return SignedPermutation(tuple(int(j) for j in twins), tuple(signs))


def _gait_clock_sign(model: mujoco.MjModel, robot: RobotSpec, data: mujoco.MjData) -> float | None:
    """-1 if the twins' feet are half a gait period apart, +1 if in phase, None otherwise (or no foot twins)."""
    twins = _twin(data.geom_xpos[[model.geom(g).id for g in robot.foot_geoms]])
    if twins is None:
        return None
    offsets = np.asarray(robot.gait.phase_offsets, dtype=np.float64)
    shift = np.mod(offsets - offsets[twins], 1.0)
    for value, sign in ((0.0, 1.0), (0.5, -1.0)):
        gap = np.abs(shift - value)
        if np.all(np.minimum(gap, 1.0 - gap) < _TOL):
            return sign
    return None


def mirror_maps(model: mujoco.MjModel, robot: RobotSpec, layout: tuple[ObsTerm, ...],
                qpos: np.ndarray, extra_actions: int = 0) -> Mirror | None:
    """The observation and action reflections of a robot in its default pose `qpos`, or None where it has none.

    `extra_actions` actions follow the joints' and are their own reflection (the gait clock's rate: the mirrored
    robot walks at the same cadence)."""
    data = _posed(model, qpos)
    joints = _joint_mirror(model, robot, data)
    clock = _gait_clock_sign(model, robot, data)
    if joints is None or clock is None:
        return None
    n = len(joints.index)
    actions = SignedPermutation(joints.index + tuple(range(n, n + extra_actions)),
                                joints.sign + (1.0,) * extra_actions)
    fixed = {**_VECTOR_TERMS, "gait_phase": ((0, 1), (clock, clock)),
             "last_action": (actions.index, actions.sign)}
    per_joint = (joints.index, joints.sign)
    index: list[int] = []
    sign: list[float] = []
    for term in layout:
        if term.name in fixed:
            part = fixed[term.name]
        elif term.name in ("joint_pos", "joint_vel"):
            part = per_joint
        else:
            return None  # a term whose reflection is not known
        if len(part[0]) != term.stop - term.start:
            return None
        index.extend(term.start + i for i in part[0])
        sign.extend(part[1])
    return Mirror(SignedPermutation(tuple(index), tuple(sign)), actions)
