"""Robot folders: both robots load, their MJCF matches the published dimensions, they stand under PD in real
MuJoCo, each is its own left/right mirror image, and every kind of broken robot.toml / MJCF is rejected with an error
naming the field."""

from __future__ import annotations

import math
import re
import shutil
from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np
import pytest

from legged_cmorl.robots import (
    HOME_KEY,
    ROBOTS_DIR,
    RobotSpec,
    RobotSpecError,
    compile_model,
    list_robots,
    load_robot,
)

ROBOTS = ("quadruped", "biped")


@pytest.fixture(scope="module")
def specs() -> dict[str, RobotSpec]:
    return {name: load_robot(name) for name in ROBOTS}


@pytest.fixture(scope="module")
def models(specs) -> dict[str, mujoco.MjModel]:
    return {name: compile_model(spec) for name, spec in specs.items()}


def test_list_robots_finds_both_and_robots_dir_is_the_repo_folder():
    assert set(ROBOTS) <= set(list_robots())
    assert ROBOTS_DIR == Path(__file__).resolve().parents[1] / "robots"


@pytest.mark.parametrize("name", ROBOTS)
def test_spec_agrees_with_compiled_model(name, specs, models):
    spec, m = specs[name], models[name]
    assert spec.name == name and spec.scene_xml.is_file()
    assert len(spec.joint_names) == len(spec.actuator_names) == len(spec.default_pose) == m.nu
    for i, (jname, aname) in enumerate(zip(spec.joint_names, spec.actuator_names)):
        a = m.actuator(aname).id
        assert a == i, "actuator i must be the i-th ctrl entry so that actions map straight onto ctrl"
        j = m.joint(jname).id
        assert m.actuator_trnid[a, 0] == j
        np.testing.assert_allclose(m.actuator_ctrlrange[a], m.jnt_range[j])  # ctrlrange = joint range
        assert m.actuator_gainprm[a, 0] == spec.kp and -m.actuator_biasprm[a, 2] == spec.kd
        np.testing.assert_allclose(m.actuator_forcerange[a], [-spec.torque_limit, spec.torque_limit])
    assert m.opt.timestep == spec.physics_dt
    assert int(m.opt.integrator) == int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST)
    assert round(spec.control_dt / spec.physics_dt) == 4  # 50 Hz policy, 4 substeps
    assert spec.fall_height < spec.min_height < spec.nominal_height
    assert len(spec.gait.phase_offsets) == len(spec.foot_geoms)


@pytest.mark.parametrize("name", ROBOTS)
def test_imu_sensors_and_home_key(name, specs, models):
    spec, m = specs[name], models[name]
    site = m.site(spec.imu_site).id
    assert m.site_bodyid[site] == m.body(spec.base_body).id
    kinds = {int(m.sensor_type[s]) for s in range(m.nsensor) if m.sensor_objid[s] == site}
    expected = {int(mujoco.mjtSensor.mjSENS_GYRO), int(mujoco.mjtSensor.mjSENS_ACCELEROMETER),
                int(mujoco.mjtSensor.mjSENS_FRAMEQUAT)}
    assert expected <= kinds
    key = m.key(HOME_KEY)
    qadr = [m.jnt_qposadr[m.joint(j).id] for j in spec.joint_names]
    np.testing.assert_allclose(key.qpos[qadr], spec.default_pose)
    np.testing.assert_allclose(key.ctrl, spec.default_pose)


