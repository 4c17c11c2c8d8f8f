"""`legged-cmorl eval [RUN_DIR] [--grid K] [--episodes E] [--stand-share S] [--json]`: score a run on a preference grid.

Writes RUN_DIR/eval/{front.json, front.png, constraints.png} and the tracking evaluation {tracking.json,
tracking.png} (achieved against commanded velocity on the task's command grid, falls, power, cost of transport;
with --randomize also tracking_randomized.*), and prints a table (or, with --json, the front document).
A run on an MO-Gymnasium task ("mo-gymnasium:ENV_ID") is scored on whole episodes as morl-baselines scores it
(discounted returns, hypervolume above the env's reference point or --ref-point); the tracking evaluation, which
needs velocity commands, is skipped with a note. Without RUN_DIR it scores the policy shipped for --task; a policy
inside the installed package (the shipped ones) is never written into: its default output is
runs/shipped-<task>/eval in the current folder, and an --out inside the package is refused.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
from pathlib import Path

from legged_cmorl.argtypes import int_in_range, positive_float, seed
from legged_cmorl.checkpoint import CheckpointError


def _command(text: str) -> list[float]:
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"expected vx,vy,yaw_rate (three numbers), got {text!r}")
    return values


def _point(text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def _range(text: str) -> tuple[float, float]:
    values = _point(text)
    if len(values) != 2 or not all(math.isfinite(v) for v in values) or values[0] > values[1]:
        raise argparse.ArgumentTypeError(f"expected LOW,HIGH (two finite numbers, LOW <= HIGH), got {text!r}")
    return values[0], values[1]


# Flags that set the legged tasks' commands, randomisation or tracking evaluation: refused for MO-Gymnasium runs.
LEGGED_ONLY = {"command": "--command", "stand_share": "--stand-share", "domain_randomization": "--domain-randomization",
               "randomize": "--randomize", "robots": "--robots", "push_interval": "--push-interval",
               "friction": "--friction", "link_mass_scale": "--link-mass-scale", "base_mass_add": "--base-mass-add"}
# The randomised tracking evaluation's settings: each needs --randomize. Flag attribute -> TrackingConfig field.
RANDOMIZED_TRACKING = {"push_interval": "push_interval_s", "friction": "friction_range",
                       "link_mass_scale": "link_mass_scale", "base_mass_add": "base_mass_add_kg"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", metavar="RUN_DIR", nargs="?", default=None,
                        help="a run folder (its checkpoints/latest.pt) or a .pt file (default: the shipped policy)")
    parser.add_argument("--task", default=None,
                        help="without RUN_DIR: whose shipped policy to evaluate (default quadruped)")
    parser.add_argument("--grid", type=int_in_range(2), default=None,
                        help="preference points per simplex edge (2 objectives: K points; 3: K(K+1)/2); "
                             "default 11 for 2 objectives, 6 for 3")
    parser.add_argument("--episodes", type=int_in_range(1), default=4,
                        help="walking episodes per preference, one fixed command each (default 4); a stand episode "
                             "is added at --stand-share")
    parser.add_argument("--horizon", type=float, default=None,
                        help="seconds per episode (default 10; MO-Gymnasium tasks: the env's whole episode)")
    parser.add_argument("--ref-point", type=_point, default=None, metavar="R1,R2,...",
                        help="MO-Gymnasium tasks: the hypervolume reference point on discounted returns (default "
                             "morl-baselines' for the env, -100 per objective for the MuJoCo envs)")
    parser.add_argument("--seed", type=seed, default=0, help="seed of the env batch and the command set")
    parser.add_argument("--gamma", type=float, default=None,
                        help="discount of the reported discounted returns (default: the run's, else 0.99)")
    parser.add_argument("--command", type=_command, action="append", default=None, metavar="VX,VY,YAW",
                        help="evaluate this command (repeat once per episode) instead of sampled ones")
    parser.add_argument("--stand-share", type=float, default=None, metavar="S",
                        help="weight of the stand-command episode added to the sampled commands (default: the "
                             "task's share of stand commands, 0.1; 0: walking commands only)")
    parser.add_argument("--max-envs", type=int_in_range(1), default=1024,
                        help="envs per batch; bigger grids run in chunks (default 1024)")
    parser.add_argument("--domain-randomization", action="store_true",
                        help="evaluate with the task's domain randomisation on (off by default)")
    parser.add_argument("--randomize", action="store_true",
                        help="also run the tracking evaluation with domain randomisation and pushes "
                             "(tracking_randomized.json / .png)")
    parser.add_argument("--robots", type=int_in_range(1), default=None,
                        help="robots per (preference, command) of the tracking evaluation (default 1, exact without "
                             "randomisation; 8 with --randomize)")
    parser.add_argument("--push-interval", type=positive_float, default=None, metavar="S",
                        help="with --randomize: seconds between the pushes of the randomised tracking evaluation "
                             "(default: its own, written to tracking_randomized.json; longer than its episode: "
                             "no pushes)")
    parser.add_argument("--friction", type=_range, default=None, metavar="LOW,HIGH",
                        help="with --randomize: the foot friction coefficient's draw range (default: the task's)")
    parser.add_argument("--link-mass-scale", type=_range, default=None, metavar="LOW,HIGH",
                        help="with --randomize: the draw range of every link's mass and inertia scale (default: "
                             "the task's)")
    parser.add_argument("--base-mass-add", type=_range, default=None, metavar="LOW,HIGH",
                        help="with --randomize: the draw range of the kg added to the base (default: the task's)")
    parser.add_argument("--out", type=Path, default=None,
                        help="output folder (default RUN_DIR/eval; for a shipped policy runs/shipped-<task>/eval)")
    parser.add_argument("--json", action="store_true", help="print the front.json document instead of a table")


def output_folder(run_dir: Path | None, task: str, out: Path | None) -> Path:
    """Where the evaluation goes: `out`, else RUN_DIR/eval; never into the installed package (the shipped policies
    are tracked files there): a policy inside it defaults to runs/shipped-<task>/eval, an `out` inside it is refused."""
    package = Path(__file__).resolve().parents[1]
    if out is not None:
        if Path(out).resolve().is_relative_to(package):
            raise ValueError(f"--out {out}: inside the installed package ({package}); choose a folder of your own")
        return Path(out)
    if run_dir is None:
        raise ValueError("--out: expected an output folder (the checkpoint has no run folder)")
    if Path(run_dir).resolve().is_relative_to(package):
        return Path("runs") / f"shipped-{task}" / "eval"
    return Path(run_dir) / "eval"


def main(args: argparse.Namespace) -> int:
    import numpy as np

    from legged_cmorl.envs.mo_gymnasium import is_mo_gymnasium_task
    from legged_cmorl.evaluate.evaluation import evaluate, evaluate_tracking_grid, write_outputs, write_tracking
    from legged_cmorl.evaluate.report import format_table
    from legged_cmorl.evaluate.rollout import RolloutConfig, domain_randomization_overrides
    from legged_cmorl.evaluate.subjects import is_rsl_rl_run, subject_from_rsl_rl_run, subject_from_run
    from legged_cmorl.evaluate.tracking import TrackingConfig, format_tracking_summary

    try:
        source = args.run_dir
        if source is None:
            from legged_cmorl.policy import shipped_policy_dir

            source = shipped_policy_dir(args.task or "quadruped")
        elif args.task is not None:
            raise ValueError("--task picks a shipped policy; with a RUN_DIR its task is the run's")
        # Every method is scored by the same code: rsl_rl baseline runs get their own loader, nothing else differs.
        if is_rsl_rl_run(source):
            subject = subject_from_rsl_rl_run(source)
        else:
            subject = subject_from_run(source)
        out_dir = output_folder(subject.run_dir, subject.task, args.out)
        mo = is_mo_gymnasium_task(subject.task)
        if mo:
            given = [flag for key, flag in LEGGED_ONLY.items() if getattr(args, key) not in (None, False)]
            if given:
                raise ValueError(f"{', '.join(given)}: for the legged tasks only ({subject.task} has no commands)")
        elif args.ref_point is not None:
            raise ValueError("--ref-point: for MO-Gymnasium tasks only (legged tasks use fixed per-step bounds)")
        randomized_keys = [key for key in RANDOMIZED_TRACKING if getattr(args, key) is not None]
        randomized = {RANDOMIZED_TRACKING[key]: getattr(args, key) for key in randomized_keys}
        if randomized_keys and not args.randomize:
            flags = ", ".join(LEGGED_ONLY[key] for key in randomized_keys)
            raise ValueError(f"{flags}: set the randomised tracking evaluation; add --randomize")
        if randomized_keys:  # a value the task refuses stops here, before anything is evaluated or written
            subject.make_env(num_envs=1, seed=args.seed, randomize=True, **randomized)
        commands = None
        episodes = args.episodes
        if args.command:
            commands = np.asarray(args.command, dtype=np.float32)
            episodes = len(commands)
        gamma = args.gamma if args.gamma is not None else (subject.gamma or RolloutConfig.gamma)
        if mo:  # morl-baselines' discount, whole episodes, nothing to switch off
            gamma = args.gamma if args.gamma is not None else 0.99
            horizon, overrides = args.horizon, {}
        else:
            horizon = 10.0 if args.horizon is None else args.horizon
            overrides = domain_randomization_overrides(args.domain_randomization)
        config = RolloutConfig(
            episodes=episodes, horizon_s=horizon, seed=args.seed, gamma=gamma, max_envs=args.max_envs,
            env_overrides=overrides, commands=commands, stand_share=args.stand_share,
        )
        report = evaluate(subject, grid=args.grid, config=config, reference_point=args.ref_point)
        paths = write_outputs(report, out_dir)
        tracking = [] if mo else [("tracking", TrackingConfig(robots=args.robots or 1, seed=args.seed))]
        if args.randomize:
            tracking.append(("tracking_randomized",
                             TrackingConfig(robots=args.robots or 8, seed=args.seed, randomize=True, **randomized)))
        summaries = []
        for stem, tracking_config in tracking:
            doc = evaluate_tracking_grid(subject, grid=args.grid, config=tracking_config)
            paths.update(write_tracking(doc, out_dir, stem))
            summaries.append((stem, doc))
    except (CheckpointError, ValueError) as exc:
        print(f"legged-cmorl eval: error: {exc}", file=sys.stderr)
        return 2
    if mo:
        print(f"note: tracking evaluation skipped ({subject.task} has no velocity commands); points are discounted "
              f"returns (gamma {gamma:g}) of whole episodes, hypervolume above {report['reference_point']}",
              file=sys.stderr)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(format_table(report))
        for stem, doc in summaries:
            print(f"{stem} (achieved velocity on the task's command grid, per preference):")
            print(format_tracking_summary(doc))
        print("wrote " + ", ".join(str(p) for p in paths.values()))
        if subject.run_dir is not None and out_dir == subject.run_dir / "eval" and not mo:
            print(f"next: legged-cmorl explore {shlex.quote(str(subject.run_dir))}  # the front beside the live robot")
    return 0
