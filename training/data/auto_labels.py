"""Automatic annotation of simulated scenes in the paper's style.

The simulator knows what a camera does not: which part each pixel shows, its mass, its full
geometry and what rests on it. The rules below use that knowledge the way the paper's
annotators used their experience with the real end effectors. Borderline cases stay neutral
(suction) or unannotated (gripper), as a careful annotator would leave them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.core.config import SuctionCup, TwoFingerGripper
from service.perception.heightmap import HeightmapGrid, sample_nearest
from training.data.annotation_tools import BAD, GOOD, NEUTRAL
from training.data.labels_3d import GripperLine
from training.sim.render import Mesh, RayHits, SurfaceProbe, cast_down


@dataclass(frozen=True)
class PartStatus:
    """What the simulation says about each part, (P,) arrays."""

    mass_kg: np.ndarray
    pinned: np.ndarray
    """Another part rests on it."""


def suction_mask(
    hits: RayHits,
    mesh_part: np.ndarray,
    probe: SurfaceProbe,
    T_bin_world: np.ndarray,
    bin_size_m: tuple[float, float, float],
    status: PartStatus,
    cup: SuctionCup,
) -> np.ndarray:
    """(H, W) uint8 suction classes of a camera view.

    Good: on a free part light enough for the cup, the cup would seal — the true surface of
    that part lies within the seal tolerance of the contact's tangent plane everywhere on the
    cup's disc (radius + 1 mm; probed by rays along the normal, so edges, holes, tight
    curvature and parts lying on top all break the seal, while a gently curved face seals) —,
    the normal is within reach (tilt margin 5 degrees) and the cup clears the walls. Neutral:
    bin, background, and pixels that seal only with lenient limits (60 % of the radius, twice
    the tolerance). Bad: every other part pixel.

    mesh_part: (M,) part index of each mesh the probe holds, -1 for bin and ground.
    """
    part = np.append(mesh_part, -1)[hits.mesh_ids]
    on_part = part >= 0
    R, t = T_bin_world[:3, :3], T_bin_world[:3, 3]
    points = hits.points_world[on_part] @ R.T + t
    normals = hits.normals_world[on_part] @ R.T
    meshes = hits.mesh_ids[on_part]
    r = cup.diameter_m / 2
    tolerance = cup.seal_tolerance_m
    strict = _seals(probe, points, normals, meshes, r + 0.001, tolerance)
    lenient = strict | _seals(probe, points, normals, meshes, 0.6 * r, 2 * tolerance)

    tilt = np.arccos(np.clip(normals[:, 2], -1.0, 1.0))
    wall = np.minimum(
        bin_size_m[0] / 2 - np.abs(points[:, 0]), bin_size_m[1] / 2 - np.abs(points[:, 1])
    )
    usable = np.append(~status.pinned & (status.mass_kg <= cup.max_payload_kg), False)
    usable = usable[part[on_part]]
    margin = np.radians(5.0)
    good = usable & strict & (tilt <= cup.max_tilt_rad - margin) & (wall >= r)
    borderline = usable & ~good & lenient & (tilt <= cup.max_tilt_rad + margin) & (wall >= 0.5 * r)
    classes = np.full(len(points), BAD, dtype=np.uint8)
    classes[good] = GOOD
    classes[borderline] = NEUTRAL
    mask = np.full(part.shape, NEUTRAL, dtype=np.uint8)
    mask[on_part] = classes
    return mask


_RING = np.exp(1j * np.linspace(0.0, 2.0 * np.pi, 8, endpoint=False))


def _seals(probe, points, normals, meshes, radius, tolerance) -> np.ndarray:
    """(P,) bool: rays cast down the normal from 5 cm above, through two rings (radius and
    half of it) of 8 points each, all meet the same mesh within `tolerance` of the tangent
    plane."""
    helper = np.where(np.abs(normals[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    e1 = np.cross(normals, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(normals, e1)
    ring = np.concatenate([_RING, 0.5 * _RING]) * radius  # (16,) complex offsets
    offsets = ring.real[None, :, None] * e1[:, None] + ring.imag[None, :, None] * e2[:, None]
    lift = 0.05
    origins = (points + lift * normals)[:, None, :] + offsets
    directions = np.broadcast_to(-normals[:, None, :], origins.shape)
    t, _, ids = probe.first_hit(origins.reshape(-1, 3), directions.reshape(-1, 3))
    t, ids = t.reshape(len(points), -1), ids.reshape(len(points), -1)
    return ((ids == meshes[:, None]) & (np.abs(lift - t) <= tolerance)).all(axis=1)


@dataclass(frozen=True)
class BinTop:
    """What the gripper annotator knows of the bin from above: true heights and part indices
    (-1: bin or ground) on a grid whose margin covers the walls, and the true surfaces."""

    height: np.ndarray
    """(rows, cols) metres in the bin frame."""
    part_map: np.ndarray
    """(rows, cols) int."""
    grid: HeightmapGrid
    probe: SurfaceProbe

    def at(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Height and part index at continuous pixels (N, 2)."""
        return sample_nearest(self.height, uv), sample_nearest(self.part_map, uv)


