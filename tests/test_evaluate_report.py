"""front.json from hand-made rollout statistics: flags, margins and metrics agree with hand computation."""

from __future__ import annotations

import json

import matplotlib.image
import numpy as np
import pytest

from legged_cmorl.evaluate.evaluation import write_outputs
from legged_cmorl.evaluate.grid import preference_grid
from legged_cmorl.evaluate.report import build_report, format_table
from legged_cmorl.evaluate.rollout import GridRollout

THRESHOLDS = np.array([0.4, 0.025, 0.025])


def hand_made_rollout(num_objectives: int = 2, weights: tuple[float, float] = (0.5, 0.5),
                      walking: tuple[bool, bool] = (True, True)) -> GridRollout:
    w = preference_grid(num_objectives, 4 if num_objectives == 2 else 3)
    p, e = len(w), 2
    # Objective j grows with w_j (a sensible trade-off), episode 1 a bit worse than episode 0.
    objectives = np.stack([0.2 + 0.6 * w, 0.1 + 0.6 * w], axis=1)  # [P, E, N]
    costs = np.full((p, e, 3), 0.01)
    costs[1, :, 0] = 0.5  # point 1 breaks foot_contact
    costs[-1, 1, 1] = 0.04  # last point: balance mean (0.01 + 0.04) / 2 = 0.025, exactly on the threshold
    return GridRollout(
        preferences=w, commands=np.zeros((e, 3), np.float32), episode_weights=np.array(weights),
        walking=np.array(walking), horizon_steps=100, control_dt=0.02, gamma=0.99,
        objectives=objectives, costs=costs, discounted_objectives=objectives * 50, discounted_costs=costs * 50,
        fell=np.zeros((p, e), bool), steps_alive=np.full((p, e), 100), invalid_actions=np.zeros((p, e), bool),
        physics_resets=np.zeros((p, e), bool), env_overrides={"randomize": False},
    )


def report_of(rollout: GridRollout) -> dict:
    n = rollout.preferences.shape[1]
    return build_report(
        rollout, task="quadruped", objective_names=[f"o{j}" for j in range(n)],
        constraint_names=["foot_contact", "balance", "height"], thresholds=THRESHOLDS, objective_min=np.zeros(n),
        objective_max=np.ones(n), cost_max=np.ones(3), bounds_source="test", grid=4, seed=0,
    )


def test_flags_margins_and_metrics_by_hand() -> None:
    report = report_of(hand_made_rollout())
    points = report["points"]
    assert [p["feasible"] for p in points] == [True, False, True, True]
    np.testing.assert_allclose(points[1]["margins"], [0.4 - 0.5, 0.015, 0.015])
    np.testing.assert_allclose(points[3]["costs"][1], 0.025)
    # Feasible objectives (mean over episodes 0.15 + 0.6 w): w = (1, 0), (1/3, 2/3), (0, 1) -> all mutually
    # non-dominated, so all three feasible points are on the front.
    assert [p["on_front"] for p in points] == [True, False, True, True]
    front = np.array([p["objectives"] for p in points if p["on_front"]])
    np.testing.assert_allclose(front, [[0.75, 0.15], [0.35, 0.55], [0.15, 0.75]])
    # HV of a staircase with reference at the origin, by hand: 0.75*0.15 + 0.35*(0.55-0.15) + 0.15*(0.75-0.55).
    assert report["metrics"]["hypervolume"] == pytest.approx(0.75 * 0.15 + 0.35 * 0.40 + 0.15 * 0.20)
    # Sparsity: sorted gaps per objective (0.2, 0.4) in both -> 2 * (0.04 + 0.16) / 2.
    assert report["metrics"]["sparsity"] == pytest.approx(0.2)
    assert report["metrics"]["front_size"] == 3 and report["metrics"]["feasible_fraction"] == 0.75
    assert report["metrics"]["expected_utility"] >= report["metrics"]["own_utility"]