@pytest.mark.parametrize("name", ROBOTS)
def test_self_collision_off_and_feet_touch_the_floor(name, specs, models):
    """Robot geoms never collide with each other; every foot geom collides with the floor (MuJoCo's mask rule)."""
    spec, m = specs[name], models[name]
    floor = m.geom("floor").id

    def collides(g1: int, g2: int) -> bool:
        return bool((m.geom_contype[g1] & m.geom_conaffinity[g2]) or (m.geom_contype[g2] & m.geom_conaffinity[g1]))

    robot = [g for g in range(m.ngeom) if m.geom_bodyid[g] != 0]
    assert not any(collides(a, b) for a in robot for b in robot if a < b)
    for foot in spec.foot_geoms:
        g = m.geom(foot).id
        assert collides(g, floor)
        assert m.geom_friction[g, 0] == pytest.approx(1.0) and m.geom_condim[g] == 3
    for body in spec.termination_bodies:
        b = m.body(body).id
        assert any(collides(g, floor) for g in robot if m.geom_bodyid[g] == b), f"{body} cannot touch the floor"
    assert all(int(m.geom_type[g]) != int(mujoco.mjtGeom.mjGEOM_MESH) for g in range(m.ngeom))


def test_quadruped_dimensions_match_the_go2_class_figures(specs, models):
    spec, m = specs["quadruped"], models["quadruped"]
    base = m.body(spec.base_body).id
    assert m.body_subtreemass[base] == pytest.approx(15.0, abs=0.6)
    assert m.body_mass[base] == pytest.approx(6.9, abs=0.3)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key(HOME_KEY).id)
    mujoco.mj_forward(m, d)
    for leg, (sx, sy) in {"FL": (1, 1), "FR": (1, -1), "RL": (-1, 1), "RR": (-1, -1)}.items():
        np.testing.assert_allclose(m.body(f"{leg}_hip").pos, [sx * 0.1934, sy * 0.0465, 0.0])
        np.testing.assert_allclose(m.body(f"{leg}_calf").pos, [0, 0, -0.213])
        foot = m.geom(f"{leg}_foot")
        assert foot.size[0] == pytest.approx(0.022)
        np.testing.assert_allclose(foot.pos, [0, 0, -0.213])
        # Feet just touch the floor in the home key: analytic base height L (cos(0.8) + cos(0.8 - 1.5)) + r.
        assert d.geom_xpos[foot.id][2] == pytest.approx(foot.size[0], abs=1e-3)
    assert d.qpos[2] == pytest.approx(0.213 * (math.cos(0.8) + math.cos(0.7)) + 0.022, abs=1e-3)
    # Go2 joint ranges (rad).
    np.testing.assert_allclose(m.joint("FL_hip_joint").range, [-1.0472, 1.0472])
    np.testing.assert_allclose(m.joint("RR_thigh_joint").range, [-1.5708, 3.4907])
    np.testing.assert_allclose(m.joint("FR_calf_joint").range, [-2.7227, -0.83776])
    # Trot: diagonal pairs in phase, lateral pairs half a cycle apart.
    off = dict(zip((g.split("_")[0] for g in spec.foot_geoms), spec.gait.phase_offsets))
    assert off["FL"] == off["RR"] and off["FR"] == off["RL"] and abs(off["FL"] - off["FR"]) == 0.5


def test_biped_dimensions(specs, models):
    spec, m = specs["biped"], models["biped"]
    assert len(spec.joint_names) == 10 and len(spec.foot_geoms) == 2
    assert 15.0 <= m.body_subtreemass[m.body(spec.base_body).id] <= 25.0
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key(HOME_KEY).id)
    mujoco.mj_forward(m, d)
    assert 0.7 <= d.qpos[2] <= 0.9
    for foot in spec.foot_geoms:
        g = m.geom(foot).id
        assert int(m.geom_type[g]) == int(mujoco.mjtGeom.mjGEOM_BOX)
        # Flat feet: the sole (box centre minus half height) is on the floor and level in the home pose.
        assert d.geom_xpos[g][2] - m.geom_size[g][2] == pytest.approx(0.0, abs=1e-3)
        assert d.geom_xmat[g].reshape(3, 3)[2, 2] == pytest.approx(1.0, abs=1e-6)
    off = spec.gait.phase_offsets
    assert abs(off[0] - off[1]) == 0.5


