"""Pick statistics from recorded rows (pure): per cell and per scorer of each end effector,
requests, reports by outcome, the success rate with its 95 % Wilson interval and latency
percentiles."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.api.schemas import ATTEMPTED, Percentiles, ScorerInfo, StatsRow
from service.core.proportion import wilson

Key = tuple[str, str, str, str, str]
"""(cell, end effector, scorer, model, version)."""


@dataclass(frozen=True)
class StatsInput:
    """What the statistics are computed from."""

    requests: list[tuple[str, float, dict[str, ScorerInfo]]]
    """(cell, latency in ms, scorer per end effector) of each request."""
    reports: list[tuple[str, str, str, str, str, str, float]]
    """(cell, end effector, scorer, model, version, outcome, time) of each report."""


def percentiles(values_ms: list[float]) -> Percentiles | None:
    if not values_ms:
        return None
    p50, p95, p99 = np.percentile(np.asarray(values_ms, float), [50, 95, 99])
    return Percentiles(p50=round(p50, 1), p95=round(p95, 1), p99=round(p99, 1))


def pick_stats(rows: StatsInput) -> list[StatsRow]:
    """One StatsRow per (cell, end effector, scorer, model, version) seen, sorted by key."""
    latency: dict[Key, list[float]] = {}
    for cell, ms, scorers in rows.requests:
        for effector, info in scorers.items():
            key = (cell, effector, info.scorer, info.model, info.version)
            latency.setdefault(key, []).append(ms)
    outcomes: dict[Key, dict[str, int]] = {}
    for cell, effector, scorer, model, version, outcome, _ in rows.reports:
        counts = outcomes.setdefault((cell, effector, scorer, model, version), {})
        counts[outcome] = counts.get(outcome, 0) + 1
    result = []
    for key in sorted(set(latency) | set(outcomes)):
        counts = outcomes.get(key, {})
        attempts = sum(n for o, n in counts.items() if o in ATTEMPTED)
        picked = counts.get("picked", 0)
        cell, effector, scorer, model, version = key
        result.append(
            StatsRow(
                cell=cell,
                end_effector=effector,
                scorer=scorer,
                model=model,
                version=version,
                requests=len(latency.get(key, [])),
                reports=sum(counts.values()),
                attempts=attempts,
                picked=picked,
                success_rate=picked / attempts if attempts else None,
                interval95=wilson(picked, attempts),
                outcomes=dict(sorted(counts.items())),
                latency_ms=percentiles(latency.get(key, [])),
            )
        )
    return result
