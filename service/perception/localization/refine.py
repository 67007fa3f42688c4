"""Refinement of a first pose: point-to-plane ICP (open3d) of the data near the bin model onto
the model, and the sides the caller left unknown measured from the inner wall faces or, where a
wall's inside is not seen, from the rim's inner edge."""

from __future__ import annotations

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from service.core.config import LocalizationConfig
from service.core.geometry import invert, make_transform, rotate_vectors, transform_points
from service.perception.localization.bin_model import bin_model

Size = tuple[float, float, float]


def near_model(
    points: np.ndarray, T_world_bin: np.ndarray, size: Size, margin_m: float, wall_band_m: float
) -> np.ndarray:
    """(N,) bool: points within `margin_m` of the rim or of the top `wall_band_m` of the inner
    walls of a bin at a pose."""
    L, W, H = size
    p = transform_points(invert(T_world_bin), points)
    ax, ay = np.abs(p[:, 0]), np.abs(p[:, 1])
    inside_xy = (ax < L / 2 + margin_m) & (ay < W / 2 + margin_m)
    near_wall = (np.abs(ax - L / 2) < margin_m) | (np.abs(ay - W / 2) < margin_m)
    height_ok = (p[:, 2] > H - wall_band_m - margin_m) & (p[:, 2] < H + margin_m)
    near_rim = np.abs(p[:, 2] - H) < margin_m
    return inside_xy & height_ok & (near_wall | near_rim)


def icp_target(
    points: np.ndarray,
    normals: np.ndarray,
    T_world_bin: np.ndarray,
    size: Size,
    config: LocalizationConfig,
) -> np.ndarray:
    """The data that could be the model (M, 3): near a model point and facing the same way, so
    the outer face of a wall is not mistaken for its inner face."""
    shape = bin_model(size, config.rim_width_m, config.model)
    model = transform_points(T_world_bin, shape.points)
    model_normals = rotate_vectors(T_world_bin, shape.normals)
    distance, nearest = cKDTree(model).query(
        points, distance_upper_bound=config.refine.target_max_distance_m
    )
    close = np.isfinite(distance)
    agree = np.zeros(len(points), bool)
    facing = np.einsum("ij,ij->i", normals[close], model_normals[nearest[close]])
    agree[close] = facing > config.refine.target_min_normal_cos
    return points[agree]


def icp(
    T_world_bin: np.ndarray, size: Size, data: np.ndarray, config: LocalizationConfig
) -> np.ndarray:
    """Point-to-plane ICP, coarse to fine correspondence distances.

    The data moves onto the model, not the reverse, so the planes are the model's exact ones
    (normals estimated on a thin rim lean towards its walls and would tilt the fit).
    """
    refine = config.refine
    shape = bin_model(size, config.rim_width_m, config.model)
    model = o3d.geometry.PointCloud(
        o3d.utility.Vector3dVector(transform_points(T_world_bin, shape.points))
    )
    model.normals = o3d.utility.Vector3dVector(rotate_vectors(T_world_bin, shape.normals))
    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(data))
    estimation = o3d.pipelines.registration.TransformationEstimationPointToPlane()
    D = np.eye(4)
    for distance in refine.icp_distances_m:
        result = o3d.pipelines.registration.registration_icp(
            source,
            model,
            distance,
            D,
            estimation,
            o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=refine.icp_iterations),
        )
        if len(result.correspondence_set) < refine.icp_min_correspondences:
            break
        D = np.asarray(result.transformation)
    return invert(D) @ T_world_bin


def measure_walls(
    T_world_bin: np.ndarray,
    size: Size,
    measured: tuple[bool, bool, bool],
    points: np.ndarray,
    normals: np.ndarray,
    config: LocalizationConfig,
) -> tuple[np.ndarray, Size, list[str]]:
    """Refine the measured length/width side by side: where the inner face of a wall is seen,
    its median position; else the inner edge of the rim there (a tilted camera sees the rim of
    the near wall but not its inner face)."""
    c = config.refine
    T_bin_world = invert(T_world_bin)
    p = transform_points(T_bin_world, points)
    n = rotate_vectors(T_bin_world, normals)
    L, W, H = size
    half = [L / 2, W / 2]
    sides = [[-L / 2, L / 2], [-W / 2, W / 2]]
    warnings = []
    for axis, name in ((0, "length"), (1, "width")):
        if not measured[axis]:
            continue
        spanned = np.abs(p[:, 1 - axis]) < half[1 - axis] - c.wall_span_inset_m
        for k, sign in enumerate((-1.0, 1.0)):
            offset = sign * p[:, axis] - half[axis]
            face = (
                spanned
                & (np.abs(offset) < c.wall_face_band_m)
                & (p[:, 2] > H - config.model.wall_band_m)
                & (p[:, 2] < H - c.wall_face_below_rim_m)
                & (-sign * n[:, axis] > c.wall_face_min_normal_cos)
            )
            rim = (
                spanned
                & (offset > -c.rim_edge_inside_m)
                & (offset < c.rim_edge_outside_m)
                & (np.abs(p[:, 2] - H) < c.rim_edge_height_m)
            )
            if face.sum() >= c.min_wall_face_points:
                sides[axis][k] = float(np.median(p[face, axis]))
            elif rim.sum() >= c.min_rim_edge_points:
                edge = np.percentile(offset[rim], c.rim_edge_percentile)
                sides[axis][k] = sign * (half[axis] + float(edge))
            else:
                warnings.append(
                    f"the bin's {'-+'[k]}{'xy'[axis]} side is not visible: its "
                    f"{name} is measured from the rim search only (about 1 cm)"
                )
    shift = np.array([sum(sides[0]) / 2, sum(sides[1]) / 2, 0.0])
    T = T_world_bin @ make_transform(np.eye(3), shift)
    new = (sides[0][1] - sides[0][0], sides[1][1] - sides[1][0], H)
    return T, tuple(float(v) for v in new), warnings
