"""The bin model: points sampled on the rim's band, the top of the inner walls and the floor, in
the bin frame (origin at the centre of the inner floor, x along the length, z up)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from service.core.config import BinModelConfig

RIM, WALL, FLOOR = 0, 1, 2
"""Codes of the parts of a `BinModel`."""


@dataclass(frozen=True)
class BinModel:
    """Points sampled on the surfaces of a bin, in the bin frame."""

    points: np.ndarray
    """(M, 3) metres."""
    normals: np.ndarray
    """(M, 3) unit normals, pointing out of the surface into the bin (or up)."""
    part: np.ndarray
    """(M,) RIM, WALL or FLOOR."""
    station: np.ndarray
    """(M,) int: rim points at the same place along the opening's edge share a station
    (-1 off the rim); a station's first point is on the innermost ring."""


@lru_cache(maxsize=64)
def bin_model(
    size: tuple[float, float, float],
    rim_width_m: float,
    config: BinModelConfig,
    with_floor: bool = False,
    wall_slope: float = 0.0,
) -> BinModel:
    """The band of `rim_width_m` just outside the opening at the rim's height, the top
    `config.wall_band_m` of the inner walls and, `with_floor`, the inner floor. The walls lean
    out by `wall_slope` metres per metre of height (a tapered tote: the opening of size L x W
    at the rim, the floor smaller). Cached: a fit builds the same model several times (its
    arrays are shared, not to be written)."""
    L, W, H = size
    spacing_m = config.spacing_m
    points, normals, parts, stations = [], [], [], []

    def add(
        p: np.ndarray,
        normal: tuple[float, float, float],
        part: int,
        station: np.ndarray | None = None,
    ) -> None:
        points.append(p)
        normals.append(np.tile(normal, (len(p), 1)))
        parts.append(np.full(len(p), part))
        stations.append(np.full(len(p), -1) if station is None else station)

    for k in range(config.rim_rings):
        offset = (k + 0.5) / config.rim_rings * rim_width_m
        ring = rectangle_ring(L / 2 + offset, W / 2 + offset, H, L, W, spacing_m)
        add(ring, (0.0, 0.0, 1.0), RIM, np.arange(len(ring)))
    band = min(config.wall_band_m, config.wall_band_max_share * H)
    zs = np.arange(H - band, H - spacing_m / 2, spacing_m)
    for axis, half, other in ((0, L / 2, W / 2), (1, W / 2, L / 2)):
        ga, gz = np.meshgrid(np.arange(-other, other + 1e-9, spacing_m), zs, indexing="ij")
        for sign in (-1.0, 1.0):
            wall = np.zeros((ga.size, 3))
            wall[:, axis] = sign * (half - wall_slope * (H - gz.ravel()))
            wall[:, 1 - axis] = ga.ravel()
            wall[:, 2] = gz.ravel()
            normal = np.zeros(3)
            normal[axis], normal[2] = -sign, wall_slope
            add(wall, tuple(normal / np.linalg.norm(normal)), WALL)
    if with_floor:
        inset = config.floor_inset_m + wall_slope * H
        gx, gy = np.meshgrid(
            np.arange(-L / 2 + inset, L / 2 - inset, spacing_m),
            np.arange(-W / 2 + inset, W / 2 - inset, spacing_m),
            indexing="ij",
        )
        add(np.c_[gx.ravel(), gy.ravel(), np.zeros(gx.size)], (0.0, 0.0, 1.0), FLOOR)
    return BinModel(
        np.concatenate(points),
        np.concatenate(normals),
        np.concatenate(parts),
        np.concatenate(stations),
    )


def rectangle_ring(
    half_x: float, half_y: float, z: float, length: float, width: float, spacing_m: float
) -> np.ndarray:
    """(M, 3) points around the rectangle |x| = half_x, |y| = half_y at height z; the count
    per side depends on (length, width) only, so rings of one bin line up point by point."""
    xs = np.linspace(-half_x, half_x, max(round(length / spacing_m), 2), endpoint=False)
    ys = np.linspace(-half_y, half_y, max(round(width / spacing_m), 2), endpoint=False)
    outline = np.concatenate(
        [
            np.c_[xs, np.full_like(xs, -half_y)],
            np.c_[-xs, np.full_like(xs, half_y)],
            np.c_[np.full_like(ys, half_x), ys],
            np.c_[np.full_like(ys, -half_x), -ys],
        ]
    )
    return np.c_[outline, np.full(len(outline), z)]
