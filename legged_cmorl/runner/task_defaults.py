"""Per-task training defaults: what a task trains with unless a flag or `--set` says otherwise.

Most settings suit every task and live in the config dataclasses. Where a task needs another value, its
declaration states it once, for every method (`TaskSpec.training` in `legged_cmorl.envs.tasks`): `legged-cmorl
train --task biped` (any `--algo`) and `legged-cmorl bench learn --task biped` then train the task's recipe without
the user having to know it. The items are `--set` items, with keys resolved the way `--set` resolves them
(`runner.config.override_key`), so a bare `cost_margin` reaches `comoga.cost_margin` of the trainer's methods and
`ppo_lag.cost_margin` of ppo-lag alike. An item a method's config has no field for (ppo-lag has no warm-up) does not
apply to it.

Order: the config's defaults, then the task's defaults, then train's flags and `--set` (which win). config.json
records the resulting values, so a run's record does not depend on the declaration.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any, TypeVar

from legged_cmorl.envs.mo_gymnasium import TRAINING as MO_GYMNASIUM_TRAINING
from legged_cmorl.envs.mo_gymnasium import is_mo_gymnasium_task
from legged_cmorl.envs.tasks import TASKS

C = TypeVar("C")


def task_defaults(task: str) -> dict[str, Any]:
    """A copy of the task's training recipe (empty for a task without one, or an unknown task: that error belongs
    to the env). Every MO-Gymnasium task shares one (`envs.mo_gymnasium.TRAINING`)."""
    if is_mo_gymnasium_task(task):
        return dict(MO_GYMNASIUM_TRAINING)
    spec = TASKS.get(task)
    return dict(spec.training) if spec is not None else {}


def task_default_items(config: Any, task: str) -> list[str]:
    """The task's defaults that `config` has a field for, as `section.key=value` items."""
    from legged_cmorl.runner.config import override_key

    items = []
    for key, value in task_defaults(task).items():
        text = value if isinstance(value, str) else json.dumps(value)
        resolved = override_key(config, f"{key}={text}")
        if resolved is not None and _has_field(config, resolved):
            items.append(f"{resolved}={text}")
    return items


def configure(default: Callable[[], C], apply: Callable[[C, list[str]], C], items: list[str]) -> C:
    """`default()` moved by its task's defaults, then by `items` (train's flags and `--set` items, which win).

    The task is the one `items` name (`run.task=...`, `--task`), else the default's: applying `items` alone first
    finds it, and reports a bad item the same way."""
    task = apply(default(), list(items)).run.task
    config = default()
    return apply(config, task_default_items(config, task) + list(items))


def _has_field(config: Any, key: str) -> bool:
    section, name = key.split(".", 1)
    return hasattr(getattr(config, section, None), name)
