"""`legged-cmorl bench learn`: every method trained on the same env-step budget, scored by the same evaluation.

    legged-cmorl bench learn --task quadruped --budget 2000000 --seeds 3 --algos comoga,ls,lag,cagrad-lag,ppo-lag --json

Every method trains with the task's own training defaults (`runner.task_defaults`: the biped's longer warm-up and
margin), as `legged-cmorl train --task TASK` would; `--set KEY=VALUE` moves a setting on top of them for every
method whose config has its section (`comoga.*`, `ppo_lag.*`, `run.*`, `network.*`). Without `--budget`, each run
trains the task's training length (the quadruped 700 iterations, the biped 500).

Each (method, seed) trains into OUT/runs/<algo>-seed<s> with the same envs x steps per iteration (so the same batch
and, from the budget, the same number of iterations), through `legged-cmorl train --algo ALGO` in a subprocess,
so a method the trainer does not accept fails visibly (its error is in the table) instead of being skipped. Every
run that trained is then evaluated with `legged_cmorl.evaluate` on the same preference grid, commands and horizon,
and RUN_DIR/eval/ is written as `legged-cmorl eval` would, with the run's row (`bench.saved_evaluation`), which
`--reuse` takes back while the checkpoint, the evaluation settings and the package source are unchanged.
`--jobs N` trains and evaluates N runs at a time, each in subprocesses of its own; a run's numbers do not depend on
what runs beside it.

Per method, mean and std (sample, over the seeds that finished) of: hypervolume, sparsity, expected utility, own
utility, worst constraint violation over the grid (max over points and constraints of cost - threshold, per step,
0 when every point is feasible), feasible fraction, training wall time. Ratios are against ppo-lag measured in the
same process (the field's default baseline). Writes OUT/learn.json, OUT/learn.md and OUT/learning_curves.png.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import math
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from legged_cmorl.bench.saved_evaluation import evaluation_key, save_evaluation, saved_evaluation
from legged_cmorl.io import atomic_write_text

BASELINE = "ppo-lag"  # the method the ratios are against: the field's default constrained baseline
# the tracking evaluation's figures (`legged_cmorl.evaluate.tracking.tracking_summary`): what a user sees
TRACKING = ("speed_end_max_lin_error", "speed_end_max_yaw_error", "walk_ratio", "energy_end_ratio", "cot_ratio",
            "max_fell")
METRICS = ("hypervolume", "sparsity", "expected_utility", "own_utility", "worst_violation", "walking_worst_violation",
           "feasible_fraction", "all_feasible", "fall_rate", "max_fall_rate", "wall_time_s") + TRACKING


def all_algos() -> tuple[str, ...]:
    """Every registered algorithm (`legged_cmorl.algo.registry`), CoMOGA first."""
    from legged_cmorl.algo.registry import algorithm_names

    return algorithm_names()


def _algos(text: str) -> list[str]:
    names = [t.strip() for t in text.split(",") if t.strip()]
    bad = [n for n in names if n not in all_algos()]
    if not names or bad:
        raise argparse.ArgumentTypeError(f"expected a comma-separated list from {', '.join(all_algos())}, "
                                         f"got {text!r}")
    return list(dict.fromkeys(names))


def _positive(text: str) -> int:
    try:
        value = int(float(text))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number of seconds, got {text!r}")
    return value


def _at_least_two(text: str) -> int:
    value = _positive(text)
    if value < 2:
        raise argparse.ArgumentTypeError(f"expected an integer >= 2 (points per simplex edge), got {value}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--task", default="quadruped", help="task (default quadruped)")
    parser.add_argument("--budget", type=_positive, default=None, metavar="ENV_STEPS",
                        help="env steps per run (rounded up to whole iterations of num_envs x steps_per_env); "
                             "default the task's training iterations x num_envs x steps_per_env (the quadruped "
                             "8 601 600, the biped 6 144 000)")
    parser.add_argument("--seeds", type=_positive, default=3, help="seeds per method: 0..S-1 (default 3)")
    parser.add_argument("--algos", type=_algos, default=None,
                        help=f"comma-separated methods (default every one: {','.join(all_algos())})")
    parser.add_argument("--num-envs", type=_positive, default=512, help="parallel envs of every method (default 512)")
    parser.add_argument("--steps-per-env", type=_positive, default=24, help="rollout steps per iteration (default 24)")
    parser.add_argument("--grid", type=_at_least_two, default=None,
                        help="evaluation preference points per simplex edge (default: eval's)")
    parser.add_argument("--episodes", type=_positive, default=4, help="evaluation episodes per preference (default 4)")
    parser.add_argument("--horizon", type=_positive_float, default=10.0,
                        help="evaluation seconds per episode (default 10)")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default runs/bench-learn-<time>)")
    parser.add_argument("--force", action="store_true", help="replace runs already in OUT/runs")
    parser.add_argument("--reuse", action="store_true",
                        help="evaluate a finished run already in OUT/runs/<algo>-seed<s> with exactly these settings "
                             "instead of training it again (others train as usual; one stopped short of its "
                             "iterations is continued with train --resume); its saved evaluation "
                             "(RUN/eval/bench_row.json) is taken when of the same checkpoint, settings and code")
    parser.add_argument("--jobs", type=_positive, default=1,
                        help="runs trained and evaluated at a time, each in processes of its own (default 1; wall "
                             "times then include the load of the others)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="a training setting for every method whose config has the key's section (run.* and "
                             "network.* reach all, comoga.* the four trainer methods, ppo_lag.* ppo-lag); "
                             "repeatable, e.g. --set comoga.fall_cost=3 --set ppo_lag.fall_cost=3")
    parser.add_argument("--json", action="store_true", help="print the result document as JSON")


# ------------------------------------------------------------------------------------------------------ settings
def _default_config(algo: str, task: str) -> Any:
    """The config `legged-cmorl train --task TASK --algo ALGO` starts from: the defaults moved by the task's own
    (`runner.task_defaults`)."""
    from legged_cmorl.runner.config import make_config

    return make_config([f"run.task={task}", f"run.algo={algo}"])


def default_iterations(task: str) -> int:
    """The iterations `legged-cmorl train --task TASK` trains (the quadruped 700, the biped 500): the default
    budget's."""
    return int(_default_config("comoga", task).run.iterations)


