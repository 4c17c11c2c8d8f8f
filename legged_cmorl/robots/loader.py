"""Load `robots/<name>/robot.toml` into a `RobotSpec` and check it against the compiled MJCF.

Why check against the MJCF: the spec repeats facts the MJCF already holds (joint order, gains, timestep). A typo
there would silently train a policy against the wrong joints or gains, so every repeated fact is compared with the
compiled model and a mismatch is a `RobotSpecError` that names the field and the expected value.
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import mujoco

from legged_cmorl.robots.spec import GaitSpec, RobotSpec

SPEC_FILE = "robot.toml"
HOME_KEY = "home"  # keyframe every robot MJCF must define: the default standing pose
_REL_TOL = 1e-6
_TRN_JOINT = int(mujoco.mjtTrn.mjTRN_JOINT)  # numpy ints do not compare reliably with mujoco enums


class RobotSpecError(ValueError):
    """A robot folder or its robot.toml is wrong; the message names the field and what was expected."""


# The repository keeps its robots in the top-level robots/ folder (a source checkout and an editable install read
# them there); a wheel ships that folder inside the package as legged_cmorl/robots/assets/ (setup.py).
_PACKAGED_ROBOTS = Path(__file__).resolve().parent / "assets"
ROBOTS_DIR = _PACKAGED_ROBOTS if _PACKAGED_ROBOTS.is_dir() else Path(__file__).resolve().parents[2] / "robots"


def robots_dir() -> Path:
    """The folder of robot folders: `$LEGGED_CMORL_ROBOTS` if set (read on every call), else ROBOTS_DIR."""
    override = os.environ.get("LEGGED_CMORL_ROBOTS")
    return Path(override).expanduser().resolve() if override else ROBOTS_DIR


def list_robots() -> list[str]:
    """Names of the robot folders (those holding a robot.toml), sorted."""
    root = robots_dir()
    if not root.is_dir():
        return []
    return sorted(p.name for p in root.iterdir() if (p / SPEC_FILE).is_file())


def _resolve_folder(name_or_folder: str | os.PathLike) -> Path:
    """A bare name (no path separator) is looked up under robots_dir(); anything else is a folder path."""
    text = os.fspath(name_or_folder)
    is_path = isinstance(name_or_folder, os.PathLike) or "/" in text or os.sep in text or text.startswith((".", "~"))
    if is_path:
        folder = Path(text).expanduser().resolve()
        if not (folder / SPEC_FILE).is_file():
            raise RobotSpecError(f"{folder}: no {SPEC_FILE} there; expected a robot folder holding {SPEC_FILE}")
        return folder
    folder = robots_dir() / text
    if not (folder / SPEC_FILE).is_file():
        known = ", ".join(list_robots()) or "(none)"
        raise RobotSpecError(f"unknown robot {text!r}; expected one of: {known} (robots folder: {robots_dir()})")
    return folder


# ----------------------------------------------------------------------------------------------------------------
# Schema: key -> (checker, required). Checkers raise RobotSpecError naming the field.


class _Ctx:
    """Formats errors as `robot.toml: <field>: <problem>; expected <value>`."""

    def __init__(self, path: Path):
        self.path = path

    def fail(self, field: str, problem: str, expected: str) -> RobotSpecError:
        return RobotSpecError(f"{self.path.name}: {field}: {problem}; expected {expected}")


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _float(ctx: _Ctx, field: str, v: Any) -> float:
    if not _is_number(v):
        raise ctx.fail(field, f"got {v!r} ({type(v).__name__})", "a finite number")
    return float(v)


def _str(ctx: _Ctx, field: str, v: Any) -> str:
    if not isinstance(v, str) or not v:
        raise ctx.fail(field, f"got {v!r} ({type(v).__name__})", "a non-empty string")
    return v


def _str_list(ctx: _Ctx, field: str, v: Any) -> tuple[str, ...]:
    if not isinstance(v, list) or not v:
        raise ctx.fail(field, f"got {v!r} ({type(v).__name__})", "a non-empty list of strings")
    out = tuple(_str(ctx, f"{field}[{i}]", x) for i, x in enumerate(v))
    for i, x in enumerate(out):
        if out.index(x) != i:
            raise ctx.fail(f"{field}[{i}]", f"{x!r} repeats {field}[{out.index(x)}]", "unique names")
    return out


def _float_list(ctx: _Ctx, field: str, v: Any) -> tuple[float, ...]:
    if not isinstance(v, list) or not v:
        raise ctx.fail(field, f"got {v!r} ({type(v).__name__})", "a non-empty list of numbers")
    return tuple(_float(ctx, f"{field}[{i}]", x) for i, x in enumerate(v))


def _float_rows(ctx: _Ctx, field: str, v: Any) -> tuple[tuple[float, ...], ...]:
    if not isinstance(v, list) or not v:
        raise ctx.fail(field, f"got {v!r} ({type(v).__name__})", "a non-empty list of lists of numbers")
    return tuple(_float_list(ctx, f"{field}[{i}]", row) for i, row in enumerate(v))


def _table(ctx: _Ctx, field: str, v: Any) -> dict:
    if not isinstance(v, dict):
        raise ctx.fail(field, f"got {v!r} ({type(v).__name__})", "a table")
    return v


Checker = Callable[[_Ctx, str, Any], Any]

_TOP: dict[str, tuple[Checker, bool]] = {
    "scene": (_str, False),
    "base_body": (_str, True),
    "imu_site": (_str, True),
    "joints": (_str_list, True),
    "actuators": (_str_list, True),
    "default_pose": (_float_list, True),
    "kp": (_float, True),
    "kd": (_float, True),
    "torque_limit": (_float, True),
    "action_scale": (_float, True),
    "foot_geoms": (_str_list, True),
    "termination_bodies": (_str_list, True),
    "nominal_height": (_float, True),
    "min_height": (_float, True),
    "max_tilt_deg": (_float, True),
    "fall_height": (_float, True),
    "physics_dt": (_float, True),
    "control_dt": (_float, True),
    "gait": (_table, True),
}
_GAIT: dict[str, tuple[Checker, bool]] = {
    "kind": (_str, True),
    "period_s": (_float, True),
    "duty": (_float, True),
    "phase_offsets": (_float_list, True),
    "swing_pose": (_float_rows, False),
}


def _parse_table(ctx: _Ctx, prefix: str, raw: dict, schema: dict[str, tuple[Checker, bool]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key in raw:
        if key not in schema:
            raise ctx.fail(f"{prefix}{key}", "unknown key", f"one of {sorted(schema)}")
    for key, (check, required) in schema.items():
        if key not in raw:
            if required:
                raise ctx.fail(f"{prefix}{key}", "missing key", f"a value ({check.__name__.lstrip('_')})")
            continue
        out[key] = check(ctx, f"{prefix}{key}", raw[key])
    return out


# ----------------------------------------------------------------------------------------------------------------
# Checks against the compiled model.


def _close(a: float, b: float) -> bool:
    return abs(a - b) <= _REL_TOL * max(1.0, abs(a), abs(b))


def _name(model: mujoco.MjModel, objtype: mujoco.mjtObj, i: int) -> str:
    return mujoco.mj_id2name(model, objtype, i) or f"#{i}"


def _names(model: mujoco.MjModel, objtype: mujoco.mjtObj, count: int) -> list[str]:
    return [_name(model, objtype, i) for i in range(count)]


def _id(model: mujoco.MjModel, objtype: mujoco.mjtObj, name: str) -> int:
    return mujoco.mj_name2id(model, objtype, name)


def _compile(ctx: _Ctx, scene: Path) -> mujoco.MjModel:
    if not scene.is_file():
        raise ctx.fail("scene", f"{scene} does not exist", "an MJCF file in the robot folder")
    try:
        return mujoco.MjModel.from_xml_path(str(scene))
    except ValueError as exc:  # MuJoCo reports XML and compile errors as ValueError
        raise ctx.fail("scene", f"{scene.name} does not compile: {exc}", "a valid MJCF") from exc


def _check_model(ctx: _Ctx, model: mujoco.MjModel, v: dict[str, Any]) -> None:
    """Every fact robot.toml repeats from the MJCF must agree with the compiled model."""
    _check_floor_and_base(ctx, model, v)
    joint_ids = _check_joints_and_actuators(ctx, model, v)
    _check_pose(ctx, model, joint_ids, v)
    _check_home_key(ctx, model, joint_ids, v)
    _check_contact_geoms(ctx, model, v)
    _check_timing(ctx, model, v)


_J = mujoco.mjtObj
_FREE = int(mujoco.mjtJoint.mjJNT_FREE)
_HINGE_OR_SLIDE = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
_PLANE = int(mujoco.mjtGeom.mjGEOM_PLANE)


def _check_floor_and_base(ctx: _Ctx, model: mujoco.MjModel, v: dict[str, Any]) -> None:
    if not any(model.geom_bodyid[g] == 0 and int(model.geom_type[g]) == _PLANE for g in range(model.ngeom)):
        # the envs detect foot and termination contacts against this floor
        raise ctx.fail("scene", f"{v['scene']} has no plane geom in the worldbody",
                       'a floor: <geom name="floor" type="plane"/> in the worldbody')
    base = _id(model, _J.mjOBJ_BODY, v["base_body"])
    if base < 0:
        raise ctx.fail("base_body", f"{v['base_body']!r} is not a body of {v['scene']}",
                       f"one of {_names(model, _J.mjOBJ_BODY, model.nbody)[1:]}")
    if not any(model.jnt_bodyid[j] == base and int(model.jnt_type[j]) == _FREE for j in range(model.njnt)):
        raise ctx.fail("base_body", f"body {v['base_body']!r} has no free joint", "the free-floating base body")
    site = _id(model, _J.mjOBJ_SITE, v["imu_site"])
    if site < 0:
        raise ctx.fail("imu_site", f"{v['imu_site']!r} is not a site of {v['scene']}",
                       f"one of {_names(model, _J.mjOBJ_SITE, model.nsite)}")
    if model.site_bodyid[site] != base:
        raise ctx.fail("imu_site", f"site {v['imu_site']!r} is on body "
                       f"{_name(model, _J.mjOBJ_BODY, model.site_bodyid[site])!r}", f"a site on {v['base_body']!r}")


def _check_joints_and_actuators(ctx: _Ctx, model: mujoco.MjModel, v: dict[str, Any]) -> list[int]:
    """Actuator i must drive joint i: the envs write actions straight into ctrl in this order."""
    joints, actuators = v["joints"], v["actuators"]
    hinge_names = [_name(model, _J.mjOBJ_JOINT, j) for j in range(model.njnt)
                   if int(model.jnt_type[j]) in _HINGE_OR_SLIDE]
    joint_ids = []
    for i, name in enumerate(joints):
        if name not in hinge_names:
            raise ctx.fail(f"joints[{i}]", f"{name!r} is not a hinge/slide joint of {v['scene']}",
                           f"one of {hinge_names}")
        joint_ids.append(_id(model, _J.mjOBJ_JOINT, name))
    if len(joints) != model.nu:
        raise ctx.fail("joints", f"{len(joints)} joints but the MJCF has {model.nu} actuators",
                       f"{model.nu} joints, one per actuator")
    if len(actuators) != len(joints):
        raise ctx.fail("actuators", f"{len(actuators)} names for {len(joints)} joints", f"{len(joints)} names")

    act_names = _names(model, _J.mjOBJ_ACTUATOR, model.nu)
    drives_joint = [int(model.actuator_trntype[k]) == _TRN_JOINT for k in range(model.nu)]
    for i, (name, j) in enumerate(zip(actuators, joint_ids)):
        a = _id(model, _J.mjOBJ_ACTUATOR, name)
        if a < 0:
            raise ctx.fail(f"actuators[{i}]", f"{name!r} is not an actuator of {v['scene']}", f"one of {act_names}")
        if a != i or not drives_joint[a] or model.actuator_trnid[a, 0] != j:
            driven = _name(model, _J.mjOBJ_JOINT, model.actuator_trnid[a, 0]) if drives_joint[a] else "no joint"
            drivers = [act_names[k] for k in range(model.nu) if drives_joint[k] and model.actuator_trnid[k, 0] == j]
            problem = (f"{name!r} drives {driven!r}, not joints[{i}] = {joints[i]!r}" if a == i or driven != joints[i]
                       else f"{name!r} is actuator {a} in the MJCF, not {i}")
            raise ctx.fail(f"actuators[{i}]", problem,
                           f"the actuator driving {joints[i]!r} as MJCF actuator {i}: "
                           f"{drivers or 'none in the MJCF'}")
        _check_position_actuator(ctx, model, a, i, v)
    return joint_ids


def _check_pose(ctx: _Ctx, model: mujoco.MjModel, joint_ids: list[int], v: dict[str, Any]) -> None:
    pose = v["default_pose"]
    if len(pose) != len(joint_ids):
        raise ctx.fail("default_pose", f"{len(pose)} values for {len(joint_ids)} joints", f"{len(joint_ids)} values")
    for i, (q, j) in enumerate(zip(pose, joint_ids)):
        lo, hi = model.jnt_range[j]
        if model.jnt_limited[j] and not lo <= q <= hi:
            raise ctx.fail(f"default_pose[{i}]", f"{q} is outside the range of {v['joints'][i]!r}",
                           f"a value in [{lo:g}, {hi:g}]")


def _check_contact_geoms(ctx: _Ctx, model: mujoco.MjModel, v: dict[str, Any]) -> None:
    geom_names = [n for n in _names(model, _J.mjOBJ_GEOM, model.ngeom) if not n.startswith("#")]
    for i, name in enumerate(v["foot_geoms"]):
        g = _id(model, _J.mjOBJ_GEOM, name)
        if g < 0:
            raise ctx.fail(f"foot_geoms[{i}]", f"{name!r} is not a geom of {v['scene']}", f"one of {geom_names}")
        if model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0:
            raise ctx.fail(f"foot_geoms[{i}]", f"geom {name!r} has contype=conaffinity=0 and never touches the floor",
                           "a colliding geom")
    body_names = _names(model, _J.mjOBJ_BODY, model.nbody)[1:]
    for i, name in enumerate(v["termination_bodies"]):
        if _id(model, _J.mjOBJ_BODY, name) <= 0:
            raise ctx.fail(f"termination_bodies[{i}]", f"{name!r} is not a body of {v['scene']}",
                           f"one of {body_names}")


def _check_timing(ctx: _Ctx, model: mujoco.MjModel, v: dict[str, Any]) -> None:
    dt = float(model.opt.timestep)
    if not _close(v["physics_dt"], dt):
        raise ctx.fail("physics_dt", f"{v['physics_dt']} differs from the MJCF timestep", f"{dt:g} (option timestep)")
    ratio = v["control_dt"] / dt
    if round(ratio) < 1 or not _close(ratio, round(ratio)):
        raise ctx.fail("control_dt", f"{v['control_dt']} is not a multiple of the MJCF timestep {dt:g}",
                       f"k * {dt:g} for an integer k >= 1, e.g. {max(1, round(ratio)) * dt:g}")


def _check_position_actuator(ctx: _Ctx, model: mujoco.MjModel, a: int, i: int, v: dict[str, Any]) -> None:
    """A <position kp kv> actuator compiles to gain = kp, bias = (0, -kp, -kv); compare with kp/kd/torque_limit."""
    name = v["actuators"][i]
    gain, bias = model.actuator_gainprm[a], model.actuator_biasprm[a]
    is_position = (int(model.actuator_gaintype[a]) == int(mujoco.mjtGain.mjGAIN_FIXED)
                   and int(model.actuator_biastype[a]) == int(mujoco.mjtBias.mjBIAS_AFFINE)
                   and bias[0] == 0 and _close(bias[1], -gain[0]))
    if not is_position:
        raise ctx.fail(f"actuators[{i}]", f"{name!r} is not a position servo", "a <position kp=.. kv=..> actuator")
    if not _close(v["kp"], gain[0]):
        raise ctx.fail("kp", f"{v['kp']} disagrees with actuator {name!r}", f"{gain[0]:g} (the MJCF kp)")
    if not _close(v["kd"], -bias[2]):
        raise ctx.fail("kd", f"{v['kd']} disagrees with actuator {name!r}", f"{-bias[2]:g} (the MJCF kv)")
    lo, hi = model.actuator_forcerange[a]
    if not model.actuator_forcelimited[a] or not (_close(-lo, v["torque_limit"]) and _close(hi, v["torque_limit"])):
        found = f"forcerange [{lo:g}, {hi:g}]" if model.actuator_forcelimited[a] else "no forcerange"
        raise ctx.fail("torque_limit", f"{v['torque_limit']} disagrees with actuator {name!r} ({found})",
                       f"{hi:g} (the MJCF forcerange)" if model.actuator_forcelimited[a]
                       else f"forcerange=\"{-v['torque_limit']:g} {v['torque_limit']:g}\" on the actuator")


def _check_home_key(ctx: _Ctx, model: mujoco.MjModel, joint_ids: list[int], v: dict[str, Any]) -> None:
    """The MJCF's `home` keyframe is where envs reset to, so it must hold the same pose as default_pose."""
    k = _id(model, mujoco.mjtObj.mjOBJ_KEY, HOME_KEY)
    if k < 0:
        raise ctx.fail("default_pose", f"the MJCF has no keyframe {HOME_KEY!r}",
                       f"a <key name=\"{HOME_KEY}\"> holding default_pose in qpos and ctrl")
    qpos, ctrl = model.key_qpos[k], model.key_ctrl[k]
    for i, (q, j) in enumerate(zip(v["default_pose"], joint_ids)):
        if not _close(q, qpos[model.jnt_qposadr[j]]):
            raise ctx.fail(f"default_pose[{i}]", f"{q} differs from keyframe {HOME_KEY!r}",
                           f"{qpos[model.jnt_qposadr[j]]:g} (key qpos of {v['joints'][i]!r})")
        if not _close(q, ctrl[i]):
            raise ctx.fail(f"default_pose[{i}]", f"{q} differs from the ctrl of keyframe {HOME_KEY!r}",
                           f"{ctrl[i]:g} (key ctrl of actuator {i})")


