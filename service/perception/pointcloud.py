"""Point-cloud primitives: voxel downsampling, outlier removal, normals. Arrays in, arrays out.

Points are (N, 3) float arrays in metres, colours (N, 3) float in 0..1, normals (N, 3) unit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

MAX_NORMAL_GRID_CELLS = 4_000_000
"""Above this many grid cells (large extents), `estimate_normals` coarsens its cells."""
KNN_WORKERS = -1
"""Threads of the outlier filter's k-d tree search (-1: every core). scipy's search leaves
Python's GIL; open3d's filter held it for its whole run (50-130 ms on the bundled and real
scenes), which stalled the server's event loop and the other worker's request."""


@dataclass(frozen=True)
class Voxelized:
    """Result of `voxel_downsample`: one point per occupied voxel."""

    points: np.ndarray
    """(M, 3) mean position of the points in each voxel."""
    colors: np.ndarray | None
    """(M, 3) mean colour, or None."""
    view_ids: np.ndarray | None
    """(M,) int: the view of the first input point in the voxel, or None."""


def voxel_downsample(
    points: np.ndarray,
    voxel_m: float,
    colors: np.ndarray | None = None,
    view_ids: np.ndarray | None = None,
) -> Voxelized:
    """Average points (and colours) per cubic voxel of side `voxel_m`; keep a view id per voxel."""
    if len(points) == 0:
        return Voxelized(
            points[:0],
            None if colors is None else colors[:0],
            None if view_ids is None else view_ids[:0],
        )
    inverse, first, counts = _voxel_groups(points, voxel_m)
    means = _group_mean(points, inverse, counts)
    return Voxelized(
        points=means,
        colors=None if colors is None else _group_mean(colors, inverse, counts),
        view_ids=None if view_ids is None else view_ids[first],
    )


def _voxel_groups(points: np.ndarray, cell_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N,) each point's voxel, (M,) the first point in each voxel, (M,) points per voxel;
    voxels in the order of their linear key. What np.unique returns, from one unstable sort:
    its `return_index` sorts stably (a merge sort), three times slower on these keys."""
    keys = np.floor(points / cell_m).astype(np.int64)
    keys -= keys.min(axis=0)
    dims = keys.max(axis=0) + 1
    linear = (keys[:, 0] * dims[1] + keys[:, 1]) * dims[2] + keys[:, 2]
    order = np.argsort(linear)
    ordered = linear[order]
    starts_group = np.empty(len(linear), dtype=bool)
    starts_group[0] = True
    np.not_equal(ordered[1:], ordered[:-1], out=starts_group[1:])
    starts = np.flatnonzero(starts_group)
    inverse = np.empty(len(linear), dtype=np.intp)
    inverse[order] = np.cumsum(starts_group) - 1
    first = np.minimum.reduceat(order, starts)
    counts = np.diff(np.append(starts, len(linear)))
    return inverse, first, counts


def _group_mean(values: np.ndarray, inverse: np.ndarray, counts: np.ndarray) -> np.ndarray:
    sums = np.stack(
        [np.bincount(inverse, weights=values[:, j], minlength=len(counts)) for j in range(3)],
        axis=1,
    )
    return (sums / counts[:, None]).astype(values.dtype)