def _apply(algo: str, config: Any, overrides: list[str]) -> Any:
    from legged_cmorl.runner.config import apply_overrides

    return apply_overrides(config, list(overrides))


def method_settings(algos: list[str], overrides: list[str], task: str) -> dict[str, list[str]]:
    """The `--set` items each method trains with: those whose key (resolved as `legged-cmorl train --set` resolves
    it, `runner.config.override_key`) lies in a section its config has. One flag can then move a setting the
    methods share under different names (`comoga.fall_cost` for the trainer's four, `ppo_lag.fall_cost` for
    ppo-lag; a bare `fall_cost` reaches both) without naming methods. Every item is applied to each taking method's
    default config here, so a bad key or value fails before anything trains (a `ValueError` naming the key); an
    item that no selected method takes, or one setting what the benchmark's own flags fix, is an error too. The
    items come on top of the task's own defaults, which every method gets anyway."""
    from legged_cmorl.runner.config import TRAIN_FLAG_KEYS, override_key

    fixed = TRAIN_FLAG_KEYS | {"run.steps_per_env"}
    sections: dict[str, set[str]] = {}
    out: dict[str, list[str]] = {}
    for algo in algos:
        config = _default_config(algo, task)
        sections[algo] = set(config.to_dict())
        keys = {item: override_key(config, item) for item in overrides}
        for item, key in keys.items():
            if key in fixed:
                raise ValueError(f"--set {item!r}: {key} is the benchmark's own (--task, --algos, --budget, "
                                 f"--num-envs, --seeds, --steps-per-env); expected a setting it does not fix")
        out[algo] = [item for item, key in keys.items() if key is not None and key.split(".", 1)[0] in sections[algo]]
        _apply(algo, config, out[algo])
    for item in overrides:
        if not any(item in taken for taken in out.values()):
            key = item.split("=", 1)[0].strip()
            what = f"the section {key.split('.', 1)[0]!r}" if "." in key else f"one setting {key!r}"
            known = sorted(set().union(*sections.values()))
            raise ValueError(f"--set {item!r}: no selected method ({', '.join(algos)}) has {what}; expected a key "
                             f"in one of the sections {', '.join(known)}")
    return out


