"""The algorithms `legged-cmorl train --algo NAME` can run, each declared once by the module that implements it.

A module of `legged_cmorl.algo` that defines `ALGORITHMS = (Algorithm(...), ...)` registers them; nothing else lists
algorithm names. The runner, the benchmarks and the evaluation read this registry. Two trainers exist:

* ``"universal"``: the project's trainer (`legged_cmorl.runner.trainer.Trainer`) with the CoMOGA-family update
  (`legged_cmorl.algo.comoga_update.ComogaUpdater`, settings in the `comoga` config section); the algorithm is its
  per-preference step rule, `step_rule(settings, multipliers) -> aggregate_fn` with the signature of
  `legged_cmorl.algo.comoga.aggregate`. Adding such an algorithm is one module with its step rule and its tests.
* ``"rsl_rl"``: stock rsl_rl's `OnPolicyRunner` (`legged_cmorl.runner.ppo_lag`, settings in `ppo_lag`).
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

TRAINERS = ("universal", "rsl_rl")


@dataclass(frozen=True)
class Algorithm:
    name: str  # the `--algo` value and `run.algo` of config.json
    summary: str  # one line for `--help` and the docs
    trainer: str  # one of TRAINERS
    # universal trainer only: (ComogaConfig, multipliers [M] tensor) -> the per-preference step function
    step_rule: Callable[[Any, Any], Callable[..., Any]] | None = None
    # keeps Lagrange multipliers, updated each iteration by projected dual ascent on the per-step cost excess
    lagrangian: bool = False

    def __post_init__(self) -> None:
        if self.trainer not in TRAINERS:
            raise ValueError(f"algorithm {self.name!r}: trainer expected one of {list(TRAINERS)}, got {self.trainer!r}")
        if (self.trainer == "universal") != (self.step_rule is not None):
            raise ValueError(f"algorithm {self.name!r}: a step_rule is needed by, and only by, the universal trainer")


_REGISTRY: dict[str, Algorithm] = {}


def _load() -> dict[str, Algorithm]:
    """Import every module of `legged_cmorl.algo` once and collect their `ALGORITHMS`: CoMOGA first, then the
    universal trainer's others, then the rest, by name."""
    if _REGISTRY:
        return _REGISTRY
    import legged_cmorl.algo as package

    found: dict[str, Algorithm] = {}
    for info in sorted(pkgutil.iter_modules(package.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"{package.__name__}.{info.name}")
        for algorithm in getattr(module, "ALGORITHMS", ()):
            if algorithm.name in found:
                raise ValueError(f"algorithm {algorithm.name!r} is declared twice ({module.__name__})")
            found[algorithm.name] = algorithm
    order = sorted(found.values(), key=lambda a: (a.name != "comoga", a.trainer != "universal", a.name))
    _REGISTRY.update({a.name: a for a in order})
    return _REGISTRY


def algorithm_names(trainer: str | None = None) -> tuple[str, ...]:
    """Every registered algorithm's name (of one trainer, when given), CoMOGA first."""
    return tuple(name for name, a in _load().items() if trainer is None or a.trainer == trainer)


def get_algorithm(name: str) -> Algorithm:
    """The registered algorithm `name`; ValueError listing the known ones otherwise."""
    registry = _load()
    if name not in registry:
        raise ValueError(f"unknown algorithm {name!r}; expected one of {', '.join(registry)}")
    return registry[name]