def test_episode_weights_and_walking_costs_by_hand() -> None:
    """Episode 1 as the stand episode at weight 0.1: every mean is 0.9 x episode 0 + 0.1 x episode 1, and the
    walking costs are episode 0's alone."""
    rollout = hand_made_rollout(weights=(0.9, 0.1), walking=(True, False))
    report = report_of(rollout)
    for p, point in enumerate(report["points"]):
        for key, values in (("objectives", rollout.objectives), ("costs", rollout.costs),
                            ("discounted_costs", rollout.discounted_costs)):
            np.testing.assert_allclose(point[key], 0.9 * values[p, 0] + 0.1 * values[p, 1])
        np.testing.assert_allclose(point["walking_costs"], rollout.costs[p, 0])
        spread = np.sqrt(0.9 * 0.1) * np.abs(rollout.objectives[p, 0] - rollout.objectives[p, 1])  # 2-point std
        np.testing.assert_allclose(point["objectives_std"], spread)
    # the last point's balance: 0.9 * 0.01 + 0.1 * 0.04 = 0.013 holds; on the walking command alone 0.01 holds too
    assert report["points"][3]["feasible"] and report["points"][3]["walking_feasible"]
    assert not report["points"][1]["walking_feasible"] and report["metrics"]["walking_feasible_fraction"] == 0.75
    assert report["settings"]["stand_share"] == pytest.approx(0.1) and report["settings"]["episodes"] == 1


def test_episode_records_reproduce_the_point_means() -> None:
    """Each point's `episodes` rows, weighted by settings.episode_weights, give its objectives, costs and fall rate;
    a fall shows on its own episode."""
    rollout = hand_made_rollout(weights=(0.9, 0.1), walking=(True, False))
    rollout.fell[2, 0] = True
    rollout.steps_alive[2, 0] = 40
    report = report_of(rollout)
    weights = np.array(report["settings"]["episode_weights"])
    for point in report["points"]:
        rows = point["episodes"]
        assert len(rows) == len(report["settings"]["commands"]) == 2
        for key in ("objectives", "costs"):
            np.testing.assert_allclose(weights @ np.array([row[key] for row in rows]), point[key])
        assert point["fall_rate"] == pytest.approx(weights @ np.array([row["fell"] for row in rows], float))
    assert [row["fell"] for row in report["points"][2]["episodes"]] == [True, False]
    assert report["points"][2]["episodes"][0]["steps_alive"] == 40 and report["points"][2]["fall_rate"] == 0.9


def test_every_point_flag_is_consistent_with_its_numbers() -> None:
    report = report_of(hand_made_rollout(3))
    thresholds = np.array(report["thresholds"])
    for point in report["points"]:
        assert point["feasible"] == bool(np.all(np.array(point["costs"]) <= thresholds))
        np.testing.assert_allclose(point["margins"], thresholds - np.array(point["costs"]))
        assert not point["on_front"] or point["feasible"]
    feasible = [np.array(p["objectives"]) for p in report["points"] if p["feasible"]]
    for point in report["points"]:
        if point["feasible"]:
            j = np.array(point["objectives"])
            dominated = any(np.all(q >= j) and np.any(q > j) for q in feasible)
            assert point["on_front"] == (not dominated)


def test_outputs_are_written_and_readable(tmp_path) -> None:
    for n in (2, 3):
        report = report_of(hand_made_rollout(n))
        paths = write_outputs(report, tmp_path / f"eval{n}")
        assert json.loads(paths["front.json"].read_text()) == json.loads(json.dumps(report))
        for name in ("front.png", "constraints.png"):
            image = matplotlib.image.imread(paths[name])
            assert image.shape[0] > 200 and image.shape[1] > 300
        assert not list((tmp_path / f"eval{n}").glob(".*.tmp"))  # nothing left from the atomic writes
    table = format_table(report)
    assert "hypervolume" in table and len(table.splitlines()) == len(report["points"]) + 2


def test_empty_front_reports_null_metrics() -> None:
    rollout = hand_made_rollout()
    rollout.costs[:] = 1.0  # every point breaks every constraint
    report = report_of(rollout)
    m = report["metrics"]
    assert m["front_size"] == 0 and m["hypervolume"] == 0.0
    assert m["sparsity"] is None and m["expected_utility"] is None and m["own_utility"] == 0.0