def bin_top(
    meshes: list[Mesh],
    mesh_part: np.ndarray,
    T_world_bin: np.ndarray,
    bin_size_m: tuple[float, float, float],
    resolution_m: float,
    probe: SurfaceProbe,
) -> BinTop:
    """The true top view of a bin of meshes ((M,) part index each, -1 for bin and ground) on a
    grid whose 3 cm margin covers the walls."""
    L, W, H = bin_size_m
    grid = HeightmapGrid(L, W, resolution_m, margin_m=0.03)
    height, ids = cast_down(meshes, T_world_bin, grid, H + 0.3, threads=1)
    return BinTop(height, np.append(mesh_part, -1)[ids], grid, probe)


@dataclass(frozen=True)
class _Tolerance:
    """Shifts the gripper limits: strict for calling a grasp good, lenient for calling it bad."""

    opening_m: float
    clearance_m: float
    min_depth_m: float
    cone_rad: float


def _tolerances(gripper: TwoFingerGripper) -> tuple[_Tolerance, _Tolerance]:
    cone = float(np.arctan(gripper.friction))
    strict = _Tolerance(
        gripper.max_opening_m - 0.004,
        gripper.clearance_m + 0.001,
        gripper.min_depth_m + 0.002,
        cone - np.radians(3.0),
    )
    lenient = _Tolerance(
        gripper.max_opening_m + 0.004,
        max(gripper.clearance_m - 0.001, 0.0),
        max(gripper.min_depth_m - 0.002, 0.001),
        cone + np.radians(8.0),
    )
    return strict, lenient