def outlier_masks(
    points: np.ndarray, neighbors: int, std_ratio: float, floor_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """(N,) bool inliers of the statistical filter: mean distance to the `neighbors` nearest
    points (the point itself the first of them) under the cloud's average of it plus
    `std_ratio` standard deviations, as open3d's (the same mask on the bundled and real
    scenes); and (N,) bool the points it removes whose mean distance is still under `floor_m`
    (metres): an edge or a thin part on a clean cloud, not a stray reading. One search."""
    if len(points) <= neighbors:
        return np.ones(len(points), dtype=bool), np.zeros(len(points), dtype=bool)
    mean, cut = neighbour_distance_cut(points, neighbors, std_ratio)
    inliers = mean < cut
    return inliers, ~inliers & (mean < floor_m)


def neighbour_distance_cut(
    points: np.ndarray, neighbors: int, std_ratio: float
) -> tuple[np.ndarray, float]:
    """The statistical filter's measure: (N,) each point's mean distance (metres) to its
    `neighbors` nearest points (itself the first of them), and the cut, their average plus
    `std_ratio` standard deviations. Needs more than `neighbors` points."""
    tree = cKDTree(points, balanced_tree=False, compact_nodes=False)
    distances, _ = tree.query(points, k=neighbors, workers=KNN_WORKERS)
    mean = distances.mean(axis=1)
    return mean, float(mean.mean() + std_ratio * mean.std(ddof=1))


def estimate_normals(
    points: np.ndarray,
    radius_m: float = 0.05,
    cell_m: float = 0.01,
    viewpoints: np.ndarray | None = None,
) -> np.ndarray:
    """(N, 3) unit normals from the covariance of all points within `radius_m`.

    The neighbourhood of a point is every point in the `cell_m` grid cells whose centres lie
    within `radius_m` of its own cell's centre: the moments of each cell are summed over that
    ball of cells (`ball_sums`), so the cost grows with the occupied cells, not the points (a
    direct radius search at 2 mm density and 5 cm takes seconds). Clouds too large for
    MAX_NORMAL_GRID_CELLS get coarser cells. Normals face `viewpoints`
    ((3,) or (N, 3)), i.e. out of the surface towards the camera that saw it; else +z.
    """
    if len(points) == 0:
        return np.zeros((0, 3))
    origin = points.min(axis=0)
    extent = points.max(axis=0) - origin + 2 * radius_m
    cell_m = max(cell_m, float(np.cbrt(np.prod(extent) / MAX_NORMAL_GRID_CELLS)))
    r_cells = int(np.floor(radius_m / cell_m + 1e-9))
    rel = points - origin
    cells = np.floor(rel / cell_m).astype(np.int64)
    dims = cells.max(axis=0) + 1
    linear = np.ravel_multi_index(cells.T, dims)
    occupied, inverse = np.unique(linear, return_inverse=True)

    # Moments per cell: count, sum of coordinates, sum of their products (10 channels).
    x, y, z = rel.T
    channels = [np.ones_like(x), x, y, z, x * x, x * y, x * z, y * y, y * z, z * z]
    per_cell = np.stack(
        [np.bincount(inverse, weights=c, minlength=len(occupied)) for c in channels], axis=1
    )
    m = ball_sums(per_cell, np.unravel_index(occupied, dims), dims, r_cells).T

    n = np.maximum(m[0], 1.0)
    mean = m[1:4] / n
    sxx, sxy, sxz, syy, syz, szz = m[4:10] / n
    cov = np.empty((len(occupied), 3, 3))
    cov[:, 0, 0] = sxx - mean[0] * mean[0]
    cov[:, 0, 1] = cov[:, 1, 0] = sxy - mean[0] * mean[1]
    cov[:, 0, 2] = cov[:, 2, 0] = sxz - mean[0] * mean[2]
    cov[:, 1, 1] = syy - mean[1] * mean[1]
    cov[:, 1, 2] = cov[:, 2, 1] = syz - mean[1] * mean[2]
    cov[:, 2, 2] = szz - mean[2] * mean[2]
    _, vectors = np.linalg.eigh(cov)
    normals = vectors[:, :, 0][inverse]
    return orient_normals(points, normals, viewpoints)


def ball_sums(
    values: np.ndarray, cells: tuple[np.ndarray, ...], dims: np.ndarray, r: int
) -> np.ndarray:
    """(K, C) for each of K occupied grid cells, the sum of the (K, C) `values` of every
    occupied cell within a ball of `r` cells around it (centre to centre, the boundary in).

    `cells`: three (K,) index arrays into a grid of shape `dims`, each cell once. The values
    are laid on a dense grid and summed up each column (z); a ball is then, for each of its
    (dx, dy) columns, the difference of two running sums, read only at the occupied cells:
    about 2 pi r^2 look-ups per cell, and memory of one grid of C channels."""
    shape = (int(dims[0]) + 2 * r, int(dims[1]) + 2 * r, int(dims[2]) + 2 * r + 1)
    grid = np.zeros((*shape, values.shape[1]))
    centre = np.ravel_multi_index((cells[0] + r, cells[1] + r, cells[2] + r + 1), shape)
    flat = grid.reshape(-1, values.shape[1])
    flat[centre] = values
    np.cumsum(grid, axis=2, out=grid)  # running sums up each column, from an empty cell
    offsets = np.arange(-r, r + 1)
    dx, dy = (d.ravel() for d in np.meshgrid(offsets, offsets, indexing="ij"))
    inside = dx**2 + dy**2 <= r * r
    dx, dy = dx[inside], dy[inside]
    half = np.floor(np.sqrt(r * r - dx**2 - dy**2) + 1e-9).astype(np.int64)
    column = (dx * shape[1] + dy) * shape[2]
    total = np.zeros_like(values, dtype=np.float64)
    for top, bottom in zip(column + half, column - half - 1, strict=True):
        total += np.take(flat, centre + top, axis=0)  # take: a third faster than flat[...]
        total -= np.take(flat, centre + bottom, axis=0)
    return total


def orient_normals(
    points: np.ndarray, normals: np.ndarray, viewpoints: np.ndarray | None
) -> np.ndarray:
    """Flip normals to face their viewpoints ((3,) or (N, 3)); without one, to face +z."""
    if viewpoints is None:
        facing = normals[:, 2]
    else:
        facing = np.einsum("ij,ij->i", normals, np.broadcast_to(viewpoints, points.shape) - points)
    return np.where(facing[:, None] < 0, -normals, normals)


def nearby_normals(
    points: np.ndarray, radius_m: float, max_nn: int, viewpoint: np.ndarray | None = None
) -> np.ndarray:
    """(N, 3) normals from at most `max_nn` neighbours within `radius_m` (open3d), for coarse
    clouds where speed matters more than a fixed neighbourhood. open3d holds the GIL meanwhile
    (20 ms on the bundled sample's coarse cloud); scipy's tree, which leaves it, took twice
    as long with the covariances in numpy."""
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius_m, max_nn))
    return orient_normals(points, np.asarray(cloud.normals), viewpoint)
