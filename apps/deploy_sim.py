"""Drive the MuJoCo robot from an exported `policy.onnx`: the sim-to-sim check, and the template of a robot's loop.

    legged-cmorl play-onnx DIR --preference 0.5 0.5 --command 0.8 0 0 [--seconds 10] [--viewer]
    python apps/deploy_sim.py DIR ...                                    (same; needs no legged_cmorl install)

It ends with a verdict: the achieved base-frame velocity (averaged after a 1 s settle) against the command, whether
the robot fell (policy.json's termination rule), and exit status 1 on a fall or a non-finite value.

This file deliberately imports only numpy, mujoco, onnxruntime and the standard library -- no torch, no legged_cmorl
-- and reads everything it needs from DIR/policy.json: if it can drive the robot, a real robot's computer can too.
Porting it to hardware means replacing `SimRobot` (read sensors, send joint targets) and keeping the rest:

    every control_dt seconds:
        state   = robot.read()                                  # IMU + joint encoders
        obs     = build_observation(state, command, last_action, phase)     # from policy.json's layout only
        actions, joint_targets = policy(obs, preference)        # onnxruntime, normaliser inside the graph
        robot.send(joint_targets)                               # PD tracking on the joints
        last_action = clip(actions); t += control_dt
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import onnxruntime as ort

POLICY_FORMAT = "legged-cmorl-policy/1"


# ---------------------------------------------------------------------------------------------------------------
# The policy: policy.json + policy.onnx


class OnnxPolicy:
    """policy.onnx behind one call; checks that policy.json and the ONNX file come from the same export."""

    def __init__(self, folder: str | Path) -> None:
        folder = Path(folder)
        json_path, onnx_path = folder / "policy.json", folder / "policy.onnx"
        for path in (json_path, onnx_path):
            if not path.is_file():
                raise FileNotFoundError(f"{path}: missing (expected the output of `legged-cmorl export --out "
                                        f"{folder}`)")
        self.spec = json.loads(json_path.read_text())
        if self.spec.get("format") != POLICY_FORMAT:
            raise ValueError(f"{json_path}: format: expected {POLICY_FORMAT!r}, got {self.spec.get('format')!r}")
        options = ort.SessionOptions()
        options.intra_op_num_threads = 1  # batch 1: a thread pool only adds wake-up latency to a control loop
        options.inter_op_num_threads = 1
        self.session = ort.InferenceSession(str(onnx_path), options, providers=["CPUExecutionProvider"])
        embedded = self.session.get_modelmeta().custom_metadata_map
        if json.loads(embedded.get("training", "null")) != self.spec["training"]:
            raise ValueError(f"{onnx_path}: its embedded metadata names another training run than {json_path}; "
                             f"re-export the folder")
        self.num_objectives = int(self.spec["preference"]["dim"])

    def check_preference(self, preference: np.ndarray) -> np.ndarray:
        """The graph cannot validate its input, so the loop does: one weight per objective, on the simplex."""
        w = np.asarray(preference, dtype=np.float32).reshape(-1)
        names = self.spec["preference"]["names"]
        if w.shape != (self.num_objectives,):
            raise ValueError(f"preference: expected {self.num_objectives} weights ({', '.join(names)}), got {w.size}")
        if not np.all(np.isfinite(w)) or np.any(w < 0) or abs(float(w.sum()) - 1.0) > 1e-4:
            raise ValueError(f"preference: expected non-negative weights summing to 1, got {w.tolist()}")
        return w

    def __call__(self, obs: np.ndarray, preference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(actions [nu], joint_targets [nu]) for one observation [obs_dim] and preference [N]."""
        actions, targets = self.session.run(["actions", "joint_targets"],
                                            {"obs": obs[None, :].astype(np.float32),
                                             "preference": preference[None, :].astype(np.float32)})
        return actions[0], targets[0]


# ---------------------------------------------------------------------------------------------------------------
# The observation, rebuilt from policy.json's layout


@dataclass
class RobotState:
    """What the robot's sensors give each control step (on hardware: IMU orientation + gyro, joint encoders)."""

    base_quat: np.ndarray  # (w, x, y, z), base orientation in the world
    base_lin_vel: np.ndarray  # m/s, base frame (on hardware: the state estimator's)
    base_ang_vel: np.ndarray  # rad/s, base frame (gyro)
    joint_pos: np.ndarray  # rad, joint_names order
    joint_vel: np.ndarray  # rad/s, joint_names order


