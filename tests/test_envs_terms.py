"""Task terms and task configs on synthetic arrays, against independent references (scipy rotations, formulas)."""

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from legged_cmorl.envs import terms
from legged_cmorl.envs.config import TaskConfig
from legged_cmorl.envs.tasks import list_tasks, resolve_config


def _wxyz(rot: Rotation) -> np.ndarray:
    xyzw = rot.as_quat()
    return np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1)


def test_quat_rotate_inverse_matches_scipy():
    rng = np.random.default_rng(0)
    rot = Rotation.random(64, random_state=1)
    vec = rng.normal(size=(64, 3))
    expected = rot.inv().apply(vec)
    np.testing.assert_allclose(terms.quat_rotate_inverse(_wxyz(rot), vec), expected, atol=1e-12)
    np.testing.assert_allclose(terms.projected_gravity(_wxyz(rot)), rot.inv().apply([0.0, 0.0, -1.0]), atol=1e-12)


def test_tilt_and_balance_cost():
    angles = np.array([0.0, 10.0, 14.9, 15.1, 30.0, 120.0])
    quat = _wxyz(Rotation.from_euler("x", angles[:, None], degrees=True))
    np.testing.assert_allclose(terms.tilt_deg(quat), angles, atol=1e-6)
    # yaw does not tilt
    yawed = _wxyz(Rotation.from_euler("zx", np.stack([np.full(6, 70.0), angles], 1), degrees=True))
    np.testing.assert_allclose(terms.tilt_deg(yawed), angles, atol=1e-6)
    np.testing.assert_array_equal(terms.balance_cost(quat, 15.0), [0, 0, 0, 1, 1, 1])


def test_height_cost():
    np.testing.assert_array_equal(terms.height_cost(np.array([0.1, 0.199, 0.2, 0.3]), 0.2), [1, 1, 0, 0])


def test_trot_reference_and_foot_contact_cost():
    offsets = np.array([0.0, 0.5, 0.5, 0.0])  # FL, FR, RL, RR: diagonal pairs in phase
    phase = np.array([0.1, 0.6, 0.1])
    standing = np.array([False, False, True])
    ref = terms.stance_reference(phase, offsets, 0.5, standing)
    np.testing.assert_array_equal(ref, [[1, 0, 0, 1], [0, 1, 1, 0], [1, 1, 1, 1]])
    np.testing.assert_array_equal(terms.foot_contact_cost(ref, ref), [0, 0, 0])
    np.testing.assert_array_equal(terms.foot_contact_cost(~ref, ref), [1, 1, 1])
    one_off = ref.copy()
    one_off[:, 0] = ~one_off[:, 0]
    np.testing.assert_array_equal(terms.foot_contact_cost(one_off, ref), [0.25, 0.25, 0.25])


def test_swing_lift_is_a_half_sine_over_each_feet_swing_phase():
    offsets = np.array([0.0, 0.5])  # two feet half a cycle apart, duty 0.6: swing is local phase [0.6, 1)
    phase = np.array([0.0, 0.6, 0.7, 0.8, 0.9, 0.3, 0.8])
    standing = np.array([False] * 6 + [True])
    lift = terms.swing_lift(phase, offsets, 0.6, standing)
    s = (np.array([0.6, 0.7, 0.8, 0.9]) - 0.6) / 0.4
    np.testing.assert_allclose(lift[1:5, 0], np.sin(np.pi * s), atol=1e-12)  # 0, sin(pi/4), 1, sin(3 pi/4)
    assert lift[0, 0] == 0.0 and lift[5, 0] == 0.0  # stance
    np.testing.assert_allclose(lift[5, 1], np.sin(np.pi * 0.5), atol=1e-12)  # foot 1 at local 0.8: mid-swing
    np.testing.assert_array_equal(lift[1:5, 1], 0.0)  # foot 1 in stance while foot 0 swings
    np.testing.assert_array_equal(lift[6], 0.0)  # told to stand: no lift
    # it lifts exactly where the stance reference says swing
    ref = terms.stance_reference(phase, offsets, 0.6, standing)
    assert np.all((lift > 0) <= ~ref)


def test_gait_phase_wraps():
    np.testing.assert_allclose(terms.gait_phase(np.array([0.0, 0.25, 0.5, 1.25]), 0.5), [0, 0.5, 0, 0.5])


def test_standing_threshold():
    cmd = np.array([[0.0, 0.0, 0.0], [0.05, 0.05, 0.05], [0.2, 0.0, 0.0], [0.0, 0.0, -0.3]])
    np.testing.assert_array_equal(terms.is_standing(cmd, 0.1), [True, True, False, False])


