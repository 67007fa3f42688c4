"""The paper's metrics (its Sec. 3.4, after Zeng et al.): precision of the proposals against
the annotations, at confidence percentiles.

A proposal is a true positive if annotated good, a false positive if annotated bad; neutral
ones do not count. Top-1: the single best point of each scene (of each rotation, for the
gripper). Top-p %: the points at or above the (100 - p)th percentile of the scene's scores —
top 1 % is the 99th percentile (the public FCN script's "top 1 %" is a 90th-percentile cut;
this is not). Counts are pooled over the test set before dividing.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from training.data.annotation_tools import BAD, GOOD

TOP_PERCENT = (1, 2, 5, 10, 20, 30, 50)
"""Points of the curve: the best p % of each scene's points."""


@dataclass
class Precision:
    """Pooled true and false positives, top-1 and at each top-p %."""

    top1_tp: int = 0
    top1_fp: int = 0
    tp: dict[int, int] = field(default_factory=lambda: dict.fromkeys(TOP_PERCENT, 0))
    fp: dict[int, int] = field(default_factory=lambda: dict.fromkeys(TOP_PERCENT, 0))
    scenes: int = 0

    def add(self, scores: np.ndarray, labels: np.ndarray) -> None:
        """One scene (or one rotation): (N,) scores and (N,) classes of the same points."""
        self.scenes += 1
        best = labels[int(np.argmax(scores))]
        self.top1_tp += int(best == GOOD)
        self.top1_fp += int(best == BAD)
        for p in TOP_PERCENT:
            chosen = labels[scores >= np.percentile(scores, 100 - p)]
            self.tp[p] += int((chosen == GOOD).sum())
            self.fp[p] += int((chosen == BAD).sum())

    @property
    def top1(self) -> float:
        return _ratio(self.top1_tp, self.top1_fp)

    def top(self, percent: int) -> float:
        return _ratio(self.tp[percent], self.fp[percent])

    def summary(self) -> dict:
        return {
            "top1": self.top1,
            "top1_percent": self.top(1),
            "curve": {str(p): self.top(p) for p in TOP_PERCENT},
            "top1_counted": self.top1_tp + self.top1_fp,
            "scenes": self.scenes,
        }


def _ratio(tp: int, fp: int) -> float:
    return tp / (tp + fp) if tp + fp else float("nan")


def mean_std(runs: list[dict]) -> dict:
    """Mean and standard deviation over runs of each figure of `Precision.summary()`."""

    def stat(values: list[float]) -> dict:
        a = np.asarray(values, dtype=float)
        return {"mean": float(np.nanmean(a)), "std": float(np.nanstd(a)), "runs": a.tolist()}

    return {
        "top1": stat([r["top1"] for r in runs]),
        "top1_percent": stat([r["top1_percent"] for r in runs]),
        "curve": {p: stat([r["curve"][p] for r in runs]) for p in runs[0]["curve"]},
        "scenes": runs[0]["scenes"],
    }
