"""`legged-cmorl bench learn` on a tiny budget: the table, the JSON document and the learning-curve PNG; a method
the trainer rejects is reported as failed, not skipped."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from legged_cmorl.bench.learn import (
    _train_subprocess,
    existing_run,
    markdown_table,
    method_settings,
    summarise,
    worst_violation,
)
from legged_cmorl.cli import main as cli_main


def test_bench_learn_with_ppo_lag_writes_table_json_and_curves(tmp_path: Path, capsys) -> None:
    out = tmp_path / "bench"
    args = ["bench", "learn", "--budget", "200", "--seeds", "2", "--algos", "ppo-lag", "--num-envs", "8",
            "--steps-per-env", "8", "--grid", "2", "--episodes", "1", "--horizon", "0.2", "--out", str(out), "--json"]
    assert cli_main([*args, "--reuse"]) == 0  # nothing to reuse yet: said up front, then everything trains
    captured = capsys.readouterr()
    doc = json.loads(captured.out)  # stdout holds the JSON document only (rsl_rl's prints kept off it)
    assert "holds no runs to reuse" in captured.err
    assert doc == json.loads((out / "learn.json").read_text())
    assert doc["iterations"] == 4 and doc["env_steps_per_run"] == 4 * 8 * 8  # the budget, rounded up
    method = doc["methods"]["ppo-lag"]
    assert method["status"] == "ok" and method["seeds_ok"] == 2
    hv = [r["hypervolume"] for r in method["runs"]]
    assert method["mean"]["hypervolume"] == pytest.approx(np.mean(hv))
    assert method["std"]["wall_time_s"] == pytest.approx(np.std([r["wall_time_s"] for r in method["runs"]], ddof=1))
    for run in method["runs"]:
        front = json.loads((Path(run["run_dir"]) / "eval" / "front.json").read_text())
        assert run["worst_violation"] == pytest.approx(worst_violation(front))
        walking = np.array([p["walking_costs"] for p in front["points"]]) - np.array(front["thresholds"])
        assert run["walking_worst_violation"] == pytest.approx(max(0.0, float(walking.max())))
        assert front["settings"]["stand_share"] == pytest.approx(0.1)  # the task's share of stand commands
        assert run["hypervolume"] == front["metrics"]["hypervolume"]
        assert run["all_feasible"] == float(all(p["feasible"] for p in front["points"]))
        assert run["max_fall_rate"] == max(p["fall_rate"] for p in front["points"])
    assert doc["ratios_vs_baseline"]["ppo-lag"]["wall_time_s"] == pytest.approx(1.0)
    table = (out / "learn.md").read_text()
    assert "| ppo-lag | ok (2/2) |" in table and "HV" in table and "falls, sampled commands" in table
    header, rule, row = table.splitlines()[2:5]
    assert header.count("|") == rule.count("|") == row.count("|")  # one cell per column
    count = sum(r["all_feasible"] for r in method["runs"])
    assert f"| {count:.0f}/2 |" in table  # seeds whose every grid point keeps every constraint
    png = (out / "learning_curves.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000

    # --reuse: the finished runs are not retrained, nor evaluated again (every file stays byte-identical) ...
    files = {p: p.read_bytes() for p in (out / "runs").rglob("*") if p.is_file()}
    trained = {p: b for p, b in files.items() if "eval" not in p.parts}
    assert cli_main([*args, "--reuse"]) == 0
    captured = capsys.readouterr()
    again = json.loads(captured.out)
    assert "holds no runs" not in captured.err and captured.err.count("reusing the evaluation") == 2
    runs = again["methods"]["ppo-lag"]["runs"]
    assert [(r.get("reused"), r.get("eval_reused")) for r in runs] == [(True, True), (True, True)]
    same = ("hypervolume", "worst_violation", "walk_ratio", "speed_end_max_lin_error", "grid")
    assert [{k: r[k] for k in same} for r in runs] == [{k: r[k] for k in same} for r in method["runs"]]
    assert {p: p.read_bytes() for p in files} == files
    # ... unless what decided the saved row changed (here: its checkpoint's digest), or the file is not one: then
    # that run is evaluated again, to the same figures
    row_files = [out / "runs" / f"ppo-lag-seed{s}" / "eval" / "bench_row.json" for s in (0, 1)]
    saved = json.loads(row_files[0].read_text())
    saved["key"]["checkpoint_sha256"] = "0" * 64
    row_files[0].write_text(json.dumps(saved))
    saved = json.loads(row_files[1].read_text())
    saved["row"]["hypervolume"] = {"not": "a number"}
    row_files[1].write_text(json.dumps(saved))
    assert cli_main([*args, "--reuse"]) == 0
    runs = json.loads(capsys.readouterr().out)["methods"]["ppo-lag"]["runs"]
    assert [(r.get("reused"), r.get("eval_reused")) for r in runs] == [(True, None), (True, None)]
    assert [r["hypervolume"] for r in runs] == hv
    assert all(json.loads(f.read_text())["row"]["hypervolume"] == h for f, h in zip(row_files, hv))
    assert {p: p.read_bytes() for p in trained} == trained
    # a run of other settings (here: another budget) is not reused; without --force it is refused, not replaced
    other = [a if a != "200" else "400" for a in args]
    assert cli_main([*other, "--reuse"]) == 0
    refused = json.loads(capsys.readouterr().out)["methods"]["ppo-lag"]["runs"]
    assert all(r["status"] == "failed" and "already holds a run" in r["error"] for r in refused)
    assert {p: p.read_bytes() for p in trained} == trained
    # nor is a run whose config differs from today's defaults in any other setting
    config_path = out / "runs" / "ppo-lag-seed0" / "config.json"
    config = json.loads(config_path.read_text())
    config["ppo_lag"]["clip_param"] = 0.3
    config_path.write_text(json.dumps(config))
    assert cli_main([*args, "--reuse"]) == 0
    rows = json.loads(capsys.readouterr().out)["methods"]["ppo-lag"]["runs"]
    assert "already holds a run" in rows[0]["error"] and rows[1].get("reused") is True
    # ... unless the benchmark is told to train with that setting: then seed 0 is its run and seed 1 is not
    assert cli_main([*args, "--reuse", "--set", "ppo_lag.clip_param=0.3"]) == 0
    doc = json.loads(capsys.readouterr().out)
    rows = doc["methods"]["ppo-lag"]["runs"]
    assert rows[0].get("reused") is True and "already holds a run" in rows[1]["error"]
    assert doc["settings"] == {"ppo-lag": ["ppo_lag.clip_param=0.3"]}
    assert ("Settings: every method at its defaults and the quadruped's own (iterations=700, "
            "mirror_augmentation=true, hold_unweighted_objectives=false); moved by --set: "
            "ppo-lag: ppo_lag.clip_param=0.3."
            in (out / "learn.md").read_text())


def test_a_method_the_trainer_rejects_is_reported_as_failed(tmp_path: Path) -> None:
    result = _train_subprocess("no-such-algo", "quadruped", 1, 4, 4, 0, tmp_path / "run", False)
    assert result["status"] == "failed" and result["returncode"] == 2
    assert "algo" in result["error"] and "legged-cmorl train" in result["command"]
    summary = summarise([{"seed": 0, **result}])
    assert summary["status"] == "failed" and summary["mean"]["hypervolume"] is None
    doc = {"task": "quadruped", "env_steps_per_run": 16, "iterations": 1, "num_envs": 4, "steps_per_env": 4,
           "seeds": [0], "methods": {"no-such-algo": {**summary, "runs": []}},
           "eval": {"grid": 2, "episodes": 1, "horizon_s": 0.2}}
    assert "| no-such-algo | failed: " in markdown_table(doc) and "no-such-algo" in markdown_table(doc)


def test_summary_statistics_skip_undefined_values() -> None:
    runs = [{"status": "ok", "hypervolume": 0.2, "sparsity": None}, {"status": "ok", "hypervolume": 0.4,
                                                                      "sparsity": 0.01},
            {"status": "failed", "error": "boom", "hypervolume": 9.0}]
    s = summarise(runs)
    assert s["status"] == "partial" and s["error"] == "boom"
    assert s["mean"]["hypervolume"] == pytest.approx(0.3) and s["std"]["hypervolume"] == pytest.approx(np.sqrt(0.02))
    assert s["mean"]["sparsity"] == 0.01 and s["std"]["sparsity"] is None and s["n"]["sparsity"] == 1
    # the table says a mean stands for fewer seeds than finished; a metric defined on every seed is unmarked
    doc = {"task": "quadruped", "env_steps_per_run": 16, "iterations": 1, "num_envs": 4, "steps_per_env": 4,
           "seeds": [0, 1, 2], "methods": {"ls": {**s, "runs": runs}}, "eval": {"grid": 2, "episodes": 1,
                                                                              "horizon_s": 0.2}}
    row = next(line for line in markdown_table(doc).splitlines() if line.startswith("| ls |"))
    assert "| 0.300 ± 0.141 | 0.0100 (1/2 seeds) |" in row and row.count("seeds)") == 1


def test_bad_bench_arguments_get_clear_errors(tmp_path: Path, capsys) -> None:
    for flag, value in (("--grid", "1"), ("--algos", "comoga,nope"), ("--budget", "0"), ("--horizon", "-1")):
        with pytest.raises(SystemExit) as exc:
            cli_main(["bench", "learn", "--budget", "100", flag, value])
        assert exc.value.code == 2 and flag in capsys.readouterr().err
    assert cli_main(["bench", "learn", "--budget", "100", "--task", "nope", "--out", str(tmp_path / "o")]) == 2
    assert "nope" in capsys.readouterr().err and not (tmp_path / "o").exists()


def test_bench_settings_reach_the_methods_whose_config_has_the_section(tmp_path: Path, capsys) -> None:
    algos = ["comoga", "ls", "ppo-lag"]
    items = ["comoga.fall_cost=3", "ppo_lag.fall_cost=3", "network.init_std=0.4"]
    got = method_settings(algos, items, "quadruped")
    assert got == {"comoga": ["comoga.fall_cost=3", "network.init_std=0.4"],
                   "ls": ["comoga.fall_cost=3", "network.init_std=0.4"],
                   "ppo-lag": ["ppo_lag.fall_cost=3", "network.init_std=0.4"]}
    assert method_settings(["comoga"], [], "quadruped") == {"comoga": []}
    # a bare key means what `legged-cmorl train --set` makes of it: the one section of each config that has it
    assert method_settings(algos, ["fall_cost=3"], "quadruped") == {algo: ["fall_cost=3"] for algo in algos}
    with pytest.raises(ValueError, match="ppo_lag.fall_cost.*no selected method"):
        method_settings(["comoga", "ls"], ["ppo_lag.fall_cost=3"], "quadruped")  # taken by none: not dropped
    with pytest.raises(ValueError, match="comoga.fall_cots"):
        method_settings(algos, ["comoga.fall_cots=3"], "quadruped")  # a misspelt key fails before anything trains
    with pytest.raises(ValueError, match="comoga.fall_cost"):
        method_settings(algos, ["comoga.fall_cost=-1"], "quadruped")  # and so does a value out of range
    for fixed in ("run.num_envs=64", "run.seed=3", "run.steps_per_env=8"):
        with pytest.raises(ValueError, match="the benchmark's own"):
            method_settings(algos, [fixed], "quadruped")  # the benchmark's flags set these, for every method alike
    out = tmp_path / "o"
    assert cli_main(["bench", "learn", "--budget", "100", "--algos", "comoga", "--set", "ppo_lag.fall_cost=3",
                     "--out", str(out)]) == 2
    assert "ppo_lag.fall_cost" in capsys.readouterr().err and not (out / "runs").exists()


def test_bench_settings_are_what_the_trainer_runs_with(tmp_path: Path) -> None:
    result = _train_subprocess("ls", "quadruped", 1, 8, 4, 0, tmp_path / "run", False, ("comoga.fall_cost=3",))
    assert result["status"] == "ok", result
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert config["comoga"]["fall_cost"] == 3.0 and config["run"]["algo"] == "ls"


def _numbers(run_dir: Path) -> list[dict]:
    """A run's metrics.jsonl rows without its timings (time/*, perf/*, the QP's solve times): what may differ
    between two trainings of one run."""
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines() if line.strip()]
    timing = ("time/", "perf/", "step/qp_solve_time")
    return [{k: v for k, v in row.items() if not k.startswith(timing)} for row in rows]


def test_runs_trained_two_at_a_time_equal_runs_trained_one_after_the_other(tmp_path: Path, capsys) -> None:
    common = ["bench", "learn", "--budget", "96", "--seeds", "1", "--algos", "ls,ppo-lag", "--num-envs", "8",
              "--steps-per-env", "4", "--grid", "2", "--episodes", "1", "--horizon", "0.2", "--json"]
    assert cli_main([*common, "--out", str(tmp_path / "one"), "--jobs", "1"]) == 0
    one = json.loads(capsys.readouterr().out)
    assert cli_main([*common, "--out", str(tmp_path / "two"), "--jobs", "2"]) == 0
    captured = capsys.readouterr()
    two = json.loads(captured.out)
    assert one["jobs"] == 1 and two["jobs"] == 2
    for algo in ("ls", "ppo-lag"):
        a, b = one["methods"][algo]["runs"][0], two["methods"][algo]["runs"][0]
        assert a["status"] == b["status"] == "ok", (a, b)
        assert _numbers(Path(a["run_dir"])) == _numbers(Path(b["run_dir"])) and len(_numbers(Path(a["run_dir"]))) == 3
        for key in ("hypervolume", "expected_utility", "worst_violation", "speed_end_max_lin_error"):
            assert a[key] == b[key], key
    assert captured.err.count("bench learn: training") == 2
    assert "2 runs trained and evaluated at a time" in (tmp_path / "two" / "learn.md").read_text()
    assert "at a time" not in (tmp_path / "one" / "learn.md").read_text()


def test_a_refused_run_folder_fails_that_run_alone(tmp_path: Path, capsys) -> None:
    """A seed whose folder holds another run is refused; the method's other seeds still train (a refusal is not a
    verdict on the method)."""
    out = tmp_path / "bench"
    (out / "runs" / "ls-seed0").mkdir(parents=True)
    (out / "runs" / "ls-seed0" / "config.json").write_text("{}")
    assert cli_main(["bench", "learn", "--budget", "32", "--seeds", "2", "--algos", "ls", "--num-envs", "8",
                     "--steps-per-env", "4", "--grid", "2", "--episodes", "1", "--horizon", "0.2", "--out", str(out),
                     "--json", "--jobs", "2"]) == 0
    runs = json.loads(capsys.readouterr().out)["methods"]["ls"]["runs"]
    assert runs[0]["status"] == "failed" and "already holds a run" in runs[0]["error"]
    assert runs[1]["status"] == "ok" and runs[1]["hypervolume"] is not None


@pytest.mark.parametrize("algo", ["ls", "ppo-lag"])
def test_reuse_continues_an_unfinished_run_exactly(tmp_path: Path, capsys, algo: str) -> None:
    """A run of the benchmark's settings that stopped short of its iterations (here: stopped at 2 of 4, as
    `train --resume --iterations 4` of a 2-iteration run would leave it) is continued with `train --resume`, and
    ends as the run trained in one go."""
    common = ["bench", "learn", "--budget", "128", "--seeds", "1", "--algos", algo, "--num-envs", "8",
              "--steps-per-env", "4", "--grid", "2", "--episodes", "1", "--horizon", "0.2", "--json"]
    assert cli_main([*common, "--out", str(tmp_path / "whole")]) == 0
    whole = json.loads(capsys.readouterr().out)["methods"][algo]["runs"][0]
    run_dir = tmp_path / "part" / "runs" / f"{algo}-seed0"
    assert _train_subprocess(algo, "quadruped", 2, 8, 4, 0, run_dir, False)["status"] == "ok"
    config = json.loads((run_dir / "config.json").read_text())
    config["run"]["iterations"] = 4  # the run's target, reached only in part
    (run_dir / "config.json").write_text(json.dumps(config, indent=2))
    assert cli_main([*common, "--out", str(tmp_path / "part"), "--reuse"]) == 0
    captured = capsys.readouterr()
    part = json.loads(captured.out)["methods"][algo]["runs"][0]
    assert f"continuing the unfinished run in {run_dir} to 4 iterations" in captured.err
    assert part["status"] == "ok" and part.get("resumed") is True and "reused" not in part
    assert _numbers(run_dir) == _numbers(Path(whole["run_dir"])) and len(_numbers(run_dir)) == 4
    for key in ("hypervolume", "expected_utility", "worst_violation", "speed_end_max_lin_error", "max_fall_rate"):
        assert part[key] == whole[key], key


def test_a_run_whose_log_outran_its_checkpoint_is_unfinished(tmp_path: Path) -> None:
    """A process that died after logging its last iteration but before saving it left every row beside an earlier
    checkpoint: the checkpoint decides, so the run is continued (its resume cuts the log back), not reused."""
    run_dir = tmp_path / "runs" / "ls-seed0"
    assert _train_subprocess("ls", "quadruped", 2, 8, 4, 0, run_dir, False)["status"] == "ok"
    assert existing_run("ls", "quadruped", 2, 8, 4, 0, run_dir) == "finished"
    config = json.loads((run_dir / "config.json").read_text())
    config["run"]["iterations"] = 4
    (run_dir / "config.json").write_text(json.dumps(config, indent=2))
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    later = [{**rows[-1], "iteration": i} for i in (3, 4)]  # what the lost iterations logged
    (run_dir / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows + later))
    assert existing_run("ls", "quadruped", 4, 8, 4, 0, run_dir) == "unfinished"
    assert existing_run("ls", "quadruped", 1, 8, 4, 0, run_dir) is None  # the checkpoint is past the budget
    (run_dir / "checkpoints" / "latest.pt").write_bytes(b"not a checkpoint")
    assert existing_run("ls", "quadruped", 4, 8, 4, 0, run_dir) is None
