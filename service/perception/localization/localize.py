"""Bin localization: find the rim, then fit a model of the rim and inner walls with ICP.

Like the paper's matching of a 3D model of the bin's top edges, without Halcon:
1. up: the densest direction of the surface normals that face the cameras;
2. yaw: the dominant horizontal direction of the wall normals (modulo 90 degrees);
3. rim: the highest height at which the cloud, seen from above, has an open region enclosed
   by structure ending at that height (the opening of the bin), whose rectangle gives the
   size and a first pose;
4. ICP (open3d, point-to-plane) of a rim-and-walls model of the bin, for each hypothesis the
   opening leaves open (length along either axis; the bin pushed towards a side the data
   does not reach), measuring the sides the caller left unknown;
5. quality: per part (rim, walls, floor), the fraction of the model points the cameras should
   see that their depth images confirm; the best hypothesis wins, and below the threshold
   the answer is BinNotFoundError.

The bin frame has its origin at the centre of the inner floor, x along the length, y along
the width, z up out of the bin. Its x axis is chosen to point along world +x (or +y) rather
than against it, which fixes the bin's 180-degree symmetry.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import open3d as o3d
from scipy import ndimage
from scipy.spatial import cKDTree

from service.core.config import LocalizationConfig
from service.core.errors import BinNotFoundError
from service.core.geometry import (
    along,
    invert,
    make_transform,
    project,
    rotate_vectors,
    transform_points,
)
from service.core.scene import View
from service.perception.pointcloud import nearby_normals, voxel_downsample

GRID_M = 0.01
"""Cell of the top-view grids of the rim search."""
WALL_BAND_M = 0.06
"""Height of the band of inner wall below the rim that the bin model includes."""
HIDDEN_M = 0.02
"""A depth reading this much nearer than a model point hides it (a part in front)."""
RING_CELLS = 6
"""Width of the border around a free region that is checked for structure."""
MIN_ENCLOSED = 0.45
"""Least share of a free region's border that must be structure rather than the edge of the
data (a bin partly out of view still qualifies; the floor around a bin does not)."""
MIN_OPENING_M2 = 0.01
"""Smallest bin opening the search accepts (10 x 10 cm)."""


@dataclass(frozen=True)
class BinFit:
    """Where the bin is and how well the model fitted."""

    T_world_bin: np.ndarray
    """(4, 4) bin -> world."""
    size_m: tuple[float, float, float]
    """Inner (length, width, height) used for the fit."""
    measured: tuple[bool, bool, bool]
    """Which parts of `size_m` were measured rather than given."""
    fit_quality: float
    """The worst of `part_quality`: every part of the bin the cameras see must fit."""
    part_quality: dict[str, float]
    """Per part seen (rim, walls, floor): fraction of its visible model points on the data."""
    rmse_m: float
    """RMS distance of the matched model points."""
    visible_model_points: int
    warnings: list[str] = field(default_factory=list)


class _Hypothesis(NamedTuple):
    """One refined guess at the bin and how well it fits."""

    T_world_bin: np.ndarray
    size: tuple[float, float, float]
    measured: tuple[bool, bool, bool]
    parts: dict[str, float]
    rmse_m: float
    visible: int
    warnings: list[str]

    @property
    def quality(self) -> float:
        return min(self.parts.values()) if self.parts else 0.0


@dataclass(frozen=True)
class _Opening:
    """The open top of the bin found in a top view, in a frame with axes (a, b, up)."""

    centre_ab: np.ndarray
    size_ab: np.ndarray
    rim_height: float
    open_sides: tuple[bool, bool, bool, bool]
    """(-a, +a, -b, +b): sides bounded by the edge of the data rather than by structure."""


def localize_bin(
    points_world: np.ndarray,
    view_ids: np.ndarray,
    views: list[View],
    size_hint: tuple[float | None, float | None, float | None],
    config: LocalizationConfig | None = None,
) -> BinFit:
    """Find `T_world_bin` in a fused cloud; parts of `size_hint` left None are measured.

    points_world: (N, 3) metres; view_ids: (N,) index into `views` of the view each point
    came from. Raises BinNotFoundError when no bin fits well enough.
    """
    config = config or LocalizationConfig()
    centres = np.array([v.T_world_camera[:3, 3] for v in views])
    # Every other point is plenty for 1 cm voxels and halves the cost of the coarse search.
    coarse = voxel_downsample(points_world[::2], config.coarse_voxel_m, view_ids=view_ids[::2])
    if len(coarse.points) < 500:
        raise BinNotFoundError(
            f"bin not found: only {len(coarse.points)} points at "
            f"{config.coarse_voxel_m * 100:g} cm "
            "resolution; the depth images show almost nothing"
        )
    normals = nearby_normals(coarse.points, 0.03, 16, centres[coarse.view_ids])
    up = _up_direction(normals, views)
    yaw_axis = _wall_axis(normals, up)
    opening = _find_opening(coarse.points, up, yaw_axis, size_hint)

    fits = [
        _fit_hypothesis(
            points_world,
            view_ids,
            views,
            opening,
            up,
            yaw_axis,
            size_hint,
            coarse.points,
            swap,
            shift,
            config,
        )
        for swap in _orientations(opening, size_hint)
        for shift in _shifts(opening, up, yaw_axis, size_hint, swap)
    ]
    best = max(fits, key=lambda f: f.quality)
    T_world_bin, size, measured, parts, rmse, visible, warnings = best
    quality = best.quality
    if len(views) > 1:
        warnings += _disagreeing_views(T_world_bin, size, views, config)
    fit = BinFit(
        T_world_bin=T_world_bin,
        size_m=size,
        measured=measured,
        fit_quality=quality,
        part_quality=parts,
        rmse_m=rmse,
        visible_model_points=visible,
        warnings=warnings,
    )
    if visible < 50:
        raise BinNotFoundError(
            f"bin not found: the fitted {_size_text(size)} bin would be almost out of view "
            f"({visible} model points visible)"
        )
    if quality < config.min_fit_quality:
        worst = min(parts, key=parts.get) if parts else "rim"
        scores = ", ".join(f"{k} {v:.0%}" for k, v in parts.items())
        raise BinNotFoundError(
            f"bin not found: the best fit of a {_size_text(size)} bin leaves its {worst} off the "
            f"data (share of the visible model on the data: {scores}; at least "
            f"{config.min_fit_quality:.0%} needed for each); check the bin "
            f"{'height' if worst == 'floor' else 'size'} and that the rim is in view"
        )
    return fit


def _fit_hypothesis(
    points_world: np.ndarray,
    view_ids: np.ndarray,
    views: list[View],
    opening: _Opening,
    up: np.ndarray,
    a: np.ndarray,
    size_hint: tuple[float | None, float | None, float | None],
    coarse_points: np.ndarray,
    swap: bool,
    shift: np.ndarray,
    config: LocalizationConfig,
) -> _Hypothesis:
    """Refine one hypothesis of the bin on the opening (its orientation, a shift of its
    centre): ICP, measured sides, quality."""
    centres = np.array([v.T_world_camera[:3, 3] for v in views])
    x_axis, y_axis, size, measured = _bin_axes(opening, up, a, size_hint, coarse_points, swap)
    centre = opening.centre_ab[0] * a + opening.centre_ab[1] * np.cross(up, a) + shift
    origin = centre + (opening.rim_height - size[2]) * up
    T_world_bin = make_transform(np.stack([x_axis, y_axis, up], axis=1), origin)

    near = _near_model(points_world, T_world_bin, size, margin_m=0.07 if any(measured) else 0.04)
    fine = voxel_downsample(points_world[near], config.fine_voxel_m, view_ids=view_ids[near])
    fine_normals = nearby_normals(fine.points, 0.02, 12, centres[fine.view_ids])
    target = _icp_target(fine.points, fine_normals, T_world_bin, size, config)
    T_world_bin = _icp(T_world_bin, size, target, config)
    warnings: list[str] = []
    if any(measured[:2]):
        T_world_bin, size, warnings = _measure_walls(
            T_world_bin, size, measured, fine.points, fine_normals
        )
        target = _icp_target(fine.points, fine_normals, T_world_bin, size, config)
        T_world_bin = _icp(T_world_bin, size, target, config)
    parts, rmse, visible = _fit_quality(T_world_bin, size, views, config)
    return _Hypothesis(T_world_bin, size, measured, parts, rmse, visible, warnings)


def bin_size_in_frame(
    points_world: np.ndarray,
    T_world_bin: np.ndarray,
    size_hint: tuple[float | None, float | None, float | None],
) -> tuple[tuple[float, float, float], list[str]]:
    """Measure the parts of the size left None for a bin whose pose is given (from the rim
    search, about 1 cm accurate)."""
    coarse = voxel_downsample(points_world[::2], GRID_M)
    up, x_axis = T_world_bin[:3, 2], T_world_bin[:3, 0]
    opening = _find_opening(coarse.points, up, x_axis, size_hint)
    floor = float(T_world_bin[:3, 3] @ up)
    measured = (opening.size_ab[0], opening.size_ab[1], opening.rim_height - floor)
    size = tuple(
        float(g) if g is not None else float(m) for g, m in zip(size_hint, measured, strict=True)
    )
    warnings = [
        f"bin {name} measured from the data: {value:.3f} m"
        for name, given, value in zip(("length", "width", "height"), size_hint, size, strict=True)
        if given is None
    ]
    return size, warnings


def _size_text(size: tuple[float, float, float]) -> str:
    return " x ".join(f"{s:.3f}" for s in size) + " m"


def _up_direction(normals: np.ndarray, views: list[View]) -> np.ndarray:
    """The densest direction of the surface normals within 60 degrees of the cameras' mean
    viewing direction reversed (floor, ground and rim share it), refined by a mean shift."""
    view = -np.mean([v.T_world_camera[:3, 2] for v in views], axis=0)
    view /= np.linalg.norm(view)
    e1 = _perpendicular(view)
    e2 = np.cross(view, e1)
    facing = normals[along(normals, view) > 0.5]
    if len(facing) < 100:
        raise BinNotFoundError(
            "bin not found: no floor-like surface faces the cameras (are they looking down "
            "into a bin?)"
        )
    edges = np.linspace(-0.87, 0.87, 36)
    hist, _, _ = np.histogram2d(along(facing, e1), along(facing, e2), bins=(edges, edges))
    hist = ndimage.uniform_filter(hist, size=3, mode="constant")
    i, j = np.unravel_index(np.argmax(hist), hist.shape)
    x, y = (edges[i] + edges[i + 1]) / 2, (edges[j] + edges[j + 1]) / 2
    up = x * e1 + y * e2 + np.sqrt(max(1.0 - x * x - y * y, 0.0)) * view
    for _ in range(10):
        near = normals[along(normals, up) > np.cos(np.radians(25))]
        new = near.sum(axis=0)
        new /= np.linalg.norm(new)
        if new @ up > np.cos(np.radians(0.05)):
            return new
        up = new
    return up


def _perpendicular(up: np.ndarray) -> np.ndarray:
    helper = np.array([1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = helper - (helper @ up) * up
    return e1 / np.linalg.norm(e1)


def _wall_axis(normals: np.ndarray, up: np.ndarray) -> np.ndarray:
    """A horizontal unit vector along one of the bin's axes: the mode of wall normals mod 90."""
    e1 = _perpendicular(up)
    e2 = np.cross(up, e1)
    walls = normals[np.abs(along(normals, up)) < 0.3]
    if len(walls) < 50:
        raise BinNotFoundError("bin not found: no wall-like vertical surfaces in view")
    horizontal = np.hypot(along(walls, e1), along(walls, e2))
    angle4 = 4.0 * np.arctan2(along(walls, e2), along(walls, e1))
    bins = 180
    hist, _ = np.histogram(
        np.mod(angle4, 2 * np.pi), bins=bins, range=(0, 2 * np.pi), weights=horizontal
    )
    smooth = sum(np.roll(hist, k) * w for k, w in ((-2, 1), (-1, 2), (0, 3), (1, 2), (2, 1)))
    peak = (np.argmax(smooth) + 0.5) * 2 * np.pi / bins
    near = np.cos(angle4 - peak) > np.cos(np.radians(20))
    refined = np.arctan2(np.sin(angle4[near]).sum(), np.cos(angle4[near]).sum()) / 4.0
    return np.cos(refined) * e1 + np.sin(refined) * e2