def _stand(m: mujoco.MjModel, spec: RobotSpec, seconds: float) -> tuple[np.ndarray, float, set[str]]:
    """Hold the PD targets at default_pose from the home key; return base heights, max tilt (deg), touching geoms."""
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key(HOME_KEY).id)
    d.ctrl[:] = spec.default_pose
    base = m.body(spec.base_body).id
    heights, tilt, touching = [], 0.0, set()
    for _ in range(round(seconds / m.opt.timestep)):
        mujoco.mj_step(m, d)
        heights.append(d.xpos[base][2])
        tilt = max(tilt, math.degrees(math.acos(min(1.0, d.xmat[base][8]))))  # angle of body z from world z
        for c in d.contact[: d.ncon]:
            touching.add(m.geom(c.geom2 if c.geom1 == m.geom("floor").id else c.geom1).name)
    return np.array(heights), tilt, touching


# How far the base may drift from nominal_height after the first 0.5 s of settling (PD sag and contact rocking).
STAND_TOL = {"quadruped": 0.015, "biped": 0.015}


@pytest.mark.parametrize("name", ROBOTS)
def test_stands_in_home_pose_under_pd_for_two_seconds(name, specs, models):
    spec, m = specs[name], models[name]
    h, tilt, touching = _stand(m, spec, 2.0)
    settled = h[round(0.5 / m.opt.timestep):]
    assert np.all(np.abs(settled - spec.nominal_height) < STAND_TOL[name]), (settled.min(), settled.max())
    assert h.min() > spec.min_height  # never sags into the height constraint
    assert tilt < 5.0
    assert touching == set(spec.foot_geoms)


def test_standing_check_detects_a_robot_without_torque(specs):
    """Negative control for the standing test: with no actuator torque the quadruped collapses below min_height."""
    spec = specs["quadruped"]
    m = compile_model(spec)
    m.actuator_forcerange[:] = [[-0.5, 0.5]] * m.nu
    h, _, touching = _stand(m, spec, 1.0)
    assert h[-1] < spec.min_height
    assert touching - set(spec.foot_geoms)


# --------------------------------------------------------------------------------------------------------------
# Broken folders. Each case edits one file of a temp copy and names the field the error must mention and a part of
# the expected value it must give.


def _sub(pattern: str, repl: str, flags: int = re.M) -> Callable[[str], str]:
    def edit(text: str) -> str:
        new, n = re.subn(pattern, repl, text, count=1, flags=flags)
        assert n == 1, f"test edit {pattern!r} matched nothing"
        return new

    return edit


SWING_POSE = r"^swing_pose = \[.*?^\]\n"  # the robot's multi-line swing pose, replaced whole


def _swing_pose(rows: int, joints: int) -> str:
    return f"swing_pose = {[[0.0] * joints] * rows}\n"


