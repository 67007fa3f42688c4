"""The coarse search, on a 1 cm cloud with rough normals: the up direction (the densest direction
of the normals that face the cameras), the yaw (the mode of the wall normals modulo 90 degrees),
and the bin's opening: the highest rim height at which the top view has a large free region
enclosed by structure ending at that height. Raises BinNotFoundError saying which cue is missing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from service.core.config import RimSearchConfig
from service.core.errors import BinNotFoundError
from service.core.geometry import along
from service.core.scene import View

SizeHint = tuple[float | None, float | None, float | None]
"""Inner (length, width, height) as given; None where it must be measured."""


@dataclass(frozen=True)
class Opening:
    """The open top of the bin found in a top view, in a frame with axes (a, b, up)."""

    centre_ab: np.ndarray
    size_ab: np.ndarray
    rim_height: float
    open_sides: tuple[bool, bool, bool, bool]
    """(-a, +a, -b, +b): sides bounded by the edge of the data rather than by structure."""


def up_direction(normals: np.ndarray, views: list[View], config: RimSearchConfig) -> np.ndarray:
    """The densest direction of the surface normals that face the cameras' mean viewing
    direction reversed (floor, ground and rim share it), refined by a mean shift."""
    view = -np.mean([v.T_world_camera[:3, 2] for v in views], axis=0)
    view /= np.linalg.norm(view)
    e1 = perpendicular(view)
    e2 = np.cross(view, e1)
    facing = normals[along(normals, view) > config.up_facing_min_cos]
    if len(facing) < config.min_up_normals:
        raise BinNotFoundError(
            "bin not found: no floor-like surface faces the cameras (are they looking down "
            "into a bin?)"
        )
    extent = config.up_histogram_extent
    edges = np.linspace(-extent, extent, config.up_histogram_edges)
    hist, _, _ = np.histogram2d(along(facing, e1), along(facing, e2), bins=(edges, edges))
    hist = ndimage.uniform_filter(hist, size=3, mode="constant")
    i, j = np.unravel_index(np.argmax(hist), hist.shape)
    x, y = (edges[i] + edges[i + 1]) / 2, (edges[j] + edges[j + 1]) / 2
    up = x * e1 + y * e2 + np.sqrt(max(1.0 - x * x - y * y, 0.0)) * view
    for _ in range(config.up_refine_iterations):
        near = normals[along(normals, up) > np.cos(config.up_refine_window_rad)]
        new = near.sum(axis=0)
        new /= np.linalg.norm(new)
        if new @ up > np.cos(config.up_converged_rad):
            return new
        up = new
    return up


def perpendicular(up: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to the unit vector `up`."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = helper - (helper @ up) * up
    return e1 / np.linalg.norm(e1)


def wall_axis(normals: np.ndarray, up: np.ndarray, config: RimSearchConfig) -> np.ndarray:
    """A horizontal unit vector along one of the bin's axes: the mode of wall normals mod 90."""
    e1 = perpendicular(up)
    e2 = np.cross(up, e1)
    walls = normals[np.abs(along(normals, up)) < config.wall_max_up_cos]
    if len(walls) < config.min_wall_normals:
        raise BinNotFoundError("bin not found: no wall-like vertical surfaces in view")
    horizontal = np.hypot(along(walls, e1), along(walls, e2))
    angle4 = 4.0 * np.arctan2(along(walls, e2), along(walls, e1))
    bins = config.wall_histogram_bins
    hist, _ = np.histogram(
        np.mod(angle4, 2 * np.pi), bins=bins, range=(0, 2 * np.pi), weights=horizontal
    )
    smooth = sum(np.roll(hist, k) * w for k, w in ((-2, 1), (-1, 2), (0, 3), (1, 2), (2, 1)))
    peak = (np.argmax(smooth) + 0.5) * 2 * np.pi / bins
    near = np.cos(angle4 - peak) > np.cos(config.wall_refine_window_rad)
    refined = np.arctan2(np.sin(angle4[near]).sum(), np.cos(angle4[near]).sum()) / 4.0
    return np.cos(refined) * e1 + np.sin(refined) * e2