def _find_opening(
    points: np.ndarray,
    up: np.ndarray,
    a: np.ndarray,
    size_hint: tuple[float | None, float | None, float | None],
) -> _Opening:
    """The bin's open top: the highest rim height enclosing a large rectangular free region.
    That region must be placeable (in view on one side at least along each axis) and fit the
    given length and width, else the answer is "bin not found": the levels below it are inside
    the bin."""
    b = np.cross(up, a)
    s, t, h = along(points, a), along(points, b), along(points, up)
    far = (np.abs(s - np.median(s)) > 5) | (np.abs(t - np.median(t)) > 5)
    if far.any():
        s, t, h = s[~far], t[~far], h[~far]
    lo = np.array([s.min(), t.min()]) - 3 * GRID_M
    ij = np.floor((np.stack([s, t], axis=1) - lo) / GRID_M).astype(np.int64)
    top = np.full(tuple(ij.max(axis=0) + 4), -np.inf)
    np.maximum.at(top, (ij[:, 0], ij[:, 1]), h)
    has_data = ndimage.binary_closing(np.isfinite(top), iterations=2, border_value=0)

    mismatch = unplaced = None
    for rim in _rim_candidates(top[np.isfinite(top)]):
        blocked = ndimage.binary_dilation(np.isfinite(top) & (top >= rim - 0.015))
        # Opening cuts necks under 8 cm: a gap where the rim leaves the view must not join
        # the inside of the bin to the floor around it.
        free = ndimage.binary_opening(has_data & ~blocked, iterations=4)
        labels, _ = ndimage.label(free)
        best = None
        for index, region in enumerate(ndimage.find_objects(labels), start=1):
            if (labels[region] == index).sum() * GRID_M**2 < MIN_OPENING_M2:
                continue
            opening = _opening_from_region(labels, index, region, blocked, has_data, top, lo, rim)
            if opening is None:
                continue
            sides = opening.open_sides
            if (sides[0] and sides[1]) or (sides[2] and sides[3]):
                unplaced = unplaced or opening
                continue
            if not any(_orientation_fits(opening.size_ab, opening.open_sides, size_hint)):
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


