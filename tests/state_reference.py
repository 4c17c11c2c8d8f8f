"""Independent references recomputed from a legged env's MuJoCo state (not through the env's own term code)."""

import mujoco
import numpy as np


def base_frame_twist(env) -> tuple[np.ndarray, np.ndarray]:
    """The base's linear velocity in the base frame [B, 3] (R(q)^T v) and its yaw rate [B] (MuJoCo's free-joint
    angular velocity is already in the body frame)."""
    lin_b = np.empty((env.num_envs, 3))
    for i in range(env.num_envs):
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, env.qpos[i, 3:7])
        lin_b[i] = rot.reshape(3, 3).T @ env.qvel[i, 0:3]
    return lin_b, env.qvel[:, 5].copy()