def _check_values(ctx: _Ctx, v: dict[str, Any]) -> None:
    """Plain-number sanity that needs no model."""
    for key in ("kp", "kd", "torque_limit", "action_scale", "nominal_height", "physics_dt", "control_dt"):
        if v[key] <= 0 and not (key == "kd" and v[key] == 0):
            raise ctx.fail(key, f"got {v[key]}", "a positive number")
    if v["min_height"] >= v["nominal_height"]:
        raise ctx.fail("min_height", f"{v['min_height']} >= nominal_height {v['nominal_height']}",
                       f"a height below nominal_height {v['nominal_height']}")
    if not 0 <= v["fall_height"] < v["min_height"]:
        raise ctx.fail("fall_height", f"got {v['fall_height']}", f"a height in [0, min_height {v['min_height']})")
    if not 0 < v["max_tilt_deg"] < 90:
        raise ctx.fail("max_tilt_deg", f"got {v['max_tilt_deg']}", "an angle in (0, 90) degrees")
    gait = v["gait"]
    if gait["period_s"] <= 0:
        raise ctx.fail("gait.period_s", f"got {gait['period_s']}", "a positive period in seconds")
    if not 0 < gait["duty"] < 1:
        raise ctx.fail("gait.duty", f"got {gait['duty']}", "a stance fraction in (0, 1)")
    n_feet = len(v["foot_geoms"])
    if len(gait["phase_offsets"]) != n_feet:
        raise ctx.fail("gait.phase_offsets", f"{len(gait['phase_offsets'])} offsets for {n_feet} feet",
                       f"{n_feet} offsets, one per foot_geoms entry")
    for i, p in enumerate(gait["phase_offsets"]):
        if not 0 <= p < 1:
            raise ctx.fail(f"gait.phase_offsets[{i}]", f"got {p}", "a phase in [0, 1)")
    swing = gait.get("swing_pose", ())
    if swing and len(swing) != n_feet:
        raise ctx.fail("gait.swing_pose", f"{len(swing)} rows for {n_feet} feet", f"{n_feet} rows, one per foot")
    n_joints = len(v["joints"])
    for i, row in enumerate(swing):
        if len(row) != n_joints:
            raise ctx.fail(f"gait.swing_pose[{i}]", f"{len(row)} offsets for {n_joints} joints",
                           f"{n_joints} joint offsets in rad, action order")


