"""Pick calibration: a scorer's raw score turned into the share of grasps scored like it that
picked when measured (`graspd-eval calibrate`, on judged grasps through the running service:
the validation split, or the train split of a dataset of a seed no network learned from; the
same score ranges read on parts of other families, the calibration split, say how far that
share moves for other parts). The suction network's probability and the
gripper hybrid's product are on different scales; their pick rates are on one, so an answer
holding both end effectors can rank them against each other. Kept in the model card of the
network it was measured for."""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from service.core.proportion import wilson

SPLIT_WORDS = {"train": "train scenes of a dataset no network learned from"}
"""How an answer names a fitted split where its bare name would mislead: calibrate fits a train
split only when its dataset's seeds are not those the network learned from."""

CalibratedScorer = Literal["model", "hybrid"]
"""The scorers a card can carry a calibration for: its network alone, or times the baseline."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _check_counts(picked: int, grasps: int) -> None:
    """Refuse more picks than grasps judged."""
    if picked > grasps:
        raise ValueError(f"picked {picked} of {grasps} grasps")


class PartSetCount(_Strict):
    """Judged grasps of another part set (a dataset split) in a block's score range, and how
    many picked."""

    grasps: int = Field(ge=1)
    picked: int = Field(ge=0)

    @model_validator(mode="after")
    def _consistent(self) -> PartSetCount:
        _check_counts(self.picked, self.grasps)
        return self


class ScoreBlock(_Strict):
    """Judged grasps whose raw scores lay in [score_min, score_max], and how many picked."""

    score_min: float = Field(ge=0, le=1)
    score_max: float = Field(ge=0, le=1)
    grasps: int = Field(ge=1)
    picked: int = Field(ge=0)
    other_part_sets: dict[str, PartSetCount] = Field(
        default_factory=dict,
        description="grasps of other part sets (splits, not fitted on) scored in this "
        "block's range: how far its rate moved for other parts",
    )

    @model_validator(mode="after")
    def _consistent(self) -> ScoreBlock:
        if self.score_max < self.score_min:
            raise ValueError(f"score_max {self.score_max} is below score_min {self.score_min}")
        _check_counts(self.picked, self.grasps)
        return self

    @property
    def rate(self) -> float:
        return self.picked / self.grasps

    @property
    def interval95(self) -> tuple[float, float]:
        interval = wilson(self.picked, self.grasps)
        assert interval is not None  # grasps >= 1
        return interval

    @property
    def spread95(self) -> tuple[float, float]:
        """The lowest and highest bound of the 95 % Wilson intervals of the block and of each
        other part set in its range: where the rate may lie for parts like any of those."""
        others = self.other_part_sets.values()
        intervals = [self.interval95] + [wilson(c.picked, c.grasps) for c in others]
        return min(i[0] for i in intervals), max(i[1] for i in intervals)


class PickCalibration(_Strict):
    """A monotone map from one scorer's raw score to a measured pick rate: blocks in rising
    score whose rates never fall (pooled adjacent violators, each block at least
    `min_block_grasps` grasps), with what they were measured on. A card keeps one per
    scorer (CalibratedScorer)."""

    split: str = Field(description="the dataset split whose scenes were judged")
    scenes: int = Field(ge=1)
    top_k: int = Field(ge=1, description="grasps judged per scene: the top k of each answer")
    min_block_grasps: int = Field(ge=1)
    blocks: list[ScoreBlock] = Field(min_length=1)
    code_version: str = Field(description="the service that answered (its filters shape rates)")
    judge: str = Field(description="what decided a pick")

    @model_validator(mode="after")
    def _monotone(self) -> PickCalibration:
        for low, high in zip(self.blocks, self.blocks[1:], strict=False):
            if high.score_min < low.score_max:
                raise ValueError("blocks: overlapping or out of score order")
            if high.rate < low.rate:
                raise ValueError("blocks: a pick rate falls as the score rises")
        return self

    @property
    def grasps(self) -> int:
        return sum(b.grasps for b in self.blocks)

    def block_of(self, scores: np.ndarray) -> np.ndarray:
        """(N,) index of the block each of the (N,) raw scores falls in: the highest block
        starting at or below it (the first block below them all), so a score between two
        blocks gets the lower block's rate."""
        starts = np.array([b.score_min for b in self.blocks])
        return np.maximum(np.searchsorted(starts, scores, side="right") - 1, 0)

    def describe(self) -> str:
        """One line for the answer's scorer info."""
        others = sorted({name for b in self.blocks for name in b.other_part_sets})
        return (
            f"pick rate measured on {self.grasps} judged grasps (the top {self.top_k} of "
            f"{self.scenes} {SPLIT_WORDS.get(self.split, self.split + ' scenes')}; {self.judge}), "
            f"{len(self.blocks)} score blocks"
            + (f"; low-high also spans the {', '.join(others)} parts" if others else "")
        )
