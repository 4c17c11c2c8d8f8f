"""`legged-cmorl tasks`: list the tasks with their robot, objectives, constraints, per-step thresholds and the
training settings that differ from the defaults for them (`runner.task_defaults`), then how to name an MO-Gymnasium
env as a task ("mo-gymnasium:ENV_ID", its costs and the ids MO-Gymnasium registers).

Reads the task declarations and robot specs only (no physics is compiled), so it answers instantly.
"""

from __future__ import annotations

import argparse
import json

from legged_cmorl.envs import mo_gymnasium
from legged_cmorl.envs.mo_costs import COST_NAMES, DEFAULT_THRESHOLD, VELOCITY_LIMITS
from legged_cmorl.envs.tasks import TASKS
from legged_cmorl.envs.terms import OBJECTIVE_BOUNDS, OBJECTIVES
from legged_cmorl.runner.task_defaults import task_defaults


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def describe(task: str) -> dict:
    from legged_cmorl.robots import load_robot

    spec = TASKS[task]
    cfg = spec.config
    robot = load_robot(cfg.robot)
    cmd = spec.commands
    return {
        "task": task,
        "robot": robot.name,
        "joints": len(robot.joint_names),
        "feet": list(robot.foot_geoms),
        "control_dt": robot.control_dt,
        "physics_dt": robot.physics_dt,
        "episode_length_s": cfg.episode_length_s,
        "objectives": [{"name": n, "per_step_bounds": list(OBJECTIVE_BOUNDS[n])} for n in cfg.objectives],
        "optional_objectives": sorted(set(OBJECTIVES) - set(cfg.objectives)),
        "constraints": [{"name": n, "threshold": spec.constraints[n]} for n in spec.constraint_names],
        "limits": {"max_tilt_deg": robot.max_tilt_deg, "min_height": robot.min_height,
                   "fall_height": robot.fall_height},
        "gait": {"kind": robot.gait.kind, "period_s": robot.gait.period_s, "duty": robot.gait.duty},
        "commands": {"lin_vel_x": list(cmd.lin_vel_x), "lin_vel_y": list(cmd.lin_vel_y),
                     "yaw_rate": list(cmd.yaw_rate), "stand_fraction": cmd.stand_fraction,
                     "axis_zero_fraction": cmd.axis_zero_fraction},
        "gymnasium_id": f"legged_cmorl/{task.capitalize()}-v0",
        "training_defaults": task_defaults(task),
    }


def describe_mo_gymnasium() -> dict:
    """The "mo-gymnasium:ENV_ID" spelling, its override keys, costs and the registered ids (None without the
    package)."""
    try:
        ids: list[str] | None = mo_gymnasium.registered_ids()
    except ValueError:
        ids = None
    return {
        "task": f"{mo_gymnasium.PREFIX}ENV_ID",
        "overrides": list(mo_gymnasium.OVERRIDE_KEYS),
        "costs": list(COST_NAMES),
        "velocity_limits": {family: limit for family, (limit, _) in VELOCITY_LIMITS.items()},
        "default_threshold": DEFAULT_THRESHOLD,
        "training_defaults": dict(mo_gymnasium.TRAINING),
        "registered_ids": ids,
    }


def main(args: argparse.Namespace) -> int:
    tasks = [describe(t) for t in TASKS]
    mo = describe_mo_gymnasium()
    if args.json:
        print(json.dumps({"tasks": tasks, "mo_gymnasium": mo}))
        return 0
    for t in tasks:
        print(f"{t['task']}  (robot {t['robot']}, {t['joints']} joints, {t['episode_length_s']:g} s episodes at "
              f"{1 / t['control_dt']:g} Hz, gymnasium {t['gymnasium_id']})")
        objs = ", ".join(f"{o['name']} [{o['per_step_bounds'][0]:g}, {o['per_step_bounds'][1]:g}]"
                         for o in t["objectives"])
        print(f"  objectives (maximise, per step): {objs}")
        if t["optional_objectives"]:
            print(f"    also available via objectives=(...): {', '.join(t['optional_objectives'])}")
        cons = ", ".join(f"{c['name']} <= {c['threshold']:g}" for c in t["constraints"])
        print(f"  constraints (mean cost per step): {cons}")
        lim = t["limits"]
        print(f"    balance: tilt > {lim['max_tilt_deg']:g} deg, height: base below {lim['min_height']:g} m, "
              f"foot_contact: {t['gait']['kind']} gait, period {t['gait']['period_s']:g} s, duty "
              f"{t['gait']['duty']:g}")
        c = t["commands"]
        print(f"  commands: vx {c['lin_vel_x']} m/s, vy {c['lin_vel_y']} m/s, yaw {c['yaw_rate']} rad/s, "
              f"{c['stand_fraction']:.0%} told to stand"
              + (f", each axis 0 in {c['axis_zero_fraction']:.0%} of draws" if c["axis_zero_fraction"] else ""))
        if t["training_defaults"]:
            print("  trains with: " + ", ".join(f"{k}={v}" for k, v in t["training_defaults"].items()))
    print(f"{mo['task']}  (any MO-Gymnasium env with Box spaces; docs/mo-gymnasium.md)")
    print("  objectives: the env's reward vector; costs (train --cost NAME, repeatable): info (the env's "
          f"info['cost']), velocity (Safety-Gymnasium's limit), per-step threshold {mo['default_threshold']:g} "
          "unless run.env_overrides.cost_thresholds says otherwise")
    print("    velocity limits (m/s): " + ", ".join(f"{f} {v:g}" for f, v in mo["velocity_limits"].items()))
    print("  trains with: " + ", ".join(f"{k}={v}" for k, v in mo["training_defaults"].items()))
    ids = mo["registered_ids"]
    print("  ids: " + (", ".join(ids) if ids is not None else "(pip install 'legged-cmorl[mo-gymnasium]')"))
    return 0
