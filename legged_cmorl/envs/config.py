"""Task settings: the `TaskConfig` dataclass (every field an override key) and override validation.

Each task declares its defaults as a `TaskConfig` (`envs.tasks`); `make(task, num_envs, **overrides)` copies them
with the overrides applied. Values are checked against the field's type so that a typo or a wrong type fails at
`make` with the bad key named, never halfway through training. `TaskConfig.to_dict()` is JSON-serialisable and
round-trips through `make(task, **config_dict)`, which is how a run folder reproduces its env.
"""

from __future__ import annotations

import dataclasses
import math
import os
import typing
from dataclasses import dataclass, fields
from typing import Any

from legged_cmorl.envs.terms import OBJECTIVES, faded_share
from legged_cmorl.settings import coerce


@dataclass(frozen=True)
class TaskConfig:
    robot: str  # robot folder name under robots/ (or a path), see legged_cmorl.robots.load_robot
    episode_length_s: float = 20.0
    objectives: tuple[str, ...] = ("velocity_tracking", "energy_efficiency")  # names in terms.OBJECTIVES

    # Objective scales.
    tracking_sigma2: float = 0.25  # (m/s)^2 and (rad/s)^2, width of the exp() tracking kernels
    # None: velocity_tracking's width is tracking_sigma2 at every command. f in (0, 1]: below 1 m/s (1 rad/s) it
    # shrinks with the command, tracking_sigma2 * max(|cmd|, f)^2, so standing scores as little at a slow command as
    # at 1 m/s (terms.kernel_widths). energy_efficiency keeps tracking_sigma2.
    tracking_width_floor: float | None = None
    # W; energy_efficiency = exp(-sum|tau qdot| / power_scale_w - tracking error / tracking_sigma2)
    power_scale_w: float = 100.0
    # None: energy_efficiency charges power, P / power_scale_w. f > 0 (m/s): it charges power per unit of achieved
    # planar speed, P / (power_scale_w * max(|v_xy|, f)) with power_scale_w in W per m/s, a cost of transport: walking
    # slower than commanded then pays only where it saves more power than distance (terms.energy_efficiency).
    cot_speed_floor: float | None = None
    smoothness_scale: float = 0.1  # smoothness = exp(-mean (a - a_prev)^2 / smoothness_scale)

    # Commands (None: the task's own ranges, `envs.tasks.CommandRanges`).
    resample_commands: bool = True  # False freezes commands (evaluation, explorer): set them with set_commands
    lin_vel_x: tuple[float, float] | None = None
    lin_vel_y: tuple[float, float] | None = None
    yaw_rate: tuple[float, float] | None = None
    stand_fraction: float | None = None
    resample_s: float | None = None
    axis_zero_fraction: float | None = None  # each axis of a command draw set to 0 with this probability
    stand_threshold: float = 0.1  # |v_xy cmd| and |yaw cmd| below this: told to stand (all-stance reference)

    # Terminations beyond the robot spec's fall_height and termination-body contacts.
    fall_tilt_deg: float = 60.0  # terminate when the base tilts more than this

    # Actions.
    action_clip: float = 10.0  # actions are clipped to [-clip, clip] before scaling
    # Share of the robot's gait.swing_pose added to the joint targets along each foot's swing phase (terms.swing_lift):
    # the clock's steps as a feed-forward motion the policy corrects. 0: off (targets are default + scale * action).
    swing_reference: float = 0.0
    # (start, end) in control steps of the batch (env.step calls since the env was made): the swing share is
    # swing_reference until start, then falls linearly to 0 at end and stays 0, so the policy takes the steps over
    # from the feed-forward motion during training. None: the share stays swing_reference.
    swing_fade: tuple[int, int] | None = None
    # s > 0: one action beyond the joints' sets the gait clock's rate, (1 + s * clip(a, -1, 1)) / gait.period_s, so
    # the policy chooses its cadence within +-s of the robot's; the clock becomes part of the state. 0: off (the
    # clock runs at the robot's period from the episode's start).
    cadence_span: float = 0.0

    # Domain randomisation; `randomize=False` turns every item below off (exact, noise-free episodes).
    randomize: bool = True
    friction_range: tuple[float, float] = (0.4, 1.25)  # foot friction coefficient, per env, drawn at reset
    link_mass_scale: tuple[float, float] = (0.9, 1.1)  # every robot link's mass and inertia, per env and link
    base_mass_add_kg: tuple[float, float] = (-1.0, 1.0)  # added to the base body's mass
    init_joint_noise: float = 0.1  # rad, uniform around the default pose at reset
    init_vel_noise: float = 0.1  # m/s and rad/s, uniform on the base twist at reset
    init_random_yaw: bool = True  # uniform heading at reset
    push_interval_s: float = 8.0  # a velocity kick to the base every this many seconds (0: never)
    push_vel: float = 0.5  # m/s, uniform in [-push_vel, push_vel] on base x and y velocity

    # Execution (no effect on results: the batch is bit-identical at any thread count).
    num_threads: int = 0  # 0: min(2, os.cpu_count())

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable: tuples become lists; `make(task, **d)` accepts the result back."""
        return {f.name: _jsonable(getattr(self, f.name)) for f in fields(self)}

    def resolved_threads(self, num_envs: int) -> int:
        n = self.num_threads or min(2, os.cpu_count() or 1)
        return max(1, min(n, num_envs))


_FIELD_TYPES = typing.get_type_hints(TaskConfig)


def settled_overrides(overrides: dict[str, Any], batch_steps: int) -> dict[str, Any]:
    """`overrides` (a task config's `to_dict()` or a run's recorded env overrides) as the env stands after
    `batch_steps` control steps: with a `swing_fade`, the swing share reached by then, held constant. A fresh env
    made with the result acts as the trained one does at that point (evaluation, explorer, export)."""
    fade = overrides.get("swing_fade")
    if fade is None:
        return dict(overrides)
    share = faded_share(float(overrides.get("swing_reference") or 0.0), (int(fade[0]), int(fade[1])), batch_steps)
    return {**overrides, "swing_reference": share, "swing_fade": None}


def sets_own_clock(overrides: Any) -> bool:
    """Whether a task config (`to_dict()`, or a run's recorded `env_overrides`) lets the policy set its gait clock's
    rate (`cadence_span` > 0), which the export does not carry."""
    return isinstance(overrides, dict) and bool(overrides.get("cadence_span"))


def field_defaults() -> dict[str, Any]:
    """Each field's default as `to_dict()` writes it (the robot has none)."""
    return {f.name: _jsonable(f.default) for f in fields(TaskConfig) if f.default is not dataclasses.MISSING}


def _jsonable(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_jsonable(v) for v in value]
    return value


# Range rules on top of the field types (the types are checked by `legged_cmorl.settings.coerce`).
_SIGNED = {"base_mass_add_kg", "lin_vel_x", "lin_vel_y", "yaw_rate"}  # may be negative
_POSITIVE = {"episode_length_s", "tracking_sigma2", "power_scale_w", "smoothness_scale", "action_clip", "resample_s"}
_POSITIVE_PAIRS = {"friction_range", "link_mass_scale"}
SHARES = ("stand_fraction", "axis_zero_fraction")  # command-mix fields that are probabilities


def check_share(key: str, value: float) -> None:
    """ValueError unless `value` is a share in [0, 1]; `key` names the field in the message."""
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"{key}: expected a share in [0, 1], got {value}")


