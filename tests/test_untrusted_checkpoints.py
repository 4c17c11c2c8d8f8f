"""A checkpoint file cannot run code: every command that reads one refuses a pickle payload before it runs.

The hostile file is a real torch checkpoint in our format whose trainer_state also holds an object that, when
unpickled, executes code writing a marker file. Each test first proves the payload is live (a plain
`torch.load(weights_only=False)` runs it), then runs the command and checks the marker never appeared.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
import torch

from apps.explorer.untrained import write_untrained_run
from legged_cmorl.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from legged_cmorl.cli import main
from legged_cmorl.runner.config import TrainConfig


class _Payload:
    """Unpickles as `exec(code)`: the kind of object a hostile .pt file carries."""

    def __init__(self, marker: Path) -> None:
        self.code = f"open({str(marker)!r}, 'w').write('the payload ran')"

    def __reduce__(self):
        return exec, (self.code,)


@pytest.fixture(scope="module")
def honest_run(tmp_path_factory) -> Path:
    return write_untrained_run(tmp_path_factory.mktemp("honest") / "run")


def _hostile_file(path: Path, honest_run: Path, marker: Path) -> Path:
    payload = load_checkpoint(honest_run)
    payload.pop("_path")
    payload["trainer_state"] = {"note": _Payload(marker)}
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(payload, path)
    torch.load(path, weights_only=False)  # the payload is live: a trusting load runs it
    assert marker.read_text() == "the payload ran"
    marker.unlink()
    return path


@pytest.fixture
def hostile_run(tmp_path, honest_run):
    """A run folder (valid config.json) whose checkpoints/latest.pt carries the payload; and the marker path."""
    marker = tmp_path / "MARKER"
    run = tmp_path / "hostile"
    _hostile_file(run / "checkpoints" / "latest.pt", honest_run, marker)
    (run / "config.json").write_text(json.dumps(TrainConfig().to_dict()))
    return run, marker


def _refused(err: str) -> bool:
    return "refused" in err and "global 'exec'" in err and "weights_only=True" in err


@pytest.mark.parametrize("argv", [
    ["eval", "{run}", "--grid", "2", "--episodes", "1", "--horizon", "0.1"],
    ["export", "{run}", "--out", "{tmp}/out"],
    ["explore", "{run}", "--port", "0"],
    ["train", "--resume", "{run}", "--no-progress"],
])
def test_commands_refuse_a_pickle_payload_before_it_runs(hostile_run, tmp_path, capsys, argv):
    run, marker = hostile_run
    before = sorted(p.name for p in tmp_path.rglob("*"))
    argv = [a.format(run=run, tmp=tmp_path) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert _refused(err), err
    assert not marker.exists()
    assert sorted(p.name for p in tmp_path.rglob("*")) == before  # nothing written either


def test_benchmarks_and_shipping_refuse_it_too(hostile_run, tmp_path, capsys):
    from legged_cmorl.shipping import main as ship_main

    run, marker = hostile_run
    for argv in (["bench", "export", str(run)], ["bench", "explore", str(run)]):
        assert main(argv) == 2
        assert re.search("^error: .*refused: .*global 'exec'", capsys.readouterr().err, re.M)
    assert ship_main([str(run), "--dest", str(tmp_path / "policies")]) == 2
    assert _refused(capsys.readouterr().err)
    assert not marker.exists() and not (tmp_path / "policies").exists()


def test_baseline_eval_refuses_a_hostile_rsl_rl_checkpoint(tmp_path, capsys):
    from legged_cmorl.runner.config import PpoLagConfig

    config = PpoLagConfig()
    run = tmp_path / "ppo"
    (run / "rsl_rl").mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({**config.to_dict(), "rsl_rl": config.train_cfg()}))
    marker = tmp_path / "MARKER"
    torch.save({"actor_state_dict": {}, "iter": 0, "infos": _Payload(marker)}, run / "rsl_rl" / "model_0.pt")
    assert main(["eval", str(run), "--grid", "2", "--episodes", "1"]) == 2
    assert _refused(capsys.readouterr().err)
    assert not marker.exists()


def test_a_saved_checkpoint_loads_without_unpickling_numpy(tmp_path, honest_run):
    """Our own files hold only tensors and plain values: the stock weights_only loader reads them, and the numpy
    arrays of the env's state come back with their dtype, shape and bits."""
    payload = load_checkpoint(honest_run)
    payload.pop("_path")
    state = {"obs": np.arange(6, dtype=np.float32).reshape(2, 3), "flags": np.array([True, False]),
             "warning": np.zeros((2, 7, 2), np.int32), "rows": [np.full(2, np.pi)], "seed": np.int64(3)}
    save_checkpoint(tmp_path / "c.pt", {**payload, "trainer_state": state})
    raw = torch.load(tmp_path / "c.pt", weights_only=True)  # no allow-list needed
    assert isinstance(raw["trainer_state"]["obs"]["__numpy__"], torch.Tensor)
    back = load_checkpoint(tmp_path / "c.pt")["trainer_state"]
    for key in ("obs", "flags", "warning"):
        assert back[key].dtype == state[key].dtype and np.array_equal(back[key], state[key])
    assert np.array_equal(back["rows"][0], state["rows"][0]) and back["seed"] == 3 and type(back["seed"]) is int
    with pytest.raises(CheckpointError, match="array of Python objects"):
        save_checkpoint(tmp_path / "d.pt", {**payload, "trainer_state": {"x": np.array([object()])}})
    assert not (tmp_path / "d.pt").exists()


def test_checkpoints_with_pickled_numpy_arrays_still_load(tmp_path, honest_run):
    """Files written before the arrays were stored as tensors pickled them; the scoped allow-list reads exactly
    those (the env's state), bit for bit."""
    payload = load_checkpoint(honest_run)
    payload.pop("_path")
    commands = np.random.default_rng(0).normal(size=(4, 3))
    torch.save({**payload, "trainer_state": {"commands": commands}}, tmp_path / "old.pt")
    assert np.array_equal(load_checkpoint(tmp_path / "old.pt")["trainer_state"]["commands"], commands)


# ---------------------------------------------------------------- run folders that do not hold together
@pytest.mark.parametrize("command", [["eval", "{run}", "--grid", "2", "--episodes", "1", "--horizon", "0.1"],
                                     ["explore", "{run}", "--port", "0"]])
def test_eval_and_explore_refuse_a_run_folder_that_does_not_hold_together(tmp_path, honest_run, capsys, command):
    def run_with(config_text: str | None, task: str = "quadruped", nan: bool = False) -> Path:
        run = tmp_path / f"run{len(list(tmp_path.iterdir()))}"
        payload = load_checkpoint(write_untrained_run(run, task=task))
        if nan:
            payload.pop("_path")
            payload["actor"]["mean_net.0.weight"][3, 1] = float("nan")
            save_checkpoint(run / "checkpoints" / "latest.pt", payload)
        if config_text is not None:
            (run / "config.json").write_text(config_text)
        return run

    quadruped_config = json.dumps(TrainConfig().to_dict())
    cases = [(run_with("{not json"), "config.json: not a valid run config"),
             (run_with(json.dumps({"run": {"max_kl": 1}})), "config.json: not a valid run config"),
             (run_with(quadruped_config, task="biped"), "the checkpoint is of 'biped' but the run folder's "
                                                        "config.json trains 'quadruped'"),
             (run_with(None, nan=True), "actor.mean_net.0.weight holds NaN/inf values")]
    for run, message in cases:
        assert main([a.format(run=run) for a in command]) == 2
        err = capsys.readouterr().err
        assert message in err, err
        assert not (run / "eval").exists()
