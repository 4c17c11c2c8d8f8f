"""Atomic writes leave files with the umask's mode (0666 less the umask), like any other tool, not mkstemp's 0600."""

from __future__ import annotations

import os

import pytest
import torch

from legged_cmorl.checkpoint import save_checkpoint
from legged_cmorl.io import atomic_write_text, atomic_write_with, current_umask, default_mode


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