def _rim_candidates(tops: np.ndarray) -> list[float]:
    """Heights that many top-view cells share (surfaces seen from above), highest first:
    peaks of the histogram of the cells' highest points."""
    if len(tops) < 50:
        return []
    lo, hi = tops.min(), tops.max()
    edges = np.arange(lo, hi + 0.01, 0.005)
    if len(edges) < 2:
        return []
    hist, edges = np.histogram(tops, bins=edges)
    smooth = np.convolve(hist, [1, 2, 1], mode="same")
    floor_level = edges[np.argmax(smooth)]
    least = max(15, 0.005 * len(tops))
    peaks = [
        (edges[i] + edges[i + 1]) / 2
        for i in range(len(smooth))
        if smooth[i] >= least
        and smooth[i] >= (smooth[i - 1] if i > 0 else 0)
        and smooth[i] >= (smooth[i + 1] if i + 1 < len(smooth) else 0)
    ]
    candidates = [p for p in sorted(peaks, reverse=True) if p > floor_level + 0.03]
    return candidates[:8] if candidates else [float(edges[-1])]


def _opening_from_region(
    labels: np.ndarray,
    index: int,
    region: tuple[slice, slice],
    blocked: np.ndarray,
    known: np.ndarray,
    top: np.ndarray,
    lo: np.ndarray,
    rim: float,
) -> _Opening | None:
    """An opening if the free region is mostly bordered by structure (rather than by the edge
    of the data) that ends at this height (else this is a level inside the bin, its walls
    going on above) and roughly rectangular.

    Its sides are the medians, over the region's rows and columns, of where each row or
    column ends, so a leak through a gap in the rim moves them little.
    """
    pad = RING_CELLS + 1
    r0 = slice(max(region[0].start - pad, 0), region[0].stop + pad)
    r1 = slice(max(region[1].start - pad, 0), region[1].stop + pad)
    mask = labels[r0, r1] == index
    filled = ndimage.binary_fill_holes(mask)
    if (filled.sum() - mask.sum()) > 0.35 * filled.sum():
        return None
    ring = ndimage.binary_dilation(filled, iterations=RING_CELLS) & ~filled
    # Around the region: structure, or the edge of the data; free cells the opening cut off
    # from the region say neither.
    border = ring & (blocked[r0, r1] | ~known[r0, r1])
    if not border.any():
        return None
    enclosed = blocked[r0, r1][border]
    if enclosed.mean() < MIN_ENCLOSED:
        return None
    around = top[r0, r1][ring & (top[r0, r1] >= rim - 0.015)]
    if len(around) and np.median(around) > rim + 0.03:
        return None
    lo_ij, hi_ij = np.zeros(2), np.zeros(2)
    for axis in (0, 1):
        lines = np.moveaxis(filled, axis, 1)
        spans = lines.any(axis=1)
        first = np.argmax(lines, axis=1)[spans]
        last = lines.shape[1] - np.argmax(lines[:, ::-1], axis=1)[spans]
        lo_ij[axis], hi_ij[axis] = np.median(first), np.median(last)
    box = np.prod(hi_ij - lo_ij)
    if box <= 0 or filled.sum() < 0.6 * box:
        return None
    # The blocked map was dilated by one cell: the opening is one cell wider on each side.
    offset = np.array([r0.start, r1.start])
    lo_ab = lo + (lo_ij + offset - 1) * GRID_M
    hi_ab = lo + (hi_ij + offset + 1) * GRID_M
    ring_cells = np.argwhere(border)
    open_sides = []
    for axis in (0, 1):
        for side, edge in ((-1, lo_ij[axis]), (1, hi_ij[axis])):
            near = (ring_cells[:, axis] - edge) * side >= -1
            open_sides.append(bool(near.any() and enclosed[near].mean() < 0.5))
    return _Opening(
        centre_ab=(lo_ab + hi_ab) / 2,
        size_ab=hi_ab - lo_ab,
        rim_height=rim,
        open_sides=tuple(open_sides),
    )


