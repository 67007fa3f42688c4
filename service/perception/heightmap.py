"""The orthographic heightmap of the bin: a top view of the bin-frame cloud on a regular grid.

Pixel (u, v): u (column) along the bin's +x, v (row) along its -y, so the image looks down on
the bin with x to the right; pixel centres at x = -L/2 + (u + 0.5) r, y = W/2 - (v + 0.5) r.
The paper annotates gripper grasps on this image and its FCN baseline runs on it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import maximum_filter


@dataclass(frozen=True)
class HeightmapGrid:
    """A grid over the bin's inner footprint, optionally with a margin around it."""

    length_m: float
    width_m: float
    resolution_m: float = 0.002
    margin_m: float = 0.0

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols)."""
        rows = round((self.width_m + 2 * self.margin_m) / self.resolution_m)
        cols = round((self.length_m + 2 * self.margin_m) / self.resolution_m)
        return rows, cols

    def to_pixel(self, xy_bin: np.ndarray) -> np.ndarray:
        """(..., 2) bin x, y metres -> (..., 2) continuous (u, v) pixels."""
        r = self.resolution_m
        u = (xy_bin[..., 0] + self.length_m / 2 + self.margin_m) / r - 0.5
        v = (self.width_m / 2 + self.margin_m - xy_bin[..., 1]) / r - 0.5
        return np.stack([u, v], axis=-1)

    def to_bin(self, uv: np.ndarray) -> np.ndarray:
        """(..., 2) continuous (u, v) pixels -> (..., 2) bin x, y metres."""
        r = self.resolution_m
        x = (uv[..., 0] + 0.5) * r - self.length_m / 2 - self.margin_m
        y = self.width_m / 2 + self.margin_m - (uv[..., 1] + 0.5) * r
        return np.stack([x, y], axis=-1)

    def centres(self) -> np.ndarray:
        """(rows, cols, 2) bin x, y of every pixel centre."""
        rows, cols = self.shape
        v, u = np.mgrid[0:rows, 0:cols].astype(np.float64)
        return self.to_bin(np.stack([u, v], axis=-1))


def heightmap(
    points_bin: np.ndarray, colors: np.ndarray, grid: HeightmapGrid
) -> tuple[np.ndarray, np.ndarray]:
    """Highest point per pixel: (rows, cols) float32 height in metres (NaN where no point
    falls) and (rows, cols, 3) float32 colour in [0, 1] of that point (0 where none).

    points_bin: (N, 3) metres in the bin frame; colors: (N, 3) in [0, 1].
    """
    rows, cols = grid.shape
    uv = np.floor(grid.to_pixel(points_bin[:, :2]) + 0.5).astype(np.int64)
    inside = np.flatnonzero(
        (uv[:, 0] >= 0) & (uv[:, 0] < cols) & (uv[:, 1] >= 0) & (uv[:, 1] < rows)
    )
    z = points_bin[inside, 2]
    cell = uv[inside, 1] * cols + uv[inside, 0]
    top = np.full(rows * cols, -np.inf)
    np.maximum.at(top, cell, z)
    at_top = np.flatnonzero(z == top[cell])
    winner = np.full(rows * cols, -1)  # of a cell's highest points, the last given
    np.maximum.at(winner, cell[at_top], at_top)
    seen = np.flatnonzero(winner >= 0)
    height = np.full(rows * cols, np.nan, dtype=np.float32)
    color = np.zeros((rows * cols, 3), dtype=np.float32)
    height[seen] = z[winner[seen]]
    color[seen] = colors[inside[winner[seen]]]
    return height.reshape(rows, cols), color.reshape(rows, cols, 3)


def sample_nearest(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Values of a (rows, cols) image at the pixels nearest to continuous (..., 2) (u, v),
    clamped to the image."""
    rows, cols = image.shape[:2]
    u = np.clip(np.rint(uv[..., 0]), 0, cols - 1).astype(np.int64)
    v = np.clip(np.rint(uv[..., 1]), 0, rows - 1).astype(np.int64)
    return image[v, u]


def sample_bilinear(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Values of a (rows, cols) image interpolated between its four nearest pixel centres at
    continuous (..., 2) (u, v), clamped to the image."""
    rows, cols = image.shape[:2]
    u = np.clip(uv[..., 0], 0, cols - 1)
    v = np.clip(uv[..., 1], 0, rows - 1)
    u0 = np.minimum(np.floor(u).astype(np.int64), cols - 2)
    v0 = np.minimum(np.floor(v).astype(np.int64), rows - 2)
    fu, fv = u - u0, v - v0
    top = image[v0, u0] * (1 - fu) + image[v0, u0 + 1] * fu
    bottom = image[v0 + 1, u0] * (1 - fu) + image[v0 + 1, u0 + 1] * fu
    return top * (1 - fv) + bottom * fv


def fill_holes(
    height: np.ndarray, color: np.ndarray, passes: int = 2
) -> tuple[np.ndarray, np.ndarray]:
    """Fill empty (NaN) pixels from their highest filled 8-neighbour (the first of them, in
    row-major order, where two are as high), `passes` times: closes the pinholes a camera's
    sampling leaves at 2 mm without inventing larger surfaces. The heights are one 3 x 3
    maximum filter (an empty pixel's own -inf never wins); colours are looked up only for the
    pixels filled."""
    height, color = height.copy(), color.copy()
    for _ in range(passes):
        empty = np.isnan(height)
        if not empty.any():
            break
        known = np.where(empty, -np.inf, height)
        best = maximum_filter(known, size=3, mode="constant", cval=-np.inf)
        v, u = np.nonzero(empty & np.isfinite(best))
        highest = best[v, u]
        padded_h = np.pad(known, 1, constant_values=-np.inf)
        padded_c = np.pad(color, ((1, 1), (1, 1), (0, 0)))
        found = np.zeros(len(v), dtype=bool)
        filled = np.zeros((len(v), color.shape[2]), dtype=color.dtype)
        for dv in (-1, 0, 1):
            for du in (-1, 0, 1):
                if du == dv == 0:
                    continue
                hit = ~found & (padded_h[1 + v + dv, 1 + u + du] == highest)
                filled[hit] = padded_c[1 + v + dv, 1 + u + du][hit]
                found |= hit
        height[v, u] = highest
        color[v, u] = filled
    return height, color


def occupancy_heightmap(
    points_bin: np.ndarray, bin_size_m: tuple[float, float, float], resolution_m: float = 0.002
) -> tuple[HeightmapGrid, np.ndarray]:
    """The bin's grid and (rows, cols) heights with pinholes filled and unseen cells at +inf:
    what a tool must clear (an unseen cell counts as occupied)."""
    grid = HeightmapGrid(bin_size_m[0], bin_size_m[1], resolution_m)
    height, _ = fill_holes(*heightmap(points_bin, np.zeros_like(points_bin), grid))
    return grid, np.where(np.isnan(height), np.inf, height)
