"""Random streams of a batched env: one Generator for the batch (the default), or one per env.

`SharedStream` draws every env's numbers from one Generator, in batch order: what a single-process run has always
used, so its episodes stay as they were. `PerEnvStreams` gives env i its own Generator seeded from
(seed, offset + i), so an env's episodes depend only on the seed and its *global* index: splitting a batch across
processes (data-parallel training, docs/training.md "Distributed training") then changes no env.
Both draw `[len(ids), *shape]` arrays for the envs `ids`.
"""

from __future__ import annotations

from typing import Any

import numpy as np


class SharedStream:
    """One Generator for the whole batch."""

    per_env = False

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def uniform(self, ids: np.ndarray, low: Any, high: Any, shape: tuple[int, ...] = ()) -> np.ndarray:
        return self.rng.uniform(low, high, (len(ids), *shape))

    def random(self, ids: np.ndarray, shape: tuple[int, ...] = ()) -> np.ndarray:
        return self.rng.random((len(ids), *shape))

    def reseeded(self, seed: int) -> SharedStream:
        return SharedStream(seed)

    def state(self) -> dict[str, Any]:
        return self.rng.bit_generator.state

    def restored(self, state: Any, where: str) -> SharedStream:
        """A copy of this stream in `state` (a `state()`); ValueError naming `where` if it is not one."""
        rng = np.random.Generator(type(self.rng.bit_generator)())
        try:
            rng.bit_generator.state = state
        except (TypeError, ValueError, KeyError) as exc:
            raise ValueError(f"{where}: expected a {type(self.rng.bit_generator).__name__} state "
                             f"(Generator.bit_generator.state), got {state!r}: {exc}") from exc
        out = SharedStream.__new__(SharedStream)
        out.rng = rng
        return out


class PerEnvStreams:
    """Env i draws from its own Generator, seeded from (seed, offset + i)."""

    per_env = True

    def __init__(self, seed: int, offset: int, num_envs: int) -> None:
        if isinstance(offset, bool) or not isinstance(offset, (int, np.integer)) or offset < 0:
            raise ValueError(f"env_index_offset: expected a non-negative integer, got {offset!r}")
        self.offset = int(offset)
        self.rngs = [np.random.default_rng([int(seed), self.offset + i]) for i in range(num_envs)]

    def uniform(self, ids: np.ndarray, low: Any, high: Any, shape: tuple[int, ...] = ()) -> np.ndarray:
        out = np.empty((len(ids), *shape))
        for row, i in enumerate(ids):
            out[row] = self.rngs[i].uniform(low, high, shape)
        return out

    def random(self, ids: np.ndarray, shape: tuple[int, ...] = ()) -> np.ndarray:
        out = np.empty((len(ids), *shape))
        for row, i in enumerate(ids):
            out[row] = self.rngs[i].random(shape)
        return out

    def reseeded(self, seed: int) -> PerEnvStreams:
        return PerEnvStreams(seed, self.offset, len(self.rngs))

    def state(self) -> dict[str, Any]:
        return {"offset": self.offset, "streams": [r.bit_generator.state for r in self.rngs]}

    def restored(self, state: Any, where: str) -> PerEnvStreams:
        """A copy of these streams in `state` (a `state()`); ValueError naming `where` if it is not one."""
        if not isinstance(state, dict) or state.get("offset") != self.offset or \
                not isinstance(state.get("streams"), (list, tuple)) or len(state["streams"]) != len(self.rngs):
            raise ValueError(f"{where}: expected per-env streams with offset {self.offset} and {len(self.rngs)} "
                             f"states (this env), got {type(state).__name__}")
        out = PerEnvStreams.__new__(PerEnvStreams)
        out.offset = self.offset
        out.rngs = []
        for i, item in enumerate(state["streams"]):
            rng = np.random.Generator(type(self.rngs[i].bit_generator)())
            try:
                rng.bit_generator.state = item
            except (TypeError, ValueError, KeyError) as exc:
                raise ValueError(f"{where}.streams[{i}]: expected a Generator state: {exc}") from exc
            out.rngs.append(rng)
        return out


def make_streams(seed: int, num_envs: int, env_index_offset: int | None) -> SharedStream | PerEnvStreams:
    """`SharedStream` when `env_index_offset` is None (the default), else `PerEnvStreams` from that offset."""
    if env_index_offset is None:
        return SharedStream(seed)
    return PerEnvStreams(seed, env_index_offset, num_envs)
