"""The energy objective charged per unit of speed (`cot_speed_floor`): formula, its purpose, refusals."""

import numpy as np
import pytest
from state_reference import base_frame_twist

from legged_cmorl.envs import make
from legged_cmorl.envs.terms import energy_efficiency

EXACT = {"randomize": False, "resample_commands": False}


@pytest.mark.parametrize("floor", [None, 0.25])
def test_energy_is_recomputed_from_the_state_the_step_ended_in(floor):
    env = make("quadruped", num_envs=3, seed=4, cot_speed_floor=floor, **EXACT)
    env.reset()
    commands = np.array([[0.5, 0.0, 0.0], [0.0, 0.0, 0.5], [1.5, -0.2, 0.0]], np.float32)
    env.set_commands(commands)
    rng = np.random.default_rng(1)
    for _ in range(6):
        _, obj, _, _, _, info = env.step(rng.normal(0, 0.4, (3, 12)).astype(np.float32))
    lin_b, yaw_rate = base_frame_twist(env)  # from the state the env ended in
    err = np.sum((lin_b[:, :2] - commands[:, :2]) ** 2, axis=1) + (yaw_rate - commands[:, 2]) ** 2
    speed = np.hypot(lin_b[:, 0], lin_b[:, 1])
    scale = 100.0 if floor is None else 100.0 * np.maximum(speed, floor)
    np.testing.assert_allclose(obj[:, 1], np.exp(-info["power"] / scale - err / 0.25), rtol=1e-4)
    assert np.all((obj[:, 1] > 0) & (obj[:, 1] <= 1))


def _score(speed: float, power: float, command: float, floor: float | None) -> float:
    lin = np.array([[speed, 0.0, 0.0]])
    return float(energy_efficiency(np.array([power]), 100.0, lin, np.zeros((1, 3)), np.array([[command, 0, 0]]),
                                   0.25, floor)[0])


def test_walking_slower_than_commanded_pays_only_where_it_saves_more_power_than_distance():
    """A gait whose power falls more slowly than its speed (28 W at 0.35 m/s against 38 W at 0.5: 80 against 76 W per
    m/s): charged for power the slower walk scores higher, charged per unit of speed the commanded walk does."""
    assert _score(0.35, 28.0, 0.5, None) > _score(0.5, 38.0, 0.5, None)
    assert _score(0.35, 28.0, 0.5, 0.25) < _score(0.5, 38.0, 0.5, 0.25)
    # Power proportional to speed (one cost of transport): the charge is the same at every speed above the floor.
    assert _score(0.8, 80.0, 0.8, 0.25) == pytest.approx(_score(1.2, 120.0, 1.2, 0.25))
    # Below the floor the charge is power over the floor's speed, so standing still is not divided by zero.
    assert _score(0.0, 5.0, 0.0, 0.25) == pytest.approx(np.exp(-5.0 / 25.0))


@pytest.mark.parametrize("bad", [0.0, -0.2, float("nan"), float("inf")])
def test_a_floor_that_is_not_a_positive_speed_is_refused(bad):
    with pytest.raises(ValueError, match="cot_speed_floor"):
        make("quadruped", num_envs=1, cot_speed_floor=bad)
