"""The fit judged against the depth images: per part of the bin (rim, walls, floor), the share
of the model points a camera should see that its depth image confirms; and, with several
cameras, a warning for each view that disagrees with the fused fit."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.core.config import LocalizationConfig
from service.core.geometry import project, rotate_vectors, transform_points
from service.core.scene import View
from service.perception.localization.bin_model import FLOOR, RIM, WALL, bin_model


@dataclass(frozen=True)
class FitCheck:
    """A bin pose judged against the depth images."""

    parts: dict[str, float]
    """Per part seen (rim, walls, floor): the share of its judged model points on the data."""
    rmse_m: float
    """RMS distance of the matched model points."""
    visible: int
    """Model points some camera sees."""
    floor_seen: float
    """Share of the floor's model points in view (seen or covered by parts) that are on the
    data: 0 when the floor is nowhere seen, so the bin's depth is unconfirmed."""


def fit_quality(
    T_world_bin: np.ndarray,
    size: tuple[float, float, float],
    views: list[View],
    config: LocalizationConfig,
) -> FitCheck:
    """The model points (rim, wall tops, floor) that a camera should see, judged against its
    depth image.

    A point is visible in a view when it falls in the image, faces the camera, has a reading
    there and is not hidden behind a nearer one (a part in the bin); it is matched when that
    reading lies within `inlier_m` of it. A reading beyond it (seeing through where the model
    puts a surface) counts against the fit, which catches a wrong height or size. The rim is
    also judged where something covers it: nothing stands on a real rim but parts heaped over
    it, so a rim fitted below the real one (at a level inside the bin) scores low.
    """
    c = config.quality
    shape = bin_model(size, config.rim_width_m, config.model, with_floor=True)
    model = transform_points(T_world_bin, shape.points)
    normals = rotate_vectors(T_world_bin, shape.normals)
    visible = np.zeros(len(model), bool)
    covered = np.zeros(len(model), bool)
    matched = np.zeros(len(model), bool)
    error = np.full(len(model), np.inf)
    for view in views:
        uv, z = project(view.K, view.T_world_camera, model)
        to_camera = view.T_world_camera[:3, 3] - model
        distance = np.linalg.norm(to_camera, axis=1)
        cos = np.einsum("ij,ij->i", normals, to_camera) / np.maximum(distance, 1e-9)
        u, v = np.rint(uv[:, 0]), np.rint(uv[:, 1])
        height, width = view.size
        ok = (
            (cos > c.min_facing_cos)
            & (z > c.min_camera_distance_m)
            & (u >= 0)
            & (u < width)
            & (v >= 0)
            & (v < height)
        )
        index = np.flatnonzero(ok)
        reading = view.depth_m[v[ok].astype(int), u[ok].astype(int)]
        has = np.isfinite(reading) & (reading > 0)
        index, reading = index[has], reading[has]
        off = (reading - z[index]) * cos[index]
        seen = off > -c.hidden_m
        visible[index[seen]] = True
        covered[index[~seen]] = True
        good = np.abs(off) <= config.inlier_m
        matched[index[good]] = True
        error[index[good]] = np.minimum(error[index[good]], np.abs(off[good]))
    count = int(visible.sum())
    parts = {}
    rim = shape.part == RIM
    stations = shape.station[rim]
    seen_at = np.bincount(stations, weights=visible[rim] | covered[rim]) > 0
    found_at = np.bincount(stations, weights=matched[rim]) > 0
    if seen_at.sum() >= c.min_visible:
        parts["rim"] = float(found_at[seen_at].mean())
    for name, part in (("walls", WALL), ("floor", FLOOR)):
        if (visible & (shape.part == part)).sum() >= c.min_visible:
            parts[name] = float(matched[visible & (shape.part == part)].mean())
    rmse = float(np.sqrt(np.mean(error[matched] ** 2))) if matched.any() else float("nan")
    floor = (shape.part == FLOOR) & (visible | covered)
    floor_seen = float(matched[floor].mean()) if floor.any() else 0.0
    return FitCheck(parts, rmse, count, floor_seen)


def disagreeing_views(
    T_world_bin: np.ndarray,
    size: tuple[float, float, float],
    views: list[View],
    config: LocalizationConfig,
) -> list[str]:
    """A warning for each view whose own depth image disagrees with the fused fit: with
    several cameras, usually a sign that its extrinsic calibration is off."""
    warnings = []
    for i, view in enumerate(views):
        parts = fit_quality(T_world_bin, size, [view], config).parts
        if parts and min(parts.values()) < config.min_confidence:
            scores = ", ".join(f"{k} {v:.0%}" for k, v in parts.items())
            warnings.append(
                f"the views disagree: view {i}'s own depth image puts only {scores} of the "
                "visible bin model on its data; check the cameras' camera_to_world calibration"
            )
    return warnings
