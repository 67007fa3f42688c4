"""A binomial proportion's 95 % interval (Wilson score): the spread stated beside every success
rate, offline (graspd-eval) and in a running cell's statistics (service.records)."""

from __future__ import annotations

import math

WILSON_Z = 1.959964
"""The normal quantile of a two-sided 95 % interval."""


def wilson(successes: float, trials: float, z: float = WILSON_Z) -> tuple[float, float] | None:
    """The Wilson score interval of a binomial proportion; None without trials."""
    if trials <= 0:
        return None
    p = successes / trials
    centre = p + z * z / (2 * trials)
    spread = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials))
    scale = 1 + z * z / trials
    return max(0.0, (centre - spread) / scale), min(1.0, (centre + spread) / scale)
