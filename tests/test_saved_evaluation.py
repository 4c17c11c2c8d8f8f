"""`bench learn --reuse` takes a saved evaluation row only while its checkpoint bytes, evaluation settings and the
package source are those it was computed with, and only when the file holds a flat row of plain values."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import pytest

from legged_cmorl.bench import saved_evaluation as saved
from legged_cmorl.bench.saved_evaluation import evaluation_key, save_evaluation, saved_evaluation

ROW = {"hypervolume": 0.5, "sparsity": float("nan"), "walk_ratio": None, "grid": 11, "all_feasible": 1.0}


def _run(tmp_path: Path) -> Path:
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "checkpoints" / "latest.pt").write_bytes(b"checkpoint bytes")
    save_evaluation(run, evaluation_key(run, None, 4, 10.0), ROW)
    return run


def test_a_saved_row_comes_back_under_the_same_key_only(tmp_path: Path, monkeypatch) -> None:
    run = _run(tmp_path)
    key = evaluation_key(run, None, 4, 10.0)
    assert key["checkpoint_sha256"] == hashlib.sha256(b"checkpoint bytes").hexdigest()
    back = saved_evaluation(run, None, 4, 10.0)
    assert back is not None and back.keys() == ROW.keys() and back["sparsity"] != back["sparsity"]  # NaN kept
    assert {k: v for k, v in back.items() if k != "sparsity"} == {k: v for k, v in ROW.items() if k != "sparsity"}
    assert saved_evaluation(run, 5, 4, 10.0) is None  # another grid
    assert saved_evaluation(run, None, 2, 10.0) is None  # other episodes
    assert saved_evaluation(run, None, 4, 6.0) is None  # another horizon
    monkeypatch.setattr(saved, "source_digest", lambda: "other source")
    assert saved_evaluation(run, None, 4, 10.0) is None  # the package's code changed since
    monkeypatch.undo()
    (run / "checkpoints" / "latest.pt").write_bytes(b"checkpoint bytes, trained on")
    assert saved_evaluation(run, None, 4, 10.0) is None  # the run's checkpoint changed since


@pytest.mark.parametrize("damage", ["nested value", "format", "not json", "too large", "list"])
def test_a_file_that_is_not_a_saved_row_is_ignored(tmp_path: Path, damage: str) -> None:
    run = _run(tmp_path)
    path = run / "eval" / "bench_row.json"
    doc = json.loads(path.read_text())
    if damage == "nested value":
        doc["row"]["hypervolume"] = [0.5]
        path.write_text(json.dumps(doc))
    elif damage == "format":
        doc["format"] = "something-else/1"
        path.write_text(json.dumps(doc))
    elif damage == "not json":
        path.write_text("{")
    elif damage == "too large":
        path.write_text(json.dumps(doc) + " " * saved.MAX_BYTES)
    else:
        path.write_text(json.dumps([doc]))
    assert saved_evaluation(run, None, 4, 10.0) is None


def test_a_run_without_a_checkpoint_has_no_key_and_saves_nothing(tmp_path: Path) -> None:
    assert evaluation_key(tmp_path, None, 4, 10.0) is None
    save_evaluation(tmp_path, None, ROW)
    assert not (tmp_path / "eval").exists()
    assert len(saved.source_digest()) == 64 and saved.source_digest() == saved.source_digest()


def test_the_source_digest_covers_the_robot_models(tmp_path: Path, monkeypatch) -> None:
    """A robot's MJCF or robot.toml decides its evaluation as much as the code does: a copy of the robots' folder
    digests alike, one with a changed robot.toml does not."""
    from legged_cmorl.robots.loader import robots_dir

    same, changed = tmp_path / "same", tmp_path / "changed"
    shutil.copytree(robots_dir(), same)
    shutil.copytree(robots_dir(), changed)
    spec = changed / "quadruped" / "robot.toml"
    spec.write_text(spec.read_text().replace("kp = 40.0", "kp = 41.0"))
    digests = {}
    for name, folder in (("same", same), ("changed", changed)):
        monkeypatch.setenv("LEGGED_CMORL_ROBOTS", str(folder))
        digests[name] = saved.source_digest()
    monkeypatch.delenv("LEGGED_CMORL_ROBOTS")
    assert digests["same"] == saved.source_digest() != digests["changed"]
