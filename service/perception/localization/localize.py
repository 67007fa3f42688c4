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

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from service.core.config import SQUARE_BIN_M, LocalizationConfig, RimSearchConfig
from service.core.deadline import Checkpoint, no_deadline
from service.core.errors import BIN_FIT_SUSPECT, BinNotFoundError
from service.core.geometry import along, make_transform
from service.core.scene import PosePrior, View
from service.perception.localization.quality import FitCheck, disagreeing_views, fit_quality
from service.perception.localization.refine import (
    held_axes,
    hold,
    icp,
    icp_target,
    level_on_floor,
    measure_walls,
    near_model,
    wall_slope,
)
from service.perception.localization.search import (
    Opening,
    OpeningMismatchError,
    SizeHint,
    find_openings,
    orientation_fits,
    rim_matches,
    up_direction,
    wall_axes,
)
from service.perception.pointcloud import nearby_normals, voxel_downsample

Size = tuple[float, float, float]

_HYPOTHESIS_THREADS = ThreadPoolExecutor(max_workers=2, thread_name_prefix="localize")
"""Hypotheses are refined two at a time: most of numpy's work leaves the GIL, so one request's
localization uses both cores where it is numpy's (open3d's normals and ICP hold the GIL, up to
about 30 ms a call on the bundled and real scenes)."""


@dataclass(frozen=True)
class BinFit:
    """Where the bin is, how well the model fitted and how sure the answer is."""

    T_world_bin: np.ndarray
    """(4, 4) bin -> world."""
    size_m: Size
    """Inner (length, width, height) used for the fit."""
    measured: tuple[bool, bool, bool]
    """Which parts of `size_m` were measured rather than given."""
    wall_slope: float
    """How far the inner walls lean out per metre of height, as measured (0: vertical)."""
    fit_quality: float
    """The worst of `part_quality`: every part of the bin the cameras see must fit."""
    part_quality: dict[str, float]
    """Per part seen (rim, walls, floor): fraction of its visible model points on the data."""
    confidence: float
    """0..1: the fit quality, lowered where cues are missing or another placement fits about
    as well. Below LocalizationConfig.min_confidence the answer is a refusal; below
    suspect_confidence it carries a bin_fit_suspect warning."""
    suspect: bool
    """The fit may be wrong: `warnings` says why (the warning starting with bin_fit_suspect)."""
    rmse_m: float
    """RMS distance of the matched model points."""
    visible_model_points: int
    warnings: list[str] = field(default_factory=list)


class Hypothesis(NamedTuple):
    """One refined guess at the bin (or at a mesh container), how well it fits and how sure it
    is."""

    T_world_bin: np.ndarray
    size: Size
    wall_slope: float
    measured: tuple[bool, bool, bool]
    check: FitCheck
    warnings: list[str]
    confidence: float
    doubts: list[str]
    """Why the fit may be wrong (see `judge`)."""

    @property
    def quality(self) -> float:
        return min(self.check.parts.values()) if self.check.parts else 0.0


