"""policy.json: everything a robot needs to run the exported policy, and nothing it cannot check.

The document is built from the checkpoint's metadata plus the task's env (made once, 1 env) and its RobotSpec, so
it states what the policy was actually trained against: joint order, default pose, action scale, PD gains, torque
limit, control/physics dt, the observation layout with each term's definition, command ranges, objectives,
constraints and thresholds, and where the policy came from (run id, iteration). The same document is attached to
policy.onnx as metadata_props, one entry per top-level key with a JSON-encoded value (`onnx_metadata`), so a
runtime that only has the .onnx file can still recover it: `{k: json.loads(v)}` equals policy.json.

A task without a robot (an MO-Gymnasium env, "mo-gymnasium:ENV_ID") gets the sections that describe it and no
more: control (its action box), observation (the env's own vector), task, preference, onnx, training.
"""

from __future__ import annotations

import json
import math
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from legged_cmorl.export.graph import SwingTargets

POLICY_FORMAT = "legged-cmorl-policy/1"

# How each observation term is computed from the robot's state, in the words a robot-side implementation needs.
# MuJoCo conventions: free-joint qpos = (x, y, z, qw, qx, qy, qz), qvel[0:3] world-frame linear velocity,
# qvel[3:6] body-frame angular velocity. Every term is `raw * scale`, scale per element (see "scale").
OBS_DEFINITIONS: dict[str, str] = {
    "base_lin_vel": "base linear velocity in the base frame, R(q_base)^T v_world (m/s) [vx, vy, vz]",
    "base_ang_vel": "base angular velocity in the base frame, as a gyro on the base reads it; MuJoCo qvel[3:6] "
                    "(rad/s) [wx, wy, wz]",
    "projected_gravity": "unit gravity direction (0, 0, -1) expressed in the base frame, R(q_base)^T (0, 0, -1); "
                         "(0, 0, -1) when upright",
    "command": "velocity command [vx (m/s), vy (m/s), yaw_rate (rad/s)] in the base frame, as given by the operator",
    "joint_pos": "joint positions minus default_pose (rad), in joint_names order",
    "joint_vel": "joint velocities (rad/s), in joint_names order",
    "last_action": "the previous control step's `actions` output clipped to [-action_clip, action_clip] (the "
                   "action the robot applied); zeros at the first step of an episode",
    "gait_phase": "gait clock [sin(2 pi phase), cos(2 pi phase)], phase = (t / gait.period_s) mod 1, t = seconds "
                  "since the episode started (0 at the first step, + control_dt per step)",
}


class PolicyJsonError(ValueError):
    """policy.json cannot describe the env: a robot could not rebuild the observation (names the term/field)."""


def _term_definition(term: Any) -> str:
    definition = getattr(term, "definition", None) or OBS_DEFINITIONS.get(term.name)
    if not definition:
        raise PolicyJsonError(f"observation term {term.name!r} has no definition (expected one of "
                              f"{sorted(OBS_DEFINITIONS)} or an ObsTerm.definition): a robot could not build it")
    return definition


def _floats(values: Any) -> list[float]:
    return [float(v) for v in values]


def observation_layout(env: Any) -> dict[str, Any]:
    terms = []
    expected_start = 0
    for term in env.obs_layout:
        start, stop = int(term.start), int(term.stop)
        if start != expected_start or stop <= start:
            raise PolicyJsonError(f"obs_layout: term {term.name!r} spans [{start}, {stop}), expected it to start at "
                                  f"{expected_start} (terms must tile the observation in order)")
        scale = _floats(term.scale) if hasattr(term.scale, "__len__") else [float(term.scale)] * (stop - start)
        if len(scale) != stop - start:
            raise PolicyJsonError(f"obs_layout: term {term.name!r} has {len(scale)} scales for {stop - start} "
                                  f"elements")
        terms.append({"name": term.name, "start": start, "stop": stop, "size": stop - start, "scale": scale,
                      "definition": _term_definition(term)})
        expected_start = stop
    if expected_start != int(env.obs_dim):
        raise PolicyJsonError(f"obs_layout: terms cover {expected_start} elements, obs_dim is {env.obs_dim}")
    return {"dim": int(env.obs_dim), "formula": "obs[start:stop] = raw_term * scale, terms concatenated in order",
            "terms": terms}


def action_mapping(env: Any, overrides: dict[str, Any] | None = None) -> tuple[list[float], float, float | None]:
    """(default_pose, action_scale, action_clip) of the deployable graph's joint_targets output: the robot's for a
    legged task; for an env without a robot (MO-Gymnasium) zeros, 1 and the bound of a symmetric, uniform action box
    (None, no clip, for any other box), so the output is the action the env applies."""
    if hasattr(env, "robot"):
        clip = (overrides or env.overrides)["action_clip"]
        return list(env.robot.default_pose), float(env.robot.action_scale), float(clip)
    low, high = np.asarray(env.action_low, dtype=np.float64), np.asarray(env.action_high, dtype=np.float64)
    symmetric = bool(np.all(low == -high) and np.all(high == high[0]) and np.isfinite(high[0]))
    return [0.0] * int(env.action_dim), 1.0, float(high[0]) if symmetric else None


