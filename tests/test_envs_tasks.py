"""Task declarations (`envs.tasks`): the env takes every task fact from the task's one declaration, evaluates the
declared constraint terms in the declared order, and a new constraint is one registered term plus a declaration."""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np
import pytest

from legged_cmorl.envs import LocomotionEnv, TaskConfig, make, terms
from legged_cmorl.envs.tasks import TASKS, resolve_config, task_spec
from legged_cmorl.robots import load_robot

EXACT = dict(randomize=False, resample_commands=False)

# The tasks' published facts (docs/tasks.md), written out independently of the declarations.
EXPECTED = {
    "quadruped": dict(thresholds=[0.4, 0.025, 0.025], ranges=[[-0.5, 1.5], [-0.3, 0.3], [-0.5, 0.5]],
                      power_scale_w=100.0,
                      training={"iterations": 700, "mirror_augmentation": True, "hold_unweighted_objectives": False}),
    "biped": dict(thresholds=[0.4, 0.025, 0.025], ranges=[[-0.5, 1.0], [0.0, 0.0], [-0.5, 0.5]], power_scale_w=200.0,
                  training={"iterations": 500, "warmup_iterations": 300, "cost_margin": 0.5}),
}


@pytest.mark.parametrize("task", ["quadruped", "biped"])
def test_the_env_takes_the_task_facts_from_the_declaration(task: str) -> None:
    env, expected = make(task, num_envs=1), EXPECTED[task]
    assert env.task_spec is TASKS[task] and env.robot.name == task
    assert env.constraint_names == ("foot_contact", "balance", "height")
    np.testing.assert_array_equal(env.constraint_thresholds, np.float32(expected["thresholds"]))
    np.testing.assert_array_equal(env.cost_bounds, [[0.0, 1.0]] * 3)
    np.testing.assert_array_equal(env.command_ranges, expected["ranges"])
    assert env.stand_fraction == 0.1
    assert env.config.power_scale_w == expected["power_scale_w"]
    assert env.objective_names == ("velocity_tracking", "energy_efficiency")
    assert TASKS[task].training == expected["training"]


def test_command_overrides_win_over_the_declared_ranges() -> None:
    env = make("quadruped", num_envs=1, lin_vel_x=[0.0, 0.5], stand_fraction=0.0)
    np.testing.assert_array_equal(env.command_ranges, [[0.0, 0.5], [-0.3, 0.3], [-0.5, 0.5]])
    assert env.stand_fraction == 0.0
    assert env.overrides["lin_vel_y"] is None  # the record keeps "the task's", so it rebuilds the same env


def test_axis_zeroing_is_off_by_default_and_leaves_the_draws_unchanged() -> None:
    """Off (the declared 0), the sampler draws nothing extra: the commands of a reset and three resamples hash to
    what the sampler drew before axis zeroing existed (commit 967da96), and no walking draw has a 0 axis."""
    env = make("quadruped", num_envs=64, seed=3, resample_s=0.02)  # a resample every control step
    assert env.task_spec.commands.axis_zero_fraction == 0.0
    env.reset()
    digest = hashlib.sha256(env.commands.tobytes())
    for _ in range(3):
        env.step(np.zeros((64, 12), dtype=np.float32))
        digest.update(env.commands.tobytes())
        assert not np.any(env.commands[~env.standing] == 0.0)
    assert digest.hexdigest() == "d740de90672b26dd164cb0a4445fd32f0cb553d7aaebbc56258fb2508446d832"


def test_axis_zeroing_sets_each_axis_to_zero_independently() -> None:
    """Ranges away from 0 and no stand draws: each axis is 0 in a share p of the draws, all three in p^3, and a
    kept axis keeps its uniform draw. 4096 draws: 4 binomial standard deviations is 0.031 at p = 0.5."""
    p, n = 0.5, 4096
    env = make("quadruped", num_envs=n, seed=0, stand_fraction=0.0, axis_zero_fraction=p,
               lin_vel_x=[0.5, 1.0], lin_vel_y=[0.5, 1.0], yaw_rate=[0.5, 1.0])
    env.reset()
    zero = env.commands == 0.0
    np.testing.assert_allclose(zero.mean(axis=0), p, atol=4 * np.sqrt(p * (1 - p) / n))
    np.testing.assert_allclose(np.all(zero, axis=1).mean(), p ** 3, atol=4 * np.sqrt(p ** 3 * (1 - p ** 3) / n))
    np.testing.assert_allclose(np.mean(zero[:, 0] & zero[:, 1]), p ** 2, atol=4 * np.sqrt(p ** 2 * (1 - p ** 2) / n))
    kept = env.commands[~zero]
    assert np.all((kept >= 0.5) & (kept <= 1.0))
    np.testing.assert_array_equal(env.standing, np.all(zero, axis=1))  # only an all-zero draw is a stand command
    every = make("quadruped", num_envs=8, seed=0, stand_fraction=0.0, axis_zero_fraction=1.0)
    every.reset()
    assert np.all(every.commands == 0.0) and np.all(every.standing)