def localize_bin(
    points_world: np.ndarray,
    view_ids: np.ndarray,
    views: list[View],
    size_hint: SizeHint,
    config: LocalizationConfig | None = None,
    prior: PosePrior | None = None,
    checkpoint: Checkpoint = no_deadline,
) -> BinFit:
    """Find `T_world_bin` in a fused cloud; parts of `size_hint` left None are measured.

    points_world: (N, 3) metres; view_ids: (N,) index into `views` of the view each point
    came from. Raises BinNotFoundError when no bin fits well enough; a fit that may be wrong
    comes back `suspect`, with the reason in its warnings. With a cell's `prior` (and the
    whole size known), the fit starts from the commissioned pose and the full search runs only
    when that fit is unsure; either way only a placement within the prior's window is an
    answer. `checkpoint` is passed between the search's steps and before each hypothesis.
    """
    config = config or LocalizationConfig()
    search = config.search
    if prior is not None and all(s is not None for s in size_hint):
        fit = _near_prior(points_world, view_ids, views, size_hint, prior, config)
        if fit is not None:
            return fit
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
    checkpoint("localize")
    normals = nearby_normals(
        coarse.points, search.normal_radius_m, search.normal_neighbors, centres[coarse.view_ids]
    )
    up = up_direction(normals, views, search)
    axes = wall_axes(normals, up, search)
    checkpoint("localize")
    openings, larger = _openings(coarse.points, up, axes, size_hint, config)
    firsts = [
        _first_pose(opening, up, size_hint, coarse.points, swap, shift, search)
        for opening in openings
        for swap in _orientations(opening, size_hint, search)
        for shift in _shifts(opening, up, size_hint, swap, search)
    ]
    checkpoint("localize")
    fine = fine_cloud(points_world, view_ids, views, firsts, config)

    def fit(first: FirstPose) -> Hypothesis:
        checkpoint("localize")
        return _refine_at(points_world, fine, views, first, config)

    fits = list(_HYPOTHESIS_THREADS.map(fit, firsts))
    if prior is not None:
        fits = [f for f in fits if within_window(f.T_world_bin, prior, f.size)]
        if not fits:
            raise BinNotFoundError(
                "bin not found within the cell profile's window (the bin moved more than "
                f"{prior.window_m * 100:g} cm or {np.degrees(prior.window_rad):g} degrees from "
                "where it was commissioned, or is out of view): check the cell with "
                "`graspd cell check`"
            )
    best, rival = _choose(fits, views[0], config)
    doubts = list(best.doubts)
    if larger is not None:
        doubts.append(
            f"a rim encloses a larger opening of {larger[0]:.3f} x {larger[1]:.3f} m around "
            "it: the bin given may be too small (a pocket among parts fits it)"
        )
    if rival is not None:
        moved = np.linalg.norm(rival.T_world_bin[:3, 3] - best.T_world_bin[:3, 3])
        doubts.append(
            f"another placement {moved * 100:.0f} cm away fits about as well (confidence "
            f"{rival.confidence:.2f} against {best.confidence:.2f}; with several bins in view "
            "the one nearest the first camera's optical axis is taken): give the cell a pose "
            "prior"
        )
    return answer(best, doubts, views, config)


class FirstPose(NamedTuple):
    """A hypothesis before refinement: a first pose of the bin, its size, and which of its
    sides were measured from the data (length, width, height)."""

    T_world_bin: np.ndarray
    size: Size
    measured: tuple[bool, bool, bool]


@dataclass(frozen=True)
class FineCloud:
    """The cloud ICP fits to: the scene at `fine_voxel_m` near the rims and upper walls of every
    first pose, with normals facing the camera that saw each voxel, made once and shared by them
    all (each hypothesis voxelizing its own data took as long as its ICP)."""

    points: np.ndarray
    """(M, 3) world frame, metres."""
    normals: np.ndarray
    """(M, 3) unit."""


def fine_cloud(
    points_world: np.ndarray,
    view_ids: np.ndarray,
    views: list[View],
    firsts: list[FirstPose],
    config: LocalizationConfig,
) -> FineCloud:
    """The points near any first pose's model (`near_model`), voxelized at `fine_voxel_m`, with
    normals: a voxel all of whose points are near a hypothesis is the one it voxelized alone
    before; voxels and normals at the edge of its region now use the data beyond it too."""

    def near(first: FirstPose) -> np.ndarray:
        T_world_bin, size, _ = first
        margin = _near_margin(first, config)
        return near_model(points_world, T_world_bin, size, margin, config.model.wall_band_m)

    inside = np.logical_or.reduce(list(_HYPOTHESIS_THREADS.map(near, firsts)))
    fine = voxel_downsample(points_world[inside], config.fine_voxel_m, view_ids=view_ids[inside])
    centres = np.array([v.T_world_camera[:3, 3] for v in views])
    refine = config.refine
    normals = nearby_normals(
        fine.points, refine.normal_radius_m, refine.normal_neighbors, centres[fine.view_ids]
    )
    return FineCloud(fine.points, normals)


def _near_margin(first: FirstPose, config: LocalizationConfig) -> float:
    """How far from the model the data a hypothesis fits to may lie: wider where a side is
    measured, never more than a share of the bin's height."""
    refine = config.refine
    margin = refine.near_margin_measured_m if any(first.measured) else refine.near_margin_m
    return min(margin, refine.target_max_height_share * first.size[2])


def tray_config(config: LocalizationConfig) -> LocalizationConfig:
    """A tray's localization: a bin's, always levelled on its floor whatever its height (a
    tray's floor is the support the parts lie on, and its walls are short)."""
    refine = config.refine.model_copy(update={"level_below_height_m": float("inf")})
    return config.model_copy(update={"refine": refine})