def _projected_gravity(q: np.ndarray) -> np.ndarray:
    """R(q)^T (0, 0, -1): the third row of the rotation matrix of (w, x, y, z), negated."""
    w, x, y, z = q
    return -np.array([2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)])


# term name -> raw value; `c` is the loop context: state, command, last_action, phase, default_pose.
TERMS: dict[str, Callable[[dict], np.ndarray]] = {
    "base_lin_vel": lambda c: c["state"].base_lin_vel,
    "base_ang_vel": lambda c: c["state"].base_ang_vel,
    "projected_gravity": lambda c: _projected_gravity(c["state"].base_quat),
    "command": lambda c: c["command"],
    "joint_pos": lambda c: c["state"].joint_pos - c["default_pose"],
    "joint_vel": lambda c: c["state"].joint_vel,
    "last_action": lambda c: c["last_action"],
    "gait_phase": lambda c: np.array([np.sin(2.0 * np.pi * c["phase"]), np.cos(2.0 * np.pi * c["phase"])]),
}


class ObservationBuilder:
    """obs = concat over policy.json's terms of raw_term * scale; refuses a layout it cannot build."""

    def __init__(self, spec: dict) -> None:
        layout = spec["observation"]
        unknown = [t["name"] for t in layout["terms"] if t["name"] not in TERMS]
        if unknown:
            raise ValueError(f"policy.json observation terms {unknown} are unknown to this runner "
                             f"(it builds {sorted(TERMS)})")
        self.terms = [(t["name"], t["start"], t["stop"], np.asarray(t["scale"], dtype=np.float64))
                      for t in layout["terms"]]
        self.dim = int(layout["dim"])
        self.default_pose = np.asarray(spec["robot"]["default_pose"], dtype=np.float64)

    def __call__(self, state: RobotState, command: np.ndarray, last_action: np.ndarray, phase: float) -> np.ndarray:
        context = {"state": state, "command": command, "last_action": last_action, "phase": phase,
                   "default_pose": self.default_pose}
        obs = np.empty(self.dim, dtype=np.float64)
        for name, start, stop, scale in self.terms:
            obs[start:stop] = TERMS[name](context) * scale
        return obs.astype(np.float32)


# ---------------------------------------------------------------------------------------------------------------
# The robot: MuJoCo here, hardware drivers on a robot


