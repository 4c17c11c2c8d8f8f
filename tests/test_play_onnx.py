"""`legged-cmorl play-onnx`: it refuses input that would drive the robot with NaN targets, and ends with a verdict
(achieved against commanded base-frame velocity, fell or not, exit 1 on a fall or a non-finite value).

The policy is the shipped quadruped, exported once; the falls and blow-ups come from real scenes (`--scene`): the
robot's own MJCF with the home keyframe rolled 90 degrees, or with an absurd gravity.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from apps import deploy_sim
from legged_cmorl.cli import main
from legged_cmorl.envs import terms
from legged_cmorl.export.pipeline import export_policy
from legged_cmorl.robots import load_robot

ROBOT_DIR = Path(__file__).resolve().parents[1] / "robots" / "quadruped"


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    return export_policy(None, tmp_path_factory.mktemp("play") / "out").out_dir


def _scene(tmp_path: Path, old: str, new: str) -> Path:
    """The quadruped's scene with one edit of its MJCF."""
    shutil.copy(ROBOT_DIR / "scene.xml", tmp_path / "scene.xml")
    text = (ROBOT_DIR / "quadruped.xml").read_text()
    assert old in text
    (tmp_path / "quadruped.xml").write_text(text.replace(old, new))
    return tmp_path / "scene.xml"


def _play(capsys, folder, *args) -> tuple[int, str]:
    rc = main(["play-onnx", str(folder), *args])
    return rc, capsys.readouterr().out


def test_a_walking_run_reports_achieved_against_commanded_velocity(folder, capsys):
    rc, out = _play(capsys, folder, "--preference", "1", "0", "--command", "1.0", "0", "0", "--seconds", "3")
    assert rc == 0, out
    assert "fell: no" in out and out.rstrip().endswith("verdict: ok")
    achieved = re.search(r"achieved \(base frame, mean after 1.00 s\): vx ([-+.\d]+) vy ([-+.\d]+) m/s, yaw ([-+.\d]+)",
                         out)
    assert achieved is not None, out
    vx, vy, yaw = (float(x) for x in achieved.groups())
    assert 0.6 < vx < 1.5 and abs(vy) < 0.3 and abs(yaw) < 0.3  # the speed end walks forward (README: 0.92 m/s)
    assert "commanded: vx +1.00 vy +0.00 m/s, yaw +0.00 rad/s" in out


def test_the_runner_velocity_is_the_env_s_base_frame_velocity(folder):
    log = deploy_sim.run(folder, [1, 0], [1.0, 0.0, 0.0], 1.0)
    np.testing.assert_allclose(log["lin_vel_b"], terms.base_lin_vel(log["qpos"], log["qvel"]), atol=1e-12)
    np.testing.assert_allclose(log["ang_vel_b"], terms.base_ang_vel(log["qvel"]), atol=1e-12)
    judged = deploy_sim.verdict(log, [1.0, 0.0, 0.0], 0.02, 1.0)
    start = int(round(0.5 / 0.02))  # a 1 s run settles for half of it
    np.testing.assert_allclose(judged.achieved[:2], log["lin_vel_b"][start:, :2].mean(axis=0))
    assert judged.ok and judged.settle_s == 0.5


def test_a_fall_is_reported_and_exits_1(folder, capsys, tmp_path):
    scene = _scene(tmp_path, 'qpos="0 0 0.3333 1 0 0 0', 'qpos="0 0 0.3333 0.7071 0.7071 0 0')  # on its side
    rc, out = _play(capsys, folder, "--preference", "1", "0", "--seconds", "1", "--scene", str(scene))
    assert rc == 1
    assert "fell: yes, t=0.02 s: the base tilted" in out and out.rstrip().endswith("verdict: FELL")


def test_a_physics_blow_up_stops_the_run_and_exits_1(folder, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warning to ./MUJOCO_LOG.TXT
    option = '<option timestep="0.005" integrator="implicitfast"/>'
    scene = _scene(tmp_path, option, option.replace("/>", ' gravity="0 0 -1e30"/>'))
    rc, out = _play(capsys, folder, "--preference", "1", "0", "--seconds", "1", "--scene", str(scene))
    assert rc == 1
    assert "stopped: t=0.02 s: the physics blew up" in out and out.rstrip().endswith("verdict: NON-FINITE")


@pytest.mark.parametrize("args, message", [
    (["--preference", "nan", "1"], "argument --preference: expected a finite number"),
    (["--preference", "1", "0", "--command", "nan", "0", "0"], "argument --command: expected a finite number"),
    (["--preference", "1", "0", "--command", "inf", "0", "0"], "argument --command: expected a finite number"),
    (["--preference", "1", "0", "--seconds", "0"], "argument --seconds: expected a positive number"),
    (["--preference", "1", "0", "--seconds", "-1"], "argument --seconds: expected a positive number"),
])
def test_input_that_would_drive_nan_targets_is_refused(folder, capsys, args, message):
    with pytest.raises(SystemExit) as exc:
        main(["play-onnx", str(folder), *args])
    assert exc.value.code == 2 and message in capsys.readouterr().err


def test_the_loop_itself_refuses_what_the_flags_would(folder):
    for preference, command, seconds, message in (([np.nan, 1.0], [0, 0, 0], 1.0, "preference"),
                                                  ([1.0, 0.0], [np.nan, 0, 0], 1.0, "command"),
                                                  ([1.0, 0.0], [0, 0, 0], 0.001, "at least one control step")):
        with pytest.raises(ValueError, match=message):
            deploy_sim.run(folder, preference, command, seconds)


def test_policy_json_states_the_fall_rule(folder):
    spec = json.loads((folder / "policy.json").read_text())
    robot = load_robot("quadruped")
    assert spec["termination"]["fall_height"] == robot.fall_height
    assert spec["termination"]["bodies"] == list(robot.termination_bodies)
    assert spec["termination"]["fall_tilt_deg"] == spec["task"]["overrides"]["fall_tilt_deg"]
