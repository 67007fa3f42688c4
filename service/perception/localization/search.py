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


class OpeningMismatchError(BinNotFoundError):
    """The rim found encloses an opening of another size than the one given."""

    def __init__(self, message: str, opening_size_m: tuple[float, float]) -> None:
        super().__init__(message)
        self.opening_size_m = opening_size_m
        """(longer, shorter) side of the opening found, metres."""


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
    a: np.ndarray
    """(3,) the horizontal unit axis the `_ab` coordinates run along (b = up x a)."""
    share: float = 1.0
    """How well the rim matched (rim_matches); 1 for an opening found enclosed."""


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


def wall_axes(normals: np.ndarray, up: np.ndarray, config: RimSearchConfig) -> list[np.ndarray]:
    """Horizontal unit vectors along the bin's axes, likeliest first: the modes of the wall
    normals' yaw modulo 90 degrees. The bin's walls give one mode; parts' flat sides may give
    others, and dark walls may give none of their own, so the next modes are tried too."""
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
    peaks = [
        i
        for i in np.argsort(-smooth)
        if smooth[i] >= smooth[i - 1] and smooth[i] >= smooth[(i + 1) % bins]
    ]
    axes: list[np.ndarray] = []
    window = np.cos(config.wall_refine_window_rad)
    for i in peaks:
        if len(axes) == config.yaw_candidates or smooth[i] < config.yaw_min_share * smooth.max():
            break
        peak = (i + 0.5) * 2 * np.pi / bins
        near = np.cos(angle4 - peak) > window
        refined = np.arctan2(np.sin(angle4[near]).sum(), np.cos(angle4[near]).sum()) / 4.0
        axis = np.cos(refined) * e1 + np.sin(refined) * e2
        if all(np.cos(4 * _angle(axis, other, up)) < window for other in axes):
            axes.append(axis)
    return axes


def _angle(u: np.ndarray, v: np.ndarray, up: np.ndarray) -> float:
    """Signed angle about `up` from horizontal unit vector v to u."""
    return float(np.arctan2(u @ np.cross(up, v), u @ v))