def _near_prior(
    points_world: np.ndarray,
    view_ids: np.ndarray,
    views: list[View],
    size: Size,
    prior: PosePrior,
    config: LocalizationConfig,
) -> BinFit | None:
    """The fit refined from a cell profile's pose, when it is sure and within the window;
    None sends the caller to the full search (the bin moved too far for ICP to follow, or
    something covers it)."""
    first = FirstPose(prior.T_world_bin, size, (False, False, False))
    fine = fine_cloud(points_world, view_ids, views, [first], config)
    fit = _refine_at(points_world, fine, views, first, config, config.prior_passes)
    if fit.confidence < config.suspect_confidence or fit.doubts:
        return None
    if not within_window(fit.T_world_bin, prior, size):
        return None
    return answer(fit, [], views, config)


def within_window(T_world_bin: np.ndarray, prior: PosePrior, size: Size) -> bool:
    """Whether a fitted pose lies within the prior's window (yaw modulo the bin's half turn,
    or its quarter turn when it is square)."""
    moved = float(np.linalg.norm(T_world_bin[:3, 3] - prior.T_world_bin[:3, 3]))
    x, x_prior = T_world_bin[:3, 0], prior.T_world_bin[:3, 0]
    cos = abs(float(x @ x_prior))
    if abs(size[0] - size[1]) < SQUARE_BIN_M:
        cos = max(cos, abs(float(x @ prior.T_world_bin[:3, 1])))
    return moved <= prior.window_m and cos >= np.cos(prior.window_rad)


def answer(
    best: Hypothesis, doubts: list[str], views: list[View], config: LocalizationConfig
) -> BinFit:
    """The chosen hypothesis as an answer: refused when not sure enough, suspect (with the
    reasons first among the warnings) when not quite sure or when there is any doubt (its
    own, or `doubts` about the choice among hypotheses)."""
    warnings = list(best.warnings)
    if len(views) > 1:
        warnings += disagreeing_views(best.T_world_bin, best.size, views, config, best.wall_slope)
    check, size = best.check, best.size
    if check.visible < config.quality.min_visible_model_points:
        raise BinNotFoundError(
            f"bin not found: the fitted {_size_text(size)} bin would be almost out of view "
            f"({check.visible} model points visible)"
        )
    if best.confidence < config.min_confidence:
        parts = check.parts
        worst = min(parts, key=parts.get) if parts else "rim"
        scores = ", ".join(f"{k} {v:.0%}" for k, v in parts.items()) or "no part seen"
        raise BinNotFoundError(
            f"bin not found: the best fit of a {_size_text(size)} bin has confidence "
            f"{best.confidence:.2f}, under the {config.min_confidence:.2f} needed (share of the "
            f"visible model on the data: {scores}"
            + "".join(f"; {d}" for d in best.doubts)
            + f"); check the bin {'height' if worst == 'floor' else 'size'} and that the rim "
            "is in view"
        )
    suspect = best.confidence < config.suspect_confidence or bool(doubts)
    if suspect:
        warnings.insert(
            0,
            f"{BIN_FIT_SUSPECT}: the bin fit may be wrong (confidence {best.confidence:.2f}; "
            f"{config.suspect_confidence:.2f} or more is sure): "
            + ("; ".join(doubts) or "its parts fit the data only partly")
            + "; check the picture or give the bin's pose",
        )
    return BinFit(
        T_world_bin=best.T_world_bin,
        size_m=size,
        measured=best.measured,
        wall_slope=best.wall_slope,
        fit_quality=best.quality,
        part_quality=check.parts,
        confidence=best.confidence,
        suspect=suspect,
        rmse_m=check.rmse_m,
        visible_model_points=check.visible,
        warnings=warnings,
    )


def _choose(
    fits: list[Hypothesis], view: View, config: LocalizationConfig
) -> tuple[Hypothesis, Hypothesis | None]:
    """The answer and, if another placement fits about as well, that rival. Among near-equal
    fits of different placements (several bins in view), the one whose centre lies nearest
    the first camera's optical axis."""
    top = max(f.confidence for f in fits)
    close = [f for f in fits if f.confidence >= top - config.rival_margin]
    axis, origin = view.T_world_camera[:3, 2], view.T_world_camera[:3, 3]

    def off_axis(f: Hypothesis) -> float:
        d = f.T_world_bin[:3, 3] - origin
        return float(np.linalg.norm(d - (d @ axis) * axis))

    best = min(close, key=off_axis) if len(close) > 1 else close[0]
    rivals = [f for f in close if not _same_placement(f.T_world_bin, best.T_world_bin, config)]
    return best, max(rivals, key=lambda f: f.confidence) if rivals else None


