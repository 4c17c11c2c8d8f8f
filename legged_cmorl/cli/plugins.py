"""Commands that come from outside the package, found through Python entry points (as pytest and flake8 find
their plugins).

The apps sit above the package and nothing in it imports them; they declare their commands in pyproject.toml:

    [project.entry-points."legged_cmorl.commands"]
    explore = "legged_cmorl_apps.commands:EXPLORE"

An entry point names a `Command`: the module that implements it (``add_arguments(parser)``, ``main(args) -> int``)
and its one-line help, kept in a module that imports nothing heavy. Loading the entry point gives ``--help`` its
line; the command's own module is imported only when the command runs. Entry points come from installed metadata:
a checkout that is only on sys.path, not installed (`pip install -e .`), has none, so its CLI lacks these commands.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import metadata
from typing import NamedTuple

COMMAND_GROUP = "legged_cmorl.commands"  # legged-cmorl NAME
BENCHMARK_GROUP = "legged_cmorl.benchmarks"  # legged-cmorl bench NAME


class Command(NamedTuple):
    """A command: the module that implements it and its one-line help."""

    module: str
    help: str


@dataclass(frozen=True)
class Unavailable:
    """A declared command whose entry point does not load (its package missing or broken)."""

    entry_point: str  # "name = value", as declared
    group: str
    reason: str

    @property
    def message(self) -> str:
        return f"unavailable: entry point '{self.entry_point}' (group {self.group}) does not load: {self.reason}"


def _loaded(entry_point: metadata.EntryPoint) -> Command:
    """The entry point's Command; raises TypeError when it names something else."""
    value = entry_point.load()
    if not (isinstance(value, tuple) and len(value) == 2 and all(isinstance(v, str) for v in value)):
        raise TypeError(f"names {type(value).__name__} {value!r}, not a (module, help) Command")
    return Command(*value)


def discover(group: str) -> dict[str, Command | Unavailable]:
    """The group's commands by name, sorted; where two distributions declare a name, the first on sys.path wins."""
    found: dict[str, Command | Unavailable] = {}
    for entry_point in sorted(metadata.entry_points(group=group), key=lambda e: e.name):
        if entry_point.name in found:
            continue
        try:
            found[entry_point.name] = _loaded(entry_point)
        except Exception as exc:  # an uninstalled or broken package must not take the other commands down
            found[entry_point.name] = Unavailable(f"{entry_point.name} = {entry_point.value}", group,
                                                  f"{type(exc).__name__}: {exc}")
    return found
