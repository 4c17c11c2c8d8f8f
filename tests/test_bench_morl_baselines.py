"""`legged-cmorl bench morl-baselines`: morl-baselines' CAPQL trained through its own entry point, scored on this
package's evaluation grid; the hypervolume and expected utility agree with morl-baselines' own indicators.

The real run needs the optional `morl-baselines` extra (not part of dev); without it the command says so."""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest

from legged_cmorl.cli import main

HAVE_MORL_BASELINES = importlib.util.find_spec("morl_baselines") is not None


@pytest.mark.skipif(HAVE_MORL_BASELINES, reason="morl-baselines is installed: the missing-package message cannot show")
def test_without_the_extra_the_command_says_what_to_install(capsys):
    with pytest.raises(SystemExit, match=r"pip install 'legged-cmorl\[morl-baselines\]'"):
        main(["bench", "morl-baselines", "--env", "mo-halfcheetah-v5", "--steps", "10"])


@pytest.mark.skipif(not HAVE_MORL_BASELINES, reason="needs the morl-baselines extra")
def test_capql_is_trained_and_scored_on_the_grid(tmp_path, capsys):
    out = tmp_path / "capql.json"
    assert main(["bench", "morl-baselines", "--env", "mo-halfcheetah-v5", "--steps", "1100", "--grid", "3",
                 "--episodes", "1", "--seed", "1", "--out", str(out), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert printed == json.loads(out.read_text())
    assert printed["steps"] == 1100 and printed["reference_point"] == [-100.0, -100.0]
    prefs = np.array([p["preference"] for p in printed["points"]])
    np.testing.assert_allclose(prefs, [[1, 0], [0.5, 0.5], [0, 1]])
    m = printed["metrics"]
    assert m["hypervolume"] > 0 and m["hypervolume"] == pytest.approx(m["hypervolume_morl_baselines"], rel=1e-12)
    assert m["expected_utility"] == pytest.approx(m["expected_utility_morl_baselines"], rel=1e-12)
    # a 1000-step episode's discounted return is bounded by its undiscounted one in size (same sign per step: energy)
    for p in printed["points"]:
        assert abs(p["discounted_objectives"][1]) <= abs(p["objectives"][1])


@pytest.mark.skipif(not HAVE_MORL_BASELINES, reason="needs the morl-baselines extra (else the package is missing)")
def test_an_unknown_or_unsuitable_env_is_refused():
    with pytest.raises(SystemExit, match="not a registered MO-Gymnasium env"):
        main(["bench", "morl-baselines", "--env", "mo-nothing-v0", "--steps", "10"])
    with pytest.raises(SystemExit, match="Box actions"):  # discrete actions: CAPQL is for continuous control
        main(["bench", "morl-baselines", "--env", "deep-sea-treasure-v0", "--steps", "10"])


def test_score_matches_a_brute_force_front():
    """`score` keeps exactly the points no other point dominates, and measures the area they dominate above the
    reference point (counted by hand)."""
    from legged_cmorl.bench.morl_baselines import score

    points = np.array([[3.0, 1.0], [1.0, 3.0], [2.0, 2.0], [1.0, 1.0], [2.5, 0.5]])
    prefs = np.array([[1.0, 0.0], [0.5, 0.5], [0.0, 1.0]])
    metrics, on_front = score(prefs, points, np.zeros(2))
    brute = [not any(np.all(q >= p) and np.any(q > p) for q in points) for p in points]
    assert on_front.tolist() == brute == [True, True, True, False, False]
    # the union of the boxes [0,3]x[0,1], [0,1]x[0,3] and [0,2]x[0,2], counted in unit cells: 3 + 2 + 1 = 6
    assert metrics["hypervolume"] == pytest.approx(6.0)
    assert metrics["expected_utility"] == pytest.approx(np.mean([3.0, 2.0, 3.0]))
    assert metrics["front_size"] == 3