def _check_number(key: str, value: float) -> None:
    if not math.isfinite(value):
        raise ValueError(f"{key}: expected a finite number, got {value!r}")
    if key in _POSITIVE and value <= 0:
        raise ValueError(f"{key}: expected a positive number, got {value!r}")
    if key not in _POSITIVE and key not in _SIGNED and value < 0:
        raise ValueError(f"{key}: expected a non-negative number, got {value!r}")


def _coerce(key: str, value: Any) -> Any:
    """`value` for the field `key`: its declared type (no strings for numbers or flags), then its range."""
    if key == "objectives" and isinstance(value, str):
        raise ValueError(f"objectives: expected a non-empty list of names from {sorted(OBJECTIVES)}, got {value!r}")
    value = coerce(value, _FIELD_TYPES[key], key, text=False)
    if key == "robot" and not value:
        raise ValueError("robot: expected a robot name or folder path, got ''")
    if key == "objectives":
        if not value:
            raise ValueError(f"objectives: expected a non-empty list of names from {sorted(OBJECTIVES)}, got []")
        for name in value:
            if name not in OBJECTIVES:
                raise ValueError(f"objectives: unknown objective {name!r}; known: {sorted(OBJECTIVES)}")
        if len(set(value)) != len(value):
            raise ValueError(f"objectives: expected distinct names, got {list(value)}")
    if key == "tracking_width_floor" and value is not None and not 0.0 < value <= 1.0:
        raise ValueError(f"tracking_width_floor: expected a command size in (0, 1] (None: off), got {value!r}")
    if key == "cot_speed_floor" and value is not None and not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"cot_speed_floor: expected a speed > 0 in m/s (None: off), got {value!r}")
    if key == "cadence_span" and not 0.0 <= value < 1.0:
        raise ValueError(f"cadence_span: expected a share in [0, 1) (0: off), got {value!r}")
    if key == "swing_fade" and value is not None and not 0 <= value[0] < value[1]:
        raise ValueError(f"swing_fade: expected [start, end] control steps with 0 <= start < end, got {list(value)}")
    if key == "num_threads" and value < 0:
        raise ValueError(f"num_threads: expected an integer >= 0 (0: automatic), got {value!r}")
    if isinstance(value, float):
        _check_number(key, value)
        if key in SHARES:
            check_share(key, value)
    if isinstance(value, tuple) and key != "objectives":
        for v in value:
            _check_number(key, v)
        low, high = value
        if low > high:
            raise ValueError(f"{key}: expected low <= high, got {[low, high]}")
        if key in _POSITIVE_PAIRS and low <= 0:
            raise ValueError(f"{key}: expected positive values, got {[low, high]}")
    return value


def apply_overrides(base: TaskConfig, overrides: dict[str, Any], task: str) -> TaskConfig:
    """`base` with `overrides` applied; ValueError naming an unknown key (and the valid ones) or a bad value."""
    valid = [f.name for f in fields(TaskConfig)]
    changes = {}
    for key, value in overrides.items():
        if key not in valid:
            raise ValueError(f"unknown override {key!r} for task {task!r}; valid keys: {', '.join(valid)}")
        changes[key] = _coerce(key, value)
    return dataclasses.replace(base, **changes)


def check_config(config: TaskConfig, where: str) -> None:
    """ValueError naming the first field of `config` that no override could have set (type or range)."""
    for f in fields(config):
        try:
            _coerce(f.name, getattr(config, f.name))
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None
