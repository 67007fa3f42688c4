"""Bin localization: find the rim, then fit a model of the rim and inner walls with ICP.

Like the paper's matching of a 3D model of the bin's top edges, without Halcon:
1. search (localization.search): the up direction, the yaw and the opening on a coarse cloud;
2. hypotheses: for each way the opening leaves open (length along either axis; the bin pushed
   towards a side the data does not reach), a first pose;
3. refine (localization.refine): ICP of a rim-and-walls model (localization.bin_model), measuring
   the sides the caller left unknown;
4. quality (localization.quality): per part (rim, walls, floor), the share of the model points
   the cameras should see that their depth images confirm; the best hypothesis wins, and below
   the threshold the answer is BinNotFoundError, never a silent pose.

The bin frame has its origin at the centre of the inner floor, x along the length, y along the
width, z up out of the bin. Its x axis is chosen to point along world +x (or +y) rather than
against it, which fixes the bin's 180-degree symmetry.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from service.core.config import LocalizationConfig, RimSearchConfig
from service.core.errors import BinNotFoundError
from service.core.geometry import along, make_transform
from service.core.scene import View
from service.perception.localization.quality import disagreeing_views, fit_quality
from service.perception.localization.refine import icp, icp_target, measure_walls, near_model
from service.perception.localization.search import (
    Opening,
    SizeHint,
    find_opening,
    orientation_fits,
    up_direction,
    wall_axis,
)
from service.perception.pointcloud import nearby_normals, voxel_downsample

Size = tuple[float, float, float]


@dataclass(frozen=True)
class BinFit:
    """Where the bin is and how well the model fitted."""

    T_world_bin: np.ndarray
    """(4, 4) bin -> world."""
    size_m: Size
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
    size: Size
    measured: tuple[bool, bool, bool]
    parts: dict[str, float]
    rmse_m: float
    visible: int
    warnings: list[str]

    @property
    def quality(self) -> float:
        return min(self.parts.values()) if self.parts else 0.0


def localize_bin(
    points_world: np.ndarray,
    view_ids: np.ndarray,
    views: list[View],
    size_hint: SizeHint,
    config: LocalizationConfig | None = None,
) -> BinFit:
    """Find `T_world_bin` in a fused cloud; parts of `size_hint` left None are measured.

    points_world: (N, 3) metres; view_ids: (N,) index into `views` of the view each point
    came from. Raises BinNotFoundError when no bin fits well enough.
    """
    config = config or LocalizationConfig()
    search = config.search
    centres = np.array([v.T_world_camera[:3, 3] for v in views])
    stride = search.coarse_stride
    coarse = voxel_downsample(
        points_world[::stride], config.coarse_voxel_m, view_ids=view_ids[::stride]
    )
    if len(coarse.points) < search.min_coarse_points:
        raise BinNotFoundError(
            f"bin not found: only {len(coarse.points)} points at "
            f"{config.coarse_voxel_m * 100:g} cm "
            "resolution; the depth images show almost nothing"
        )
    normals = nearby_normals(
        coarse.points, search.normal_radius_m, search.normal_neighbors, centres[coarse.view_ids]
    )
    up = up_direction(normals, views, search)
    yaw_axis = wall_axis(normals, up, search)
    opening = find_opening(coarse.points, up, yaw_axis, size_hint, search)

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
        for swap in _orientations(opening, size_hint, search)
        for shift in _shifts(opening, up, yaw_axis, size_hint, swap, search)
    ]
    best = max(fits, key=lambda f: f.quality)
    T_world_bin, size, measured, parts, rmse, visible, warnings = best
    quality = best.quality
    if len(views) > 1:
        warnings += disagreeing_views(T_world_bin, size, views, config)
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
    if visible < config.quality.min_visible_model_points:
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
    opening: Opening,
    up: np.ndarray,
    a: np.ndarray,
    size_hint: SizeHint,
    coarse_points: np.ndarray,
    swap: bool,
    shift: np.ndarray,
    config: LocalizationConfig,
) -> _Hypothesis:
    """Refine one hypothesis of the bin on the opening (its orientation, a shift of its
    centre): ICP, measured sides, quality."""
    refine = config.refine
    centres = np.array([v.T_world_camera[:3, 3] for v in views])
    x_axis, y_axis, size, measured = _bin_axes(
        opening, up, a, size_hint, coarse_points, swap, config.search
    )
    centre = opening.centre_ab[0] * a + opening.centre_ab[1] * np.cross(up, a) + shift
    origin = centre + (opening.rim_height - size[2]) * up
    T_world_bin = make_transform(np.stack([x_axis, y_axis, up], axis=1), origin)

    margin = refine.near_margin_measured_m if any(measured) else refine.near_margin_m
    near = near_model(points_world, T_world_bin, size, margin, config.model.wall_band_m)
    fine = voxel_downsample(points_world[near], config.fine_voxel_m, view_ids=view_ids[near])
    fine_normals = nearby_normals(
        fine.points, refine.normal_radius_m, refine.normal_neighbors, centres[fine.view_ids]
    )
    target = icp_target(fine.points, fine_normals, T_world_bin, size, config)
    T_world_bin = icp(T_world_bin, size, target, config)
    warnings: list[str] = []
    if any(measured[:2]):
        T_world_bin, size, warnings = measure_walls(
            T_world_bin, size, measured, fine.points, fine_normals, config
        )
        target = icp_target(fine.points, fine_normals, T_world_bin, size, config)
        T_world_bin = icp(T_world_bin, size, target, config)
    parts, rmse, visible = fit_quality(T_world_bin, size, views, config)
    return _Hypothesis(T_world_bin, size, measured, parts, rmse, visible, warnings)


def bin_size_in_frame(
    points_world: np.ndarray,
    T_world_bin: np.ndarray,
    size_hint: SizeHint,
    config: LocalizationConfig | None = None,
) -> tuple[Size, list[str]]:
    """Measure the parts of the size left None for a bin whose pose is given (from the rim
    search, about 1 cm accurate)."""
    search = (config or LocalizationConfig()).search
    coarse = voxel_downsample(points_world[:: search.coarse_stride], search.grid_m)
    up, x_axis = T_world_bin[:3, 2], T_world_bin[:3, 0]
    opening = find_opening(coarse.points, up, x_axis, size_hint, search)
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


def _size_text(size: Size) -> str:
    return " x ".join(f"{s:.3f}" for s in size) + " m"


def _orientations(opening: Opening, size_hint: SizeHint, config: RimSearchConfig) -> list[bool]:
    """Whether the bin's length runs along b rather than a: the hypotheses worth fitting, best
    first. Both when the given size fits the opening either way round."""
    sa, sb = opening.size_ab
    L, W, _ = size_hint
    if L is None and W is None:
        return [bool(sb > sa)]
    fits = orientation_fits(opening.size_ab, opening.open_sides, size_hint, config)
    if fits[0] != fits[1]:
        return [fits[1]]
    misfit = [
        sum(abs(s - g) for s, g in zip(seen, (L, W), strict=True) if g is not None)
        for seen in ((sa, sb), (sb, sa))
    ]
    first = bool(misfit[1] < misfit[0])
    return [first, not first]


def _shifts(
    opening: Opening,
    up: np.ndarray,
    a: np.ndarray,
    size_hint: SizeHint,
    swap: bool,
    config: RimSearchConfig,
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
        if extent is not None and low != high and extent - seen > config.min_shift_m:
            push += (extent - seen) / 2 * (direction if high else -direction)
    return [np.zeros(3), push] if push.any() else [np.zeros(3)]


def _bin_axes(
    opening: Opening,
    up: np.ndarray,
    a: np.ndarray,
    size_hint: SizeHint,
    points: np.ndarray,
    swap: bool,
    config: RimSearchConfig,
) -> tuple[np.ndarray, np.ndarray, Size, tuple[bool, bool, bool]]:
    """Bin x and y axes (length along b if `swap`), the size to fit (given parts, else
    measured) and which parts were measured."""
    b = np.cross(up, a)
    sa, sb = opening.size_ab
    L, W, H = size_hint
    x_axis = b if swap else a
    measured_x, measured_y = (sb, sa) if swap else (sa, sb)
    world_ref = (
        np.array([1.0, 0.0, 0.0])
        if abs(x_axis[0]) > config.world_axis_min
        else np.array([0.0, 1.0, 0.0])
    )
    if x_axis @ world_ref < 0:
        x_axis = -x_axis
    y_axis = np.cross(up, x_axis)
    if H is None:
        s, t, h = along(points, a), along(points, b), along(points, up)
        inset = config.floor_inset_m
        inside = (np.abs(s - opening.centre_ab[0]) < opening.size_ab[0] / 2 - inset) & (
            np.abs(t - opening.centre_ab[1]) < opening.size_ab[1] / 2 - inset
        )
        floor = (
            np.percentile(h[inside], config.floor_percentile)
            if inside.sum() > config.min_floor_points
            else opening.rim_height - config.unseen_floor_depth_m
        )
        height = max(opening.rim_height - floor, config.min_height_m)
    else:
        height = H
    size = (L if L is not None else measured_x, W if W is not None else measured_y, height)
    measured = (L is None, W is None, H is None)
    return x_axis, y_axis, tuple(float(v) for v in size), measured