def swing_targets(env: Any) -> SwingTargets | None:
    """The deployable graph's swing term (`export.graph.SwingTargets`) for an env whose task adds the robot's
    swing pose to the joint targets (`TaskConfig.swing_reference` > 0); None for every other env."""
    overrides = dict(env.overrides)  # what policy.json's gait section states (build_policy_json)
    share = float(overrides.get("swing_reference") or 0.0)  # absent for an env without a robot
    if not share:
        return None
    from legged_cmorl.export.graph import SwingTargets  # torch only where a graph needs the term

    terms = {term.name: term for term in env.obs_layout}
    phase, command = terms["gait_phase"], terms["command"]
    if any(float(x) != 1.0 for x in np.broadcast_to(phase.scale, (2,))):
        raise PolicyJsonError(f"obs_layout: gait_phase scale {phase.scale}: the swing term reads it unscaled")
    gait = env.robot.gait
    pose = (share * np.asarray(gait.swing_pose, dtype=np.float64)).tolist()
    return SwingTargets(pose, gait.phase_offsets, gait.duty, float(overrides["stand_threshold"]), int(phase.start),
                        int(command.start), _floats(np.broadcast_to(command.scale, (3,))))


def env_policy_json(meta: dict[str, Any], env: Any) -> dict[str, Any]:
    """policy.json of a task without a robot (an MO-Gymnasium env): no robot, termination, gait or commands
    sections; the observation is the env's own vector, the actions its action box."""
    _, _, clip = action_mapping(env)
    doc = {
        "format": POLICY_FORMAT,
        "control": {
            "control_dt": float(env.control_dt),
            "action_low": _floats(env.action_low),
            "action_high": _floats(env.action_high),
            "actions_are": "the env's actions; the env clips them to [action_low, action_high]",
            "joint_targets_are": ("the actions clipped to the action box (what the env applies)" if clip is not None
                                  else "the actions, unclipped (clip them to the action box)"),
        },
        "observation": {"dim": int(env.obs_dim), "formula": "the env's own observation vector, raw"},
        "task": {
            "name": env.task,
            "overrides": json.loads(json.dumps(dict(env.overrides))),
            "objective_names": list(env.objective_names),
            "constraint_names": list(env.constraint_names),
            "constraint_thresholds": _floats(env.constraint_thresholds),
            "thresholds_are": "per-step mean cost limits",
            "max_episode_steps": int(env.max_episode_steps),
        },
    }
    doc.update(_shared_sections(meta))
    _check_consistent(doc, meta)
    return doc


def _shared_sections(meta: dict[str, Any]) -> dict[str, Any]:
    return {
        "preference": {
            "dim": int(meta["num_objectives"]),
            "names": list(meta["objective_names"]),
            "constraint": "non-negative, sums to 1 (one weight per objective, in names order)",
        },
        "onnx": {
            "inputs": {"obs": ["batch", int(meta["obs_dim"])], "preference": ["batch", int(meta["num_objectives"])]},
            "outputs": {"actions": ["batch", int(meta["action_dim"])],
                        "joint_targets": ["batch", int(meta["action_dim"])]},
            "normaliser": "baked in: feed raw (scaled) observations",
        },
        "training": {
            "run_id": str(meta["run_id"]),
            "iteration": int(meta["iteration"]),
            "algo": str(meta["algo"]),
            "checkpoint": str(meta.get("_path", "")),
        },
    }


