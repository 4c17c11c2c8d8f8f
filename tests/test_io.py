"""Atomic writes leave files with the umask's mode (0666 less the umask), like any other tool, not mkstemp's 0600;
removing a run folder's entries never follows a symlink out of it."""

from __future__ import annotations

import os

import pytest
import torch

from legged_cmorl.checkpoint import save_checkpoint
from legged_cmorl.io import (
    atomic_write_text,
    atomic_write_with,
    current_umask,
    default_mode,
    present_entries,
    remove_entries,
)


@pytest.fixture(params=[0o022, 0o002, 0o077])
def umask(request):
    previous = os.umask(request.param)
    yield request.param
    os.umask(previous)


def test_atomic_writes_take_the_umask_mode(tmp_path, umask):
    assert current_umask() == umask
    assert default_mode() == 0o666 & ~umask and default_mode(folder=True) == 0o777 & ~umask
    atomic_write_text(tmp_path / "a.json", "{}\n")
    atomic_write_with(tmp_path / "b.bin", lambda path: path.write_bytes(b"x"))
    save_checkpoint(tmp_path / "run" / "checkpoints" / "latest.pt", {
        "format": "x", "run_id": "r", "iteration": 0, "algo": "comoga", "task": "quadruped", "task_overrides": {},
        "obs_dim": 1, "action_dim": 1, "num_objectives": 2, "num_constraints": 3, "objective_names": ["a", "b"],
        "constraint_names": ["c", "d", "e"], "network": {}, "actor": {"w": torch.zeros(1)}})
    for path in (tmp_path / "a.json", tmp_path / "b.bin", tmp_path / "run" / "checkpoints" / "latest.pt"):
        assert oct(path.stat().st_mode & 0o777) == oct(0o666 & ~umask), path
    assert not [p for p in tmp_path.rglob(".*.tmp")]  # no temporary file left beside them


def test_remove_entries_removes_links_never_their_targets(tmp_path):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "precious.pt").write_text("x")
    (elsewhere / "note.txt").write_text("y")
    run = tmp_path / "run"
    (run / "tb").mkdir(parents=True)
    (run / "tb" / "events").write_text("z")
    (run / "config.json").write_text("{}")
    (run / "checkpoints").symlink_to(elsewhere, target_is_directory=True)
    (run / "train.log").symlink_to(elsewhere / "note.txt")
    (run / "summary.json").symlink_to(tmp_path / "missing")  # dangling
    (run / "unnamed.txt").write_text("kept")
    names = ["config.json", "checkpoints", "tb", "train.log", "summary.json", "metrics.jsonl"]
    assert present_entries(run, names) == names[:-1]  # the dangling link counts, the absent file does not
    removed = remove_entries(run, names)
    assert [p.name for p in removed] == names[:-1]
    assert sorted(p.name for p in run.iterdir()) == ["unnamed.txt"]
    assert sorted(p.name for p in elsewhere.iterdir()) == ["note.txt", "precious.pt"]  # targets untouched
    assert remove_entries(run, names) == []  # nothing left to remove


@pytest.mark.parametrize("name", ["", ".", "..", "../elsewhere", "a/b"])
def test_remove_entries_refuses_anything_but_a_plain_name(tmp_path, name):
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "run").mkdir()
    with pytest.raises(ValueError, match="not a plain entry name"):
        remove_entries(tmp_path / "run", [name])
    assert (tmp_path / "elsewhere").is_dir() and (tmp_path / "run").is_dir()
