"""What `graspd preprocess --json` prints: how a scene went through the pipeline."""

from __future__ import annotations

import math

from pydantic import BaseModel, Field

from service.perception.pipeline import PreprocessResult


class PreprocessReport(BaseModel):
    """What `graspd preprocess --json` prints: how the scene went through the pipeline."""

    scene: str = Field(description="the scene folder")
    T_world_bin: list[list[float]] = Field(description="4x4 bin -> world, metres")
    localized: bool = Field(description="False when scene.json gave the bin pose")
    fit_quality: float | None = Field(description="worst of part_quality; None if not localized")
    part_quality: dict[str, float] | None = Field(
        description="rim, walls, floor: share of the visible bin model on the data"
    )
    confidence: float | None = Field(description="0..1 how sure the fit is; None if given")
    suspect: bool = Field(description="the fit may be wrong: a bin_fit_suspect warning says why")
    fit_rmse_m: float | None = Field(description="RMS distance of the matched model points")
    bin_size_m: list[float] = Field(description="inner [length, width, height]")
    bin_size_measured: list[bool] = Field(description="which of bin_size_m were measured")
    num_points: dict[str, int] = Field(description="points after each stage")
    sampled_points: int
    sampled_with_replacement: bool
    timings_ms: dict[str, float] = Field(description="milliseconds per stage, and total")
    warnings: list[str]

    @classmethod
    def from_result(cls, scene: str, result: PreprocessResult) -> PreprocessReport:
        fit = result.bin_fit
        return cls(
            scene=scene,
            T_world_bin=[[round(float(v), 6) for v in row] for row in result.T_world_bin],
            localized=fit is not None,
            fit_quality=None if fit is None else round(fit.fit_quality, 4),
            part_quality=None
            if fit is None
            else {k: round(v, 4) for k, v in fit.part_quality.items()},
            confidence=None if fit is None else round(fit.confidence, 4),
            suspect=fit is not None and fit.suspect,
            fit_rmse_m=None
            if fit is None or not math.isfinite(fit.rmse_m)
            else round(fit.rmse_m, 5),
            bin_size_m=[round(v, 4) for v in result.bin_size_m],
            bin_size_measured=list(result.bin_size_measured),
            num_points=result.num_points,
            sampled_points=len(result.sample),
            sampled_with_replacement=result.sampled_with_replacement,
            timings_ms={k: round(v, 1) for k, v in result.timings_ms.items()},
            warnings=result.warnings,
        )