def load_robot(name_or_folder: str | os.PathLike) -> RobotSpec:
    """Parse and validate a robot: a name under `robots_dir()` or a path to a folder holding robot.toml.

    Raises RobotSpecError (a ValueError) naming the first bad field and the expected value.
    """
    folder = _resolve_folder(name_or_folder)
    path = folder / SPEC_FILE
    ctx = _Ctx(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise RobotSpecError(f"{path.name}: not valid TOML ({exc}); expected a TOML file") from exc

    v = _parse_table(ctx, "", raw, _TOP)
    v.setdefault("scene", "scene.xml")
    v["gait"] = _parse_table(ctx, "gait.", v["gait"], _GAIT)
    _check_values(ctx, v)

    scene = (folder / v["scene"]).resolve()
    model = _compile(ctx, scene)
    _check_model(ctx, model, v)

    gait = v["gait"]
    return RobotSpec(
        name=folder.name,
        folder=folder,
        scene_xml=scene,
        base_body=v["base_body"],
        imu_site=v["imu_site"],
        joint_names=v["joints"],
        actuator_names=v["actuators"],
        default_pose=v["default_pose"],
        kp=v["kp"],
        kd=v["kd"],
        torque_limit=v["torque_limit"],
        action_scale=v["action_scale"],
        foot_geoms=v["foot_geoms"],
        termination_bodies=v["termination_bodies"],
        nominal_height=v["nominal_height"],
        min_height=v["min_height"],
        max_tilt_deg=v["max_tilt_deg"],
        fall_height=v["fall_height"],
        gait=GaitSpec(kind=gait["kind"], period_s=gait["period_s"], duty=gait["duty"],
                      phase_offsets=gait["phase_offsets"], swing_pose=gait.get("swing_pose", ())),
        physics_dt=v["physics_dt"],
        control_dt=v["control_dt"],
    )


def compile_model(spec: RobotSpec) -> mujoco.MjModel:
    """The compiled scene of a loaded spec (a fresh MjModel each call: callers may mutate theirs)."""
    return mujoco.MjModel.from_xml_path(str(spec.scene_xml))


__all__ = ["HOME_KEY", "ROBOTS_DIR", "SPEC_FILE", "RobotSpecError", "compile_model", "list_robots",
           "load_robot", "robots_dir"]