class SimRobot:
    """The robot's scene in MuJoCo; joint targets go to the MJCF position actuators (their kp/kd do the PD)."""

    def __init__(self, spec: dict, scene: str | Path | None = None) -> None:
        robot, control = spec["robot"], spec["control"]
        self.model = mujoco.MjModel.from_xml_path(str(scene or robot["scene_xml"]))
        self.data = mujoco.MjData(self.model)
        if abs(self.model.opt.timestep - control["physics_dt"]) > 1e-9:
            raise ValueError(f"scene timestep {self.model.opt.timestep} s differs from policy.json physics_dt "
                             f"{control['physics_dt']} s")
        self.decimation = int(control["decimation"])
        joints = [self.model.joint(name) for name in robot["joint_names"]]
        self.qpos_adr = np.array([j.qposadr[0] for j in joints])
        self.dof_adr = np.array([j.dofadr[0] for j in joints])
        self.actuator_ids = np.array([self.model.actuator(name).id for name in robot["actuator_names"]])
        base = self.model.body(robot["base_body"])
        root = self.model.jnt_qposadr[base.jntadr[0]]  # the base's free joint: qpos[root:root+7], qvel[dof:dof+6]
        self.root_qpos, self.root_dof = int(root), int(self.model.jnt_dofadr[base.jntadr[0]])
        self.default_pose = np.asarray(robot["default_pose"])
        bodies = spec.get("termination", {}).get("bodies", [])
        self.termination_bodies = {int(self.model.body(name).id) for name in bodies}
        self.touched_floor = False  # a termination body touched the floor during the last send()

    def reset(self, qpos: np.ndarray | None = None, qvel: np.ndarray | None = None) -> None:
        """The "home" keyframe (or the default pose) unless a state is given."""
        if self.model.nkey:
            mujoco.mj_resetDataKeyframe(self.model, self.data, 0)
        else:
            mujoco.mj_resetData(self.model, self.data)
            self.data.qpos[self.qpos_adr] = self.default_pose
        if qpos is not None:
            self.data.qpos[:] = qpos
        if qvel is not None:
            self.data.qvel[:] = qvel
        self.data.ctrl[self.actuator_ids] = self.default_pose
        mujoco.mj_forward(self.model, self.data)

    def read(self) -> RobotState:
        q, v = self.data.qpos, self.data.qvel
        quat = q[self.root_qpos + 3:self.root_qpos + 7].copy()
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, quat)
        return RobotState(base_quat=quat,
                          base_lin_vel=rot.reshape(3, 3).T @ v[self.root_dof:self.root_dof + 3],  # world -> base
                          base_ang_vel=v[self.root_dof + 3:self.root_dof + 6].copy(),  # MuJoCo: body frame
                          joint_pos=q[self.qpos_adr].copy(), joint_vel=v[self.dof_adr].copy())

    def send(self, joint_targets: np.ndarray) -> None:
        """Hold the targets for one control period (decimation physics steps)."""
        self.data.ctrl[self.actuator_ids] = joint_targets
        self.touched_floor = False
        for _ in range(self.decimation):
            mujoco.mj_step(self.model, self.data)
            self.touched_floor |= self._termination_contact()

    def _termination_contact(self) -> bool:
        """A termination body (policy.json termination.bodies) touches a geom of the world body (the floor)."""
        if not self.termination_bodies:
            return False
        body_of = self.model.geom_bodyid
        for contact in self.data.contact[: self.data.ncon]:
            pair = {int(body_of[contact.geom1]), int(body_of[contact.geom2])}
            if 0 in pair and pair & self.termination_bodies:
                return True
        return False

    def blew_up(self) -> bool:
        """The physics diverged: non-finite state, or MuJoCo flagged bad accelerations/positions/velocities (it
        then resets the state itself, which would otherwise look like a robot teleported home)."""
        bad = (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL)
        finite = np.all(np.isfinite(self.data.qpos)) and np.all(np.isfinite(self.data.qvel))
        return not finite or any(self.data.warning[int(w)].number > 0 for w in bad)

    def base_velocity(self) -> tuple[np.ndarray, np.ndarray]:
        """(linear, angular) base velocity in the base frame: R(q)^T v_world, and MuJoCo's body-frame qvel[3:6]."""
        q = self.data.qpos[self.root_qpos + 3:self.root_qpos + 7]
        rotation = np.empty(9)
        mujoco.mju_quat2Mat(rotation, q / np.linalg.norm(q))
        v = self.data.qvel[self.root_dof:self.root_dof + 6]
        return rotation.reshape(3, 3).T @ v[:3], v[3:].copy()


# ---------------------------------------------------------------------------------------------------------------
# The control loop


def fall_reason(spec: dict, robot: SimRobot) -> str | None:
    """Why the robot counts as fallen now (policy.json's termination rule), or None while it stands."""
    rule = spec.get("termination", {})
    tilt_limit = float(rule.get("fall_tilt_deg", spec["task"]["overrides"].get("fall_tilt_deg", 60.0)))
    up_z = -_projected_gravity(robot.read().base_quat)[2]  # cos(tilt)
    tilt = float(np.degrees(np.arccos(np.clip(up_z, -1.0, 1.0))))
    height = float(robot.data.qpos[robot.root_qpos + 2])
    if tilt > tilt_limit:
        return f"the base tilted {tilt:.0f} deg (> {tilt_limit:g})"
    if "fall_height" in rule and height < float(rule["fall_height"]):
        return f"the base dropped to {height:.3f} m (< {float(rule['fall_height']):g})"
    if robot.touched_floor:
        return "a termination body touched the floor"
    return None


