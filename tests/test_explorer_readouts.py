"""The explorer's readout: commanded vs achieved base-frame velocity and power, from a real LiveSim's steps."""

from __future__ import annotations

import numpy as np
import pytest

from apps.explorer.readouts import readout_html, tracking_readout
from apps.explorer.sim import LiveSim
from apps.explorer.untrained import write_untrained_run
from legged_cmorl.envs import terms
from legged_cmorl.policy import load_policy


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    run = write_untrained_run(tmp_path_factory.mktemp("readout") / "untrained", output_gain=20.0)
    return LiveSim(load_policy(run), lanes=2, seed=0)


def test_readout_averages_the_last_second_of_what_the_env_did(sim):
    assert tracking_readout(sim.history, 0, sim.control_dt) is None
    sim.set_command(vx=0.6, vy=0.1, yaw=-0.2)
    velocities, powers = [], []
    for _ in range(80):
        record = sim.step()
        qpos, qvel = np.asarray(sim.env.qpos, np.float64), np.asarray(sim.env.qvel, np.float64)
        lin, ang = terms.base_lin_vel(qpos, qvel), terms.base_ang_vel(qvel)
        velocities.append(np.stack([lin[:, 0], lin[:, 1], ang[:, 2]], axis=1))
        powers.append(record.power)
    readout = tracking_readout(sim.history, 1, sim.control_dt)
    assert readout.robot == 1 and readout.seconds == pytest.approx(1.0)
    np.testing.assert_allclose(readout.commanded, [0.6, 0.1, -0.2], atol=1e-6)
    np.testing.assert_allclose(readout.achieved, np.mean(velocities[-50:], axis=0)[1], rtol=1e-9, atol=1e-12)
    assert readout.power_w == pytest.approx(float(np.mean(powers[-50:], axis=0)[1]))
    assert readout.power_w > 1.0  # the robot moves its joints: power is measured, not a placeholder
    np.testing.assert_allclose(readout.tracking_error, readout.achieved - readout.commanded)
    page = readout_html(readout)
    assert "robot 2, last 1.0 s" in page and f"{readout.achieved[0]:+.2f}" in page and "+0.60" in page
    assert f"{readout.power_w:.0f} W" in page


def test_a_stand_command_is_what_the_readout_calls_commanded(sim):
    sim.set_command(stand=True)
    for _ in range(5):
        sim.step()
    np.testing.assert_array_equal(tracking_readout(sim.history, 0, sim.control_dt).commanded, [0.0, 0.0, 0.0])
    sim.set_command(stand=False)