def find_opening(
    points: np.ndarray,
    up: np.ndarray,
    a: np.ndarray,
    size_hint: SizeHint,
    config: RimSearchConfig,
) -> Opening:
    """The bin's open top: the highest rim height enclosing a large rectangular free region.
    That region must be placeable (in view on one side at least along each axis) and fit the
    given length and width, else the answer is "bin not found": the levels below it are inside
    the bin."""
    grid_m = config.grid_m
    b = np.cross(up, a)
    s, t, h = along(points, a), along(points, b), along(points, up)
    far = (np.abs(s - np.median(s)) > config.max_extent_m) | (
        np.abs(t - np.median(t)) > config.max_extent_m
    )
    if far.any():
        s, t, h = s[~far], t[~far], h[~far]
    lo = np.array([s.min(), t.min()]) - 3 * grid_m
    ij = np.floor((np.stack([s, t], axis=1) - lo) / grid_m).astype(np.int64)
    top = np.full(tuple(ij.max(axis=0) + 4), -np.inf)
    np.maximum.at(top, (ij[:, 0], ij[:, 1]), h)
    has_data = ndimage.binary_closing(
        np.isfinite(top), iterations=config.data_closing_cells, border_value=0
    )

    mismatch = unplaced = None
    for rim in rim_candidates(top[np.isfinite(top)], config):
        blocked = ndimage.binary_dilation(np.isfinite(top) & (top >= rim - config.rim_tolerance_m))
        free = ndimage.binary_opening(has_data & ~blocked, iterations=config.opening_cut_cells)
        labels, _ = ndimage.label(free)
        best = None
        for index, region in enumerate(ndimage.find_objects(labels), start=1):
            if (labels[region] == index).sum() * grid_m**2 < config.min_opening_m2:
                continue
            opening = _opening_from_region(
                labels, index, region, blocked, has_data, top, lo, rim, config
            )
            if opening is None:
                continue
            sides = opening.open_sides
            if (sides[0] and sides[1]) or (sides[2] and sides[3]):
                unplaced = unplaced or opening
                continue
            if not any(orientation_fits(opening.size_ab, opening.open_sides, size_hint, config)):
                mismatch = mismatch or opening
                continue
            if best is None or np.prod(opening.size_ab) > np.prod(best.size_ab):
                best = opening
        if best is not None:
            return best
        if mismatch is not None or unplaced is not None:
            break  # this is the rim's level, but its opening is unusable; lower ones are inside
    if mismatch is not None:
        given = " x ".join("?" if v is None else f"{v:.3f}" for v in size_hint[:2])
        raise BinNotFoundError(
            "bin not found: the rim found encloses an opening of "
            f"{mismatch.size_ab.max():.3f} x {mismatch.size_ab.min():.3f} m, but the bin given "
            f"is {given} m (length x width); check the bin size"
        )
    if unplaced is not None:
        raise BinNotFoundError(
            "bin not found: the opening found runs out of the view on opposite sides, so where "
            "the bin ends is unknown; the rim must be in view on at least one side along each "
            "axis"
        )
    raise BinNotFoundError(
        "bin not found: no rim encloses an open region (looked for the top edge of walls "
        "around a free space, seen from above)"
    )


def rim_candidates(tops: np.ndarray, config: RimSearchConfig) -> list[float]:
    """Heights that many top-view cells share (surfaces seen from above), highest first:
    peaks of the histogram of the cells' highest points."""
    if len(tops) < config.min_top_cells:
        return []
    lo, hi = tops.min(), tops.max()
    step = config.rim_histogram_bin_m
    edges = np.arange(lo, hi + 2 * step, step)
    if len(edges) < 2:
        return []
    hist, edges = np.histogram(tops, bins=edges)
    smooth = np.convolve(hist, [1, 2, 1], mode="same")
    floor_level = edges[np.argmax(smooth)]
    least = max(config.rim_min_cells, config.rim_min_share * len(tops))
    peaks = [
        (edges[i] + edges[i + 1]) / 2
        for i in range(len(smooth))
        if smooth[i] >= least
        and smooth[i] >= (smooth[i - 1] if i > 0 else 0)
        and smooth[i] >= (smooth[i + 1] if i + 1 < len(smooth) else 0)
    ]
    candidates = [
        p for p in sorted(peaks, reverse=True) if p > floor_level + config.rim_above_floor_m
    ]
    return candidates[: config.max_rim_candidates] if candidates else [float(edges[-1])]