TOML_CASES = {
    "unknown key": (_sub(r"^kp = ", 'colour = "red"\nkp = '), "colour", "one of"),
    "unknown key in table": (_sub(r"^duty = ", "swing = 1\nduty = "), "gait.swing", "one of"),
    "missing key": (_sub(r"^kp = 40\.0\n", ""), "kp", "missing"),
    "missing table": (_sub(r"^\[gait\].*\Z", "", re.M | re.S), "gait", "missing"),
    "task facts are not robot facts": (_sub(r"^\[gait\]", "[thresholds]\nheight = 0.025\n\n[gait]"), "thresholds",
                                       "one of"),
    "wrong type": (_sub(r"^kp = 40\.0", 'kp = "forty"'), "kp", "a finite number"),
    "wrong list type": (_sub(r"^foot_geoms = .*$", 'foot_geoms = "FL_foot"'), "foot_geoms", "list of strings"),
    "bool is not a number": (_sub(r"^action_scale = .*$", "action_scale = true"), "action_scale", "number"),
    "joint not in MJCF": (_sub(r'"FR_hip_joint", "FR_thigh', '"FR_hipp_joint", "FR_thigh'), "joints[3]",
                          "FR_hip_joint"),
    "duplicate joint": (_sub(r'"FR_hip_joint", "FR_thigh', '"FL_hip_joint", "FR_thigh'), "joints[3]", "unique"),
    "actuator order": (_sub(r'actuators = \[\n  "FL_hip_joint", "FL_thigh_joint"',
                            'actuators = [\n  "FL_thigh_joint", "FL_hip_joint"'), "actuators[0]", "FL_hip_joint"),
    "actuator missing": (_sub(r'actuators = \[\n  "FL_hip_joint"', 'actuators = [\n  "FL_hip_motor"'),
                         "actuators[0]", "one of"),
    "foot geom missing": (_sub(r'"FL_foot", "FR_foot"', '"FL_toe", "FR_foot"'), "foot_geoms[0]", "FL_foot"),
    "termination body missing": (_sub(r'"base", "FL_thigh"', '"trunk", "FL_thigh"'), "termination_bodies[0]",
                                 "base"),
    "base body missing": (_sub(r'^base_body = "base"', 'base_body = "torso"'), "base_body", "one of"),
    "base body not free": (_sub(r'^base_body = "base"', 'base_body = "FL_hip"'), "base_body", "free"),
    "imu site missing": (_sub(r'^imu_site = "imu"', 'imu_site = "gyro"'), "imu_site", "imu"),
    "pose outside range": (_sub(r"^  0\.0, 0\.8, -1\.5,", "  0.0, 0.8, -3.0,"), "default_pose[2]",
                           "[-2.7227, -0.83776]"),
    "pose differs from home key": (_sub(r"^  0\.0, 0\.8, -1\.5,", "  0.0, 0.9, -1.5,"), "default_pose[1]", "0.8"),
    "pose too short": (_sub(r"^  0\.0, 0\.8, -1\.5,\n", ""), "default_pose", "12 values"),
    "kp disagrees": (_sub(r"^kp = 40\.0", "kp = 35.0"), "kp", "40"),
    "kd disagrees": (_sub(r"^kd = 1\.0", "kd = 2.0"), "kd", "1"),
    "torque limit disagrees": (_sub(r"^torque_limit = 25\.0", "torque_limit = 33.5"), "torque_limit", "25"),
    "gait offsets count": (_sub(r"^phase_offsets = .*$", "phase_offsets = [0.0, 0.5, 0.5]"), "gait.phase_offsets",
                           "4 offsets"),
    "gait offset out of [0, 1)": (_sub(r"^phase_offsets = .*$", "phase_offsets = [0.0, 0.5, 1.5, 0.0]"),
                                  "gait.phase_offsets[2]", "[0, 1)"),
    "gait duty": (_sub(r"^duty = .*$", "duty = 1.0"), "gait.duty", "(0, 1)"),
    "swing pose rows": (_sub(SWING_POSE, _swing_pose(3, 12), re.M | re.S), "gait.swing_pose", "4 rows"),
    "swing pose row length": (_sub(SWING_POSE, _swing_pose(4, 11), re.M | re.S), "gait.swing_pose[0]",
                              "12 joint offsets"),
    "swing pose type": (_sub(SWING_POSE, "swing_pose = [0.1, 0.2]\n", re.M | re.S), "gait.swing_pose[0]",
                        "list of numbers"),
    "control_dt not a multiple": (_sub(r"^control_dt = .*$", "control_dt = 0.0125"), "control_dt", "0.005"),
    "physics_dt differs": (_sub(r"^physics_dt = .*$", "physics_dt = 0.002"), "physics_dt", "0.005"),
    "min_height above nominal": (_sub(r"^min_height = .*$", "min_height = 0.3"), "min_height", "below nominal"),
    "fall_height above min": (_sub(r"^fall_height = .*$", "fall_height = 0.25"), "fall_height", "min_height"),
    "tilt": (_sub(r"^max_tilt_deg = .*$", "max_tilt_deg = 120.0"), "max_tilt_deg", "(0, 90)"),
    "scene missing": (_sub(r'^scene = "scene.xml"', 'scene = "nope.xml"'), "scene", "MJCF file"),
    "not TOML": (_sub(r"^kp = 40\.0", "kp = = 40"), "robot.toml", "TOML"),
}