def expected_changes(algo: str, settings: list[str], task: str) -> set[str]:
    """`changed_settings` of the run this benchmark trains (the task's defaults and `settings`), train's own flags
    and steps_per_env aside (`settings` never hold those: `method_settings` refuses them)."""
    from legged_cmorl.runner.config import changed_settings

    return set(changed_settings(_apply(algo, _default_config(algo, task), settings).to_dict()))


# ------------------------------------------------------------------------------------------------------ training
def _last_error_line(proc: subprocess.CompletedProcess) -> str:
    """The last non-empty line a failed subprocess wrote (stderr, else stdout): its error, for the table."""
    lines = [ln for ln in (proc.stderr or proc.stdout or "").strip().splitlines() if ln.strip()]
    return lines[-1] if lines else f"exit status {proc.returncode}"


def _train_subprocess(algo: str, task: str, iterations: int, num_envs: int, steps: int, seed: int,
                      run_dir: Path, force: bool, settings: tuple[str, ...] = ()) -> dict[str, Any]:
    """Train one run with `legged-cmorl train` in a subprocess: the training row (status, wall times; the
    trainer's last error line, exit status and command when it failed)."""
    argv = ["train", "--task", task, "--algo", algo, "--iterations", str(iterations), "--num-envs", str(num_envs),
            "--seed", str(seed), "--run-dir", str(run_dir), "--no-progress", "--set", f"run.steps_per_env={steps}"]
    for item in settings:
        argv += ["--set", item]
    if force:
        argv.append("--force")
    return _train_cli(argv, run_dir)


def _resume_subprocess(run_dir: Path, iterations: int) -> dict[str, Any]:
    """Continue an unfinished run with `legged-cmorl train --resume RUN_DIR --iterations N` in a subprocess (exact:
    it ends as if it had never stopped); the training row, as `_train_subprocess`'s."""
    row = _train_cli(["train", "--resume", str(run_dir), "--iterations", str(iterations), "--no-progress"], run_dir)
    return {**row, "resumed": True} if row["status"] == "ok" else row


def _train_cli(argv: list[str], run_dir: Path) -> dict[str, Any]:
    code = "import sys; from legged_cmorl.cli import main; sys.exit(main(sys.argv[1:]))"
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True)
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        return {"status": "failed", "returncode": proc.returncode, "process_wall_s": wall,
                "error": _last_error_line(proc), "command": "legged-cmorl " + " ".join(argv)}
    # the trainer's own per-iteration times exclude the subprocess's imports and env construction
    wall_train = training_wall_time(run_dir)
    return {"status": "ok", "process_wall_s": wall, "wall_time_s": wall if np.isnan(wall_train) else wall_train}


def training_wall_time(run_dir: Path) -> float:
    """Sum of a run's logged `time/iteration` (metrics.jsonl); NaN when it is missing, unreadable or not finite."""
    from legged_cmorl.evaluate.curves import load_curve

    try:
        times = load_curve(run_dir).get("time/iteration")
    except (OSError, ValueError):
        return float("nan")
    if times is None or not len(times) or not np.all(np.isfinite(times)):
        return float("nan")
    return float(np.sum(times))