def run(folder: str | Path, preference, command, seconds: float, scene: str | Path | None = None,
        qpos: np.ndarray | None = None, qvel: np.ndarray | None = None,
        on_step: Callable[[SimRobot], bool] | None = None) -> dict[str, np.ndarray]:
    """Run the policy for `seconds`; returns per-control-step arrays: qpos / qvel after each step, actions, obs,
    the base-frame velocities `lin_vel_b` / `ang_vel_b`, and `fall` (the reason, "" while standing). It stops early
    when the physics blows up or a value turns non-finite: `stopped` then holds the reason ("" otherwise).

    `on_step(robot) -> keep_going` is called after every control step (the viewer uses it to draw and pace).
    """
    policy = OnnxPolicy(folder)
    spec = policy.spec
    preference = policy.check_preference(preference)
    command = np.asarray(command, dtype=np.float64).reshape(-1)
    if command.shape != (3,) or not np.all(np.isfinite(command)):
        raise ValueError(f"command: expected 3 finite numbers (vx m/s, vy m/s, yaw_rate rad/s), got "
                         f"{command.tolist()}")
    control_dt = float(spec["control"]["control_dt"])
    if not (np.isfinite(seconds) and seconds >= control_dt):
        raise ValueError(f"seconds: expected at least one control step ({control_dt} s), got {seconds}")
    build_obs = ObservationBuilder(spec)
    robot = SimRobot(spec, scene)
    robot.reset(qpos, qvel)

    period = float(spec["gait"]["period_s"])
    clip = float(spec["control"]["action_clip"])
    steps = int(round(seconds / control_dt))
    last_action = np.zeros(len(spec["robot"]["joint_names"]))
    log: dict[str, list] = {"qpos": [], "qvel": [], "actions": [], "obs": [], "lin_vel_b": [], "ang_vel_b": [],
                            "fall": []}
    stopped = ""
    for k in range(steps):
        phase = (k * control_dt / period) % 1.0  # gait clock: seconds since the episode started / period
        obs = build_obs(robot.read(), command, last_action, phase)
        actions, joint_targets = policy(obs, preference)
        if not (np.all(np.isfinite(actions)) and np.all(np.isfinite(joint_targets))):
            stopped = f"t={k * control_dt:.2f} s: the policy output non-finite actions"
            break
        robot.send(joint_targets)
        if robot.blew_up():
            stopped = f"t={(k + 1) * control_dt:.2f} s: the physics blew up (non-finite or diverging state)"
            break
        last_action = np.clip(actions, -clip, clip)  # what the robot applied is what the next obs reports
        lin_vel_b, ang_vel_b = robot.base_velocity()
        for key, value in (("qpos", robot.data.qpos), ("qvel", robot.data.qvel), ("actions", actions), ("obs", obs),
                           ("lin_vel_b", lin_vel_b), ("ang_vel_b", ang_vel_b)):
            log[key].append(np.array(value))
        log["fall"].append(fall_reason(spec, robot) or "")
        if on_step is not None and not on_step(robot):
            break
    out = {key: np.asarray(values) for key, values in log.items()}
    out["stopped"] = np.asarray(stopped)
    return out


SETTLE_S = 1.0  # the robot starts from standing: velocities are averaged after this (at most half the run)


@dataclass
class Verdict:
    """What a run achieved against what it was told: base-frame velocity after the settle, fall, blow-up."""

    commanded: np.ndarray  # [vx, vy, yaw_rate]
    achieved: np.ndarray | None  # the mean base-frame [vx, vy, yaw_rate] from settle_s to the fall or the end
    settle_s: float
    fall: str | None  # "t=... s: reason" of the first fallen step
    stopped: str | None  # why the run stopped early (non-finite value), None when it ran to the end

    @property
    def ok(self) -> bool:
        return self.fall is None and self.stopped is None

    def lines(self) -> list[str]:
        c = self.commanded
        out = []
        if self.achieved is None:
            out.append(f"  velocity: no steps after the {self.settle_s:.2f} s settle to average")
        else:
            a, e = self.achieved, self.achieved - c
            out.append(f"  achieved (base frame, mean after {self.settle_s:.2f} s): vx {a[0]:+.2f} vy {a[1]:+.2f} m/s, "
                       f"yaw {a[2]:+.2f} rad/s")
            out.append(f"  commanded: vx {c[0]:+.2f} vy {c[1]:+.2f} m/s, yaw {c[2]:+.2f} rad/s (error vx {e[0]:+.2f} "
                       f"vy {e[1]:+.2f} m/s, yaw {e[2]:+.2f} rad/s)")
        out.append(f"  fell: {'no' if self.fall is None else 'yes, ' + self.fall}")
        if self.stopped is not None:
            out.append(f"  stopped: {self.stopped}")
        out.append("verdict: " + ("ok" if self.ok else "NON-FINITE" if self.stopped else "FELL"))
        return out