Q = "quadruped.xml"
MJCF_CASES = {  # (file, edit, field, expected)
    "MJCF kp differs from robot.toml": (Q, _sub(r'<position kp="40"', '<position kp="45"'), "kp", "45"),
    "MJCF forcerange missing": (Q, _sub(r' forcerange="-25 25"', ""), "torque_limit", "forcerange"),
    "MJCF actuator on another joint": (
        Q, _sub(r'name="FL_hip_joint" joint="FL_hip_joint"', 'name="FL_hip_joint" joint="FL_thigh_joint"'),
        "actuators[0]", "FL_hip_joint"),
    "MJCF motor, not a servo": (
        Q, _sub(r'<position class="quadruped" name="FL_hip_joint" joint="FL_hip_joint"/>',
                '<motor name="FL_hip_joint" joint="FL_hip_joint" ctrlrange="-1 1"/>'),
        "actuators[0]", "position"),
    "MJCF actuators declared out of order": (
        Q, _sub(r'(    <position class="quadruped" name="FL_hip_joint" joint="FL_hip_joint"/>\n)'
                r'(    <position class="quadruped" name="FL_thigh_joint" joint="FL_thigh_joint"/>\n)', r"\2\1"),
        "actuators[0]", "as MJCF actuator 0"),
    "MJCF home key missing": (Q, _sub(r'<key name="home"', '<key name="rest"'), "default_pose", "home"),
    "MJCF home ctrl differs": (Q, _sub(r'ctrl="0 0\.8 -1\.5', 'ctrl="0 0.7 -1.5'), "default_pose[1]", "ctrl"),
    "MJCF timestep differs": (Q, _sub(r'timestep="0\.005"', 'timestep="0.004"'), "physics_dt", "0.004"),
    "MJCF does not compile": (Q, _sub(r"</worldbody>", "</worldbody><bogus/>"), "scene", "does not compile"),
    "scene without a floor plane": (
        "scene.xml",
        _sub(r'<geom name="floor" type="plane" size="0 0 0.05"', '<geom name="floor" type="box" size="5 5 0.05"'),
        "scene", "plane"),
}


def _broken_copy(tmp_path: Path, file: str, edit: Callable[[str], str]) -> Path:
    folder = tmp_path / "quadruped"
    shutil.copytree(ROBOTS_DIR / "quadruped", folder)
    target = folder / file
    target.write_text(edit(target.read_text()))
    return folder


@pytest.mark.parametrize("case", sorted(TOML_CASES))
def test_broken_robot_toml_names_the_field(case, tmp_path):
    edit, field, expected = TOML_CASES[case]
    folder = _broken_copy(tmp_path, "robot.toml", edit)
    with pytest.raises(RobotSpecError) as info:
        load_robot(folder)
    msg = str(info.value)
    assert f"{field}:" in msg or msg.startswith(field), msg
    assert expected in msg, msg


@pytest.mark.parametrize("case", sorted(MJCF_CASES))
def test_broken_mjcf_names_the_field(case, tmp_path):
    file, edit, field, expected = MJCF_CASES[case]
    folder = _broken_copy(tmp_path, file, edit)
    with pytest.raises(RobotSpecError) as info:
        load_robot(folder)
    msg = str(info.value)
    assert f"robot.toml: {field}:" in msg, msg
    assert expected in msg, msg


def test_unmodified_copy_loads_and_errors_are_value_errors(tmp_path):
    folder = _broken_copy(tmp_path, "robot.toml", lambda text: text)
    assert load_robot(folder).joint_names == load_robot("quadruped").joint_names
    assert issubclass(RobotSpecError, ValueError)


def test_unknown_robot_lists_known_ones():
    with pytest.raises(RobotSpecError, match=r"unknown robot 'hexapod'.*biped.*quadruped"):
        load_robot("hexapod")