def run_all(runs: list[tuple[str, int, Path]], jobs: int,
            one: Callable[[str, int, Path], dict[str, Any]]) -> dict[tuple[str, int], dict[str, Any]]:
    """`one(algo, seed, run_dir)` for every run, `jobs` at a time (each call waits on its own subprocesses, so
    threads suffice): the rows by (algo, seed), whatever order they finish in."""
    if jobs == 1:
        return {(algo, seed): one(algo, seed, run_dir) for algo, seed, run_dir in runs}
    with concurrent.futures.ThreadPoolExecutor(max_workers=jobs) as pool:
        futures = {(algo, seed): pool.submit(one, algo, seed, run_dir) for algo, seed, run_dir in runs}
        return {key: future.result() for key, future in futures.items()}


def reusable_run(algo: str, task: str, iterations: int, num_envs: int, steps: int, seed: int,
                 run_dir: Path, settings: tuple[str, ...] = ()) -> dict[str, Any] | None:
    """The training row of a finished run already in `run_dir` that is exactly the one this benchmark would train
    (`existing_run`), or None when there is no such run.
    `--reuse` evaluates it instead of training it again, so an interrupted benchmark, or runs trained beforehand
    with `legged-cmorl train`, cost no second training."""
    if existing_run(algo, task, iterations, num_envs, steps, seed, run_dir, settings) != "finished":
        return None
    return _reused_row(run_dir)


def _reused_row(run_dir: Path) -> dict[str, Any]:
    return {"status": "ok", "reused": True, "process_wall_s": 0.0, "wall_time_s": training_wall_time(run_dir)}


def existing_run(algo: str, task: str, iterations: int, num_envs: int, steps: int, seed: int,
                 run_dir: Path, settings: tuple[str, ...] = ()) -> str | None:
    """"finished" or "unfinished" (a checkpoint short of the last iteration: a run that was stopped) for a run in
    `run_dir` that is exactly the one this benchmark would train (same method, task, seed, envs, steps and
    iterations, every other setting at today's default moved by `settings` and by nothing else); None when there is
    no such run."""
    try:
        config = json.loads((run_dir / "config.json").read_text())
        rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines() if line.strip()]
    except (OSError, ValueError):
        return None
    run = config.get("run", {}) if isinstance(config, dict) else {}
    task_of_run = run.get("task", config.get("env", {}).get("task"))
    wanted = {"algo": algo, "seed": seed, "num_envs": num_envs, "steps_per_env": steps, "iterations": iterations}
    if task_of_run != task or any(run.get(k) != v for k, v in wanted.items()):
        return None
    from legged_cmorl.runner.config import changed_settings

    changed = {item for item in changed_settings(config) if not item.startswith("run.steps_per_env=")}
    if changed != expected_changes(algo, list(settings), task):
        return None  # trained with settings other than the ones this benchmark trains with
    # The checkpoint, not the log, says how far a run got: a process that died after logging its last row but
    # before saving its last checkpoint left a log of every iteration beside an earlier checkpoint.
    done = _checkpoint_iteration(run_dir / "checkpoints" / "latest.pt")
    if done is None or done > iterations:
        return None
    if done < iterations:
        return "unfinished"
    return "finished" if len(rows) == iterations and rows[-1].get("iteration") == iterations else None


def _checkpoint_iteration(path: Path) -> int | None:
    """The iterations a run's checkpoint holds; None for a missing or unreadable one."""
    from legged_cmorl.checkpoint import CheckpointError, load_checkpoint

    if not path.is_file():
        return None
    try:
        iteration = load_checkpoint(path)["iteration"]
    except (CheckpointError, OSError, KeyError):
        return None
    return iteration if isinstance(iteration, int) and not isinstance(iteration, bool) else None


# ------------------------------------------------------------------------------------------------------ evaluation
def _subject(run_dir: Path):
    from legged_cmorl.evaluate.subjects import is_rsl_rl_run, subject_from_rsl_rl_run, subject_from_run

    return subject_from_rsl_rl_run(run_dir) if is_rsl_rl_run(run_dir) else subject_from_run(run_dir)


