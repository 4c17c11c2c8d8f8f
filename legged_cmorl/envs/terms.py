"""Task terms as pure numpy functions of batched state: objectives, costs, observations, gait reference, power.

Every function takes arrays with a leading batch axis B and returns arrays with that axis, with no MuJoCo objects
and no Python loop over envs, so the same code serves the CPU batch today and a GPU backend later, and each term can
be unit-tested on synthetic arrays. MuJoCo conventions: quaternions are (w, x, y, z); a free joint's qvel[0:3] is
the world-frame linear velocity and qvel[3:6] the body-frame angular velocity.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # annotations only: the config module validates objective names against this one
    from legged_cmorl.envs.config import TaskConfig
    from legged_cmorl.robots.spec import RobotSpec

# ---------------------------------------------------------------------------------------------------------------
# Frames


def quat_rotate_inverse(quat: np.ndarray, vec: np.ndarray) -> np.ndarray:
    """Express world vectors `vec` [B, 3] in the frames of unit quaternions `quat` [B, 4] (w, x, y, z): R(q)^T v.

    Rotating v by (w, u) is v + w t + u x t with t = 2 u x v; the inverse uses the conjugate (w, -u). Two cross
    products per row are cheaper than building B rotation matrices.
    """
    w = quat[:, :1]
    u = -quat[:, 1:4]  # the conjugate rotates world -> body
    t = 2.0 * np.cross(u, vec)
    return vec + w * t + np.cross(u, t)


def projected_gravity(quat: np.ndarray) -> np.ndarray:
    """The unit gravity direction (0, 0, -1) in the base frame, [B, 3]; (0, 0, -1) when upright."""
    # R^T e_z is the third row of R, written out for (w, x, y, z).
    w, x, y, z = quat[:, 0], quat[:, 1], quat[:, 2], quat[:, 3]
    out = np.empty((quat.shape[0], 3), dtype=quat.dtype)
    out[:, 0] = -2.0 * (x * z - w * y)
    out[:, 1] = -2.0 * (y * z + w * x)
    out[:, 2] = -(1.0 - 2.0 * (x * x + y * y))
    return out


def tilt_deg(quat: np.ndarray) -> np.ndarray:
    """Angle between the base's z axis and the world's vertical, degrees [B] (0 upright, 90 on its side)."""
    up_z = -projected_gravity(quat)[:, 2]
    return np.degrees(np.arccos(np.clip(up_z, -1.0, 1.0)))


def base_lin_vel(qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
    """Linear velocity of the free-floating base in its own frame, [B, 3]."""
    return quat_rotate_inverse(qpos[:, 3:7], qvel[:, 0:3])


def base_ang_vel(qvel: np.ndarray) -> np.ndarray:
    """Angular velocity of the base in its own frame (what a gyro reads), [B, 3]: MuJoCo stores it so already."""
    return qvel[:, 3:6]


# ---------------------------------------------------------------------------------------------------------------
# Gait reference


def gait_phase(episode_time: np.ndarray, period_s: float) -> np.ndarray:
    """Phase of the gait clock in [0, 1), [B]: (t / period) mod 1, t the time since the episode started."""
    return np.mod(episode_time / period_s, 1.0)


def stance_reference(phase: np.ndarray, phase_offsets: np.ndarray, duty: float, standing: np.ndarray) -> np.ndarray:
    """Which feet should be on the ground, bool [B, F].

    Foot f is in stance while ((phase + offset_f) mod 1) < duty; envs told to stand (`standing` [B]) keep every
    foot in stance.
    """
    local = np.mod(phase[:, None] + np.asarray(phase_offsets)[None, :], 1.0)
    return (local < duty) | standing[:, None]


def swing_lift(phase: np.ndarray, phase_offsets: np.ndarray, duty: float, standing: np.ndarray) -> np.ndarray:
    """How far each foot is through its swing, float [B, F]: sin(pi s) with s in [0, 1) the share of the swing
    phase ((phase + offset_f) mod 1 in [duty, 1)) gone by, 0 in stance and for envs told to stand."""
    local = np.mod(phase[:, None] + np.asarray(phase_offsets)[None, :], 1.0)
    lift = np.sin(np.pi * np.clip((local - duty) / (1.0 - duty), 0.0, 1.0))
    return np.where((local < duty) | standing[:, None], 0.0, lift)


def faded_share(share: float, fade: tuple[int, int] | None, steps: int) -> float:
    """`share` until `steps` reaches fade[0], then linearly down to 0 at fade[1] and 0 after; `share` when `fade`
    is None."""
    if fade is None:
        return float(share)
    start, end = fade
    return float(share) * min(1.0, max(0.0, (end - steps) / (end - start)))


def is_standing(commands: np.ndarray, threshold: float) -> np.ndarray:
    """An env is told to stand when |v_xy command| < threshold and |yaw-rate command| < threshold, bool [B]."""
    return (np.hypot(commands[:, 0], commands[:, 1]) < threshold) & (np.abs(commands[:, 2]) < threshold)


# ---------------------------------------------------------------------------------------------------------------
# Objectives (higher is better, bounded per step)


def tracking_error_sq(lin_vel_b: np.ndarray, ang_vel_b: np.ndarray, commands: np.ndarray) -> tuple[np.ndarray, ...]:
    """(|v_xy - v_cmd|^2, (w_z - w_cmd)^2) per env, base-frame velocities against (vx, vy, yaw_rate) commands."""
    err_lin = np.sum(np.square(lin_vel_b[:, :2] - commands[:, :2]), axis=1)
    err_yaw = np.square(ang_vel_b[:, 2] - commands[:, 2])
    return err_lin, err_yaw


def kernel_widths(commands: np.ndarray, sigma2: float, floor: float) -> tuple[np.ndarray, np.ndarray]:
    """(linear, yaw) widths of the tracking kernels per env with a `floor` in (0, 1]: `sigma2 * clip(|cmd|, floor,
    1)^2` per part (|v_xy cmd| in m/s, |yaw cmd| in rad/s).

    The shrinking width makes a miss cost the same share of the command below 1 m/s (1 rad/s): with one width,
    standing still scores exp(-|cmd|^2 / sigma2) of the maximum, 0.78 at 0.25 m/s against 0.02 at 1 m/s, so slow
    commands teach walking little. At 1 m/s and faster the width is `sigma2`.
    """
    lin = np.clip(np.hypot(commands[:, 0], commands[:, 1]), floor, 1.0)
    yaw = np.clip(np.abs(commands[:, 2]), floor, 1.0)
    return sigma2 * np.square(lin), sigma2 * np.square(yaw)


def velocity_tracking(lin_vel_b: np.ndarray, ang_vel_b: np.ndarray, commands: np.ndarray, sigma2: float = 0.25,
                      floor: float | None = None) -> np.ndarray:
    """exp(-|v_xy - v_cmd|^2 / s_lin) + 0.5 exp(-(w_z - w_cmd)^2 / s_yaw), in (0, 1.5]; base-frame velocities.
    Without a floor both widths are `sigma2`; with one, `kernel_widths(commands, sigma2, floor)`."""
    err_lin, err_yaw = tracking_error_sq(lin_vel_b, ang_vel_b, commands)
    if floor is None:
        return np.exp(-err_lin / sigma2) + 0.5 * np.exp(-err_yaw / sigma2)
    width_lin, width_yaw = kernel_widths(commands, sigma2, floor)
    return np.exp(-err_lin / width_lin) + 0.5 * np.exp(-err_yaw / width_yaw)


def joint_power(actuator_force: np.ndarray, joint_vel: np.ndarray) -> np.ndarray:
    """Mechanical power sum_j |tau_j * qdot_j| in W, averaged over the substeps of a control step.

    actuator_force, joint_vel: [B, S, J] (S substeps) or [B, J], force and velocity of the same instant (the
    physics pairs each substep's actuator force with the joint velocity it was computed from).
    """
    power = np.sum(np.abs(actuator_force * joint_vel), axis=-1)
    return power.mean(axis=1) if power.ndim == 2 else power


def energy_efficiency(power: np.ndarray, power_scale: float, lin_vel_b: np.ndarray, ang_vel_b: np.ndarray,
                      commands: np.ndarray, sigma2: float, speed_floor: float | None = None) -> np.ndarray:
    """Efficiency of doing what was commanded: exp(-power / power_scale - tracking error / sigma2), in (0, 1].

    The error is |v_xy - v_cmd|^2 + (w_z - w_cmd)^2 over one width `sigma2` at every command (the tracking
    objective may narrow its own with the command; this one stays loose, so the slider's frugal end can give up
    speed). Power alone would make standing still this objective's optimum whatever the command, so the slider's
    energy end would stand; with the error in, the energy end follows the command loosely and cheaply: it gives up
    speed only where a watt saved is worth more than the tracking lost (log-derivatives: d error / sigma2 against
    d power / power_scale). A stand command (all zeros) asks for standing still at the least power.

    With a `speed_floor` the charge is power per unit of speed, power / (power_scale max(|v_xy|, speed_floor)), a
    cost of transport: on a gait whose power falls more slowly than its speed, walking slower no longer pays.
    """
    err_lin, err_yaw = tracking_error_sq(lin_vel_b, ang_vel_b, commands)
    if speed_floor is not None:
        power_scale = power_scale * np.maximum(np.linalg.norm(lin_vel_b[:, :2], axis=1), speed_floor)
    return np.exp(-power / power_scale - (err_lin + err_yaw) / sigma2)


def smoothness(action: np.ndarray, last_action: np.ndarray, scale: float) -> np.ndarray:
    """exp(-mean_j (a_j - a_prev_j)^2 / scale), in (0, 1]: penalises the action rate."""
    return np.exp(-np.mean(np.square(action - last_action), axis=1) / scale)


# ---------------------------------------------------------------------------------------------------------------
# Costs (in [0, 1] per step)


def foot_contact_cost(contacts: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Fraction of feet whose contact state disagrees with the stance reference, [B] in [0, 1]."""
    return np.mean(contacts != reference, axis=1)


def balance_cost(quat: np.ndarray, max_tilt_deg: float) -> np.ndarray:
    """1 while the base tilts more than max_tilt_deg from upright, else 0."""
    # cos is monotone on [0, 180]: tilt > max  <=>  up_z < cos(max); avoids arccos on the hot path.
    up_z = -projected_gravity(quat)[:, 2]
    return (up_z < np.cos(np.radians(max_tilt_deg))).astype(np.float64)


def height_cost(base_z: np.ndarray, min_height: float) -> np.ndarray:
    """1 while the base is lower than min_height (flat floor at z = 0), else 0."""
    return (base_z < min_height).astype(np.float64)


# ---------------------------------------------------------------------------------------------------------------
# Registries: a task declares its objectives and constraints by name (`envs.tasks`); the env evaluates the named
# terms in the declared order, and the algorithm only ever sees the resulting [B, N] and [B, M] arrays.


@dataclass(frozen=True, slots=True)
class StepContext:
    """What a registered term may read after a control step: the state at its end, arrays with batch axis B."""

    qpos: np.ndarray  # [B, nq]
    qvel: np.ndarray  # [B, nv]
    lin_vel_b: np.ndarray  # [B, 3] base linear velocity in the base frame
    ang_vel_b: np.ndarray  # [B, 3] base angular velocity in the base frame
    commands: np.ndarray  # [B, 3] (vx, vy, yaw_rate)
    power: np.ndarray  # [B] W, `joint_power` over the step's substeps
    action: np.ndarray  # [B, J] this step's action, clipped
    last_action: np.ndarray  # [B, J] the previous step's
    foot_contacts: np.ndarray  # bool [B, F] during the last substep
    stance_reference: np.ndarray  # bool [B, F] the gait reference
    config: TaskConfig  # the resolved task settings (objective scales, ...)
    robot: RobotSpec  # the robot's own limits (min_height, max_tilt_deg, ...)


@dataclass(frozen=True)
class Term:
    """A registered objective or constraint cost: its function of the step and its per-step (low, high) bounds.

    The bounds are a property of the function (every term is bounded per step by construction); evaluation
    normalises fronts with the objectives' bounds, and a physics blow-up scores the objectives' lows and the
    costs' highs.
    """

    fn: Callable[[StepContext], np.ndarray]
    bounds: tuple[float, float]


OBJECTIVES: dict[str, Term] = {
    "velocity_tracking": Term(
        lambda c: velocity_tracking(c.lin_vel_b, c.ang_vel_b, c.commands, c.config.tracking_sigma2,
                                    c.config.tracking_width_floor), (0.0, 1.5)),
    "energy_efficiency": Term(
        lambda c: energy_efficiency(c.power, c.config.power_scale_w, c.lin_vel_b, c.ang_vel_b, c.commands,
                                    c.config.tracking_sigma2, c.config.cot_speed_floor), (0.0, 1.0)),
    "smoothness": Term(lambda c: smoothness(c.action, c.last_action, c.config.smoothness_scale), (0.0, 1.0)),
}

CONSTRAINTS: dict[str, Term] = {
    "foot_contact": Term(lambda c: foot_contact_cost(c.foot_contacts, c.stance_reference), (0.0, 1.0)),
    "balance": Term(lambda c: balance_cost(c.qpos[:, 3:7], c.robot.max_tilt_deg), (0.0, 1.0)),
    "height": Term(lambda c: height_cost(c.qpos[:, 2], c.robot.min_height), (0.0, 1.0)),
}

# Per-step bounds of each objective by name: the table evaluation normalises fronts and hypervolume with.
OBJECTIVE_BOUNDS: dict[str, tuple[float, float]] = {name: term.bounds for name, term in OBJECTIVES.items()}
