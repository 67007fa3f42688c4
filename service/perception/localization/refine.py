"""Refinement of a first pose: point-to-plane ICP (open3d) of the data near the bin model onto
the model, and the sides the caller left unknown measured from the inner wall faces or, where a
wall's inside is not seen, from the rim's inner edge."""

from __future__ import annotations

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from service.core.config import LocalizationConfig
from service.core.geometry import (
    in_box,
    invert,
    make_transform,
    rotate_vectors,
    transform_points,
    transformed_axis,
)
from service.perception.localization.bin_model import BinModel, bin_model

Size = tuple[float, float, float]


def near_model(
    points: np.ndarray, T_world_bin: np.ndarray, size: Size, margin_m: float, wall_band_m: float
) -> np.ndarray:
    """(N,) bool: points within `margin_m` of the rim or of the top `wall_band_m` of the inner
    walls of a bin at a pose. Only the points inside the world-axis box around that region are
    taken to the bin frame (most of a scene's cloud lies elsewhere), their height first."""
    L, W, H = size
    corners = np.array(
        [[sx * (L / 2 + margin_m), sy * (W / 2 + margin_m), z] for sx in (-1, 1) for sy in (-1, 1)
         for z in (H - wall_band_m - margin_m, H + margin_m)]
    )  # fmt: skip
    world = transform_points(T_world_bin, corners)
    low, high = world.min(axis=0), world.max(axis=0)
    near = np.zeros(len(points), bool)
    boxed = in_box(points, low, high)
    T_bin_world = invert(T_world_bin)
    z = transformed_axis(T_bin_world, points[boxed], 2)  # the height first: it cuts the most
    height_ok = (z > H - wall_band_m - margin_m) & (z < H + margin_m)
    boxed, z = boxed[height_ok], z[height_ok]
    banded = points[boxed]
    ax = np.abs(transformed_axis(T_bin_world, banded, 0))
    ay = np.abs(transformed_axis(T_bin_world, banded, 1))
    inside_xy = (ax < L / 2 + margin_m) & (ay < W / 2 + margin_m)
    near_wall = (np.abs(ax - L / 2) < margin_m) | (np.abs(ay - W / 2) < margin_m)
    near_rim = np.abs(z - H) < margin_m
    near[boxed] = inside_xy & (near_wall | near_rim)
    return near


def icp_target(
    points: np.ndarray,
    normals: np.ndarray,
    T_world_bin: np.ndarray,
    size: Size,
    config: LocalizationConfig,
    wall_slope: float = 0.0,
) -> np.ndarray:
    """(N,) bool: the data that could be the box model, near a model point and facing the same
    way, so the outer face of a wall is not mistaken for its inner face."""
    shape = bin_model(size, config.rim_width_m, config.model, wall_slope=wall_slope)
    return model_target(points, normals, T_world_bin, shape, config)


def model_target(
    points: np.ndarray,
    normals: np.ndarray,
    T_world_bin: np.ndarray,
    shape: BinModel,
    config: LocalizationConfig,
) -> np.ndarray:
    """(N,) bool: the data that could be a model of the container (a box model or a mesh's
    samples) at a pose, as `icp_target` says."""
    model = transform_points(T_world_bin, shape.points)
    model_normals = rotate_vectors(T_world_bin, shape.normals)
    reach = min(
        config.refine.target_max_distance_m,
        config.refine.target_max_height_share * float(shape.points[:, 2].max()),
    )
    distance, nearest = cKDTree(model).query(points, distance_upper_bound=reach)
    close = np.isfinite(distance)
    agree = np.zeros(len(points), bool)
    facing = np.einsum("ij,ij->i", normals[close], model_normals[nearest[close]])
    agree[close] = facing > config.refine.target_min_normal_cos
    return agree


def icp(
    T_world_bin: np.ndarray,
    size: Size,
    data: np.ndarray,
    config: LocalizationConfig,
    wall_slope: float = 0.0,
    distances_m: tuple[float, ...] | None = None,
) -> np.ndarray:
    """Point-to-plane ICP, coarse to fine correspondence distances (`distances_m`, else the
    configured ones).

    The data moves onto the model, not the reverse, so the planes are the model's exact ones
    (normals estimated on a thin rim lean towards its walls and would tilt the fit).
    """
    shape = bin_model(size, config.rim_width_m, config.model, wall_slope=wall_slope)
    return icp_to_model(T_world_bin, shape, data, config, distances_m)


def level_on_floor(
    T_world_bin: np.ndarray, size: Size, points: np.ndarray, config: LocalizationConfig
) -> np.ndarray:
    """The pose tilted (and raised) so that its floor lies on the floor data seen inside it:
    ICP fits the rim and the tops of the walls, which hold a shallow tray's tilt loosely, while
    the floor around the parts holds it firmly. Left as it is when too little floor is seen or
    the correction would be large (then the floor data is something else)."""
    c = config.refine
    L, W, _ = size
    boxed = _near_floor(points, T_world_bin, size, c.level_band_m)
    p = transform_points(invert(T_world_bin), boxed)
    on = (
        (np.abs(p[:, 0]) < L / 2 - c.level_inset_m)
        & (np.abs(p[:, 1]) < W / 2 - c.level_inset_m)
        & (np.abs(p[:, 2]) < c.level_band_m)
    )
    for _ in range(2):
        if on.sum() < c.level_min_points:
            return T_world_bin
        A = np.c_[p[on, 0], p[on, 1], np.ones(on.sum())]
        plane = np.linalg.lstsq(A, p[on, 2], rcond=None)[0]
        residual = np.abs(np.c_[p[:, 0], p[:, 1], np.ones(len(p))] @ plane - p[:, 2])
        on &= residual < c.level_inlier_m
    normal = np.array([-plane[0], -plane[1], 1.0])
    normal /= np.linalg.norm(normal)
    if np.arccos(normal[2]) > c.level_max_rad:
        return T_world_bin
    axis = np.cross([0.0, 0.0, 1.0], normal)
    if np.linalg.norm(axis) < 1e-12:
        return T_world_bin @ make_transform(np.eye(3), [0.0, 0.0, plane[2]])
    R = Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.arccos(normal[2])).as_matrix()
    return T_world_bin @ make_transform(R, [0.0, 0.0, plane[2]])