def test_folder_without_robot_toml(tmp_path):
    with pytest.raises(RobotSpecError, match="robot.toml"):
        load_robot(tmp_path)


def test_robots_dir_override_adds_a_robot_by_adding_a_folder(tmp_path, monkeypatch):
    shutil.copytree(ROBOTS_DIR / "quadruped", tmp_path / "dog")
    monkeypatch.setenv("LEGGED_CMORL_ROBOTS", str(tmp_path))
    assert list_robots() == ["dog"]
    spec = load_robot("dog")
    assert spec.name == "dog" and spec.folder == (tmp_path / "dog").resolve()


def _open_loop_trot(m: mujoco.MjModel, spec: RobotSpec, swing: float, seconds: float = 3.0
                    ) -> tuple[float, float, float]:
    """A hand-made trot around default_pose (gait reference from robot.toml): swing legs lift the calf and move the
    thigh forward, stance legs sweep it back. Returns (forward displacement, lowest base height, lowest up-z)."""
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key(HOME_KEY).id)
    home = np.asarray(spec.default_pose)
    thigh = [spec.joint_names.index(f"{leg}_thigh_joint") for leg in ("FL", "FR", "RL", "RR")]
    calf = [spec.joint_names.index(f"{leg}_calf_joint") for leg in ("FL", "FR", "RL", "RR")]
    period, duty, lift = spec.gait.period_s * 0.8, spec.gait.duty, 0.5
    base = m.body(spec.base_body).id
    low, up = np.inf, 1.0
    for k in range(round(seconds / m.opt.timestep)):
        phases = (k * m.opt.timestep / period + np.asarray(spec.gait.phase_offsets)) % 1.0
        ctrl = home.copy()
        for f, ph in enumerate(phases):
            if ph >= duty:  # swing
                s = (ph - duty) / (1 - duty)
                ctrl[calf[f]] -= lift * math.sin(math.pi * s)
                ctrl[thigh[f]] += swing * math.cos(math.pi * s) - 0.5 * lift * math.sin(math.pi * s)
            else:  # stance
                ctrl[thigh[f]] -= swing * math.cos(math.pi * ph / duty)
        d.ctrl[:] = ctrl
        mujoco.mj_step(m, d)
        low, up = min(low, d.xpos[base][2]), min(up, d.xmat[base][8])
    return float(d.xpos[base][0]), float(low), float(up)


def test_quadruped_gains_and_torques_suffice_for_an_open_loop_trot(specs, models):
    """With kp 40 / 25 Nm a scripted trot moves the robot both ways and keeps it upright above min_height: the
    actuators have the authority a learned gait needs."""
    spec, m = specs["quadruped"], models["quadruped"]
    forward, low, up = _open_loop_trot(m, spec, swing=0.2)
    backward, low_b, up_b = _open_loop_trot(m, spec, swing=-0.2)
    assert forward > 0.4 and backward < -0.2, (forward, backward)
    assert min(low, low_b) > spec.min_height
    # Forward it stays within the balance limit; the scripted backward trot, with no feedback, pitches to ~22 deg.
    assert up > math.cos(math.radians(spec.max_tilt_deg))


def test_open_loop_trot_check_rejects_softer_gains(specs):
    """Negative control: at kp 30 the robot sags (stands at ~0.21 m) and the same trot covers ~0.23 m, not ~0.7."""
    spec = specs["quadruped"]
    m = compile_model(spec)
    m.actuator_gainprm[:, 0] = 30.0
    m.actuator_biasprm[:, 1] = -30.0
    forward, _, _ = _open_loop_trot(m, spec, swing=0.2)
    assert forward < 0.4
    h, _, _ = _stand(m, spec, 2.0)
    assert abs(h[-1] - spec.nominal_height) > STAND_TOL["quadruped"]


# Left <-> right name swaps of each robot's naming scheme (biped L_/R_, quadruped FL/FR and RL/RR).
MIRROR_SWAPS = {"biped": (("L_", "R_"),), "quadruped": (("FL", "FR"), ("RL", "RR"))}