def find_openings(
    points: np.ndarray,
    up: np.ndarray,
    a: np.ndarray,
    size_hint: SizeHint,
    config: RimSearchConfig,
) -> list[Opening]:
    """Candidates for the bin's open top, highest rim first: at each candidate rim height, the
    largest free region enclosed by structure ending at that height. Each must be placeable
    (in view on one side at least along each axis) and fit the given length and width; with
    none, the answer is "bin not found" saying why. Lower levels may be pockets among parts:
    the fit's check against the depth images decides."""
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

    openings: list[Opening] = []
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
                labels, index, region, blocked, has_data, top, lo, rim, a, config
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
            openings.append(best)
    if openings:
        return openings
    if mismatch is not None:
        given = " x ".join("?" if v is None else f"{v:.3f}" for v in size_hint[:2])
        found = (float(mismatch.size_ab.max()), float(mismatch.size_ab.min()))
        raise OpeningMismatchError(
            "bin not found: the rim found encloses an opening of "
            f"{found[0]:.3f} x {found[1]:.3f} m, but the bin given is {given} m (length x "
            "width); check the bin size",
            found,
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
    a: np.ndarray,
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
        a=a,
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


def rim_matches(
    points: np.ndarray,
    up: np.ndarray,
    a: np.ndarray,
    size: tuple[float, float],
    config: RimSearchConfig,
) -> list[Opening]:
    """Openings of a bin of known inner (length, width) placed where the top view's structure
    at a rim height lies along the opening's edge and the band just inside it is seen lower:
    scanned over heights and both orientations. Works from whatever of the rim is seen, so
    rims cut off by the view, dark walls and data clipped below the rim still give a pose;
    the best few distinct placements go on to be fitted and judged."""
    grid_m = config.grid_m
    b = np.cross(up, a)
    s, t, h = along(points, a), along(points, b), along(points, up)
    keep = (np.abs(s - np.median(s)) <= config.max_extent_m) & (
        np.abs(t - np.median(t)) <= config.max_extent_m
    )
    s, t, h = s[keep], t[keep], h[keep]
    pad = max(size) / 2 + 2 * grid_m
    lo = np.array([s.min(), t.min()]) - pad
    ij = np.floor((np.stack([s, t], axis=1) - lo) / grid_m).astype(np.int64)
    top = np.full(tuple(ij.max(axis=0) + int(np.ceil(pad / grid_m)) + 1), -np.inf)
    np.maximum.at(top, (ij[:, 0], ij[:, 1]), h)
    tops = top[np.isfinite(top)]
    if len(tops) < config.min_top_cells:
        return []
    tolerance = config.rim_match_tolerance_m
    lowest = np.percentile(tops, 1) + config.rim_above_floor_m / 2
    levels = np.arange(tops.max(), lowest, -config.rim_match_step_m)
    inner_from, inner_to = config.rim_match_inside_m
    reach = int(np.ceil((max(size) / 2 + max(inner_to, grid_m)) / grid_m)) + 1
    scored = []
    for rim in levels:
        at_rim = np.abs(top - rim) <= tolerance
        below_rim = np.isfinite(top) & (top < rim - config.rim_match_drop_m)
        at_count, below_count = int(at_rim.sum()), int(below_rim.sum())
        tables = None
        for swap in (False, True):
            half = np.array(size[::-1] if swap else size) / 2
            edge_ring = (half - grid_m, half + grid_m)
            band_ring = (half + inner_from, half + inner_to)
            # A ring holds at most every cell set in the grid, so a height with too few of
            # them cannot pass the least share: it is not scanned (the same placements kept).
            bound = min(
                at_count / _ring_cells(*edge_ring, grid_m),
                below_count / _ring_cells(*band_ring, grid_m),
            )
            if bound <= config.rim_match_min_share:
                continue
            if tables is None:
                tables = _integral(at_rim, reach), _integral(below_rim, reach)
            edge = _ring_share(tables[0], reach, *edge_ring, grid_m)
            share = edge * _ring_share(tables[1], reach, *band_ring, grid_m)
            i, j = np.unravel_index(np.argmax(share), share.shape)
            centre = lo + (np.array([i, j]) + 0.5) * grid_m
            scored.append((share[i, j], rim, centre, 2 * half))
    scored.sort(key=lambda x: -x[0])
    kept: list[Opening] = []
    for share, rim, centre, size_ab in scored:
        if share <= config.rim_match_min_share or len(kept) == config.rim_match_hypotheses:
            break
        if any(
            abs(o.rim_height - rim) < config.rim_match_distinct_m
            and np.allclose(o.size_ab, size_ab)
            and np.linalg.norm(o.centre_ab - centre) < config.rim_match_distinct_m
            for o in kept
        ):
            continue
        kept.append(Opening(centre, size_ab, float(rim), (False,) * 4, a, float(share)))
    return kept


def _integral(mask: np.ndarray, reach: int) -> np.ndarray:
    """(n + 1 + 2 reach, m + 1 + 2 reach) integral image of a boolean grid, its edges repeated
    `reach` cells out: box sums of up to that half-size in four look-ups, with no clipping."""
    table = np.pad(mask.astype(np.int32).cumsum(0).cumsum(1), ((1, 0), (1, 0)))
    return np.pad(table, reach, mode="edge")


def _ring_share(
    table: np.ndarray, reach: int, inner: np.ndarray, outer: np.ndarray, grid_m: float
) -> np.ndarray:
    """For every cell as a centre, the share of the rectangular ring between half-sizes
    `inner` and `outer` (metres, per axis, at most `reach` cells) whose cells are set, from the
    grid's integral image `table` (`_integral` with that reach)."""
    n, m = table.shape[0] - 1 - 2 * reach, table.shape[1] - 1 - 2 * reach

    def box(half_m: np.ndarray) -> np.ndarray:
        r = _half_cells(half_m, grid_m)
        high, low = reach + r + 1, reach - r
        rows = table[high[0] : high[0] + n] - table[low[0] : low[0] + n]
        return rows[:, high[1] : high[1] + m] - rows[:, low[1] : low[1] + m]

    return (box(outer) - box(inner)) / _ring_cells(inner, outer, grid_m)


def _ring_cells(inner: np.ndarray, outer: np.ndarray, grid_m: float) -> int:
    """Cells in the rectangular ring between half-sizes `inner` and `outer` (metres, per axis),
    at least 1: what `_ring_share` divides by."""

    def box(half_m: np.ndarray) -> int:
        r = _half_cells(half_m, grid_m)
        return int((2 * r[0] + 1) * (2 * r[1] + 1))

    return max(box(outer) - box(inner), 1)


def _half_cells(half_m: np.ndarray, grid_m: float) -> np.ndarray:
    """(2,) int: a box's half-size in whole cells beside its centre cell."""
    return np.maximum(np.round(half_m / grid_m).astype(int), 0)
