"""Non-learned grasp scorers: the baseline the learned models are measured against, and the
service's fallback when no model is there. Arrays in, arrays out; bin frame, metres.

- Suction: surface flatness. Within the cup's radius the points lie on a plane, facing up
  within reach, off the bin floor, high in the pile.
- Gripper: a local height peak with finger clearance. For each of the 16 closing directions,
  the point is the top of what is around it, and two fingers placed either side of it, at
  some opening up to the maximum, reach down far enough without touching anything; high in
  the pile.
- Hybrid: a network's scores times the baseline's (the `hybrid` scorer policy).
- Weights: towards the top of the pile (every score), and for the gripper down where the
  cloud around a grasp stands above it (overshadowed; applied by the service's detector).
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import maximum_filter

from service.core.config import (
    OVERSHADOW_CELL_M,
    OVERSHADOW_RADIUS_M,
    OVERSHADOW_SCALE_M,
    PILE_TOP_WEIGHT_ON_FLOOR,
    SuctionCup,
    TwoFingerGripper,
)
from service.grasping.grasp_geometry import cup_patches
from service.grasping.gripper_angles import GRIPPER_ANGLES, closing_direction, gripper_angle_rad
from service.perception.heightmap import (
    HeightmapGrid,
    heightmap,
    occupancy_heightmap,
    sample_nearest,
)


def suction_scores(
    points_bin: np.ndarray,
    normals_bin: np.ndarray,
    query: np.ndarray,
    cup: SuctionCup,
    neighbours: int = 96,
    flatness_m: float = 0.001,
) -> np.ndarray:
    """(M,) score in [0, 1] of the points `query` (indices into the (N, 3) cloud): how flat
    the surface is under the cup — exp(-(rms / flatness_m)^2), rms the distance from their
    best-fit plane of all points within the cup's radius seen from above, whatever their
    height (so a face's edge, with the lower surface beside it, is not flat; the pipeline's 5 cm
    normals are too smooth to vary at the cup's scale) — times reachability (normal within the
    cup's tilt) and pile_top_weight. Zero on the bin floor (within 5 mm of it) and
    where under 8 points support the fit."""
    patch = cup_patches(points_bin, points_bin[query], cup.diameter_m / 2, neighbours)
    rms = patch.rms_m
    flat = np.exp(-((np.where(np.isfinite(rms), rms, 0.0) / flatness_m) ** 2))
    reachable = normals_bin[query, 2] >= np.cos(cup.max_tilt_rad)
    z = points_bin[query, 2]
    on_top = pile_top_weight(z, float(points_bin[:, 2].max()))
    return np.where(reachable & (z > 0.005) & (patch.count >= 8), flat * on_top, 0.0)


def hybrid_scores(network_scores: np.ndarray, baseline_scores: np.ndarray) -> np.ndarray:
    """(M,) or (16, M): a network's raw scores times the baseline's on the same points (and
    angles). The baseline is zero where the geometry rules the tool out (not a local top or no
    room for the fingers; a cup out of reach or on the floor) and small where it fits badly, and
    carries the pile-top weight; the network ranks what is left by what it learned of parts.
    On the val split this lifted the gripper's top-1 above both alone (docs/training.md,
    Hybrid scorers)."""
    return network_scores * baseline_scores


def pile_top_weight(z_m: np.ndarray, top_m: float) -> np.ndarray:
    """(...,) weight of grasps at heights `z_m` above the floor: PILE_TOP_WEIGHT_ON_FLOOR on
    the floor rising linearly to 1 at `top_m`, the pile's highest point (what lies under
    others is often pinned)."""
    floor = PILE_TOP_WEIGHT_ON_FLOOR
    return floor + (1.0 - floor) * np.asarray(z_m) / max(top_m, 1e-6)


def gripper_scores(
    points_bin: np.ndarray,
    query: np.ndarray,
    bin_size_m: tuple[float, float, float],
    gripper: TwoFingerGripper,
    n: int = GRIPPER_ANGLES,
    resolution_m: float = 0.002,
) -> np.ndarray:
    """(n, M) score in [0, 1] per closing angle of the points `query`: how far (as a fraction
    of the finger depth) two fingers either side of the point reach below it without touching
    anything, at the best opening up to the maximum, times pile_top_weight; zero unless the
    point is the local top (nothing within 5 mm of it stands more than 3 mm higher). Unseen
    cells count as occupied."""
    grid, height = occupancy_heightmap(points_bin, bin_size_m, resolution_m)
    return gripper_scores_on(grid, height, points_bin[query], gripper, n)


def gripper_scores_on(
    grid: HeightmapGrid,
    height: np.ndarray,
    p: np.ndarray,
    gripper: TwoFingerGripper,
    n: int = GRIPPER_ANGLES,
) -> np.ndarray:
    """gripper_scores of the (M, 3) points `p` on an occupancy heightmap already made
    (service.perception.heightmap.occupancy_heightmap)."""
    resolution_m = grid.resolution_m
    around = maximum_filter(np.where(np.isinf(height), -np.inf, height), size=5)
    uv = grid.to_pixel(p[:, :2])
    peak = np.flatnonzero(p[:, 2] >= sample_nearest(around, uv) - 0.003)
    top, uv = p[peak, 2], uv[peak]  # the rest score zero: measured only here

    t, w = gripper.finger_thickness_m, gripper.finger_width_m
    along = np.linspace(-t / 2, t / 2, 3)
    across = np.linspace(-w / 2, w / 2, 5)
    openings = np.linspace(0.02, gripper.max_opening_m, 4)
    half = n // 2 if n % 2 == 0 else n
    scores = np.zeros((half, len(p)))
    for k in range(half):
        d3 = closing_direction(float(gripper_angle_rad(k, n)))
        d = np.array([d3[0], -d3[1]]) / resolution_m  # pixel axes: v grows along -y
        q = np.array([d[1], -d[0]])  # across the closing, pixels per metre
        offsets = along[:, None, None] * d + across[None, :, None] * q  # (3, 5, 2)
        best = np.zeros(len(peak))
        for opening in openings:
            reach = np.full(len(peak), np.inf)
            for side in (-1.0, 1.0):
                centre = uv + side * (opening / 2 + t / 2) * d
                footprint = centre[:, None, None, :] + offsets[None]
                reach = np.minimum(reach, top - sample_nearest(height, footprint).max(axis=(1, 2)))
            depth = np.clip(reach, 0.0, gripper.finger_depth_m) / gripper.finger_depth_m
            best = np.maximum(best, np.where(reach >= gripper.min_depth_m, depth, 0.0))
        scores[k, peak] = best
    scores *= pile_top_weight(p[:, 2], float(np.max(height[np.isfinite(height)], initial=0.0)))
    return np.concatenate([scores, scores]) if half != n else scores


def overshadow_m(
    points_bin: np.ndarray,
    query_bin: np.ndarray,
    bin_size_m: tuple[float, float, float],
    radius_m: float,
    cell_m: float,
) -> np.ndarray:
    """(M,) metres by which the highest point of the cloud within `radius_m` of each query
    point (a square of `cell_m` cells, seen from above) stands above it: 0 on a local top,
    large for a part with another lying over it. points_bin (N, 3), query_bin (M, 3)."""
    grid = HeightmapGrid(bin_size_m[0], bin_size_m[1], cell_m)
    top, _ = heightmap(points_bin, np.zeros_like(points_bin), grid)
    reach = 2 * int(np.ceil(radius_m / cell_m)) + 1
    around = maximum_filter(
        np.nan_to_num(top, nan=-np.inf), size=reach, mode="constant", cval=-np.inf
    )
    return np.maximum(sample_nearest(around, grid.to_pixel(query_bin[:, :2])) - query_bin[:, 2], 0)


def overshadow_weight(
    points_bin: np.ndarray, query_bin: np.ndarray, bin_size_m: tuple[float, float, float]
) -> np.ndarray:
    """(M,) in (0, 1]: exp(-overshadow_m / OVERSHADOW_SCALE_M) within OVERSHADOW_RADIUS_M, 1 on
    a local top."""
    above = overshadow_m(points_bin, query_bin, bin_size_m, OVERSHADOW_RADIUS_M, OVERSHADOW_CELL_M)
    return np.exp(-above / OVERSHADOW_SCALE_M)