def _near_floor(
    points: np.ndarray, T_world_bin: np.ndarray, size: Size, band_m: float
) -> np.ndarray:
    """The points inside the world-axis box around a bin's floor, `band_m` above and below it
    (a cheap first cut before the transform to the bin frame)."""
    L, W, _ = size
    corners = np.array(
        [
            [sx * L / 2, sy * W / 2, sz * band_m]
            for sx in (-1, 1)
            for sy in (-1, 1)
            for sz in (-1, 1)
        ]
    )
    world = transform_points(T_world_bin, corners)
    low, high = world.min(axis=0), world.max(axis=0)
    return points[in_box(points, low, high)]


def held_axes(
    normals: np.ndarray, T_world_bin: np.ndarray, config: LocalizationConfig
) -> np.ndarray:
    """(3,) bool: the bin-frame axes (x, y) along which no fitted data holds the bin: too few
    points face along the axis (no wall seen across it, as when one end is out of view and the
    other seen edge-on), so ICP's move along it is not to be trusted blindly."""
    along_bin = rotate_vectors(invert(T_world_bin), normals)
    facing = np.abs(along_bin) > config.refine.axis_facing_cos
    held = facing.sum(axis=0) < config.refine.min_axis_points
    held[2] = False
    return held


def hold(T_fitted: np.ndarray, T_first: np.ndarray, held: np.ndarray) -> np.ndarray:
    """The fitted pose with its position along the `held` bin-frame axes of the first pose."""
    if not held.any():
        return T_fitted
    moved = T_first[:3, :3].T @ (T_fitted[:3, 3] - T_first[:3, 3])
    moved[held] = 0.0
    T = T_fitted.copy()
    T[:3, 3] = T_first[:3, 3] + T_first[:3, :3] @ moved
    return T


def icp_to_model(
    T_world_bin: np.ndarray,
    shape: BinModel,
    data: np.ndarray,
    config: LocalizationConfig,
    distances_m: tuple[float, ...] | None = None,
) -> np.ndarray:
    """`icp` onto any model of the container (a box model or a mesh's samples)."""
    refine = config.refine
    model = o3d.geometry.PointCloud(
        o3d.utility.Vector3dVector(transform_points(T_world_bin, shape.points))
    )
    model.normals = o3d.utility.Vector3dVector(rotate_vectors(T_world_bin, shape.normals))
    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(data))
    estimation = o3d.pipelines.registration.TransformationEstimationPointToPlane()
    D = np.eye(4)
    for distance in refine.icp_distances_m if distances_m is None else distances_m:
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


def wall_slope(
    points: np.ndarray,
    normals: np.ndarray,
    T_world_bin: np.ndarray,
    size: Size,
    config: LocalizationConfig,
) -> float:
    """How far the inner walls lean out per metre of height (0: vertical), from the data
    facing into the bin near a pose's walls: per wall, the median inward offset in each depth
    band below the rim, and the slope of a line through them; the median over the walls seen.
    A shift or turn of the pose moves the offsets along a wall, not their change with depth, so
    a rough first pose measures it as well as the right one."""
    c = config.refine
    p = transform_points(invert(T_world_bin), points)
    n = rotate_vectors(invert(T_world_bin), normals)
    L, W, H = size
    band = min(config.model.wall_band_m, config.model.wall_band_max_share * H)
    depth = H - p[:, 2]
    bands = np.arange(0.0, band + 1e-9, c.slope_band_m)
    slopes, weights = [], []
    for axis, half, other in ((0, L / 2, W / 2), (1, W / 2, L / 2)):
        spanned = np.abs(p[:, 1 - axis]) < other - c.wall_span_inset_m
        for sign in (-1.0, 1.0):
            inward = half - sign * p[:, axis]
            on = (
                spanned
                & (np.abs(inward) < c.slope_search_m)
                & (depth > 0)
                & (depth < band)
                & (-sign * n[:, axis] > c.wall_face_min_normal_cos)
            )
            k = np.digitize(depth[on], bands)
            rows = [
                (np.median(depth[on][k == b]), np.median(inward[on][k == b]))
                for b in np.unique(k)
                if (k == b).sum() >= c.min_slope_band_points
            ]
            if len(rows) >= 3:
                d, x = np.array(rows).T
                slopes.append(np.polyfit(d, x, 1)[0])
                weights.append(on.sum())
    if not slopes:
        return 0.0
    order = np.argsort(slopes)
    middle = order[np.searchsorted(np.cumsum(np.array(weights)[order]), sum(weights) / 2)]
    return float(np.clip(slopes[middle], 0.0, c.max_wall_slope))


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
