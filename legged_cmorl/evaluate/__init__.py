"""Evaluation of preference-conditioned policies: preference grid -> rollouts -> CP front, HV, SP, plots.

    from legged_cmorl.evaluate import evaluate, subject_from_run, write_outputs
    report = evaluate(subject_from_run("runs/quadruped-..."), grid=11)
    write_outputs(report, "runs/quadruped-.../eval")

Modules: `grid` (simplex lattices), `metrics` (front, hypervolume, sparsity, utility), `bounds` (the fixed per-task
normalisation table), `subjects` (what is evaluated: a policy(obs, w) callable + its env), `rollout` (batched
deterministic rollouts), `report` (front.json), `plots`, `cli` (`legged-cmorl eval`).
"""

from legged_cmorl.evaluate.evaluation import evaluate, write_outputs
from legged_cmorl.evaluate.rollout import RolloutConfig
from legged_cmorl.evaluate.subjects import (
    EvalSubject,
    PreferenceAppendedPolicy,
    subject_from_rsl_rl,
    subject_from_run,
)

__all__ = ["evaluate", "write_outputs", "RolloutConfig", "EvalSubject", "PreferenceAppendedPolicy", "subject_from_run",
           "subject_from_rsl_rl"]
