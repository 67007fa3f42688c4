"""A flat surface as the container (table, conveyor, pallet top): the support plane found by
a seeded RANSAC and refined by least squares; the workspace on it from a given pose (its
position and yaw kept, its height and tilt taken from the plane) or, without one, centred on
the plane's data in view with x along the first camera's image x. Same bin-frame convention:
origin on the surface at the workspace's centre, z up; no walls."""

from __future__ import annotations

import numpy as np

from service.core.config import LocalizationConfig, SurfaceConfig
from service.core.errors import BIN_FIT_SUSPECT, BinNotFoundError
from service.core.geometry import invert, make_transform, transform_points
from service.core.scene import View
from service.perception.localization.localize import BinFit, SizeHint
from service.perception.pointcloud import voxel_downsample

RANSAC_CHUNK = 64
"""Plane hypotheses scored at once: bounds the (points x hypotheses) array to a few MB."""
RANSAC_SCORED_POINTS = 4000
"""Points each plane hypothesis is counted on: ranks planes carrying a fifth of the data or
more as well as all the points would, at a fraction of the cost."""


def localize_surface(
    points_world: np.ndarray,
    views: list[View],
    size_hint: SizeHint,
    T_world_prior: np.ndarray | None,
    config: LocalizationConfig,
) -> BinFit:
    """The workspace frame on the support plane. points_world: (N, 3) metres. Raises
    BinNotFoundError when no plane carries enough of the data."""
    c = config.surface
    coarse = voxel_downsample(points_world[:: c.stride], c.voxel_m).points
    if len(coarse) < c.min_points:
        raise BinNotFoundError(
            f"surface not found: only {len(coarse)} points at {c.voxel_m * 100:g} cm "
            "resolution; the depth images show almost nothing"
        )
    on_plane = coarse[ransac_plane(coarse, c.ransac_distance_m, c.ransac_iterations)]
    if len(on_plane) < c.min_plane_share * len(coarse):
        raise BinNotFoundError(
            f"surface not found: the largest plane carries {len(on_plane) / len(coarse):.0%} "
            f"of the data, under the {c.min_plane_share:.0%} a support surface needs"
        )
    centroid = on_plane.mean(axis=0)
    _, _, vt = np.linalg.svd(on_plane - centroid, full_matrices=False)
    up = vt[2] / np.linalg.norm(vt[2])
    camera = views[0].T_world_camera[:3, 3]
    if (camera - centroid) @ up < 0:
        up = -up
    if T_world_prior is not None:
        x = T_world_prior[:3, 0] - (T_world_prior[:3, 0] @ up) * up
        origin = T_world_prior[:3, 3] - ((T_world_prior[:3, 3] - centroid) @ up) * up
    else:
        x = views[0].T_world_camera[:3, 0] - (views[0].T_world_camera[:3, 0] @ up) * up
        origin = centroid
    x /= np.linalg.norm(x)
    T_world_surface = make_transform(np.stack([x, np.cross(up, x), up], axis=1), origin)
    if T_world_prior is None:
        flat = transform_points(invert(T_world_surface), on_plane)[:, :2]
        middle = (np.percentile(flat, 2, axis=0) + np.percentile(flat, 98, axis=0)) / 2
        T_world_surface = T_world_surface @ make_transform(np.eye(3), [*middle, 0.0])
    local = transform_points(invert(T_world_surface), coarse)
    size, measured = _workspace_size(local, size_hint, c)
    inside = (np.abs(local[:, 0]) <= size[0] / 2) & (np.abs(local[:, 1]) <= size[1] / 2)
    count = max(int(inside.sum()), 1)
    below = inside & (local[:, 2] < -c.below_plane_m)
    support = inside & (np.abs(local[:, 2]) <= c.ransac_distance_m)
    confidence = min(1.0 - below.sum() / count, support.sum() / count / c.min_support_share, 1.0)
    warnings = [
        f"workspace {name} measured from the data: {value:.3f} m"
        for name, value, was in zip(("length", "width", "height"), size, measured, strict=True)
        if was
    ]
    if T_world_prior is None:
        warnings.append(
            "surface: no workspace pose given, so the bin frame's x follows the first camera's "
            "image x and its origin the middle of the surface in view"
        )
    if confidence < config.min_confidence:
        raise BinNotFoundError(
            f"surface not found: {below.sum()} of the {inside.sum()} points over the workspace "
            f"lie below the plane found, or too few on it (confidence {confidence:.2f})"
        )
    suspect = confidence < config.suspect_confidence
    if suspect:
        warnings.insert(
            0,
            f"{BIN_FIT_SUSPECT}: the support plane may be wrong (confidence {confidence:.2f}): "
            "data lies below it or little of the workspace is on it",
        )
    rmse = float(np.sqrt(np.mean(local[support, 2] ** 2))) if support.any() else float("nan")
    return BinFit(
        T_world_bin=T_world_surface,
        size_m=size,
        measured=measured,
        wall_slope=0.0,
        fit_quality=confidence,
        part_quality={"surface": float(support.sum() / count)},
        confidence=confidence,
        suspect=suspect,
        rmse_m=rmse,
        visible_model_points=int(support.sum()),
        warnings=warnings,
    )


def ransac_plane(points: np.ndarray, distance_m: float, iterations: int) -> np.ndarray:
    """(N,) bool: the points within `distance_m` of the plane through three of them that has
    the most such points (counted on a seeded sample of them), over `iterations` seeded
    draws. Deterministic, unlike open3d's
    parallel segment_plane, so the same scene always gives the same answer."""
    rng = np.random.default_rng(0)
    triplets = points[rng.integers(0, len(points), (iterations, 3))]
    scored = points[rng.choice(len(points), min(len(points), RANSAC_SCORED_POINTS), False)]
    normals = np.cross(triplets[:, 1] - triplets[:, 0], triplets[:, 2] - triplets[:, 0])
    length = np.linalg.norm(normals, axis=1)
    usable = length > 1e-12
    normals = normals[usable] / length[usable, None]
    offsets = -np.einsum("ij,ij->i", normals, triplets[usable, 0])
    best, best_count = None, -1
    for start in range(0, len(normals), RANSAC_CHUNK):
        chunk = slice(start, start + RANSAC_CHUNK)
        counts = (np.abs(scored @ normals[chunk].T + offsets[chunk]) <= distance_m).sum(axis=0)
        k = int(np.argmax(counts))
        if counts[k] > best_count:
            best, best_count = start + k, int(counts[k])
    if best is None:
        return np.zeros(len(points), bool)
    return np.abs(points @ normals[best] + offsets[best]) <= distance_m


def _workspace_size(
    local: np.ndarray, size_hint: SizeHint, c: SurfaceConfig
) -> tuple[tuple[float, float, float], tuple[bool, bool, bool]]:
    """The given (length, width, height), the missing parts measured: the extent of the data
    on the surface, and the tallest part plus a margin."""
    near = np.abs(local[:, 2]) <= c.ransac_distance_m
    extent = np.percentile(local[near, :2], 98, axis=0) - np.percentile(local[near, :2], 2, axis=0)
    above = local[:, 2] > c.ransac_distance_m
    tallest = float(np.percentile(local[above, 2], 99)) if above.sum() > 10 else 0.0
    measured_values = (
        float(extent[0]),
        float(extent[1]),
        max(tallest + c.height_margin_m, c.min_height_m),
    )
    size = tuple(
        float(g) if g is not None else m for g, m in zip(size_hint, measured_values, strict=True)
    )
    return size, tuple(g is None for g in size_hint)
