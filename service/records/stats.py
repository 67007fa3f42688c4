"""Pick statistics from the database's hourly counts (pure): per cell and per scorer of each
end effector, requests, reports by outcome, the success rate with its 95 % Wilson interval,
latency percentiles read from a histogram of geometric buckets, and the attempts at grasps with
a pick rate read against it."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from service.api.schemas import ATTEMPTED, Percentiles, PickRateCheck, StatsRow
from service.core.proportion import wilson

LATENCY_STEP = 1.025
"""Latency buckets are 2.5 % wide (1 ms to hours in a few hundred buckets); a percentile is the
upper edge of its bucket, so it is never reported lower than it was, and at most 2.5 % higher."""
PERCENTILES = (0.50, 0.95, 0.99)

Key = tuple[str, str, str, str, str]
"""(cell, end effector, scorer, model, version)."""


@dataclass
class StatsInput:
    """Grouped counts, by Key."""

    requests: dict[Key, int] = field(default_factory=dict)
    latency: dict[Key, dict[int, int]] = field(default_factory=dict)
    """Requests per latency_bucket."""
    outcomes: dict[Key, dict[str, int]] = field(default_factory=dict)
    """Reports per outcome."""
    rated: dict[Key, tuple[int, int, float]] = field(default_factory=dict)
    """(attempts, picked, expected picks) of the attempts at grasps with a pick rate."""


def latency_bucket(ms: float) -> int:
    """The histogram bucket of a latency: [STEP**b, STEP**(b+1)) ms; below 1 ms, bucket 0."""
    return max(0, math.floor(math.log(max(ms, 1.0)) / math.log(LATENCY_STEP)))


def bucket_top_ms(bucket: int) -> float:
    return round(LATENCY_STEP ** (bucket + 1), 1)


def percentiles(histogram: dict[int, int]) -> Percentiles | None:
    """Nearest-rank percentiles of a latency histogram, as bucket upper edges (ms)."""
    total = sum(histogram.values())
    if not total:
        return None
    values, seen = [], 0
    buckets = sorted(histogram.items())
    wanted = iter(PERCENTILES)
    q = next(wanted)
    for bucket, n in buckets:
        seen += n
        while q is not None and seen >= math.ceil(q * total):
            values.append(bucket_top_ms(bucket))
            q = next(wanted, None)
    p50, p95, p99 = values
    return Percentiles(p50=p50, p95=p95, p99=p99)


def pick_stats(counts: StatsInput) -> list[StatsRow]:
    """One StatsRow per (cell, end effector, scorer, model, version) seen, sorted by key."""
    result = []
    for key in sorted(set(counts.requests) | set(counts.outcomes)):
        outcomes = counts.outcomes.get(key, {})
        attempts = sum(n for o, n in outcomes.items() if o in ATTEMPTED)
        picked = outcomes.get("picked", 0)
        cell, effector, scorer, model, version = key
        result.append(
            StatsRow(
                cell=cell,
                end_effector=effector,
                scorer=scorer,
                model=model,
                version=version,
                requests=counts.requests.get(key, 0),
                reports=sum(outcomes.values()),
                attempts=attempts,
                picked=picked,
                success_rate=picked / attempts if attempts else None,
                interval95=wilson(picked, attempts),
                outcomes=dict(sorted(outcomes.items())),
                latency_ms=percentiles(counts.latency.get(key, {})),
                pick_rate_check=pick_rate_check(*counts.rated[key])
                if key in counts.rated
                else None,
            )
        )
    return result


def pick_rate_check(attempts: int, picked: int, expected_picks: float) -> PickRateCheck:
    """The measured rate of rated attempts, its interval, and how it stands to the expected."""
    expected = expected_picks / attempts
    low, high = wilson(picked, attempts)
    verdict = "below" if high < expected else "above" if low > expected else "consistent"
    return PickRateCheck(
        attempts=attempts,
        picked=picked,
        expected_rate=round(expected, 4),
        success_rate=picked / attempts,
        interval95=(low, high),
        verdict=verdict,
    )