def evaluate_grasps(
    top: BinTop,
    uv: np.ndarray,
    theta: np.ndarray,
    gripper: TwoFingerGripper,
    tolerance: _Tolerance,
) -> np.ndarray:
    """(N,) bool: would the vertical grasp centred at pixel `uv` (N, 2), closing along angle
    `theta` (N,), hold the part under its centre and nothing else?

    For one of several depths (deepest first) the fingers must fit beside the part's
    cross-section (its span along the closing line, swept across the finger width) within the
    opening, find free space down to the fingertips on both sides, the span must hold only
    that part, and each finger must meet a surface it does not slip on.
    """
    res = top.grid.resolution_m
    rows, cols = top.height.shape
    S = int(np.ceil((gripper.max_opening_m / 2 + gripper.finger_thickness_m + 0.01) / res))
    s = np.arange(-S, S + 1)
    half_w = round(gripper.finger_width_m / 2 / res)
    t = np.arange(-half_w, half_w + 1)
    sin, cos = np.sin(theta), np.cos(theta)
    du, dv, pu, pv = -sin, -cos, cos, -sin
    u = uv[:, 0, None, None] + s[None, :, None] * du[:, None, None] + t * pu[:, None, None]
    v = uv[:, 1, None, None] + s[None, :, None] * dv[:, None, None] + t * pv[:, None, None]
    ui = np.clip(np.rint(u), 0, cols - 1).astype(np.int64)
    vi = np.clip(np.rint(v), 0, rows - 1).astype(np.int64)
    band = top.height[vi, ui].max(axis=2)  # (N, 2S+1) highest point under the finger's width
    centre_line = top.height[vi[:, :, half_w], ui[:, :, half_w]]
    line_part = top.part_map[vi[:, :, half_w], ui[:, :, half_w]]
    z0, target = top.at(uv)

    clear_px = int(np.ceil(tolerance.clearance_m / res))
    thick_px = int(np.ceil(gripper.finger_thickness_m / res))
    offset = s[None, :]
    ok = np.zeros(len(uv), dtype=bool)
    for depth in np.linspace(gripper.finger_depth_m, tolerance.min_depth_m, 5):
        z_tip = (z0 - depth)[:, None]
        occupied = band > z_tip + 0.001
        run_right = np.cumprod(occupied[:, S:], axis=1).sum(axis=1)
        run_left = np.cumprod(occupied[:, S::-1], axis=1).sum(axis=1)
        s_max, s_min = (run_right - 1)[:, None], -(run_left - 1)[:, None]
        width = (run_right + run_left - 1) * res
        right = (offset > s_max + clear_px) & (offset <= s_max + clear_px + thick_px)
        left = (offset < s_min - clear_px) & (offset >= s_min - clear_px - thick_px)
        inside = (s_max[:, 0] + clear_px + thick_px <= S) & (
            s_min[:, 0] - clear_px - thick_px >= -S
        )
        blocked = ((right | left) & (band > z_tip + 0.0005)).any(axis=1)
        span = (offset >= s_min) & (offset <= s_max)
        others = (span & (centre_line > z_tip + 0.001) & (line_part != target[:, None])).any(axis=1)
        fits = width + 2 * tolerance.clearance_m <= tolerance.opening_m
        candidate = (run_right > 0) & inside & ~blocked & fits & ~others & ~ok
        if candidate.any():
            candidate[candidate] = _antipodal(
                top,
                uv[candidate],
                theta[candidate],
                s_max[candidate, 0],
                s_min[candidate, 0],
                z0[candidate],
                z_tip[candidate, 0],
                tolerance.cone_rad,
            )
        ok |= candidate
    return ok & (target >= 0)


def _antipodal(top, uv, theta, s_max, s_min, z0, z_tip, cone_rad) -> np.ndarray:
    """(N,) bool: closing from outside the span, each finger first touches a surface whose
    normal lies within the friction cone about the closing direction (a cylinder gripped
    above its widest line, or a slanted face, slips out)."""
    res = top.grid.resolution_m
    centre = top.grid.to_bin(uv)
    closing = np.stack([-np.sin(theta), np.cos(theta)], axis=1)
    levels = np.linspace(0.0, 1.0, 5)[1:-1]
    columns = np.arange(len(uv))
    held = np.ones(len(uv), dtype=bool)
    for side, last in ((1.0, s_max), (-1.0, s_min)):
        start = centre + ((last + side * 3.0) * res)[:, None] * closing
        origins = np.concatenate([np.c_[start, z_tip + f * (z0 - z_tip)] for f in levels])
        inward = np.tile(np.c_[-side * closing, np.zeros(len(uv))], (len(levels), 1))
        t, normals, _ = top.probe.first_hit(origins, inward)
        t = t.reshape(len(levels), -1)
        first = np.argmin(t, axis=0)
        n = normals.reshape(len(levels), -1, 3)[first, columns]
        facing = side * (n[:, 0] * closing[:, 0] + n[:, 1] * closing[:, 1])
        held &= np.isfinite(t[first, columns]) & (facing >= np.cos(cone_rad))
    return held


def _free(status: PartStatus, gripper: TwoFingerGripper) -> np.ndarray:
    """(P,) bool: nothing rests on the part and the gripper can carry it."""
    return ~status.pinned & (status.mass_kg <= gripper.max_payload_kg)


