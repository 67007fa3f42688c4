"""The fit judged against the depth images: per part of the bin (rim, walls, floor), the share
of the model points a camera should see that its depth image confirms; and, with several
cameras, a warning for each view that disagrees with the fused fit."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.core.config import LocalizationConfig
from service.core.geometry import project, rotate_vectors, transform_points
from service.core.scene import View
from service.perception.localization.bin_model import FLOOR, RIM, WALL, BinModel, bin_model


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
    worst_side: tuple[str, float] | None = None
    """The rim's side (-x, +x, -y, +y) whose innermost ring, where seen, is least often on the
    data, and that share: low when the cameras see past the rim there (the bin is longer that
    way, or placed beside the real one)."""
    unheld: tuple[str, ...] = ()
    """The bin's axes ("length", "width") along which nothing confirms its position: neither
    end's rim is seen, nor a wall across that axis, so an error there would go unseen."""


def fit_quality(
    T_world_bin: np.ndarray,
    size: tuple[float, float, float],
    views: list[View],
    config: LocalizationConfig,
    wall_slope: float = 0.0,
) -> FitCheck:
    """The model points (rim, wall tops, floor) that a camera should see, judged against its
    depth image.

    A point is visible in a view when it falls in the image, faces the camera, has a reading
    there and is not hidden behind a nearer one (a part in the bin); it is matched when that
    reading lies within `inlier_m` of it. A reading beyond it (seeing through where the model
    puts a surface) counts against the fit, which catches a wrong height or size; so does one
    far beyond a point seen too obliquely to judge, which catches walls standing where the
    camera sees the ground past them (a bin placed beside the real one). The rim is
    also judged where something covers it: nothing stands on a real rim but parts heaped over
    it, so a rim fitted below the real one (at a level inside the bin) scores low. And it is
    judged side by side, where its innermost ring (on the top of any wall) is seen: the worst
    side says whether the cameras see past the rim somewhere (a bin placed beside the real
    one, its far rim over the ground; or a side measured too short).
    """
    return judge_model(
        T_world_bin,
        bin_model(size, config.rim_width_m, config.model, True, wall_slope),
        views,
        config,
    )


def judge_model(
    T_world_bin: np.ndarray, shape: BinModel, views: list[View], config: LocalizationConfig
) -> FitCheck:
    """A model of the container's surfaces (a box model or a mesh's samples) at a pose, judged
    against the depth images as `fit_quality` says."""
    c = config.quality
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
            (cos > 0)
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
        judged = cos[index] > c.min_facing_cos
        through = ~judged & (reading - z[index] > c.see_through_m)
        visible[index[through]] = True
        index, reading = index[judged], reading[judged]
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
    worst_side, unheld = None, ()
    if rim.any() and seen_at.sum() >= c.min_visible:
        parts["rim"] = float(found_at[seen_at].mean())
        innermost = np.unique(stations, return_index=True)[1]
        clear_at = np.zeros(len(seen_at), bool)
        clear_at[stations[innermost]] = visible[rim][innermost]
        side = _rim_sides(shape.points[rim], stations, len(seen_at))
        shares = {
            SIDES[k]: float(found_at[clear_at & (side == k)].mean())
            for k in range(4)
            if (clear_at & (side == k)).sum() >= c.min_side_stations
        }
        if shares:
            worst_side = min(shares.items(), key=lambda kv: kv[1])
        walls_seen = visible & (shape.part == WALL)
        unheld = tuple(
            name
            for axis, name in ((0, "length"), (1, "width"))
            if not any(SIDES[2 * axis + k] in shares for k in (0, 1))
            and (np.abs(shape.normals[walls_seen, axis]) > config.refine.axis_facing_cos).sum()
            < c.min_visible
        )
    for name, part in (("walls", WALL), ("floor", FLOOR)):
        if (visible & (shape.part == part)).sum() >= c.min_visible:
            parts[name] = float(matched[visible & (shape.part == part)].mean())
    rmse = float(np.sqrt(np.mean(error[matched] ** 2))) if matched.any() else float("nan")
    floor = (shape.part == FLOOR) & (visible | covered)
    floor_seen = float(matched[floor].mean()) if floor.any() else 0.0
    return FitCheck(parts, rmse, count, floor_seen, worst_side, unheld)


SIDES = ("-x", "+x", "-y", "+y")


def _rim_sides(points_bin: np.ndarray, stations: np.ndarray, count: int) -> np.ndarray:
    """(count,) the side (0: -x, 1: +x, 2: -y, 3: +y) of each rim station."""
    half = np.abs(points_bin[:, :2]).max(axis=0)
    along_x = np.abs(points_bin[:, 0]) / half[0] > np.abs(points_bin[:, 1]) / half[1]
    side = np.where(along_x, points_bin[:, 0] > 0, 2 + (points_bin[:, 1] > 0))
    per_station = np.zeros(count, int)
    per_station[stations] = side
    return per_station


def disagreeing_views(
    T_world_bin: np.ndarray,
    size: tuple[float, float, float],
    views: list[View],
    config: LocalizationConfig,
    wall_slope: float = 0.0,
) -> list[str]:
    """A warning for each view whose own depth image disagrees with the fused fit: with
    several cameras, usually a sign that its extrinsic calibration is off."""
    warnings = []
    for i, view in enumerate(views):
        parts = fit_quality(T_world_bin, size, [view], config, wall_slope).parts
        if parts and min(parts.values()) < config.min_confidence:
            scores = ", ".join(f"{k} {v:.0%}" for k, v in parts.items())
            warnings.append(
                f"the views disagree: view {i}'s own depth image puts only {scores} of the "
                "visible bin model on its data; check the cameras' camera_to_world calibration"
            )
    return warnings