def build_policy_json(meta: dict[str, Any], env: Any) -> dict[str, Any]:
    """The policy.json document (plain JSON types) for checkpoint metadata `meta` and the env of its task."""
    if not hasattr(env, "robot"):
        return env_policy_json(meta, env)
    robot = env.robot
    decimation = env.control_dt / env.physics_dt
    if abs(decimation - round(decimation)) > 1e-6:
        raise PolicyJsonError(f"control_dt: expected a multiple of physics_dt {env.physics_dt}, got {env.control_dt}")
    overrides = dict(env.overrides)
    if "action_clip" not in overrides:
        raise PolicyJsonError(f"env.overrides: expected the resolved task config with 'action_clip', got keys "
                              f"{sorted(overrides)}")
    from legged_cmorl.envs.config import sets_own_clock

    if sets_own_clock(overrides):
        raise PolicyJsonError(f"cadence_span: this policy sets its gait clock's rate ({overrides['cadence_span']}), "
                              "which the exported graph and policy.json do not describe; expected 0")

    lin_vel_x, lin_vel_y, yaw_rate = (_floats(r) for r in env.command_ranges)  # an override, else the task's

    doc = {
        "format": POLICY_FORMAT,
        "robot": {
            "name": robot.name,
            "scene_xml": str(robot.scene_xml),
            "base_body": robot.base_body,
            "imu_site": robot.imu_site,
            "joint_names": list(robot.joint_names),
            "actuator_names": list(robot.actuator_names),
            "default_pose": _floats(robot.default_pose),
            "joint_range": [_floats(env.model.joint(name).range) for name in robot.joint_names],
            "ctrl_range": [_floats(env.model.actuator(name).ctrlrange) if env.model.actuator(name).ctrllimited[0]
                           else None for name in robot.actuator_names],  # None: unclamped
            "kp": float(robot.kp),
            "kd": float(robot.kd),
            "torque_limit": float(robot.torque_limit),
            "foot_geoms": list(robot.foot_geoms),
            "nominal_height": float(robot.nominal_height),
        },
        "control": {
            "control_dt": float(env.control_dt),
            "physics_dt": float(env.physics_dt),
            "decimation": int(round(decimation)),
            "action_scale": float(robot.action_scale),
            "action_clip": float(overrides["action_clip"]),
            "joint_target": "joint_target = default_pose + action_scale * clip(actions, -action_clip, action_clip) "
                            + ("+ gait.swing_reference * sum_f lift_f * gait.swing_pose[f], lift_f = sin(pi s) "
                               "while foot f swings (s = ((phase + phase_offsets[f]) mod 1 - duty) / (1 - duty) in "
                               "[0, 1)), 0 in stance and when told to stand (|v_xy command| and |yaw command| below "
                               "gait.stand_threshold) " if overrides.get("swing_reference") else "")
                            + "(= the joint_targets output), clamped to "
                            "robot.ctrl_range, tracked by position actuators tau = clip(kp * (joint_target - q) - "
                            "kd * qdot, -torque_limit, torque_limit), held for `decimation` physics steps",
            "actions_are": "scaled offsets from default_pose (joint_targets output = absolute joint positions, rad)",
        },
        "termination": {
            "fall_tilt_deg": float(overrides["fall_tilt_deg"]),
            "fall_height": float(robot.fall_height),
            "bodies": list(robot.termination_bodies),
            "rule": "a fall (the episode ends): the base tilts more than fall_tilt_deg from upright, the base "
                    "height drops below fall_height (m), or one of `bodies` touches the floor",
        },
        "gait": {
            "kind": robot.gait.kind,
            "period_s": float(robot.gait.period_s),
            "duty": float(robot.gait.duty),
            "phase_offsets": _floats(robot.gait.phase_offsets),
            "stand_threshold": float(overrides["stand_threshold"]),
            "swing_reference": float(overrides.get("swing_reference", 0.0)),
            "swing_pose": [_floats(row) for row in robot.gait.swing_pose],
        },
        "observation": observation_layout(env),
        "commands": {
            "order": ["lin_vel_x", "lin_vel_y", "yaw_rate"],
            "frame": "base",
            "lin_vel_x": lin_vel_x,
            "lin_vel_y": lin_vel_y,
            "yaw_rate": yaw_rate,
            "ranges_are": "the uniform training ranges; commands outside them are extrapolation",
        },
        "task": {
            "name": env.task,
            "overrides": json.loads(json.dumps(overrides)),
            "objective_names": list(env.objective_names),
            "constraint_names": list(env.constraint_names),
            "constraint_thresholds": _floats(env.constraint_thresholds),
            "thresholds_are": "per-step mean cost limits",
            "max_episode_steps": int(env.max_episode_steps),
        },
    }
    doc.update(_shared_sections(meta))
    _check_consistent(doc, meta)
    return doc


def _check_consistent(doc: dict[str, Any], meta: dict[str, Any]) -> None:
    """Fail at export time, not on the robot: names and sizes must agree between checkpoint, env and robot."""
    n_joints = len(doc["robot"]["joint_names"]) if "robot" in doc else int(meta["action_dim"])
    if n_joints != int(meta["action_dim"]):
        raise PolicyJsonError(f"robot.joint_names: {n_joints} joints but the policy has {meta['action_dim']} actions")
    if doc["task"]["objective_names"] != list(meta["objective_names"]):
        raise PolicyJsonError(f"task.objective_names: env has {doc['task']['objective_names']}, checkpoint "
                              f"{list(meta['objective_names'])}")
    if doc["task"]["constraint_names"] != list(meta["constraint_names"]):
        raise PolicyJsonError(f"task.constraint_names: env has {doc['task']['constraint_names']}, checkpoint "
                              f"{list(meta['constraint_names'])}")
    for value in _walk_numbers(doc):
        if not math.isfinite(value):
            raise PolicyJsonError("policy.json would hold a NaN/inf value")


def _walk_numbers(node: Any):
    if isinstance(node, dict):
        for v in node.values():
            yield from _walk_numbers(v)
    elif isinstance(node, list):
        for v in node:
            yield from _walk_numbers(v)
    elif isinstance(node, float):
        yield node


def onnx_metadata(doc: dict[str, Any]) -> dict[str, str]:
    """ONNX metadata_props for `doc`: one key per top-level section, JSON-encoded (compact, key order kept)."""
    return {key: json.dumps(value, separators=(",", ":")) for key, value in doc.items()}
