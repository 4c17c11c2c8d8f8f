"""The robot spec: what the tasks need to know about a robot's body beyond its MJCF.

One folder per robot under `robots/<name>/` holds `scene.xml` (robot + floor + light), the robot MJCF it includes,
and `robot.toml`, parsed into `RobotSpec` by `legged_cmorl.robots.load_robot` and validated against the MJCF. What a
task asks of the robot (objectives, constraint thresholds, command ranges) is the task's, `legged_cmorl.envs.tasks`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class GaitSpec:
    """A periodic contact reference: foot f is in stance while ((t / period_s + phase_offsets[f]) mod 1) < duty."""

    kind: str  # "trot" (quadruped), "alternating" (biped), ...
    period_s: float
    duty: float  # stance fraction of the cycle, in (0, 1)
    phase_offsets: tuple[float, ...]  # one per foot, in [0, 1), same order as RobotSpec.foot_geoms
    # Per foot, joint offsets (rad, action order) that lift it at mid-swing; a task may add them to the joint
    # targets along the clock's swing phase (`TaskConfig.swing_reference`). Empty: the robot declares none.
    swing_pose: tuple[tuple[float, ...], ...] = ()


@dataclass(frozen=True)
class RobotSpec:
    name: str
    folder: Path
    scene_xml: Path  # absolute path of the scene file to load
    base_body: str  # the free-floating body whose pose is the "base"
    imu_site: str  # site of the gyro/accelerometer sensors, on the base
    joint_names: tuple[str, ...]  # action order; actuator i drives joint i
    actuator_names: tuple[str, ...]  # position actuators, same order as joint_names
    default_pose: tuple[float, ...]  # joint positions (rad) of the nominal stance, inside the joint ranges
    kp: float  # position-actuator stiffness (Nm/rad), must equal the MJCF actuator's kp
    kd: float  # damping (Nm s/rad), must equal the MJCF actuator's kv
    torque_limit: float  # Nm, must equal the MJCF actuator's forcerange
    action_scale: float  # joint target = default_pose + action_scale * action
    foot_geoms: tuple[str, ...]  # contact geoms of the feet, one per foot
    termination_bodies: tuple[str, ...]  # bodies whose floor contact ends an episode (base, thighs)
    nominal_height: float  # m, base height standing in the default pose
    min_height: float  # m, the height constraint's limit: cost 1 while the base is below it
    max_tilt_deg: float  # the balance constraint's limit: cost 1 while the base tilts more than this
    fall_height: float  # m, terminate below this base height
    gait: GaitSpec
    physics_dt: float  # MJCF timestep, s (validated against the MJCF option)
    control_dt: float  # policy period, s; a multiple of physics_dt
