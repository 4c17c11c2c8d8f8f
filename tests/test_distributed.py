"""Data-parallel training over 2 gloo ranks (torchrun) against the single-process run it must reproduce.

The reference is one process holding all 2B envs with per-env random streams (`env_index_offset=0`), so both sides
step the same envs; the ranks' update sums its statistics with `algo.reduce.AllReduce`.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import dist_worker
import pytest
import torch

from legged_cmorl.algo.reduce import Reducer
from legged_cmorl.checkpoint import load_checkpoint
from legged_cmorl.runner.distributed import DesyncError, check_in_sync, parameter_hash

ROOT = Path(__file__).resolve().parents[1]
TORCHRUN = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2"]
TRAIN = ["-m", "legged_cmorl", "train", "--task", "quadruped", "--num-envs", "3", "--seed", "1", "--no-progress",
         "--set", "run.steps_per_env=6", "--set", "comoga.warmup_iterations=1", "--set", "comoga.num_groups=2",
         "--set", "network.actor_hidden=[32,32]", "--set", "network.critic_hidden=[32,32]"]


def _env() -> dict[str, str]:
    return {**os.environ, "MUJOCO_GL": "egl", "PYTHONPATH": str(ROOT / "tests")}


def _torchrun(args: list[str], timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run(TORCHRUN + args, cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=timeout)


def _assert_close(a: dict, b: dict, atol: float) -> None:
    assert a.keys() == b.keys()
    for key in a:
        torch.testing.assert_close(a[key].double(), b[key].double(), atol=atol, rtol=1e-4, msg=key)


def test_two_ranks_reproduce_one_process_and_agree(tmp_path):
    """(a) 2 ranks x 6 envs = 1 process x 12 envs over 2 iterations, to float tolerance: parameters, losses, QP
    multipliers (3 groups, so one group spans both ranks); (b) the two ranks end bit-identical."""
    ref_dir, dist_dir = tmp_path / "ref", tmp_path / "dist"
    ref_dir.mkdir()
    dist_dir.mkdir()
    dist_worker.main(ref_dir, 12, 2)
    assert not torch.distributed.is_initialized()  # the single-process path never joins a process group
    done = _torchrun([str(ROOT / "tests" / "dist_worker.py"), str(dist_dir), "6", "2"])
    assert done.returncode == 0, done.stderr[-3000:]
    ref = torch.load(ref_dir / "rank0.pt", weights_only=False)
    ranks = [torch.load(dist_dir / f"rank{r}.pt", weights_only=False) for r in (0, 1)]
    for part in ("actor", "critic"):
        _assert_close(ref[part], ranks[0][part], atol=1e-5)
        for key in ranks[0][part]:
            assert torch.equal(ranks[0][part][key], ranks[1][part][key]), (part, key)
    torch.testing.assert_close(ref["multipliers"], ranks[0]["multipliers"], atol=1e-6, rtol=1e-4)
    assert torch.equal(ranks[0]["multipliers"], ranks[1]["multipliers"])
    for mine, theirs in zip(ref["metrics"], ranks[0]["metrics"]):
        for key in ("critic_loss", "distill_kl_after", "kl_old_new", "step/kl_actual", "cost_estimate/0",
                    "objectives/velocity_tracking", "episodes/falls"):
            assert theirs[key] == pytest.approx(mine[key], rel=1e-4, abs=1e-6), key


def _children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        out += [int(c) for c in (task / "children").read_text().split()]
    return out


def _rank_pid(torchrun_pid: int, rank: int) -> int | None:
    for child in _children(torchrun_pid):
        try:
            environ = Path(f"/proc/{child}/environ").read_bytes().split(b"\0")
        except OSError:
            continue
        if f"RANK={rank}".encode() in environ:
            return child
    return None


def _wait_for(path: Path, proc: subprocess.Popen, timeout: float = 180) -> None:
    end = time.monotonic() + timeout
    while not path.exists():
        assert proc.poll() is None, proc.communicate()[1][-3000:]
        assert time.monotonic() < end, f"{path} did not appear"
        time.sleep(0.2)


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="finds the ranks through /proc")
def test_a_killed_rank_ends_the_job(tmp_path):
    """(d) SIGKILL on rank 1 mid-run: rank 0 and torchrun end with an error within a timeout, never hang."""
    run_dir = tmp_path / "run"
    proc = subprocess.Popen(TORCHRUN + TRAIN + ["--iterations", "500", "--run-dir", str(run_dir), "--dist-timeout",
                                                "30"], cwd=ROOT, env=_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        _wait_for(run_dir / "metrics.jsonl", proc)
        victim = _rank_pid(proc.pid, 1)
        assert victim is not None
        os.kill(victim, signal.SIGKILL)
        start = time.monotonic()
        _, err = proc.communicate(timeout=90)
        assert proc.returncode != 0
        assert time.monotonic() - start < 90
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


@pytest.mark.slow
def test_sigterm_then_resume_is_exact(tmp_path):
    """(c) SIGTERM to torchrun: every rank stops after the same iteration with a checkpoint; --resume under the same
    world size ends bit-identical to an uninterrupted run; another world size is refused."""
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    done = _torchrun(TRAIN + ["--iterations", "8", "--run-dir", str(whole)])
    assert done.returncode == 0, done.stderr[-3000:]
    proc = subprocess.Popen(TORCHRUN + TRAIN + ["--iterations", "8", "--run-dir", str(cut), "--set",
                                                "run.save_interval=1"], cwd=ROOT, env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for(cut / "checkpoints" / "iter_000001.pt", proc)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    stopped = load_checkpoint(cut)["iteration"]
    assert 1 <= stopped < 8, err[-3000:]
    assert f"stopped at iteration {stopped}" in err
    done = _torchrun(["-m", "legged_cmorl", "train", "--resume", str(cut), "--no-progress"])
    assert done.returncode == 0, done.stderr[-3000:]
    a, b = load_checkpoint(whole), load_checkpoint(cut)
    assert a["iteration"] == b["iteration"] == 8
    for key in a["actor"]:
        assert torch.equal(a["actor"][key], b["actor"][key]), key
    single = subprocess.run([sys.executable, "-m", "legged_cmorl", "train", "--resume", str(cut), "--iterations",
                             "9", "--no-progress"], cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=120)
    assert single.returncode == 2
    assert "same world size" in single.stderr and "--nproc-per-node 2" in single.stderr


@pytest.mark.slow
def test_bench_scale_prints_one_json_object():
    done = subprocess.run([sys.executable, "-m", "legged_cmorl", "bench", "scale", "--json", "--ranks", "1,2",
                           "--num-envs", "4", "--steps", "4", "--iterations", "1", "--warmup", "0"], cwd=ROOT,
                          env=_env(), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads(done.stdout)
    assert [r["ranks"] for r in result["results"]] == [1, 2]
    assert result["results"][0]["scaling_efficiency"] == 1.0
    assert all(r["env_steps_per_s"] > 0 for r in result["results"])


class _Ranks(Reducer):
    """Two ranks as the parameter check sees them: `all_equal` answers as a real group would."""

    distributed = True
    world_size = 2

    def __init__(self, agree: bool) -> None:
        self.agree = agree

    def all_equal(self, value: object) -> bool:
        return self.agree


def test_a_parameter_mismatch_stops_the_run_with_a_clear_error():
    trainer = dist_worker.Trainer(dist_worker.config(4, 1), dist_worker.make_task_env(dist_worker.config(4, 1), 0))
    check_in_sync(_Ranks(agree=True), trainer)
    with pytest.raises(DesyncError, match="ranks hold different parameters at iteration 0"):
        check_in_sync(_Ranks(agree=False), trainer)
    before = parameter_hash(trainer)
    with torch.no_grad():
        trainer.critic.reward.net[0].bias[0] += 1e-7
    assert parameter_hash(trainer) != before