def _frame(quat: np.ndarray) -> np.ndarray:
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, quat)
    return mat.reshape(3, 3)


def _mirror_name(name: str, swaps: tuple[tuple[str, str], ...]) -> str:
    for left, right in swaps:
        if name.startswith(left):
            return right + name[len(left):]
        if name.startswith(right):
            return left + name[len(right):]
    return name


@pytest.mark.parametrize("robot", ROBOTS)
def test_the_robots_are_left_right_mirror_images(models, robot):
    """Reflecting y -> -y maps every left body, geom, joint and actuator onto its right twin (positions with y
    negated, the same masses, inertias, sizes, frictions, ranges, damping and gains) and the base onto itself, so a
    learned left/right asymmetry in the gait is the policy's, not the model's."""
    m, swaps = models[robot], MIRROR_SWAPS[robot]
    flip = np.array([1.0, -1.0, 1.0])
    names = [m.body(i).name for i in range(m.nbody)]
    pairs = 0
    for i, name in enumerate(names):
        twin = names.index(_mirror_name(name, swaps))
        np.testing.assert_allclose(m.body_pos[i] * flip, m.body_pos[twin], atol=1e-12, err_msg=name)
        np.testing.assert_allclose(m.body_ipos[i] * flip, m.body_ipos[twin], atol=1e-12, err_msg=name)
        np.testing.assert_allclose(m.body_mass[i], m.body_mass[twin], err_msg=name)
        np.testing.assert_allclose(m.body_inertia[i], m.body_inertia[twin], err_msg=name)
        mine = [g for g in range(m.ngeom) if m.geom_bodyid[g] == i]
        theirs = [g for g in range(m.ngeom) if m.geom_bodyid[g] == twin]
        assert len(mine) == len(theirs), name
        for g, h in zip(mine, theirs):
            np.testing.assert_allclose(m.geom_pos[g] * flip, m.geom_pos[h], atol=1e-12, err_msg=name)
            np.testing.assert_allclose(m.geom_size[g], m.geom_size[h], err_msg=name)
            np.testing.assert_allclose(m.geom_friction[g], m.geom_friction[h], err_msg=name)
            # the frame R reflected in the xz plane is F R F; the primitive shapes are symmetric about their own
            # axes, so each axis of the twin's frame may point either way
            reflected, twin_frame = np.diag(flip) @ _frame(m.geom_quat[g]) @ np.diag(flip), _frame(m.geom_quat[h])
            for k in range(3):
                assert (np.allclose(reflected[:, k], twin_frame[:, k], atol=1e-4)
                        or np.allclose(reflected[:, k], -twin_frame[:, k], atol=1e-4)), name
            assert m.geom_type[g] == m.geom_type[h] and m.geom_contype[g] == m.geom_contype[h], name
        pairs += twin != i
    assert pairs == {"biped": 10, "quadruped": 12}[robot]  # every leg body has a twin
    for j in range(1, m.njnt):  # joint 0 is the free root
        twin = m.joint(_mirror_name(m.joint(j).name, swaps)).id
        np.testing.assert_allclose(m.jnt_range[j], m.jnt_range[twin])
        np.testing.assert_allclose(m.jnt_axis[j], m.jnt_axis[twin])
        np.testing.assert_allclose(m.dof_damping[m.jnt_dofadr[j]], m.dof_damping[m.jnt_dofadr[twin]])
        np.testing.assert_allclose(m.dof_armature[m.jnt_dofadr[j]], m.dof_armature[m.jnt_dofadr[twin]])
    for a in range(m.nu):
        twin = m.actuator(_mirror_name(m.actuator(a).name, swaps)).id
        np.testing.assert_allclose(m.actuator_gainprm[a], m.actuator_gainprm[twin])
        np.testing.assert_allclose(m.actuator_biasprm[a], m.actuator_biasprm[twin])
        np.testing.assert_allclose(m.actuator_forcerange[a], m.actuator_forcerange[twin])
