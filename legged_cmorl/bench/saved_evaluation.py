"""A run's `bench learn` evaluation row, kept in RUN_DIR/eval/bench_row.json so that `--reuse` need not evaluate
the same policy again.

A saved row stands for its run only while everything that decided it is unchanged, so it is stored with a key:
the SHA-256 of the checkpoint evaluated (checkpoints/latest.pt), the evaluation settings (grid, episodes, horizon)
and a digest of the source (every .py file of `legged_cmorl` and every file of the robots' folder). A benchmark
spread over several sittings (or one whose process died) then evaluates only the runs it has not evaluated with
today's code and robots; any other difference evaluates again. The file is untrusted input like any other: a row
is taken only when it is a JSON object of plain numbers, booleans, strings and nulls under the expected format and
key.
"""

from __future__ import annotations

import functools
import hashlib
import json
from pathlib import Path
from typing import Any

from legged_cmorl.io import atomic_write_text

FORMAT = "legged-cmorl-bench-learn-row/1"
FILE = "bench_row.json"
MAX_BYTES = 1 << 20  # a row is a few hundred bytes; anything far larger is not one


def source_digest() -> str:
    """SHA-256 over the relative path and bytes of every .py file of the installed `legged_cmorl` package and of
    every file of the robots' folder (`robots_dir()`: a robot's MJCF or robot.toml decides its evaluation too)."""
    import legged_cmorl
    from legged_cmorl.robots.loader import robots_dir

    return _tree_digest((Path(legged_cmorl.__file__).resolve().parent, "*.py"), (robots_dir(), "*"))


@functools.cache
def _tree_digest(*trees: tuple[Path, str]) -> str:
    digest = hashlib.sha256()
    for number, (root, pattern) in enumerate(trees):
        digest.update(f"tree {number}".encode() + b"\0")
        for path in sorted(p for p in root.rglob(pattern) if p.is_file() and "__pycache__" not in p.parts):
            digest.update(path.relative_to(root).as_posix().encode() + b"\0")
            digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()


def _file_digest(path: Path) -> str | None:
    digest = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                digest.update(block)
    except OSError:
        return None
    return digest.hexdigest()


def evaluation_key(run_dir: Path, grid: int | None, episodes: int, horizon: float) -> dict[str, Any] | None:
    """What decides a run's evaluation row; None when the run has no checkpoints/latest.pt to fingerprint."""
    checkpoint = _file_digest(Path(run_dir) / "checkpoints" / "latest.pt")
    if checkpoint is None:
        return None
    return {"checkpoint_sha256": checkpoint, "grid": grid, "episodes": int(episodes), "horizon_s": float(horizon),
            "code": source_digest()}


def save_evaluation(run_dir: Path, key: dict[str, Any] | None, row: dict[str, Any]) -> None:
    """Write RUN_DIR/eval/bench_row.json (atomically) for `row` under `key` (the key of the checkpoint evaluated,
    taken before the evaluation began); nothing when the key is None."""
    if key is None:
        return
    doc = {"format": FORMAT, "key": key, "row": row}
    atomic_write_text(Path(run_dir) / "eval" / FILE, json.dumps(doc, indent=1, allow_nan=True) + "\n")


def _plain(value: Any) -> bool:
    return value is None or isinstance(value, (bool, int, float, str))


def saved_evaluation(run_dir: Path, grid: int | None, episodes: int, horizon: float) -> dict[str, Any] | None:
    """The row saved for this run, when its key equals today's (same checkpoint bytes, settings and package source)
    and it is a flat object of plain values; otherwise None (the run is evaluated again)."""
    path = Path(run_dir) / "eval" / FILE
    try:
        if path.stat().st_size > MAX_BYTES:
            return None
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT or not isinstance(doc.get("row"), dict):
        return None
    key = evaluation_key(run_dir, grid, episodes, horizon)
    if key is None or doc.get("key") != key:
        return None
    row = doc["row"]
    if not all(isinstance(k, str) and _plain(v) for k, v in row.items()):
        return None
    return row