def grasp_verdicts(
    top: BinTop,
    uv: np.ndarray,
    theta: np.ndarray,
    status: PartStatus,
    gripper: TwoFingerGripper,
) -> np.ndarray:
    """(N,) GOOD, BAD or NEUTRAL for grasps centred at pixels `uv` (N, 2) closing along
    `theta` (N,). Good: holds with strict limits on a free part the gripper can carry. Bad:
    fails even with lenient limits, or the part is pinned or too heavy. Neutral: in between,
    or nothing but bin under the centre."""
    strict, lenient = _tolerances(gripper)
    strict_ok = evaluate_grasps(top, uv, theta, gripper, strict)
    lenient_ok = evaluate_grasps(top, uv, theta, gripper, lenient)
    _, target = top.at(uv)
    free = np.append(_free(status, gripper), False)[np.where(target >= 0, target, -1)]
    verdict = np.full(len(uv), NEUTRAL, dtype=np.uint8)
    verdict[~lenient_ok | ~free] = BAD
    verdict[strict_ok & free] = GOOD
    verdict[target < 0] = NEUTRAL
    return verdict


def gripper_lines(
    top: BinTop,
    status: PartStatus,
    gripper: TwoFingerGripper,
    rng: np.random.Generator,
    centres_per_part: int = 4,
    max_good: int = 6,
    max_bad: int = 4,
) -> list[GripperLine]:
    """Good grasps and hard negatives as lines on the heightmap, like the paper's annotators
    drew them: the centre is where the gripper goes, the angle its closing direction, the
    length the radius around the centre where the verdict holds.

    Candidates: a few centres on the visible top of each part (the middle of what is seen and
    random points near its highest), 8 closing directions each (a line has no direction:
    theta and theta + 180 degrees are the same grasp); borderline ones are not annotated.
    """
    inner = grid_inner_mask(top.grid)
    thetas = np.pi * np.arange(8) / 8
    lines: list[GripperLine] = []
    for p in range(len(status.mass_kg)):
        cells = np.argwhere((top.part_map == p) & inner)
        if len(cells) < 20:
            continue
        heights = top.height[cells[:, 0], cells[:, 1]]
        picks = [int(np.argmin(((cells - cells.mean(axis=0)) ** 2).sum(axis=1)))]
        high = np.flatnonzero(heights >= heights.max() - 0.005)
        picks += list(rng.choice(high, size=min(centres_per_part - 1, len(high)), replace=False))
        vu = cells[picks]
        uv = np.repeat(vu[:, ::-1].astype(np.float64), len(thetas), axis=0)
        theta = np.tile(thetas, len(vu))
        verdict = grasp_verdicts(top, uv, theta, status, gripper)
        for label, limit in ((GOOD, max_good), (BAD, max_bad)):
            idx = np.flatnonzero(verdict == label)
            if len(idx) > limit:
                idx = np.sort(rng.choice(idx, size=limit, replace=False))
            if len(idx) == 0:
                continue
            radius = _radius(top, uv[idx], theta[idx], status, gripper, label, p)
            xy = top.grid.to_bin(uv[idx])
            lines += [
                GripperLine(float(x), float(y), float(a), float(r), int(label))
                for (x, y), a, r in zip(xy, theta[idx], radius, strict=True)
            ]
    return lines


def grid_inner_mask(grid: HeightmapGrid) -> np.ndarray:
    """(rows, cols) bool: pixel centres inside the bin's inner footprint."""
    xy = grid.centres()
    return (np.abs(xy[..., 0]) < grid.length_m / 2) & (np.abs(xy[..., 1]) < grid.width_m / 2)


def _radius(top, uv, theta, status, gripper, label, part) -> np.ndarray:
    """Largest of 12, 9, 6, 4 mm around each centre over which the verdict holds (same part
    and same verdict at four centres shifted along and across the closing); 3 mm otherwise."""
    res = top.grid.resolution_m
    radius = np.full(len(uv), 0.003)
    settled = np.zeros(len(uv), dtype=bool)
    closing = np.stack([-np.sin(theta), -np.cos(theta)], axis=-1)  # pixel directions
    across = np.stack([np.cos(theta), -np.sin(theta)], axis=-1)
    shifts = np.stack([closing, -closing, across, -across], axis=1)  # (N, 4, 2)
    for r in (0.012, 0.009, 0.006, 0.004):
        shifted = (uv[:, None, :] + r / res * shifts).reshape(-1, 2)
        verdict = grasp_verdicts(top, shifted, np.repeat(theta, 4), status, gripper)
        _, under = top.at(shifted)
        holds = ((verdict == label) & (under == part)).reshape(-1, 4).all(axis=1) & ~settled
        radius[holds] = r
        settled |= holds
    return radius
