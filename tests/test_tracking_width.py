"""The tracking objective's command-scaled kernel width (`tracking_width_floor`): formula, objectives, refusals."""

import numpy as np
import pytest
from state_reference import base_frame_twist

from legged_cmorl.envs import make
from legged_cmorl.envs.terms import kernel_widths

EXACT = {"randomize": False, "resample_commands": False}


def test_widths_shrink_with_the_command_below_one_and_stop_at_the_floor():
    commands = np.array([[0.3, 0.4, -0.2],   # |v_xy| 0.5, yaw under the floor
                         [0.1, 0.0, 0.8],    # linear under the floor
                         [1.2, 0.9, 1.6],    # both above 1: sigma2 itself
                         [0.0, 0.0, 0.0]])   # a stand command: the floor
    lin, yaw = kernel_widths(commands, 0.25, 0.4)
    np.testing.assert_allclose(lin, 0.25 * np.array([0.5, 0.4, 1.0, 0.4]) ** 2)
    np.testing.assert_allclose(yaw, 0.25 * np.array([0.4, 0.8, 1.0, 0.4]) ** 2)


@pytest.mark.parametrize("floor", [None, 0.5])
def test_tracking_uses_the_widths_of_each_envs_command_and_energy_the_one_width(floor):
    env = make("quadruped", num_envs=3, seed=2, tracking_width_floor=floor, **EXACT)
    env.reset()
    commands = np.array([[0.25, 0.0, 0.0], [-0.5, 0.0, 0.3], [1.5, 0.2, -0.6]], np.float32)
    env.set_commands(commands)
    rng = np.random.default_rng(0)
    for _ in range(4):
        _, obj, _, _, _, info = env.step(rng.normal(0, 0.3, (3, 12)).astype(np.float32))
    # Recomputed from the state the env ended in (the objectives are of the step's last state).
    lin_b, yaw_rate = base_frame_twist(env)
    err_lin = np.sum((lin_b[:, :2] - commands[:, :2]) ** 2, axis=1)
    err_yaw = (yaw_rate - commands[:, 2]) ** 2
    if floor is None:
        width_lin = width_yaw = np.full(3, 0.25)
    else:
        width_lin = 0.25 * np.array([0.5, 0.5, 1.0]) ** 2  # |v_xy|: 0.25 -> floor, 0.5, 1.51 -> 1
        width_yaw = 0.25 * np.array([0.5, 0.5, 0.6]) ** 2
    np.testing.assert_allclose(obj[:, 0], np.exp(-err_lin / width_lin) + 0.5 * np.exp(-err_yaw / width_yaw),
                               rtol=1e-5)
    # The energy objective's tracking error keeps the one width: its end of the slider may give up speed.
    np.testing.assert_allclose(obj[:, 1], np.exp(-info["power"] / 100.0 - (err_lin + err_yaw) / 0.25), rtol=1e-4)


def test_standing_at_a_slow_command_scores_as_at_one_metre_per_second():
    """The width's purpose: standing still scores exp(-1 / 0.25) of the linear kernel at 0.5 m/s as at 1 m/s."""
    env = make("quadruped", num_envs=2, seed=0, tracking_width_floor=0.5, **EXACT)
    env.reset()
    env.set_commands(np.array([[0.5, 0.0, 0.0], [1.0, 0.0, 0.0]], np.float32))
    _, obj, _, _, _, _ = env.step(np.zeros((2, 12), np.float32))
    np.testing.assert_allclose(obj[:, 0], np.exp(-1 / 0.25) + 0.5, atol=0.03)


@pytest.mark.parametrize("bad", [0.0, -0.2, 1.5, float("nan")])
def test_a_floor_outside_zero_to_one_is_refused(bad):
    with pytest.raises(ValueError, match="tracking_width_floor"):
        make("quadruped", num_envs=1, tracking_width_floor=bad)