def _same_placement(T_a: np.ndarray, T_b: np.ndarray, config: LocalizationConfig) -> bool:
    """Within the rival distance and angle (modulo the bin's half turn about its z)."""
    if np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]) > config.rival_distance_m:
        return False
    cos = abs(float(T_a[:3, 0] @ T_b[:3, 0]))
    tilt = float(T_a[:3, 2] @ T_b[:3, 2])
    return min(cos, tilt) > np.cos(config.rival_angle_rad)


def judge(
    check: FitCheck, config: LocalizationConfig, size_given: bool = True
) -> tuple[float, list[str]]:
    """The confidence of a fit, and its doubts: why it may be wrong (each makes an answer
    suspect; missing cues, and a rim seen past when the size was given, also lower the
    confidence below its worst part's score)."""
    confidence = min(check.parts.values()) if check.parts else 0.0
    doubts = []
    if len(check.parts) < 2:
        confidence *= config.missing_cue_factor
        seen = next(iter(check.parts), "nothing")
        doubts.append(f"only its {seen} was seen to judge it")
    if check.worst_side is not None and check.worst_side[1] < config.quality.min_side_share:
        side, share = check.worst_side
        doubts.append(
            f"the cameras see past its rim on the {side} side ({share:.0%} of that side on "
            "the data): the bin may reach farther that way, or stand elsewhere"
        )
        if size_given:
            confidence *= config.missing_cue_factor
    for axis in check.unheld:
        doubts.append(
            f"nothing confirms its position along its {axis}: neither end's rim nor a wall "
            "across it is seen"
        )
    if check.floor_seen < config.min_floor_seen:
        confidence *= config.missing_cue_factor
        doubts.append(
            f"its floor is nowhere on the data ({check.floor_seen:.0%} of the floor in view), "
            "so its depth is unconfirmed"
        )
    return confidence, doubts


def _openings(
    points: np.ndarray,
    up: np.ndarray,
    axes: list[np.ndarray],
    size_hint: SizeHint,
    config: LocalizationConfig,
) -> tuple[list[Opening], tuple[float, float] | None]:
    """First guesses at the opening: the free regions enclosed by a rim (along the likeliest
    axes) and, when the length and width are known, the placements along each candidate axis
    whose rim line the data fills best; and, if a rim encloses an opening larger than the
    size given, that opening's size (the answer is then suspect: perhaps a pocket in a bigger
    bin)."""
    larger = None
    try:
        openings = find_openings(points, up, axes[0], size_hint, config.search)
    except BinNotFoundError as error:
        if size_hint[0] is None or size_hint[1] is None:
            raise
        openings, refusal = [], error
        if isinstance(error, OpeningMismatchError):
            given = max(size_hint[0], size_hint[1])
            tolerance = max(
                config.search.size_tolerance_m, config.search.size_tolerance_share * given
            )
            if error.opening_size_m[0] > given + tolerance:
                larger = error.opening_size_m
    if size_hint[0] is not None and size_hint[1] is not None:
        size = (size_hint[0], size_hint[1])
        matches = [m for a in axes for m in rim_matches(points, up, a, size, config.search)]
        matches.sort(key=lambda m: -m.share)
        openings += matches[: config.search.rim_match_hypotheses]
        if not openings:
            raise refusal
    distinct: list[Opening] = []
    for opening in openings:
        if not any(_same_opening(opening, kept, up, config.search) for kept in distinct):
            distinct.append(opening)
    return distinct, larger


def _same_opening(o: Opening, p: Opening, up: np.ndarray, config: RimSearchConfig) -> bool:
    """Two first guesses ICP would take to the same fit: about the same axis, height, centre
    and size."""
    if abs(o.a @ p.a) < np.cos(config.wall_refine_window_rad / 4) and abs(
        o.a @ np.cross(up, p.a)
    ) < np.cos(config.wall_refine_window_rad / 4):
        return False
    b = np.cross(up, o.a)
    centre_o = o.centre_ab[0] * o.a + o.centre_ab[1] * b
    centre_p = p.centre_ab[0] * p.a + p.centre_ab[1] * np.cross(up, p.a)
    size_p = p.size_ab if abs(o.a @ p.a) > 0.5 else p.size_ab[::-1]
    d = config.rim_match_distinct_m
    return bool(
        abs(o.rim_height - p.rim_height) < d
        and np.linalg.norm(centre_o - centre_p) < d
        and np.all(np.abs(o.size_ab - size_p) < d)
    )


