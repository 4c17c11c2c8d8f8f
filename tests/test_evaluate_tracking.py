"""The tracking evaluation measures what a user sees: achieved base-frame velocity, falls, power, CoT."""

from __future__ import annotations

import numpy as np
import pytest

from legged_cmorl.envs import make, terms
from legged_cmorl.evaluate.tracking import (
    TrackingConfig,
    evaluate_tracking,
    format_tracking_summary,
    task_tracking_commands,
    tracking_commands,
    tracking_summary,
)


def _make(task: str):
    def make_env(num_envs: int, seed: int = 0, **overrides):
        return make(task, num_envs=num_envs, seed=seed, **overrides)

    return make_env


def _steering_policy(obs: np.ndarray, w: np.ndarray) -> np.ndarray:
    """A fixed function of (obs, w) that differs per command and preference, so a swapped row would show."""
    a = np.zeros((obs.shape[0], 12), dtype=np.float32)
    a[:, 1] = 0.15 * obs[:, 9] * w[:, 0]  # thigh offsets driven by the commanded vx (obs[9], scale 2) and w
    a[:, 4] = -0.3 * obs[:, 10]  # and the commanded vy
    a[:, 7] = 0.2 * w[:, 1]
    return a


def test_command_grid_covers_every_axis_both_ways_and_skips_empty_ranges():
    quad = dict(tracking_commands((-0.5, 1.5), (-0.3, 0.3), (-0.5, 0.5)))
    assert quad["stand"] == (0.0, 0.0, 0.0)
    assert [quad[f"forward {v}"] for v in ("0.50", "1.00", "1.50")] == [(0.5, 0, 0), (1.0, 0, 0), (1.5, 0, 0)]
    assert quad["backward -0.50"] == (-0.5, 0, 0) and quad["backward -0.25"] == (-0.25, 0, 0)
    assert quad["lateral left 0.30"] == (0, 0.3, 0) and quad["lateral right -0.30"] == (0, -0.3, 0)
    assert quad["yaw left 0.50"] == (0, 0, 0.5) and quad["yaw right -0.50"] == (0, 0, -0.5)
    assert quad["forward 0.50 + yaw 0.50"] == (0.5, 0, 0.5)
    biped = tracking_commands((-0.5, 1.0), (0.0, 0.0), (-0.5, 0.5))
    assert not any("lateral" in name for name, _ in biped)
    assert all(c[1] == 0 for _, c in biped)
    # an env's grid comes from the ranges it samples from: the task config's override wins over the robot's
    env = make("quadruped", num_envs=1, lin_vel_x=[0.0, 0.9])
    names = [name for name, _ in task_tracking_commands(env)]
    assert "forward 0.90" in names and not any(n.startswith("backward") for n in names)