def worst_violation(report: dict[str, Any], key: str = "costs") -> float:
    """max over grid points and constraints of (cost - threshold), per step, floored at 0. `key="walking_costs"`:
    on the walking commands alone (`costs` where a report has none: written before the stand episode existed, or
    evaluated on stand commands only)."""
    d = np.asarray(report["thresholds"], dtype=np.float64)
    rows = [p["costs"] if p.get(key) is None else p[key] for p in report["points"]]
    costs = np.asarray(rows, dtype=np.float64).reshape(-1, d.shape[0])
    return float(max(0.0, np.max(costs - d[None]))) if costs.size else 0.0


def _evaluate(run_dir: Path, grid: int | None, episodes: int, horizon: float) -> dict[str, Any]:
    import contextlib

    from legged_cmorl.evaluate import RolloutConfig, evaluate, write_outputs
    from legged_cmorl.evaluate.evaluation import evaluate_tracking_grid, write_tracking
    from legged_cmorl.evaluate.tracking import tracking_summary

    key = evaluation_key(run_dir, grid, episodes, horizon)  # of the checkpoint as it is before evaluating it
    with contextlib.redirect_stdout(sys.stderr):
        subject = _subject(run_dir)
        config = RolloutConfig(episodes=episodes, horizon_s=horizon, seed=0, gamma=subject.gamma or 0.99)
        start = time.perf_counter()
        report = evaluate(subject, grid=grid, config=config)
        write_outputs(report, run_dir / "eval")
        tracking = evaluate_tracking_grid(subject, grid=grid)
        write_tracking(tracking, run_dir / "eval")
    m = report["metrics"]
    worst = worst_violation(report)
    row = {"hypervolume": m.get("hypervolume"), "sparsity": m.get("sparsity"),
           "expected_utility": m.get("expected_utility"), "own_utility": m.get("own_utility"),
           "worst_violation": worst,
           "walking_worst_violation": worst_violation(report, "walking_costs"),
           "feasible_fraction": m.get("feasible_fraction"),
           # the worst case over the grid holds every threshold (1.0) or not (0.0); its mean is the seeds' share
           "all_feasible": float(worst == 0.0),
           "fall_rate": m.get("fall_rate"), "front_size": m.get("front_size"), "grid": report["settings"]["grid"],
           # the tracking grid's fixed commands (6 s) can keep every robot up where these sampled ones (10 s) do not
           "max_fall_rate": max((p["fall_rate"] for p in report["points"]), default=None),
           **tracking_summary(tracking),
           "eval_wall_s": time.perf_counter() - start}
    save_evaluation(run_dir, key, row)
    return {**row, "report": report}


def _evaluate_subprocess(run_dir: Path, grid: int | None, episodes: int, horizon: float) -> dict[str, Any]:
    """`_evaluate`'s result (without the report) from a subprocess, so that runs evaluate beside each other
    (matplotlib's plotting is not thread-safe); RuntimeError with its last error line when it fails."""
    code = ("import json, sys; from pathlib import Path; from legged_cmorl.bench.learn import _evaluate; "
            "grid = None if sys.argv[2] == '-' else int(sys.argv[2]); "
            "result = _evaluate(Path(sys.argv[1]), grid, int(sys.argv[3]), float(sys.argv[4])); "
            "result.pop('report'); print(json.dumps(result))")
    args = [str(run_dir), "-" if grid is None else str(grid), str(episodes), repr(float(horizon))]
    proc = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(_last_error_line(proc))
    return json.loads(proc.stdout.strip().splitlines()[-1])


# ------------------------------------------------------------------------------------------------------ summary
def _stats(values: list[Any]) -> tuple[float | None, float | None, int]:
    nums = [float(v) for v in values if isinstance(v, (int, float)) and math.isfinite(float(v))]
    if not nums:
        return None, None, 0
    return float(np.mean(nums)), (float(np.std(nums, ddof=1)) if len(nums) > 1 else None), len(nums)


