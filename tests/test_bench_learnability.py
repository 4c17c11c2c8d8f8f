"""`legged-cmorl bench learnability`: stock PPO on velocity tracking alone, scored by the tracking evaluation."""

from __future__ import annotations

import json

import pytest

from legged_cmorl.bench.learnability import verdict
from legged_cmorl.cli import main as cli_main


def test_verdict_needs_every_command_within_tolerance_and_no_fall():
    good = {"max_lin_error": 0.09, "max_yaw_error": 0.1, "fell": 0.0}
    assert verdict(good, 0.1)["tracks_every_command"]
    assert not verdict({**good, "max_lin_error": 0.11}, 0.1)["tracks_every_command"]
    assert not verdict({**good, "max_yaw_error": 0.16}, 0.1)["tracks_every_command"]
    assert not verdict({**good, "fell": 0.125}, 0.1)["tracks_every_command"]
    assert not verdict({**good, "max_lin_error": None}, 0.1)["tracks_every_command"]  # a robot fell unmeasured


def test_two_iterations_train_score_and_fail_the_verdict(capsys):
    """An all but untrained policy stands: the check runs end to end and says it does not track (exit 1)."""
    rc = cli_main(["bench", "learnability", "--iterations", "2", "--num-envs", "32", "--steps", "8", "--json"])
    out, err = capsys.readouterr()
    doc = json.loads(out)
    assert "2/2" in err  # the progress bar counted both iterations (on stderr: stdout stays one JSON object)
    assert rc == 1 and doc["verdict"] == "PPO does not track every command"
    assert doc["iterations"] == 2 and doc["ppo_train_cfg"]["num_steps_per_env"] == 8
    for name in ("deterministic", "randomized"):
        v = doc[name]["verdict"]
        assert v["tracks_every_command"] is False and v["lin_tolerance"] == 0.1
        assert v["max_lin_error"] == pytest.approx(1.5, abs=0.15)  # standing still misses the 1.5 m/s command
    assert doc["randomized"]["tracking"]["config"]["randomize"] is True