def _orientation_fits(
    size_ab: np.ndarray,
    open_sides: tuple[bool, bool, bool, bool],
    size_hint: tuple[float | None, float | None, float | None],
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
            tolerance = max(0.04, 0.1 * given)
            ok &= length <= given + tolerance and (is_open or length >= given - tolerance)
        fits.append(bool(ok))
    return fits


def _orientations(
    opening: _Opening, size_hint: tuple[float | None, float | None, float | None]
) -> list[bool]:
    """Whether the bin's length runs along b rather than a: the hypotheses worth fitting, best
    first. Both when the given size fits the opening either way round."""
    sa, sb = opening.size_ab
    L, W, _ = size_hint
    if L is None and W is None:
        return [bool(sb > sa)]
    fits = _orientation_fits(opening.size_ab, opening.open_sides, size_hint)
    if fits[0] != fits[1]:
        return [fits[1]]
    misfit = [
        sum(abs(s - g) for s, g in zip(seen, (L, W), strict=True) if g is not None)
        for seen in ((sa, sb), (sb, sa))
    ]
    first = bool(misfit[1] < misfit[0])
    return [first, not first]


def _shifts(
    opening: _Opening,
    up: np.ndarray,
    a: np.ndarray,
    size_hint: tuple[float | None, float | None, float | None],
    swap: bool,
) -> list[np.ndarray]:
    """Shifts of the bin's centre from the opening's worth fitting: none, and, where a side of
    the opening ends at the edge of the data (out of view, or the floor hidden behind the near
    wall) and the given size is longer than what is seen, the bin pushed out that way."""
    b = np.cross(up, a)
    given = size_hint[1::-1] if swap else size_hint[:2]
    push = np.zeros(3)
    for k, (direction, seen, extent) in enumerate(
        ((a, opening.size_ab[0], given[0]), (b, opening.size_ab[1], given[1]))
    ):
        low, high = opening.open_sides[2 * k], opening.open_sides[2 * k + 1]
        if extent is not None and low != high and extent - seen > 0.01:
            push += (extent - seen) / 2 * (direction if high else -direction)
    return [np.zeros(3), push] if push.any() else [np.zeros(3)]


def _bin_axes(
    opening: _Opening,
    up: np.ndarray,
    a: np.ndarray,
    size_hint: tuple[float | None, float | None, float | None],
    points: np.ndarray,
    swap: bool,
) -> tuple[np.ndarray, np.ndarray, tuple[float, float, float], tuple[bool, bool, bool]]:
    """Bin x and y axes (length along b if `swap`), the size to fit (given parts, else
    measured) and which parts were measured."""
    b = np.cross(up, a)
    sa, sb = opening.size_ab
    L, W, H = size_hint
    x_axis = b if swap else a
    measured_x, measured_y = (sb, sa) if swap else (sa, sb)
    world_ref = np.array([1.0, 0.0, 0.0]) if abs(x_axis[0]) > 0.1 else np.array([0.0, 1.0, 0.0])
    if x_axis @ world_ref < 0:
        x_axis = -x_axis
    y_axis = np.cross(up, x_axis)
    if H is None:
        s, t, h = along(points, a), along(points, b), along(points, up)
        inside = (np.abs(s - opening.centre_ab[0]) < opening.size_ab[0] / 2 - 0.03) & (
            np.abs(t - opening.centre_ab[1]) < opening.size_ab[1] / 2 - 0.03
        )
        floor = np.percentile(h[inside], 2) if inside.sum() > 20 else opening.rim_height - 0.1
        height = max(opening.rim_height - floor, 0.02)
    else:
        height = H
    size = (L if L is not None else measured_x, W if W is not None else measured_y, height)
    measured = (L is None, W is None, H is None)
    return x_axis, y_axis, tuple(float(v) for v in size), measured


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
    (-1 off the rim)."""


RIM_RINGS = 4
"""Rings sampling the rim's top across its band: the rim is found at a station when any
ring is, so a thin rim and a wide one both count as there."""


def bin_model(
    size: tuple[float, float, float],
    rim_width_m: float,
    spacing_m: float = 0.01,
    with_floor: bool = False,
) -> BinModel:
    """The band of `rim_width_m` just outside the opening at the rim's height, the top
    WALL_BAND_M of the inner walls and, `with_floor`, the inner floor. Only the top of the
    walls: lower down, walls of real totes slope and parts hide them."""
    L, W, H = size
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

    for k in range(RIM_RINGS):
        offset = (k + 0.5) / RIM_RINGS * rim_width_m
        ring = _ring(L / 2 + offset, W / 2 + offset, H, L, W, spacing_m)
        add(ring, (0.0, 0.0, 1.0), RIM, np.arange(len(ring)))
    zs = np.arange(H - min(WALL_BAND_M, 0.75 * H), H - spacing_m / 2, spacing_m)
    for axis, half, other in ((0, L / 2, W / 2), (1, W / 2, L / 2)):
        ga, gz = np.meshgrid(np.arange(-other, other + 1e-9, spacing_m), zs, indexing="ij")
        for sign in (-1.0, 1.0):
            wall = np.zeros((ga.size, 3))
            wall[:, axis] = sign * half
            wall[:, 1 - axis] = ga.ravel()
            wall[:, 2] = gz.ravel()
            normal = [0.0, 0.0, 0.0]
            normal[axis] = -sign
            add(wall, tuple(normal), WALL)
    if with_floor:
        gx, gy = np.meshgrid(
            np.arange(-L / 2 + 0.02, L / 2 - 0.02, spacing_m),
            np.arange(-W / 2 + 0.02, W / 2 - 0.02, spacing_m),
            indexing="ij",
        )
        add(np.c_[gx.ravel(), gy.ravel(), np.zeros(gx.size)], (0.0, 0.0, 1.0), FLOOR)
    return BinModel(
        np.concatenate(points),
        np.concatenate(normals),
        np.concatenate(parts),
        np.concatenate(stations),
    )


def _ring(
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


def _near_model(
    points: np.ndarray, T_world_bin: np.ndarray, size: tuple[float, float, float], margin_m: float
) -> np.ndarray:
    """(N,) bool: points within `margin_m` of the rim or the inner walls of a bin at a pose."""
    L, W, H = size
    p = transform_points(invert(T_world_bin), points)
    ax, ay = np.abs(p[:, 0]), np.abs(p[:, 1])
    inside_xy = (ax < L / 2 + margin_m) & (ay < W / 2 + margin_m)
    near_wall = (np.abs(ax - L / 2) < margin_m) | (np.abs(ay - W / 2) < margin_m)
    height_ok = (p[:, 2] > H - WALL_BAND_M - margin_m) & (p[:, 2] < H + margin_m)
    near_rim = np.abs(p[:, 2] - H) < margin_m
    return inside_xy & height_ok & (near_wall | near_rim)


def _icp_target(
    points: np.ndarray,
    normals: np.ndarray,
    T_world_bin: np.ndarray,
    size: tuple[float, float, float],
    config: LocalizationConfig,
) -> np.ndarray:
    """The data that could be the model (M, 3): near a model point and facing the same way, so
    the outer face of a wall is not mistaken for its inner face."""
    shape = bin_model(size, config.rim_width_m)
    model = transform_points(T_world_bin, shape.points)
    model_normals = rotate_vectors(T_world_bin, shape.normals)
    distance, nearest = cKDTree(model).query(points, distance_upper_bound=0.04)
    close = np.isfinite(distance)
    agree = np.zeros(len(points), bool)
    agree[close] = np.einsum("ij,ij->i", normals[close], model_normals[nearest[close]]) > 0.5
    return points[agree]


def _icp(
    T_world_bin: np.ndarray,
    size: tuple[float, float, float],
    data: np.ndarray,
    config: LocalizationConfig,
) -> np.ndarray:
    """Point-to-plane ICP, coarse to fine correspondence distances.

    The data moves onto the model, not the reverse, so the planes are the model's exact ones
    (normals estimated on a thin rim lean towards its walls and would tilt the fit).
    """
    shape = bin_model(size, config.rim_width_m)
    model = o3d.geometry.PointCloud(
        o3d.utility.Vector3dVector(transform_points(T_world_bin, shape.points))
    )
    model.normals = o3d.utility.Vector3dVector(rotate_vectors(T_world_bin, shape.normals))
    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(data))
    estimation = o3d.pipelines.registration.TransformationEstimationPointToPlane()
    D = np.eye(4)
    for distance in (0.03, 0.01, 0.005):
        result = o3d.pipelines.registration.registration_icp(
            source,
            model,
            distance,
            D,
            estimation,
            o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=20),
        )
        if len(result.correspondence_set) < 30:
            break
        D = np.asarray(result.transformation)
    return invert(D) @ T_world_bin


def _measure_walls(
    T_world_bin: np.ndarray,
    size: tuple[float, float, float],
    measured: tuple[bool, bool, bool],
    points: np.ndarray,
    normals: np.ndarray,
) -> tuple[np.ndarray, tuple[float, float, float], list[str]]:
    """Refine the measured length/width side by side: where the inner face of a wall is seen,
    its median position; else the inner edge of the rim there (a tilted camera sees the rim of
    the near wall but not its inner face)."""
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
        spanned = np.abs(p[:, 1 - axis]) < half[1 - axis] - 0.02
        for k, sign in enumerate((-1.0, 1.0)):
            offset = sign * p[:, axis] - half[axis]
            face = (
                spanned
                & (np.abs(offset) < 0.03)
                & (p[:, 2] > H - WALL_BAND_M)
                & (p[:, 2] < H - 0.01)
                & (-sign * n[:, axis] > 0.8)
            )
            rim = spanned & (offset > -0.03) & (offset < 0.07) & (np.abs(p[:, 2] - H) < 0.006)
            if face.sum() >= 30:
                sides[axis][k] = float(np.median(p[face, axis]))
            elif rim.sum() >= 15:
                edge = np.percentile(offset[rim], 3)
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


def _disagreeing_views(
    T_world_bin: np.ndarray,
    size: tuple[float, float, float],
    views: list[View],
    config: LocalizationConfig,
) -> list[str]:
    """A warning for each view whose own depth image disagrees with the fused fit: with
    several cameras, usually a sign that its extrinsic calibration is off."""
    warnings = []
    for i, view in enumerate(views):
        parts, _, _ = _fit_quality(T_world_bin, size, [view], config)
        if parts and min(parts.values()) < config.min_fit_quality:
            scores = ", ".join(f"{k} {v:.0%}" for k, v in parts.items())
            warnings.append(
                f"the views disagree: view {i}'s own depth image puts only {scores} of the "
                "visible bin model on its data; check the cameras' camera_to_world calibration"
            )
    return warnings


def _fit_quality(
    T_world_bin: np.ndarray,
    size: tuple[float, float, float],
    views: list[View],
    config: LocalizationConfig,
) -> tuple[dict[str, float], float, int]:
    """(matched fraction per part seen, RMS distance of the matched, visible count) of the model
    points (rim, wall tops, floor) that a camera should see, judged against its depth image.

    A point is visible in a view when it falls in the image, faces the camera, has a reading
    there and is not hidden behind a nearer one (a part in the bin); it is matched when that
    reading lies within `inlier_m` of it. A reading beyond it (seeing through where the model
    puts a surface) counts against the fit, which catches a wrong height or size.
    """
    shape = bin_model(size, config.rim_width_m, with_floor=True)
    model = transform_points(T_world_bin, shape.points)
    normals = rotate_vectors(T_world_bin, shape.normals)
    visible = np.zeros(len(model), bool)
    matched = np.zeros(len(model), bool)
    error = np.full(len(model), np.inf)
    for view in views:
        uv, z = project(view.K, view.T_world_camera, model)
        to_camera = view.T_world_camera[:3, 3] - model
        distance = np.linalg.norm(to_camera, axis=1)
        cos = np.einsum("ij,ij->i", normals, to_camera) / np.maximum(distance, 1e-9)
        u, v = np.rint(uv[:, 0]), np.rint(uv[:, 1])
        height, width = view.size
        ok = (cos > 0.3) & (z > 0.05) & (u >= 0) & (u < width) & (v >= 0) & (v < height)
        index = np.flatnonzero(ok)
        reading = view.depth_m[v[ok].astype(int), u[ok].astype(int)]
        has = np.isfinite(reading) & (reading > 0)
        index, reading = index[has], reading[has]
        off = (reading - z[index]) * cos[index]
        seen = off > -HIDDEN_M
        visible[index[seen]] = True
        good = np.abs(off) <= config.inlier_m
        matched[index[good]] = True
        error[index[good]] = np.minimum(error[index[good]], np.abs(off[good]))
    count = int(visible.sum())
    parts = {}
    rim = shape.part == RIM
    stations = shape.station[rim]
    seen_at = np.bincount(stations, weights=visible[rim]) > 0
    found_at = np.bincount(stations, weights=matched[rim]) > 0
    if seen_at.sum() >= 20:
        parts["rim"] = float(found_at[seen_at].mean())
    for name, part in (("walls", WALL), ("floor", FLOOR)):
        if (visible & (shape.part == part)).sum() >= 20:
            parts[name] = float(matched[visible & (shape.part == part)].mean())
    rmse = float(np.sqrt(np.mean(error[matched] ** 2))) if matched.any() else float("nan")
    return parts, rmse, count