def summarise(runs: list[dict[str, Any]]) -> dict[str, Any]:
    ok = [r for r in runs if r["status"] == "ok"]
    out: dict[str, Any] = {"seeds_ok": len(ok), "seeds": len(runs), "mean": {}, "std": {}, "n": {}}
    for key in METRICS:
        mean, std, n = _stats([r.get(key) for r in ok])
        out["mean"][key], out["std"][key], out["n"][key] = mean, std, n
    failed = [r for r in runs if r["status"] != "ok"]
    out["status"] = "ok" if not failed else ("failed" if not ok else "partial")
    if failed:
        out["error"] = failed[0].get("error", failed[0]["status"])
    return out


def ratios(methods: dict[str, dict[str, Any]]) -> dict[str, dict[str, float | None]]:
    base = methods.get(BASELINE)
    if base is None or base["status"] == "failed":
        return {}
    out = {}
    for name, m in methods.items():
        row = {}
        for key in ("hypervolume", "expected_utility", "wall_time_s"):
            a, b = m["mean"].get(key), base["mean"].get(key)
            row[key] = (a / b) if (a is not None and b not in (None, 0.0)) else None
        out[name] = row
    return out


def _cell(mean: float | None, std: float | None, digits: int = 3) -> str:
    if mean is None:
        return "-"
    return f"{mean:.{digits}f}" + (f" ± {std:.{digits}f}" if std is not None else "")


def _method_cell(method: dict[str, Any], key: str, digits: int = 3) -> str:
    """`_cell` of one method's metric, marked "(k/n seeds)" when it is defined on fewer seeds than finished (the
    sparsity of a one-point front)."""
    cell = _cell(method["mean"][key], method["std"][key], digits)
    k, n = method["n"].get(key, 0), method["seeds_ok"]
    return cell + (f" ({k}/{n} seeds)" if 0 < k < n else "")


def _seed_count(method: dict[str, Any]) -> str:
    """'k/n': how many of the evaluated seeds keep every constraint at every grid point."""
    share, n = method["mean"].get("all_feasible"), method["n"].get("all_feasible", 0)
    return "-" if share is None else f"{round(share * n)}/{n}"