def test_rows_match_single_env_rollouts_measured_by_hand():
    """Each (w, command) row equals a one-robot rollout of that pair, measured here step by step."""
    preferences = np.array([[1.0, 0.0], [0.3, 0.7]], dtype=np.float32)
    config = TrackingConfig(horizon_s=1.0, settle_s=0.4, robots=1)
    doc = evaluate_tracking(_steering_policy, _make("quadruped"), preferences, config)
    names = [c["name"] for c in doc["commands"]]
    # the robot's nominal mass, summed here from the model's bodies independently of the env's own bookkeeping
    model = make("quadruped", num_envs=1).model
    root = model.body_rootid[model.body("base").id]
    mass = sum(model.body_mass[b] for b in range(1, model.nbody) if model.body_rootid[b] == root)
    for p, c in ((0, names.index("forward 1.50")), (1, names.index("lateral right -0.30"))):
        env = make("quadruped", num_envs=1, resample_commands=False, randomize=False)
        env.reset()
        env.set_commands(np.asarray(doc["commands"][c]["command"]))
        obs = env.observe()
        vel, power, costs, contacts = [], [], [], [env.foot_contacts[0].copy()]
        for t in range(doc["horizon_steps"]):
            obs, _, cost, terminated, _, info = env.step(_steering_policy(obs, preferences[p:p + 1]))
            assert not terminated.any()
            contacts.append(env.foot_contacts[0].copy())
            if t >= doc["settle_steps"]:
                lin = terms.base_lin_vel(env.qpos, env.qvel)[0]
                vel.append([lin[0], lin[1], env.qvel[0, 5]])
                power.append(float(info["power"][0]))
                costs.append(cost[0])
        row = doc["points"][p]["commands"][c]
        np.testing.assert_allclose(row["costs"], np.mean(costs, axis=0), rtol=1e-6, atol=1e-9)
        # gait: contacts after each step of the window; a touchdown is a foot down that was up a step before
        window = np.array(contacts[doc["settle_steps"] + 1:])
        before = np.array(contacts[doc["settle_steps"]:-1])
        np.testing.assert_allclose(row["gait"]["stance_share"], window.mean(axis=0), rtol=1e-12)
        assert row["gait"]["all_feet_down"] == pytest.approx(window.all(axis=1).mean(), rel=1e-12)
        touchdowns = (window & ~before).sum() / window.shape[1]
        assert row["gait"]["touchdown_hz"] == pytest.approx(touchdowns / (len(window) * doc["control_dt"]))
        np.testing.assert_allclose(row["achieved"], np.mean(vel, axis=0), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(row["error"], np.abs(np.mean(vel, axis=0) - row["command"]), atol=1e-7)
        assert row["power_w"] == pytest.approx(np.mean(power), rel=1e-9)
        speed = np.hypot(*np.mean(vel, axis=0)[:2])
        assert row["cot"] == pytest.approx(np.mean(power) / (mass * 9.81 * speed), rel=1e-9)
        assert row["fell"] == 0.0
    # a robot standing at the default pose achieves ~0: its error is the command itself
    still = evaluate_tracking(lambda o, w: np.zeros((len(o), 12), np.float32), _make("quadruped"), preferences[:1],
                              config)
    for row in still["points"][0]["commands"]:
        np.testing.assert_allclose(row["error"], np.abs(row["command"]), atol=0.03)
        # it stands on all four feet and never steps: the gait reference's swing phases are all foot-contact cost
        assert row["gait"] == {"stance_share": [1.0] * 4, "all_feet_down": 1.0, "touchdown_hz": 0.0,
                               "step_hz": 0.0, "clock_hz": pytest.approx(1.0 / still["gait_period_s"])}
        assert row["costs"][0] == pytest.approx(0.0 if row["name"] == "stand" else 0.5, abs=0.02)
    assert still["constraints"] == {"names": ["foot_contact", "balance", "height"],
                                    "thresholds": pytest.approx([0.4, 0.025, 0.025])}
    assert still["points"][0]["max_lin_error"] == pytest.approx(1.5, abs=0.03)
    assert "forward 0.50->" in format_tracking_summary(still)


def _twitching_policy():
    """Every 25 control steps the front-left leg folds up for 1 step (its foot leaves the ground for 2-3 steps,
    a bounce) and 10 steps later for 7 (a step of 8 steps in the air); the other legs hold the default pose."""
    calls = [0]

    def policy(obs: np.ndarray, w: np.ndarray) -> np.ndarray:
        a = np.zeros((obs.shape[0], 12), dtype=np.float32)
        k = calls[0] % 25
        if k == 0 or 10 <= k < 17:
            a[:, 1] = a[:, 2] = -3.0
        calls[0] += 1
        return a

    return policy


def test_steps_are_touchdowns_after_min_air_s_off_the_ground():
    """step_hz counts a touchdown only after the foot was up for at least min_air_s; touchdown_hz counts every
    one. Counted here by hand, foot by foot, on a one-robot rollout of the same policy."""
    config = TrackingConfig(horizon_s=3.0, settle_s=0.4, robots=1, min_air_s=0.06)
    doc = evaluate_tracking(_twitching_policy(), _make("quadruped"), np.array([[1.0, 0.0]]), config)
    env = make("quadruped", num_envs=1, resample_commands=False, randomize=False)
    env.reset()
    env.set_commands(np.zeros(3))
    obs, policy = env.observe(), _twitching_policy()
    contacts = [env.foot_contacts[0].copy()]
    for _ in range(doc["horizon_steps"]):
        obs, *_ = env.step(policy(obs, np.array([[1.0, 0.0]])))
        contacts.append(env.foot_contacts[0].copy())
    min_air = 3  # 0.06 s of 0.02 s control steps
    touchdowns = steps = 0
    for foot in range(4):
        air = 0
        for t in range(1, len(contacts)):
            down, was_down = contacts[t][foot], contacts[t - 1][foot]
            if t > doc["settle_steps"] and down and not was_down:
                touchdowns += 1
                steps += air >= min_air
            air = 0 if down else air + 1
    window = doc["horizon_steps"] - doc["settle_steps"]
    stand = doc["points"][0]["commands"][0]
    assert stand["name"] == "stand"
    assert stand["gait"]["touchdown_hz"] == pytest.approx(touchdowns / 4 / (window * doc["control_dt"]))
    assert stand["gait"]["step_hz"] == pytest.approx(steps / 4 / (window * doc["control_dt"]))
    assert 0 < steps < touchdowns  # the twitch's bounces are touchdowns, not steps
    assert doc["config"]["min_air_s"] == 0.06
    with pytest.raises(ValueError, match="min_air_s"):
        TrackingConfig(min_air_s=-0.01).validate()


def test_clock_rate_is_the_one_the_policy_sets():
    """With `cadence_span` s the last action a sets the clock to (1 + s clip(a, -1, 1)) / period: the reported
    rate per command is that of the action the policy gives it (here +1, 0, -1 by the command's sign of vx)."""
    def make_env(num_envs: int, seed: int = 0, **overrides):
        return make("quadruped", num_envs=num_envs, seed=seed, cadence_span=0.3, **overrides)

    def policy(obs: np.ndarray, w: np.ndarray) -> np.ndarray:
        a = np.zeros((obs.shape[0], 13), dtype=np.float32)
        a[:, 12] = np.sign(obs[:, 9])  # the commanded vx (obs[9], scale 2)
        return a

    config = TrackingConfig(horizon_s=1.0, settle_s=0.2, robots=1)
    doc = evaluate_tracking(policy, make_env, np.array([[1.0, 0.0]]), config)
    period = doc["gait_period_s"]
    for row in doc["points"][0]["commands"]:
        expected = (1.0 + 0.3 * np.sign(row["command"][0])) / period
        assert row["gait"]["clock_hz"] == pytest.approx(expected, rel=1e-9), row["name"]


def test_a_robot_that_falls_is_counted_and_never_passes():
    """Joint targets at the limits fold the legs: every robot falls, no velocity is reported for a row whose robots
    all fell before the measurement window, and the point's worst error is None (never a pass)."""
    collapse = lambda o, w: np.tile(np.array([0.0, 10.0, 10.0] * 4, np.float32), (len(o), 1))  # noqa: E731
    doc = evaluate_tracking(collapse, _make("quadruped"), np.array([[1.0, 0.0]]),
                            TrackingConfig(horizon_s=3.0, settle_s=2.0, robots=2))
    point = doc["points"][0]
    assert point["fell"] == 1.0
    assert all(row["fell"] == 1.0 for row in point["commands"])
    assert point["max_lin_error"] is None and point["mean_power_w"] is None
    assert all(row["achieved"] == [None, None, None] for row in point["commands"])


def test_randomized_tracking_pushes_and_differs_per_robot():
    zero = lambda o, w: np.zeros((len(o), 12), np.float32)  # noqa: E731
    config = TrackingConfig(horizon_s=1.2, settle_s=0.2, robots=3, randomize=True, push_interval_s=0.5)
    doc = evaluate_tracking(zero, _make("quadruped"), np.array([[1.0, 0.0]]), config)
    assert doc["config"]["randomize"] is True
    # pushes (0.5 m/s kicks) move a standing robot: its stand row is no longer at rest
    stand = doc["points"][0]["commands"][0]
    assert max(abs(v) for v in stand["achieved"][:2]) > 0.01
    with pytest.raises(ValueError, match="settle_s"):
        TrackingConfig(horizon_s=1.0, settle_s=1.0).validate()


def test_summary_states_the_targets_figures():
    def row(cmd, got, cot, fell=0.0):
        return {"command": cmd, "achieved": got, "cot": cot, "fell": fell}

    commands = [{"name": n, "command": c} for n, c in (("stand", [0, 0, 0]), ("f0.5", [0.5, 0, 0]),
                                                      ("f1.0", [1.0, 0, 0]), ("f0.25", [0.25, 0, 0]))]
    speed = {"max_lin_error": 0.05, "max_yaw_error": 0.1, "fell": 0.0,
             "commands": [row([0, 0, 0], [0, 0, 0], None), row([0.5, 0, 0], [0.5, 0, 0], 1.0),
                          row([1.0, 0, 0], [0.98, 0, 0], 0.8), row([0.25, 0, 0], [0.0, 0, 0], 9.0)]}
    energy = {"max_lin_error": 0.3, "max_yaw_error": 0.2, "fell": 0.25,
              "commands": [row([0, 0, 0], [0, 0, 0], None), row([0.5, 0, 0], [0.4, 0, 0], 0.6),
                           row([1.0, 0, 0], [0.9, 0, 0], 0.7), row([0.25, 0, 0], [0.0, 0, 0], 9.0)]}
    s = tracking_summary({"commands": commands, "points": [speed, energy]})
    assert s["speed_end_max_lin_error"] == 0.05 and s["speed_end_fell"] == 0.0
    assert s["walk_ratio"] == pytest.approx(0.8) and s["energy_end_ratio"] == pytest.approx(0.8)  # 0.25 is below 0.5
    assert s["cot_ratio"] == pytest.approx(max(0.6 / 1.0, 0.7 / 0.8))
    assert s["max_fell"] == 0.25
    energy["commands"][2]["achieved"] = [None, None, None]
    assert tracking_summary({"commands": commands, "points": [speed, energy]})["energy_end_ratio"] is None
