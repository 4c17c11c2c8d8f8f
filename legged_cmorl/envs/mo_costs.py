"""Per-step cost terms of MO-Gymnasium tasks: the env's own `info["cost"]` and a built-in velocity limit.

`info`: the cost the env reports itself, `info["cost"]` after each step (the Safety-Gymnasium convention), a number
or a vector (one cost per entry).

`velocity`: 1 when the step's speed exceeds the env's limit, else 0, as Safety-Gymnasium defines the cost of its
velocity tasks (`Safety*Velocity-v1`, `safety_gymnasium/tasks/safe_velocity/`): the forward velocity
`info["x_velocity"]` for HalfCheetah, Hopper, Walker2d and Swimmer, the planar speed |(vx, vy)| for Ant and
Humanoid, against the v1 limits below (m/s). The default per-step threshold 0.025 is the usual Safety-Gymnasium cost
limit of 25 per 1000-step episode.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

# MO-Gymnasium family (the id without its version) -> (Safety-Gymnasium v1 velocity limit, planar speed?)
VELOCITY_LIMITS: dict[str, tuple[float, bool]] = {
    "mo-halfcheetah": (3.2096, False),
    "mo-hopper": (0.7402, False),
    "mo-hopper-2obj": (0.7402, False),
    "mo-hopper-2d": (0.7402, False),
    "mo-walker2d": (2.3415, False),
    "mo-swimmer": (0.2282, False),
    "mo-ant": (2.6222, True),
    "mo-ant-2obj": (2.6222, True),
    "mo-ant-2d": (2.6222, True),
    "mo-humanoid": (1.4149, True),
}
DEFAULT_THRESHOLD = 0.025  # per step: 25 per 1000-step episode
COST_NAMES = ("info", "velocity")


def env_family(env_id: str) -> str:
    """'mo-hopper-2obj-v5' -> 'mo-hopper-2obj': the id without its '-vN' version suffix."""
    head, _, version = env_id.rpartition("-v")
    return head if head and version.isdigit() else env_id


@dataclass(frozen=True)
class VelocityCost:
    """1.0 when the speed in the step's info exceeds `limit` (planar |(vx, vy)| or forward vx), else 0.0."""

    limit: float
    planar: bool

    def __call__(self, info: Mapping[str, Any]) -> list[float]:
        vx = float(info["x_velocity"])
        speed = math.hypot(vx, float(info["y_velocity"])) if self.planar else vx
        return [float(speed > self.limit)]


@dataclass(frozen=True)
class InfoCost:
    """The env's own `info["cost"]`, `size` numbers (a scalar cost is one)."""

    size: int

    def __call__(self, info: Mapping[str, Any]) -> list[float]:
        values = [float(x) for x in _as_list(info.get("cost", 0.0))]
        if len(values) != self.size:
            raise ValueError(f"info['cost']: expected {self.size} number(s) as on the first step, got {values}")
        return values


def _as_list(value: Any) -> list[Any]:
    return list(value.reshape(-1)) if hasattr(value, "reshape") else (list(value) if isinstance(value, (list, tuple))
                                                                       else [value])


@dataclass(frozen=True)
class CostTerm:
    """One named cost source: `fn(info) -> list of per-step costs`, their names, bounds and default thresholds."""

    name: str
    fn: Any
    names: tuple[str, ...]
    bounds: tuple[tuple[float, float], ...]


def build_cost_terms(env_id: str, names: list[str], probe_info: Mapping[str, Any]) -> list[CostTerm]:
    """The cost terms `names` (from COST_NAMES) for `env_id`, checked against one step's info of that env."""
    terms = []
    for name in names:
        if name == "info":
            if "cost" not in probe_info:
                raise ValueError(f"cost: 'info' reads info['cost'], which {env_id} does not report")
            size = len(_as_list(probe_info["cost"]))
            labels = ("cost",) if size == 1 else tuple(f"cost_{k}" for k in range(size))
            terms.append(CostTerm("info", InfoCost(size), labels, ((0.0, math.inf),) * size))
        elif name == "velocity":
            family = env_family(env_id)
            if family not in VELOCITY_LIMITS:
                raise ValueError(f"cost: 'velocity' has Safety-Gymnasium limits for {sorted(VELOCITY_LIMITS)} only, "
                                 f"not {env_id}")
            limit, planar = VELOCITY_LIMITS[family]
            terms.append(CostTerm("velocity", VelocityCost(limit, planar), ("velocity",), ((0.0, 1.0),)))
        else:
            raise ValueError(f"cost: unknown cost {name!r}; known: {list(COST_NAMES)}")
    return terms