def verdict(log: dict[str, np.ndarray], command, control_dt: float, seconds: float) -> Verdict:
    """Judge a `run` log: the first fallen step, and the velocities averaged from the settle to it (or the end)."""
    fallen = [k for k, reason in enumerate(log["fall"].tolist()) if reason]
    end = fallen[0] if fallen else len(log["fall"])
    settle = min(SETTLE_S, seconds / 2.0)
    start = int(round(settle / control_dt))
    achieved = None
    if end > start:
        achieved = np.concatenate([log["lin_vel_b"][start:end, :2].mean(axis=0), log["ang_vel_b"][start:end, 2:].mean(
            axis=0)])
    fall = f"t={(fallen[0] + 1) * control_dt:.2f} s: {log['fall'][fallen[0]]}" if fallen else None
    stopped = str(log["stopped"]) or None
    return Verdict(np.asarray(command, dtype=np.float64), achieved, settle, fall, stopped)


def _finite(text: str) -> float:
    """argparse type: a finite number (this file imports nothing of legged_cmorl, whose argtypes do the same)."""
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not np.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def _seconds(text: str) -> float:
    value = _finite(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive number of seconds, got {text!r}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dir", help="export folder holding policy.onnx and policy.json")
    parser.add_argument("--preference", type=_finite, nargs="+", required=True,
                        help="one weight per objective, non-negative, summing to 1 (policy.json preference.names)")
    parser.add_argument("--command", type=_finite, nargs=3, default=[0.5, 0.0, 0.0],
                        metavar=("VX", "VY", "YAW_RATE"), help="velocity command in the base frame (m/s, m/s, rad/s)")
    parser.add_argument("--seconds", type=_seconds, default=10.0, help="how long to run (default 10)")
    parser.add_argument("--scene", help="MJCF scene to load instead of policy.json's robot.scene_xml")
    parser.add_argument("--viewer", action="store_true", help="show the MuJoCo viewer, paced to real time")


def _viewer_hook(control_dt: float) -> tuple[Callable[[SimRobot], bool], Callable[[], None]]:
    import mujoco.viewer

    state: dict = {}

    def on_step(robot: SimRobot) -> bool:
        if "viewer" not in state:
            state["viewer"] = mujoco.viewer.launch_passive(robot.model, robot.data)
            state["next"] = time.perf_counter()
        viewer = state["viewer"]
        viewer.sync()
        state["next"] += control_dt
        time.sleep(max(0.0, state["next"] - time.perf_counter()))
        return viewer.is_running()

    return on_step, lambda: state["viewer"].close() if "viewer" in state else None


def main(args: argparse.Namespace) -> int:
    """Run, print what happened and the verdict; 0 when the robot stayed up with finite values, 1 when it fell or
    a value turned non-finite, 2 for bad input."""
    try:
        spec = OnnxPolicy(args.dir).spec
        hook, close = _viewer_hook(spec["control"]["control_dt"]) if args.viewer else (None, lambda: None)
        try:
            log = run(args.dir, args.preference, args.command, args.seconds, scene=args.scene, on_step=hook)
        finally:
            close()
    except (FileNotFoundError, ValueError) as exc:
        print(f"play-onnx: error: {exc}", file=sys.stderr)
        return 2
    control_dt = float(spec["control"]["control_dt"])
    judged = verdict(log, args.command, control_dt, args.seconds)
    qpos = log["qpos"]
    seconds = len(qpos) * control_dt
    print(f"{spec['robot']['name']}: {seconds:.2f} s, preference {args.preference}, command {args.command}")
    if len(qpos):
        start, end = qpos[0, :2], qpos[-1, :2]
        print(f"  base moved {np.linalg.norm(end - start):.2f} m (mean speed "
              f"{np.linalg.norm(end - start) / seconds:.2f} m/s), final height {qpos[-1, 2]:.3f} m, min height "
              f"{qpos[:, 2].min():.3f} m")
    if "termination" not in spec:
        print("  note: policy.json has no termination rule (exported before it was added): falls are judged on the "
              "base tilt alone; re-export for the full rule")
    for line in judged.lines():
        print(line)
    return 0 if judged.ok else 1


if __name__ == "__main__":
    cli = argparse.ArgumentParser(prog="deploy_sim", description=__doc__.splitlines()[0])
    add_arguments(cli)
    sys.exit(main(cli.parse_args()))