def _opening_from_region(
    labels: np.ndarray,
    index: int,
    region: tuple[slice, slice],
    blocked: np.ndarray,
    known: np.ndarray,
    top: np.ndarray,
    lo: np.ndarray,
    rim: float,
    config: RimSearchConfig,
) -> Opening | None:
    """An opening if the free region is mostly bordered by structure (rather than by the edge
    of the data) that ends at this height (else this is a level inside the bin, its walls
    going on above) and roughly rectangular.

    Its sides are the medians, over the region's rows and columns, of where each row or
    column ends, so a leak through a gap in the rim moves them little.
    """
    pad = config.ring_cells + 1
    r0 = slice(max(region[0].start - pad, 0), region[0].stop + pad)
    r1 = slice(max(region[1].start - pad, 0), region[1].stop + pad)
    mask = labels[r0, r1] == index
    filled = ndimage.binary_fill_holes(mask)
    if (filled.sum() - mask.sum()) > config.max_hole_share * filled.sum():
        return None
    ring = ndimage.binary_dilation(filled, iterations=config.ring_cells) & ~filled
    # Around the region: structure, or the edge of the data; free cells the opening cut off
    # from the region say neither.
    border = ring & (blocked[r0, r1] | ~known[r0, r1])
    if not border.any():
        return None
    enclosed = blocked[r0, r1][border]
    if enclosed.mean() < config.min_enclosed:
        return None
    around = top[r0, r1][ring & (top[r0, r1] >= rim - config.rim_tolerance_m)]
    if len(around) and np.median(around) > rim + config.rim_end_m:
        return None
    lo_ij, hi_ij = np.zeros(2), np.zeros(2)
    for axis in (0, 1):
        lines = np.moveaxis(filled, axis, 1)
        spans = lines.any(axis=1)
        first = np.argmax(lines, axis=1)[spans]
        last = lines.shape[1] - np.argmax(lines[:, ::-1], axis=1)[spans]
        lo_ij[axis], hi_ij[axis] = np.median(first), np.median(last)
    box = np.prod(hi_ij - lo_ij)
    if box <= 0 or filled.sum() < config.min_rectangularity * box:
        return None
    # The blocked map was dilated by one cell: the opening is one cell wider on each side.
    offset = np.array([r0.start, r1.start])
    lo_ab = lo + (lo_ij + offset - 1) * config.grid_m
    hi_ab = lo + (hi_ij + offset + 1) * config.grid_m
    ring_cells = np.argwhere(border)
    open_sides = []
    for axis in (0, 1):
        for side, edge in ((-1, lo_ij[axis]), (1, hi_ij[axis])):
            near = (ring_cells[:, axis] - edge) * side >= -1
            open_sides.append(
                bool(near.any() and enclosed[near].mean() < config.open_side_max_enclosed)
            )
    return Opening(
        centre_ab=(lo_ab + hi_ab) / 2,
        size_ab=hi_ab - lo_ab,
        rim_height=rim,
        open_sides=tuple(open_sides),
    )


def orientation_fits(
    size_ab: np.ndarray,
    open_sides: tuple[bool, bool, bool, bool],
    size_hint: SizeHint,
    config: RimSearchConfig,
) -> list[bool]:
    """For (length along a, length along b): can an opening of `size_ab` be the given bin?
    A side bounded by the edge of the data may look shorter than it is."""
    fits = []
    for swap in (False, True):
        seen = size_ab[::-1] if swap else size_ab
        open_axes = (
            (any(open_sides[2:]), any(open_sides[:2]))
            if swap
            else (any(open_sides[:2]), any(open_sides[2:]))
        )
        ok = True
        for given, length, is_open in zip(size_hint[:2], seen, open_axes, strict=True):
            if given is None:
                continue
            tolerance = max(config.size_tolerance_m, config.size_tolerance_share * given)
            ok &= length <= given + tolerance and (is_open or length >= given - tolerance)
        fits.append(bool(ok))
    return fits
