"""front.png labels every point without two labels on top of each other; constraints.png has one legend, with the
entries the figure shows. Checked on the shipped policies' own front.json and on made-up fronts that crowd."""

from __future__ import annotations

import itertools
import json

import matplotlib.pyplot as plt
import numpy as np
import pytest

from legged_cmorl.evaluate.plots import constraints_figure, front_figure
from legged_cmorl.policy import shipped_policy_dir


def _report(objectives: np.ndarray, costs: np.ndarray, feasible: list[bool], thresholds=(0.4, 0.025, 0.025),
            stand_share: float = 0.1) -> dict:
    n = objectives.shape[1]
    k = len(objectives)
    prefs = [[1 - t, t] for t in np.linspace(0, 1, k)] if n == 2 else np.random.default_rng(0).dirichlet(
        np.ones(n), size=k).tolist()
    points = [{"preference": list(map(float, w)), "objectives": list(map(float, j)), "costs": list(map(float, c)),
               "costs_std": [0.01] * len(c), "feasible": f, "on_front": f, "walking_costs": list(map(float, c))}
              for w, j, c, f in zip(prefs, objectives, costs, feasible)]
    return {"task": "quadruped", "objective_names": [f"o{i}" for i in range(n)],
            "constraint_names": ["foot_contact", "balance", "height"], "thresholds": list(thresholds),
            "points": points, "settings": {"stand_share": stand_share},
            "metrics": {"hypervolume": 0.5, "sparsity": 0.01, "front_size": sum(feasible), "num_points": k}}


def _label_boxes(fig):
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    return [[(t.get_text(), t.get_window_extent(renderer)) for t in ax.texts] for ax in fig.axes if ax.texts]


def _assert_labels_apart(fig, expected_labels: int | None = None):
    panels = _label_boxes(fig)
    assert panels
    for labels in panels:
        for (ta, a), (tb, b) in itertools.combinations(labels, 2):
            assert not a.overlaps(b), f"labels {ta!r} and {tb!r} overlap"
        if expected_labels is not None:
            assert len(labels) == expected_labels
    return panels


@pytest.mark.parametrize("task", ["quadruped", "biped"])
def test_the_shipped_fronts_are_drawn_with_no_label_over_another(task):
    report = json.loads((shipped_policy_dir(task) / "eval" / "front.json").read_text())
    fig = front_figure(report)
    (labels,) = _assert_labels_apart(fig)
    # Every point is named by one label: its own, or the range label of the points drawn on top of it.
    shown = " ".join(text for text, _ in labels)
    assert "(1.00,0.00)" in shown or "1.00–" in shown or "–1.00" in shown  # the velocity end is named
    plt.close(fig)


def test_a_crowded_front_merges_coincident_points_and_separates_the_rest():
    t = np.linspace(0, 1, 11)
    j = np.stack([0.8 + 0.4 * t, 0.96 - 0.3 * t ** 2], axis=1)
    j[:4] = j[0] + np.arange(4)[:, None] * 1e-4  # four points on top of each other
    fig = front_figure(_report(j, np.full((11, 3), 0.01), [True] * 11))
    (labels,) = _assert_labels_apart(fig, expected_labels=8)
    assert any(text == "(1.00–0.70,0.00–0.30)" or text == "(0.70–1.00,0.00–0.30)" for text, _ in labels)
    plt.close(fig)


def test_three_objectives_get_one_panel_per_pair_with_labels_apart():
    j = np.random.default_rng(1).uniform(0.5, 1.0, (21, 3))
    fig = front_figure(_report(j, np.full((21, 3), 0.01), [True] * 21))
    assert len(_assert_labels_apart(fig)) == 3
    plt.close(fig)


def _legend_labels(fig) -> list[str]:
    assert all(ax.get_legend() is None for ax in fig.axes)  # no per-panel legend repeated three times
    (legend,) = fig.legends
    return [t.get_text() for t in legend.get_texts()]


def test_constraints_figure_has_one_legend_with_only_what_it_shows():
    j = np.stack([np.linspace(1, 0.5, 5), np.linspace(0.6, 0.95, 5)], axis=1)
    fig = constraints_figure(_report(j, np.full((5, 3), 0.01), [True] * 5))
    assert sorted(_legend_labels(fig)) == ["satisfied", "threshold d", "walking commands alone", "± std over episodes"]
    plt.close(fig)

    costs = np.full((5, 3), 0.01)
    costs[0, 0] = 0.9  # point 0 violates foot contact: infeasible, and so "satisfied here" in the other panels
    fig = constraints_figure(_report(j, costs, [False, True, True, True, True], stand_share=0.0))
    assert sorted(_legend_labels(fig)) == ["satisfied", "satisfied here, violates another constraint",
                                           "threshold d", "violated", "± std over episodes"]
    # Each panel names its own threshold beside its line.
    assert [t.get_text() for ax in fig.axes for t in ax.texts] == ["d = 0.4", "d = 0.025", "d = 0.025"]
    plt.close(fig)
