"""argparse types shared by the commands: a bad flag value is refused by the parser, which names the flag.

    parser.add_argument("--seed", type=seed, default=0)   # "argument --seed: expected an integer in [0, 4294967295]"
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

# Seeds fit 32 bits: numpy, torch and MuJoCo all take them, with room for the offsets derived from them.
SEED_MAX = 2**32 - 1


def int_in_range(low: int, high: int | None = None) -> Callable[[str], int]:
    """An integer in [low, high] (no upper end when high is None)."""
    span = f"in [{low}, {high}]" if high is not None else f">= {low}"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer {span}, got {text!r}") from None
        if value < low or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"expected an integer {span}, got {value}")
        return value

    return parse


def finite_float(low: float | None = None, high: float | None = None, low_open: bool = False) -> Callable[[str], float]:
    """A finite number in [low, high] ((low, high] with low_open); either end may be None (unbounded)."""
    left = "(" if low_open else "["
    span = f" in {left}{'-inf' if low is None else low}, {'inf' if high is None else high}]"

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number{span}, got {text!r}") from None
        below = low is not None and (value <= low if low_open else value < low)
        if not math.isfinite(value) or below or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"expected a finite number{span}, got {text!r}")
        return value

    return parse


seed = int_in_range(0, SEED_MAX)
port = int_in_range(0, 65535)
positive_float = finite_float(0.0, low_open=True)