def markdown_table(doc: dict[str, Any]) -> str:
    lines = [f"# bench learn: {doc['task']}, {doc['env_steps_per_run']} env steps per run "
             f"({doc['iterations']} iterations of {doc['num_envs']} envs x {doc['steps_per_env']} steps), "
             f"seeds {doc['seeds']}", "",
             "| method | status | HV ↑ | SP ↓ | EU ↑ | worst violation ↓ | walking only ↓ | feasible | "
             "seeds feasible everywhere | speed end error m/s ↓ | speed end yaw error ↓ | walk ratio ↑ | "
             "energy end ratio ↑ | CoT energy / speed end ↓ | tracking falls ↓ | falls, sampled commands ↓ | "
             "train wall time (s) |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, m in doc["methods"].items():
        status = m["status"] + (f" ({m['seeds_ok']}/{m['seeds']})" if m["status"] != "failed" else "")
        if m["status"] != "ok":
            status += f": {m.get('error', '')}".replace("|", "/")
        lines.append(f"| {name} | {status} | {_method_cell(m, 'hypervolume')} | {_method_cell(m, 'sparsity', 4)} | "
                     f"{_method_cell(m, 'expected_utility')} | {_method_cell(m, 'worst_violation')} | "
                     f"{_method_cell(m, 'walking_worst_violation')} | {_method_cell(m, 'feasible_fraction', 2)} | "
                     f"{_seed_count(m)} | "
                     + "".join(f"{_method_cell(m, key, 2)} | " for key in (*TRACKING, "max_fall_rate"))
                     + f"{_method_cell(m, 'wall_time_s', 1)} |")
    e = doc["eval"]
    lines += ["", f"Evaluation: grid {e['grid']}, {e['episodes']} walking episodes per preference and a stand episode "
              f"at the task's share of stand commands, {e['horizon_s']} s horizon; mean ± sample std over the seeds "
              f"that finished, or over the k of them a metric is defined on, marked (k/n seeds) (sparsity needs "
              f"two front points). Worst violation: max over grid points and constraints of cost - threshold per step "
              f"(0: all feasible); walking only: the same on the walking commands alone. Tracking "
              f"(`legged-cmorl eval`'s tracking.json: the task's command grid, no randomisation): the speed end's "
              f"worst per-axis error; the least achieved / commanded speed on forward commands >= 0.5 m/s over "
              f"every preference (walk ratio) and at the energy end alone; the energy end's cost of transport over "
              f"the speed end's on those commands; the largest share of robots falling at any preference. Falls, "
              f"sampled commands: the same share on the evaluation's own sampled commands and horizon."]
    moved = {algo: items for algo, items in doc.get("settings", {}).items() if items}
    own = doc.get("task_defaults") or {}
    settings = "Settings: every method at its defaults"
    if own:
        # as `--set` spells them (true, not Python's True)
        spelt = (f"{k}={v if isinstance(v, str) else json.dumps(v)}" for k, v in own.items())
        settings += f" and the {doc['task']}'s own ({', '.join(spelt)})"
    if moved:
        settings += "; moved by --set: " + "; ".join(f"{algo}: {', '.join(items)}" for algo, items in moved.items())
    lines += ["", settings + "."]
    if doc.get("jobs", 1) > 1:
        lines += ["", f"{doc['jobs']} runs trained and evaluated at a time: the wall times include the others' load."]
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------------------ main
def run_benchmark(task: str, budget: int | None, seeds: int, algos: list[str], num_envs: int, steps_per_env: int,
                  out: Path, grid: int | None = None, episodes: int = 4, horizon: float = 10.0,
                  force: bool = False, reuse: bool = False, overrides: list[str] | None = None,
                  jobs: int = 1, log=None) -> dict[str, Any]:
    from legged_cmorl.envs import make
    from legged_cmorl.evaluate.curves import load_curve, plot_learning_curves
    from legged_cmorl.runner.task_defaults import task_defaults

    log = sys.stderr if log is None else log  # looked up per call, so a redirected stderr gets the progress lines

    probe = make(task, num_envs=1)  # unknown task: ValueError listing the known ones, before anything trains
    settings = method_settings(algos, list(overrides or []), task)  # a bad --set fails here too
    per_iteration = num_envs * steps_per_env
    if budget is None:  # what `legged-cmorl train --task TASK` trains, at these envs and steps
        budget = default_iterations(task) * per_iteration
    iterations = max(1, math.ceil(budget / per_iteration))
    if reuse and not any((out / "runs").glob("*-seed*")):
        # said up front: a --reuse pointed at the wrong folder would otherwise start training every run quietly
        print(f"bench learn: --reuse: {out / 'runs'} holds no runs to reuse; every run trains", file=log, flush=True)
    out.mkdir(parents=True, exist_ok=True)
    methods: dict[str, dict[str, Any]] = {}
    curves: dict[str, list[dict[str, np.ndarray]]] = {}
    total_start = time.perf_counter()
    trained: dict[tuple[str, int], dict[str, Any]] = {}  # the runs --reuse takes as they are
    unfinished: set[tuple[str, int]] = set()  # the runs --reuse continues (`train --resume`)
    runs: list[tuple[str, int, Path]] = []
    for algo in algos:
        for seed in range(seeds):
            run_dir = out / "runs" / f"{algo}-seed{seed}"
            runs.append((algo, seed, run_dir))
            found = (existing_run(algo, task, iterations, num_envs, steps_per_env, seed, run_dir,
                                  tuple(settings[algo])) if reuse else None)
            if found == "finished":
                print(f"bench learn: reusing the finished run in {run_dir}", file=log, flush=True)
                trained[algo, seed] = _reused_row(run_dir)
            elif found == "unfinished":
                unfinished.add((algo, seed))

    def train_and_evaluate(algo: str, seed: int, run_dir: Path) -> dict[str, Any]:
        train = trained.get((algo, seed))
        if train is None and (algo, seed) in unfinished:
            print(f"bench learn: continuing the unfinished run in {run_dir} to {iterations} iterations", file=log,
                  flush=True)
            train = _resume_subprocess(run_dir, iterations)
        elif train is None:
            print(f"bench learn: training {algo} seed {seed} ({iterations} iterations) in {run_dir}", file=log,
                  flush=True)
            train = _train_subprocess(algo, task, iterations, num_envs, steps_per_env, seed, run_dir, force,
                                      tuple(settings[algo]))
        row = {"seed": seed, "run_dir": str(run_dir), **train}
        if train["status"] != "ok":
            print(f"bench learn: {algo} seed {seed} failed: {row.get('error')}", file=log, flush=True)
            return row
        saved = saved_evaluation(run_dir, grid, episodes, horizon) if train.get("reused") else None
        if saved is not None:
            print(f"bench learn: reusing the evaluation in {run_dir / 'eval'}", file=log, flush=True)
            return {**row, **saved, "eval_reused": True}
        try:
            if jobs == 1:
                result = _evaluate(run_dir, grid, episodes, horizon)
                result.pop("report")
            else:
                result = _evaluate_subprocess(run_dir, grid, episodes, horizon)
            row.update(result)
        except Exception as exc:
            row.update(status="eval failed", error=f"{type(exc).__name__}: {exc}")
        return row

    rows = run_all(runs, jobs, train_and_evaluate)
    for algo in algos:
        method_runs = [rows[algo, seed] for seed in range(seeds)]
        for row in method_runs:
            if row["status"] == "ok":
                try:
                    curves.setdefault(algo, []).append(load_curve(Path(row["run_dir"])))
                except (OSError, ValueError) as exc:
                    row.update(status="eval failed", error=f"{type(exc).__name__}: {exc}")
        methods[algo] = {**summarise(method_runs), "runs": method_runs}
    doc: dict[str, Any] = {
        "benchmark": "learn", "task": task, "budget_env_steps": budget, "iterations": iterations,
        "num_envs": num_envs, "steps_per_env": steps_per_env, "env_steps_per_run": iterations * per_iteration,
        "seeds": list(range(seeds)), "algos": algos, "settings": settings, "jobs": jobs,
        "task_defaults": task_defaults(task),
        "eval": {"grid": next((r["grid"] for m in methods.values() for r in m["runs"] if "grid" in r), grid),
                 "episodes": episodes, "horizon_s": horizon},
        "methods": methods, "baseline": BASELINE, "ratios_vs_baseline": ratios(methods),
        "total_wall_s": time.perf_counter() - total_start,
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "python": platform.python_version()},
    }
    png = out / "learning_curves.png"
    plot_learning_curves(curves, probe.objective_names, probe.constraint_names, probe.constraint_thresholds, png,
                         title=f"{task}: mean ± std over seeds, {num_envs} envs x {steps_per_env} steps/iteration")
    doc["outputs"] = {"json": str(out / "learn.json"), "markdown": str(out / "learn.md"), "curves_png": str(png)}
    atomic_write_text(out / "learn.md", markdown_table(doc))
    atomic_write_text(out / "learn.json", json.dumps(doc, indent=2) + "\n")
    return doc


def main(args: argparse.Namespace) -> int:
    out = args.out if args.out is not None else Path("runs") / f"bench-learn-{time.strftime('%Y%m%d-%H%M%S')}"
    try:
        algos = args.algos or list(all_algos())
        doc = run_benchmark(args.task, args.budget, args.seeds, algos, args.num_envs, args.steps_per_env, out,
                            grid=args.grid, episodes=args.episodes, horizon=args.horizon, force=args.force,
                            reuse=args.reuse, overrides=args.overrides, jobs=args.jobs)
    except ValueError as exc:
        print(f"legged-cmorl bench learn: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(doc, indent=2))
    else:
        print(markdown_table(doc))
        print("wrote " + ", ".join(doc["outputs"].values()))
    return 0
