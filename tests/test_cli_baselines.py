"""End to end through the CLI: a ppo-lag baseline run is trained by `legged-cmorl train --algo ppo-lag`, scored
by `legged-cmorl eval` with the same code that scores CoMOGA runs, and exported and opened in the explorer from the
same checkpoints/ layout as every other run."""

from __future__ import annotations

import json

from legged_cmorl.cli import main


def test_ppo_lag_run_trains_and_evaluates_through_the_cli(tmp_path, capsys):
    run_dir = tmp_path / "ppo-lag"
    assert main(["train", "--task", "quadruped", "--algo", "ppo-lag", "--iterations", "1", "--num-envs", "16",
                 "--run-dir", str(run_dir), "--no-progress"]) == 0
    assert (run_dir / "config.json").is_file()
    err = capsys.readouterr().err
    assert f"checkpoint {run_dir / 'checkpoints' / 'latest.pt'}" in err
    for command in (f"legged-cmorl eval {run_dir}", f"legged-cmorl explore {run_dir}",
                    f"legged-cmorl export {run_dir} --out {run_dir / 'export'}",
                    f"tensorboard --logdir {run_dir / 'tb'}"):
        assert command in err

    assert main(["eval", str(run_dir), "--grid", "2", "--episodes", "1", "--horizon", "0.5", "--json"]) == 0
    document = json.loads(capsys.readouterr().out)
    assert len(document["points"]) == 2
    assert [p["preference"] for p in document["points"]] in ([[1.0, 0.0], [0.0, 1.0]], [[0.0, 1.0], [1.0, 0.0]])
    for point in document["points"]:
        costs_ok = all(c <= d + 1e-9 for c, d in zip(point["costs"], document["thresholds"]))
        assert point["feasible"] == costs_ok
    assert (run_dir / "eval" / "front.json").is_file()

    assert main(["export", str(run_dir), "--out", str(tmp_path / "export"), "--json"]) == 0
    exported = json.loads(capsys.readouterr().out)
    assert exported["iteration"] == 1 and exported["max_abs_diff"]["onnx"] < 1e-4
    policy_json = json.loads((tmp_path / "export" / "policy.json").read_text())
    assert policy_json["training"]["algo"] == "ppo-lag"

    from apps.explorer.runs import load_run

    loaded = load_run(run_dir)
    assert loaded.policy.meta["algo"] == "ppo-lag" and loaded.front is not None and len(loaded.front.points) == 2
