"""The paper's metrics (its Sec. 3.4, after Zeng et al.): precision of the proposals against
the annotations, at confidence ranks — with every denominator shown.

An event is one scene (one rotation of one, for the gripper). A proposal is a true positive
if annotated good, a false positive if annotated bad; neutral ones do not count in the
precision (the paper's rule), but they are counted and reported: `top1_of_all` is good
proposals over all events (a neutral or unlabelled best point is a miss), and
`top1_off_part` is the share of events whose best point shows no part (container, floor,
ground) where the labels know it. Top-1: the single best point of each event. Top-p %:
exactly ceil(p % x N) points of each event, ties broken in a seeded random order (so a
scorer that gives most points the same value cannot put all of them into its "top 1 %").
Counts are pooled over the test set before dividing; an event set with nothing counted has no
precision (None), and a run of them is reported as empty, never dropped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from service.core.proportion import wilson
from training.data.annotation_tools import BAD, GOOD, NEUTRAL

TOP_PERCENT = (1, 2, 5, 10, 20, 30, 50)
"""Points of the curve: the best p % of each scene's points."""


def ranking(scores: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(N,) indices of (N,) scores, best first, equal scores in a random order from `rng`."""
    return np.lexsort((rng.random(len(scores)), -np.asarray(scores, dtype=np.float64)))


def top_count(percent: float, n: int) -> int:
    """How many of n points the best `percent` % are: ceil(p % x n), at least 1."""
    return max(1, math.ceil(percent / 100 * n - 1e-9))


@dataclass
class Precision:
    """Pooled counts of one sampling run over a test set."""

    seed: int = 0
    """Of the tie-breaking order."""
    events: int = 0
    top1_good: int = 0
    top1_bad: int = 0
    top1_neutral: int = 0
    top1_off_part: int = 0
    events_with_parts: int = 0
    """Events whose labels say which points show no part."""
    tp: dict[int, int] = field(default_factory=lambda: dict.fromkeys(TOP_PERCENT, 0))
    fp: dict[int, int] = field(default_factory=lambda: dict.fromkeys(TOP_PERCENT, 0))

    def __post_init__(self) -> None:
        self._rng = np.random.default_rng(self.seed)

    def add(
        self, scores: np.ndarray, labels: np.ndarray, off_part: np.ndarray | None = None
    ) -> None:
        """One event: (N,) scores and (N,) classes of the same points, and (N,) bool where a
        point shows no part (None when unknown)."""
        order = ranking(scores, self._rng)
        self.events += 1
        best = int(order[0])
        self.top1_good += int(labels[best] == GOOD)
        self.top1_bad += int(labels[best] == BAD)
        self.top1_neutral += int(labels[best] == NEUTRAL)
        if off_part is not None:
            self.events_with_parts += 1
            self.top1_off_part += int(off_part[best])
        for p in TOP_PERCENT:
            chosen = labels[order[: top_count(p, len(order))]]
            self.tp[p] += int((chosen == GOOD).sum())
            self.fp[p] += int((chosen == BAD).sum())

    @property
    def top1(self) -> float | None:
        return _ratio(self.top1_good, self.top1_good + self.top1_bad)

    def top(self, percent: int) -> float | None:
        return _ratio(self.tp[percent], self.tp[percent] + self.fp[percent])

    def summary(self) -> dict:
        return {
            "top1": self.top1,
            "top1_percent": self.top(1),
            "curve": {str(p): self.top(p) for p in TOP_PERCENT},
            "top1_counted": self.top1_good + self.top1_bad,
            "top1_of_all": _ratio(self.top1_good, self.events),
            "top1_neutral_share": _ratio(self.top1_neutral, self.events),
            "top1_off_part_share": _ratio(self.top1_off_part, self.events_with_parts),
            "top1_percent_counted": self.tp[1] + self.fp[1],
            "events": self.events,
        }


def _ratio(num: int, den: int) -> float | None:
    return num / den if den else None


def _stat(values: list[float | None]) -> dict:
    """Mean and standard deviation over the runs that have the figure; `empty_runs` counts
    those that do not (mean None when none has it)."""
    have = np.asarray([v for v in values if v is not None], dtype=float)
    return {
        "mean": float(have.mean()) if len(have) else None,
        "std": float(have.std()) if len(have) else None,
        "runs": list(values),
        "empty_runs": len(values) - len(have),
    }


def mean_std(runs: list[dict]) -> dict:
    """Each figure of `Precision.summary()` over runs, with the 95 % Wilson interval of the
    mean top-1 and top-1 % (the sample size is one run's counted events: runs resample the
    same scenes, they are not new data; the top-1 % points of one scene are not independent
    either, so read that interval as a lower bound on the uncertainty)."""
    keys = ("top1", "top1_percent", "top1_of_all", "top1_neutral_share", "top1_off_part_share")
    summary = {key: _stat([r[key] for r in runs]) for key in keys}
    summary["curve"] = {p: _stat([r["curve"][p] for r in runs]) for p in runs[0]["curve"]}
    for key, counted in (("top1", "top1_counted"), ("top1_percent", "top1_percent_counted")):
        n = float(np.mean([r[counted] for r in runs]))
        mean = summary[key]["mean"]
        summary[key]["counted"] = n
        summary[key]["interval95"] = None if mean is None else wilson(mean * n, n)
    summary["scenes"] = runs[0]["events"]
    return summary