def _fast_joints(c: terms.StepContext) -> np.ndarray:
    return np.mean(np.abs(c.qvel[:, 6:]) > 2.0, axis=1)


def test_costs_follow_the_declared_order_and_a_new_constraint_is_one_term(monkeypatch) -> None:
    monkeypatch.setitem(terms.CONSTRAINTS, "fast_joints", terms.Term(_fast_joints, (0.0, 1.0)))
    spec = dataclasses.replace(task_spec("quadruped"), name="quadruped_fast_joints",
                               constraints={"height": 0.05, "fast_joints": 0.1, "foot_contact": 0.4})
    custom = LocomotionEnv(spec, load_robot("quadruped"), resolve_config("quadruped", EXACT), num_envs=3, seed=0)
    reference = make("quadruped", num_envs=3, seed=0, **EXACT)
    assert custom.constraint_names == ("height", "fast_joints", "foot_contact")
    np.testing.assert_array_equal(custom.constraint_thresholds, np.float32([0.05, 0.1, 0.4]))

    np.testing.assert_array_equal(custom.reset(), reference.reset())
    rng = np.random.default_rng(0)
    fast_seen = False
    for _ in range(20):
        actions = rng.uniform(-3, 3, (3, 12)).astype(np.float32)
        _, _, costs, terminated, _, _ = custom.step(actions)
        _, _, ref_costs, ref_terminated, _, _ = reference.step(actions)
        np.testing.assert_array_equal(terminated, ref_terminated)
        np.testing.assert_array_equal(costs[:, [0, 2]], ref_costs[:, [2, 0]])  # same terms, declared order
        live = ~terminated  # an ended env's state is already the next episode's
        fast = np.mean(np.abs(reference.qvel[:, 6:]) > 2.0, axis=1)
        np.testing.assert_array_equal(costs[live, 1], np.float32(fast[live]))
        fast_seen |= bool(np.any(fast[live] > 0))
    assert fast_seen  # the new cost was exercised, not only its zeros


@pytest.mark.parametrize("change,match", [
    (dict(constraints={"slip": 0.1}), "task 'quadruped': constraints: unknown constraint 'slip'"),
    (dict(constraints={"height": 1.5}), r"constraints.height: expected a per-step threshold in \[0, 1\]"),
    (dict(constraints={}), "at least one"),
    (dict(config=TaskConfig(robot="quadruped", objectives=("speed",))), "unknown objective 'speed'"),
    (dict(config=TaskConfig(robot="quadruped", power_scale_w=-1.0)), "power_scale_w: expected a positive"),
])
def test_a_bad_declaration_names_the_task_and_the_field(change: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        dataclasses.replace(task_spec("quadruped"), **change)


@pytest.mark.parametrize("change,match", [
    (dict(lin_vel_x=(1.5, -0.5)), r"commands.lin_vel_x: expected finite \[low, high\]"),
    (dict(stand_fraction=2.0), r"commands.stand_fraction: expected a share in \[0, 1\]"),
    (dict(resample_s=0.0), "commands.resample_s: expected a positive time"),
    (dict(axis_zero_fraction=-0.1), r"commands.axis_zero_fraction: expected a share in \[0, 1\]"),
])
def test_bad_command_ranges_name_the_field(change: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        dataclasses.replace(task_spec("quadruped").commands, **change)


def test_unknown_task_lists_the_declared_ones() -> None:
    with pytest.raises(ValueError, match="known tasks: quadruped, biped"):
        task_spec("hexapod")