def test_velocity_tracking_maximal_at_command_and_formula():
    cmd = np.array([[1.0, 0.2, -0.3]] * 3)
    lin = np.array([[1.0, 0.2, 0.5], [0.5, 0.2, 0.0], [1.0, 0.2, 0.0]])
    ang = np.array([[0.0, 0.0, -0.3], [0.0, 0.0, -0.3], [0.1, 0.0, 0.2]])
    r = terms.velocity_tracking(lin, ang, cmd)
    assert r[0] == pytest.approx(1.5)  # vertical velocity and roll/pitch rates do not count
    assert r[1] == pytest.approx(np.exp(-0.25 / 0.25) + 0.5)
    assert r[2] == pytest.approx(1.0 + 0.5 * np.exp(-0.25 / 0.25))


def test_power_energy_and_smoothness():
    tau = np.array([[[1.0, -2.0], [3.0, 0.0]]])  # [B=1, S=2, J=2]
    qd = np.array([[[2.0, 1.0], [-1.0, 5.0]]])
    power = terms.joint_power(tau, qd)
    assert power[0] == pytest.approx(((2 + 2) + (3 + 0)) / 2)
    # at the commanded motion it is exp(-P / scale); each tracking error costs as in velocity_tracking's kernels
    still, cmd = np.zeros((3, 3)), np.zeros((3, 3))
    lin = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.3, -0.4, 0.0]])
    ang = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.5], [0.0, 0.0, 0.0]])
    p = np.array([0.0, 100.0, 50.0])
    assert terms.energy_efficiency(p, 100.0, still, still, cmd, 0.25) == pytest.approx([1.0, np.exp(-1), np.exp(-0.5)])
    assert terms.energy_efficiency(p, 100.0, lin, ang, cmd, 0.25) == pytest.approx(
        [1.0, np.exp(-1 - 0.25 / 0.25), np.exp(-0.5 - 0.25 / 0.25)])
    # standing still is not the optimum of a walking command: a robot at the command with some power beats it
    walk = np.array([[1.0, 0.0, 0.0]])
    at_command = terms.energy_efficiency(np.array([60.0]), 100.0, walk, np.zeros((1, 3)), walk, 0.25)
    standing = terms.energy_efficiency(np.array([4.0]), 100.0, np.zeros((1, 3)), np.zeros((1, 3)), walk, 0.25)
    assert at_command[0] > 10 * standing[0]
    a = np.array([[0.0, 0.0], [1.0, -1.0]])
    assert terms.smoothness(a, np.zeros_like(a), 0.1) == pytest.approx([1.0, np.exp(-10.0)])


def test_unknown_task_lists_known():
    with pytest.raises(ValueError, match="known tasks: quadruped, biped"):
        resolve_config("hexapod", {})
    assert list_tasks() == ["quadruped", "biped"]


def test_unknown_override_names_key_and_valid_keys():
    with pytest.raises(ValueError) as exc:
        resolve_config("quadruped", {"episode_lenght_s": 5.0})
    assert "episode_lenght_s" in str(exc.value) and "episode_length_s" in str(exc.value)


@pytest.mark.parametrize("key,value,match", [
    ("episode_length_s", -1.0, "positive"),
    ("randomize", 1, "true or false"),
    ("friction_range", [1.0], r"\[low, high\]"),
    ("friction_range", [1.2, 0.4], "low <= high"),
    ("objectives", ["velocity_tracking", "speed"], "unknown objective 'speed'"),
    ("objectives", "velocity_tracking", "list of names"),
    ("stand_fraction", 1.5, r"\[0, 1\]"),
    ("axis_zero_fraction", 1.5, r"axis_zero_fraction: expected a share in \[0, 1\]"),
    ("num_threads", -1, "num_threads"),
])
def test_bad_override_values(key, value, match):
    with pytest.raises(ValueError, match=match):
        resolve_config("quadruped", {key: value})


def test_config_round_trips_through_json():
    cfg = resolve_config("biped", {"objectives": ["velocity_tracking", "energy_efficiency", "smoothness"],
                                   "randomize": False, "friction_range": (0.5, 1)})
    data = json.loads(json.dumps(cfg.to_dict()))
    again = resolve_config("biped", data)
    assert again == cfg and isinstance(again, TaskConfig)
    assert again.objectives == ("velocity_tracking", "energy_efficiency", "smoothness")
