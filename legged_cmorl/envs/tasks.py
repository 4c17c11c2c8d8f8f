"""The task declarations: one `TaskSpec` per task states everything that makes it that task.

A task is a robot walking after velocity commands, with objectives to maximise and constraint costs to keep under
per-step thresholds. Its declaration names the robot folder, the objectives and constraints (terms registered in
`terms.OBJECTIVES` / `terms.CONSTRAINTS`, listed in the env's array order) with the thresholds, the command
distribution, the defaults of every override key (`TaskConfig`), and the training recipe the runner starts from.
The env, the gymnasium registration, `legged-cmorl tasks` and `runner.task_defaults` read this table and nothing
else; the robot folder holds only the body (MJCF, joints, feet, gains, gait clock, and the height and tilt limits
the constraint terms compare with).

Adding a task is one entry here. Adding a constraint is one term in `terms.CONSTRAINTS` and its name and threshold
in the declarations of the tasks that use it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields
from typing import Any

from legged_cmorl.envs import terms
from legged_cmorl.envs.config import SHARES, TaskConfig, apply_overrides, check_config, check_share


@dataclass(frozen=True)
class CommandRanges:
    """Velocity commands (base frame) drawn uniformly at reset and again every `resample_s` seconds."""

    lin_vel_x: tuple[float, float]  # m/s, forward
    lin_vel_y: tuple[float, float]  # m/s, lateral; (0, 0): no lateral commands
    yaw_rate: tuple[float, float]  # rad/s
    stand_fraction: float  # share of draws that are stand commands (0, 0, 0)
    resample_s: float
    # Each axis of a draw is set to 0 with this probability, independently of the others, so that commands on one
    # axis alone (backward, sideways, turning in place) are drawn often; uniform draws almost never leave an axis
    # at 0.
    axis_zero_fraction: float = 0.0

    def __post_init__(self) -> None:
        for name in ("lin_vel_x", "lin_vel_y", "yaw_rate"):
            low, high = getattr(self, name)
            if not (math.isfinite(low) and math.isfinite(high) and low <= high):
                raise ValueError(f"commands.{name}: expected finite [low, high] with low <= high, got {[low, high]}")
        for name in SHARES:
            check_share(f"commands.{name}", getattr(self, name))
        if not self.resample_s > 0.0:
            raise ValueError(f"commands.resample_s: expected a positive time in seconds, got {self.resample_s}")

    def overridden_by(self, config: TaskConfig) -> CommandRanges:
        """These ranges with every command field the config sets (not None) in their place."""
        changes = {f.name: getattr(config, f.name) for f in fields(self) if getattr(config, f.name) is not None}
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class TaskSpec:
    """One task: robot, objectives and settings (`config`), constraints with thresholds, commands, training recipe."""

    name: str
    # Defaults of every override key of `make(task, **overrides)`: the robot folder, the objectives (names in
    # terms.OBJECTIVES, in the env's order), objective scales, randomisation, ...
    config: TaskConfig
    # Constraint name (terms.CONSTRAINTS) -> per-step threshold d on its mean cost, in the env's cost order.
    constraints: dict[str, float]
    # Used wherever the config's lin_vel_x, lin_vel_y, yaw_rate, stand_fraction, resample_s or axis_zero_fraction
    # is None.
    commands: CommandRanges
    # The recipe: `--set`-style key -> value, keys resolved the way `--set` resolves them, applied under train's
    # flags and `--set` items (`runner.task_defaults`). Empty: the config dataclasses' defaults suit the task.
    training: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        where = f"task {self.name!r}"
        check_config(self.config, where)
        if not self.constraints:
            raise ValueError(f"{where}: constraints: expected at least one constraint name -> threshold")
        for name, threshold in self.constraints.items():
            if name not in terms.CONSTRAINTS:
                raise ValueError(f"{where}: constraints: unknown constraint {name!r}; known: "
                                 f"{sorted(terms.CONSTRAINTS)}")
            low, high = terms.CONSTRAINTS[name].bounds
            if isinstance(threshold, bool) or not isinstance(threshold, (int, float)) or not low <= threshold <= high:
                raise ValueError(f"{where}: constraints.{name}: expected a per-step threshold in [{low:g}, {high:g}] "
                                 f"(the cost's range), got {threshold!r}")
        object.__setattr__(self, "constraints", dict(self.constraints))
        object.__setattr__(self, "training", dict(self.training))

    @property
    def robot(self) -> str:
        return self.config.robot

    @property
    def objective_names(self) -> tuple[str, ...]:
        return tuple(self.config.objectives)

    @property
    def constraint_names(self) -> tuple[str, ...]:
        return tuple(self.constraints)


def _table(*specs: TaskSpec) -> dict[str, TaskSpec]:
    table = {spec.name: spec for spec in specs}
    if len(table) != len(specs):
        raise ValueError(f"tasks: expected distinct names, got {[spec.name for spec in specs]}")
    return table


TASKS: dict[str, TaskSpec] = _table(
    TaskSpec(
        name="quadruped",
        config=TaskConfig(robot="quadruped", objectives=("velocity_tracking", "energy_efficiency"),
                          power_scale_w=100.0),
        constraints={"foot_contact": 0.4, "balance": 0.025, "height": 0.025},
        # The paper commands forward -1..2 m/s; these narrower ranges train in minutes on a CPU.
        commands=CommandRanges(lin_vel_x=(-0.5, 1.5), lin_vel_y=(-0.3, 0.3), yaw_rate=(-0.5, 0.5),
                               stand_fraction=0.1, resample_s=5.0),
        # Forward walking is learned in the first 350 iterations; backward, sideways and slow commands take the
        # next 350. Fitting each state's mirror image too (the robot is its own) evens out the gait's left and
        # right and tracks sideways and backward more closely on every seed. The slider's ends drop the QP row of
        # their weight-0 objective: the velocity end then tracks without having to save energy at every step
        # (within 0.1 m/s on every seed; docs/results.md, "Tracking").
        training={"iterations": 700, "mirror_augmentation": True, "hold_unweighted_objectives": False},
    ),
    TaskSpec(
        name="biped",
        config=TaskConfig(robot="biped", objectives=("velocity_tracking", "energy_efficiency"),
                          power_scale_w=200.0),
        constraints={"foot_contact": 0.4, "balance": 0.025, "height": 0.025},
        commands=CommandRanges(lin_vel_x=(-0.5, 1.0), lin_vel_y=(0.0, 0.0), yaw_rate=(-0.5, 0.5),
                               stand_fraction=0.1, resample_s=5.0),
        # Falls are absorbing, so the biped's balance and height estimates start far above their budgets and its
        # first ~100 iterations are recovery steps: the preference-conditioned phase has to begin after it walks
        # (a 300-iteration warm-up of 500). Training against half of every threshold (cost_margin 0.5) holds the
        # feet to the gait clock closely (foot contact 0.2 rather than 0.32): with the looser 0.8 d the biped
        # met the clock by marching in place and did not walk (docs/results.md, "The biped: what holds it back").
        # The mirror-image fit stays off: with it one of three seeds stopped walking. The weight-0 rows stay in
        # the QP: left out, one seed of three walked faster, none backward, and more robots fell when pushed
        # (docs/results.md).
        training={"iterations": 500, "warmup_iterations": 300, "cost_margin": 0.5},
    ),
)


def list_tasks() -> list[str]:
    return list(TASKS)


def task_spec(task: str) -> TaskSpec:
    """The declaration of `task`; ValueError listing the known tasks."""
    if task not in TASKS:
        raise ValueError(f"task: unknown task {task!r}; known tasks: {', '.join(TASKS)}")
    return TASKS[task]


def resolve_config(task: str, overrides: dict[str, Any]) -> TaskConfig:
    """The task's config with `overrides` applied; ValueError naming an unknown task or key, or a bad value."""
    return apply_overrides(task_spec(task).config, overrides, task)
