"""Preference arithmetic for the sliders: every value the page shows or sends stays on the simplex.

The policy rejects any w off the simplex (`legged_cmorl.policy.validate_preference`), so the page never holds an
"un-normalised" slider state: moving one weight rescales the others in proportion (their ratios are what the user
set before), and the result is what every slider then displays.
"""

from __future__ import annotations

import numpy as np


def uniform(n: int) -> np.ndarray:
    return np.full(n, 1.0 / n)


def normalise(w: np.ndarray) -> np.ndarray:
    """Project a non-negative vector onto the simplex by scaling (all-zero -> uniform)."""
    w = np.clip(np.asarray(w, dtype=np.float64), 0.0, None)
    total = w.sum()
    return uniform(len(w)) if total <= 0 or not np.isfinite(total) else w / total


def set_weight(w: np.ndarray, index: int, value: float) -> np.ndarray:
    """w with w[index] = value (clipped to [0, 1]) and the others rescaled to sum to 1 - value.

    The others keep their ratios; if they were all zero they share the rest equally, so a slider pulled down from 1
    always hands its weight to somebody.
    """
    w = normalise(w)
    n = len(w)
    if not 0 <= index < n:
        raise IndexError(f"objective index: expected 0..{n - 1}, got {index}")
    value = float(np.clip(value, 0.0, 1.0))
    if n == 1:
        return np.ones(1)
    others = np.delete(w, index)
    rest = others.sum()
    others = others * ((1.0 - value) / rest) if rest > 1e-12 else np.full(n - 1, (1.0 - value) / (n - 1))
    return np.insert(others, index, value)


def trade_off(w: np.ndarray) -> float:
    """The trade-off slider's position: the weight given away from objective 0 (for N = 2 that is w[1])."""
    return float(1.0 - normalise(w)[0])


def from_trade_off(w: np.ndarray, t: float) -> np.ndarray:
    """Move the trade-off slider: objective 0 gets 1 - t, the others share t in their current ratios."""
    return set_weight(w, 0, 1.0 - float(t))


def presets(n: int) -> dict[str, np.ndarray]:
    """Each corner of the simplex (all weight on one objective) and its centre."""
    out = {f"corner {i}": np.eye(n)[i] for i in range(n)}
    out["centre"] = uniform(n)
    return out


def format_w(w: np.ndarray) -> str:
    return "(" + ", ".join(f"{x:.2f}" for x in w) + ")"