def _first_pose(
    opening: Opening,
    up: np.ndarray,
    size_hint: SizeHint,
    coarse_points: np.ndarray,
    swap: bool,
    shift: np.ndarray,
    config: RimSearchConfig,
) -> FirstPose:
    """One hypothesis of the bin on the opening (its orientation, a shift of its centre)."""
    a = opening.a
    x_axis, y_axis, size, measured = _bin_axes(opening, up, size_hint, coarse_points, swap, config)
    centre = opening.centre_ab[0] * a + opening.centre_ab[1] * np.cross(up, a) + shift
    origin = centre + (opening.rim_height - size[2]) * up
    T_world_bin = make_transform(np.stack([x_axis, y_axis, up], axis=1), origin)
    return FirstPose(T_world_bin, size, measured)


def _refine_at(
    points_world: np.ndarray,
    shared: FineCloud,
    views: list[View],
    first: FirstPose,
    config: LocalizationConfig,
    passes: int = 1,
) -> Hypothesis:
    """A first pose refined: the walls' lean measured and ICP on the data near the model (`passes`
    times, each from the last fit and without its coarsest step), a shallow bin levelled on
    its floor (its short walls hold the tilt loosely), the sides left unknown measured, the fit
    judged. For a known size, along an axis no fitted data faces, the fit with the first pose's
    position there is judged too (ICP's move along it is a guess: the rim's flat top lets it
    slide, or its edges pull it right), and the better kept."""
    refine = config.refine
    T_world_bin, size, measured = first
    near = near_model(
        shared.points, T_world_bin, size, _near_margin(first, config), config.model.wall_band_m
    )
    fine = shared.points[near]
    fine_normals = shared.normals[near]
    T_first = T_world_bin
    for k in range(passes):
        slope = wall_slope(fine, fine_normals, T_world_bin, size, config)
        target = icp_target(fine, fine_normals, T_world_bin, size, config, slope)
        if k == 0:
            held = held_axes(fine_normals[target], T_world_bin, config)
        distances = refine.icp_distances_m[1 if k else 0 :]
        T_world_bin = icp(T_world_bin, size, fine[target], config, slope, distances)
    if size[2] <= refine.level_below_height_m:
        floor_data = points_world[:: refine.level_stride]
        T_world_bin = level_on_floor(T_world_bin, size, floor_data, config)
    warnings: list[str] = []
    if any(measured[:2]):
        T_world_bin, size, warnings = measure_walls(
            T_world_bin, size, measured, fine, fine_normals, config
        )
        target = icp_target(fine, fine_normals, T_world_bin, size, config, slope)
        T_world_bin = icp(T_world_bin, size, fine[target], config, slope)
    poses = [T_world_bin]
    if held.any() and not any(measured[:2]):
        poses.append(hold(T_world_bin, T_first, held))
    judged = []
    for T in poses:
        check = fit_quality(T, size, views, config, slope)
        judged.append((T, check, *judge(check, config, not any(measured[:2]))))
    T_world_bin, check, confidence, doubts = max(judged, key=lambda j: j[2])
    return Hypothesis(T_world_bin, size, slope, measured, check, warnings, confidence, doubts)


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
    opening = find_openings(coarse.points, up, x_axis, size_hint, search)[0]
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
    size_hint: SizeHint,
    swap: bool,
    config: RimSearchConfig,
) -> list[np.ndarray]:
    """Shifts of the bin's centre from the opening's worth fitting: none, and, where a side of
    the opening ends at the edge of the data (out of view, or the floor hidden behind the near
    wall) and the given size is longer than what is seen, the bin pushed out that way."""
    a = opening.a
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
    size_hint: SizeHint,
    points: np.ndarray,
    swap: bool,
    config: RimSearchConfig,
) -> tuple[np.ndarray, np.ndarray, Size, tuple[bool, bool, bool]]:
    """Bin x and y axes (length along b if `swap`), the size to fit (given parts, else
    measured) and which parts were measured."""
    a = opening.a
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
