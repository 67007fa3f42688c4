"""Grasp geometry: the 6-DoF tool poses the service returns, the gripper's opening measured on
the heightmap, clearance from the walls, and spreading the grasps out. Pure functions, bin
frame, metres; the gripper's angles are service.grasping.gripper_angles.

Tool frame of every pose: z along the approach (into the part), y along the gripper's closing
line, x = y cross z; origin at the suction cup's contact point or between the fingertips.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from service.core.config import (
    CUP_LIP_MARGIN_M,
    CUP_LIP_SEARCH_M,
    CUP_SHIFT_DIRECTIONS,
    CUP_SHIFT_MAX_STEP_M,
    CUP_SHIFTS_M,
    GRIPPER_CONTACT_LEVELS,
    GRIPPER_SUPPORT_TIP_HEIGHT_M,
    GRIPPER_TIP_CLEARANCE_M,
    SUPPORT_CLEARANCE_M,
    SuctionCup,
    TwoFingerGripper,
)
from service.grasping.gripper_angles import closing_direction
from service.perception.heightmap import HeightmapGrid, sample_bilinear, sample_nearest


@dataclass(frozen=True)
class GraspPose:
    """One candidate grasp in the bin frame."""

    end_effector: str
    score: float
    T_bin_tool: np.ndarray
    """(4, 4) tool -> bin."""
    contact_bin: np.ndarray
    """(3,) the scored surface point."""
    angle_index: int | None = None
    width_m: float | None = None


def suction_rotations(normals_bin: np.ndarray) -> np.ndarray:
    """(M, 3, 3) tool -> bin rotations approaching along -normal; the tool's x is the bin's x
    made perpendicular to the approach (the bin's y where the approach is along x)."""
    z = -normals_bin / np.linalg.norm(normals_bin, axis=1, keepdims=True)
    ref = np.where(np.abs(z[:, :1]) > 0.9, [[0.0, 1.0, 0.0]], [[1.0, 0.0, 0.0]])
    x = ref - np.sum(ref * z, axis=1, keepdims=True) * z
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=2)


@dataclass(frozen=True)
class CupPatch:
    """The surface under a cup at M centres."""

    rms_m: np.ndarray
    """(M,) rms distance of the points under the cup from their best-fit plane; inf with
    under 8 points."""
    normal: np.ndarray
    """(M, 3) the plane's unit normal, facing up."""
    count: np.ndarray
    """(M,) how many points the plane rests on."""
    lip_m: np.ndarray
    """(M,) the largest distance from the plane of the points nearest to 12 samples of the
    cup's lip; inf where a sample has no point within CUP_LIP_SEARCH_M (the lip hangs over an
    edge or a shadow, which the points inside the cup cannot show)."""

    @staticmethod
    def unfitted(count: int) -> CupPatch:
        """`count` patches with nothing to fit: no seal."""
        return CupPatch(
            np.full(count, np.inf),
            np.tile([0.0, 0.0, 1.0], (count, 1)),
            np.zeros(count, int),
            np.full(count, np.inf),
        )

    def rows_or_unfitted(self, rows: np.ndarray) -> CupPatch:
        """The patches at `rows`, unfitted where a row is -1."""
        stacked = [
            np.concatenate([a, b])
            for a, b in zip(self._arrays(), CupPatch.unfitted(1)._arrays(), strict=True)
        ]
        return CupPatch(*(a[rows] for a in stacked))

    def replaced(self, rows: np.ndarray, other: CupPatch) -> CupPatch:
        """These patches with `rows` replaced by `other`'s, in order."""
        arrays = [a.copy() for a in self._arrays()]
        for a, b in zip(arrays, other._arrays(), strict=True):
            a[rows] = b
        return CupPatch(*arrays)

    def _arrays(self) -> tuple[np.ndarray, ...]:
        return self.rms_m, self.normal, self.count, self.lip_m


def cup_patches(
    points_bin: np.ndarray,
    centres_bin: np.ndarray,
    radius_m: float,
    neighbours: int = 96,
    tree: cKDTree | None = None,
) -> CupPatch:
    """Planes fitted to the surface under a cup at M centres: every point of the (N, 3) cloud
    within `radius_m` of a centre seen from above, whatever its height (so an edge, with the
    lower surface beside it, is not flat), and the plane's fit at the lip (sampled
    CUP_LIP_MARGIN_M beyond the radius). `tree`: a cKDTree of points_bin[:, :2], for callers
    that fit several batches on one cloud."""
    tree = cKDTree(points_bin[:, :2]) if tree is None else tree
    _, idx = tree.query(centres_bin[:, :2], k=neighbours, distance_upper_bound=radius_m)
    found = idx < len(points_bin)
    count = found.sum(axis=1)
    padded = np.vstack([points_bin, np.zeros((1, 3))])
    near = padded[idx] * found[:, :, None]
    mean = near.sum(axis=1) / np.maximum(count, 1)[:, None]
    centred = (near - mean[:, None, :]) * found[:, :, None]
    covariance = np.einsum("mki,mkj->mij", centred, centred) / np.maximum(count, 1)[:, None, None]
    values, vectors = np.linalg.eigh(covariance)
    rms = np.sqrt(np.clip(values[:, 0], 0.0, None))
    normal = vectors[:, :, 0] * np.where(vectors[:, 2:3, 0] < 0, -1.0, 1.0)
    e1, e2 = tangent_frames(normal)
    phi = np.linspace(0.0, 2 * np.pi, 12, endpoint=False)
    lip = centres_bin[:, None, :] + (radius_m + CUP_LIP_MARGIN_M) * (
        np.cos(phi)[None, :, None] * e1[:, None, :] + np.sin(phi)[None, :, None] * e2[:, None, :]
    )  # (M, 12, 3) in the fitted plane
    _, nearest = tree.query(lip[..., :2], k=1, distance_upper_bound=CUP_LIP_SEARCH_M)
    off_plane = np.abs(np.einsum("mki,mi->mk", padded[nearest] - mean[:, None, :], normal))
    lip_m = np.where((nearest < len(points_bin)).all(axis=1), off_plane.max(axis=1), np.inf)
    return CupPatch(np.where(count >= 8, rms, np.inf), normal, count, lip_m)


def cup_shifts(
    points_bin: np.ndarray, centres_bin: np.ndarray, radius_m: float, tree: cKDTree
) -> tuple[np.ndarray, CupPatch]:
    """For M cup centres, the cloud's points under a ring of centres around each (CUP_SHIFTS_M
    in CUP_SHIFT_DIRECTIONS directions, seen from above) on the same face (within
    CUP_SHIFT_MAX_STEP_M of the centre's height), and of those the one whose cup departs least
    from a plane, the worse of its rms and its lip: (M, 3) centres and their CupPatch. A centre
    with no point of the ring on its face keeps itself, unfitted (rms and lip inf). `tree`: a
    cKDTree of points_bin[:, :2]."""
    phi = np.linspace(0.0, 2 * np.pi, CUP_SHIFT_DIRECTIONS, endpoint=False)
    circle = np.stack([np.cos(phi), np.sin(phi)], axis=1)
    ring = np.concatenate([r * circle for r in CUP_SHIFTS_M])  # (S, 2)
    _, nearest = tree.query(
        centres_bin[:, None, :2] + ring, k=1, distance_upper_bound=CUP_LIP_SEARCH_M
    )
    found = nearest < len(points_bin)
    shifted = np.vstack([points_bin, np.zeros((1, 3))])[nearest]  # (M, S, 3)
    usable = found & (np.abs(shifted[..., 2] - centres_bin[:, None, 2]) <= CUP_SHIFT_MAX_STEP_M)
    m, s = np.nonzero(usable)
    if len(m) == 0:
        return centres_bin, CupPatch.unfitted(len(centres_bin))
    patch = cup_patches(points_bin, shifted[m, s], radius_m, tree=tree)
    departure = np.full(usable.shape, np.inf)
    departure[m, s] = np.maximum(patch.rms_m, patch.lip_m)
    best = np.argmin(departure, axis=1)
    slot = np.full(usable.shape, -1)  # -1: no point of the ring on the face
    slot[m, s] = np.arange(len(m))
    chosen = slot[np.arange(len(centres_bin)), best]
    centres = np.where(
        chosen[:, None] >= 0, shifted[np.arange(len(centres_bin)), best], centres_bin
    )
    return centres, patch.rows_or_unfitted(chosen)


def tangent_frames(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two (M, 3) unit vectors perpendicular to the (M, 3) unit normals and to each other."""
    helper = np.where(np.abs(normal[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    e1 = np.cross(normal, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return e1, np.cross(normal, e1)


def gripper_rotation(theta_rad: float) -> np.ndarray:
    """(3, 3) tool -> bin rotation of a vertical grasp closing along angle theta."""
    y = closing_direction(theta_rad)
    z = np.array([0.0, 0.0, -1.0])
    return np.stack([np.cross(y, z), y, z], axis=1)


@dataclass(frozen=True)
class GripperOpening:
    """M grasps measured across their closing lines."""

    centre_bin: np.ndarray
    """(M, 3) between the part's edges, at the fingertips' depth."""
    width_m: np.ndarray
    """(M,) the part plus clearance each side, clipped to the gripper's maximum."""
    depth_m: np.ndarray
    """(M,) how far below the contact both fingertips reach."""
    face_angle_rad: np.ndarray
    """(M,) the larger, over the two sides, of the angle between the part's outline where a
    finger presses on it and the finger's face, seen from above (0: square to the closing
    line; a corner under the finger counts as its steeper side); inf where it could not be
    measured, or where the grip is shallower than the gripper's least depth (not measured)."""
    face_tilt_rad: np.ndarray
    """(M,) the larger, over the two sides, of the slope from vertical of the part's face
    where a finger presses on it (0: a vertical wall); inf where the part does not reach the
    finger's level, or where the grip is too shallow (as face_angle_rad)."""

    def holds(self, friction: float) -> np.ndarray:
        """(M,) True where both contact faces lie within the friction cone of the closing
        line: the angle between a face's normal and the closing line, from its angle seen from
        above and its slope, is at most atan(friction)."""
        measured, cosine = self._face_cosine()
        return measured & (cosine >= np.cos(np.arctan(friction)))

    def friction_margin(self, friction: float) -> np.ndarray:
        """(M,) how far inside the friction cone the worse contact face lies: 1 where both
        faces are square to the closing line, 0 at the cone's edge and beyond or where not
        measured. Faces read on 2 mm cells from above cannot show an overhang or a corner
        finer than a cell, so one measured near the edge is often beyond it (docs/picks.md)."""
        measured, cosine = self._face_cosine()
        cos_cone = np.cos(np.arctan(friction))
        return np.where(measured, np.clip((cosine - cos_cone) / (1.0 - cos_cone), 0.0, 1.0), 0.0)

    def _face_cosine(self) -> tuple[np.ndarray, np.ndarray]:
        """(M,) whether both faces were measured, and (M,) the cosine between the worse face's
        normal and the closing line (1 where not measured)."""
        measured = np.isfinite(self.face_angle_rad) & np.isfinite(self.face_tilt_rad)
        angle = np.where(measured, self.face_angle_rad, 0.0)
        tilt = np.where(measured, self.face_tilt_rad, 0.0)
        return measured, np.cos(angle) * np.cos(tilt)


def grip_offset_m(
    height: np.ndarray,
    grid: HeightmapGrid,
    centre_bin: np.ndarray,
    theta_rad: np.ndarray,
    width_m: np.ndarray,
    top_m: np.ndarray,
    gripper: TwoFingerGripper,
    reach_m: float,
) -> np.ndarray:
    """(M,) metres from each grasp's centre to the middle of the part's extent across its
    closing line: the surface between the fingers followed out both ways along the fingers'
    width until it first drops `min_depth_m` below the grasp's top (the opening's own test),
    at most `reach_m` each way. Near one end of a long part the fingers hold it far from its
    centre of mass, and a heavy part turns out of them in the lift.

    height: (rows, cols) metres, +inf where unknown; centre_bin: (M, 3); theta_rad, width_m,
    top_m: (M,)."""
    r = grid.resolution_m
    steps = np.arange(1, int(np.ceil(reach_m / r)) + 1) * r  # (S,)
    d = closing_direction(theta_rad)[:, :2]  # (M, 2)
    q = np.c_[-d[:, 1], d[:, 0]]  # along the fingers' width
    inside = np.maximum(width_m / 2 - gripper.clearance_m, 0.0)  # the part between the fingers
    between = np.linspace(-1.0, 1.0, 5)[None, :] * inside[:, None]  # (M, B)
    spread = between[:, :, None] * d[:, None, :]  # (M, B, 2)
    ends = _surface_ends(height, grid, centre_bin[:, :2], q, spread, top_m, gripper, steps)
    minus, plus = (np.where(ended, distance, reach_m) for ended, distance in ends)
    return np.abs(plus - minus) / 2


def _surface_ends(
    height: np.ndarray,
    grid: HeightmapGrid,
    start_xy: np.ndarray,
    along: np.ndarray,
    spread: np.ndarray,
    top_m: np.ndarray,
    gripper: TwoFingerGripper,
    steps: np.ndarray,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Where a part ends each way (-along, then +along) from (M, 2) `start_xy`: the first of
    `steps` (S,) metres out at which the surface under every offset of `spread` ((M, B, 2) or
    (1, B, 2)) drops `min_depth_m` below `top_m` (M,). Per side, (M,) whether it ended within
    the steps and (M,) the distance to the middle of the last cell still on the part."""
    r = grid.resolution_m
    ends = []
    for side in (-1.0, 1.0):
        line = start_xy[:, None, :] + side * steps[None, :, None] * along[:, None, :]  # (M, S, 2)
        xy = line[:, :, None, :] + spread[:, None, :, :]
        drop = (
            sample_nearest(height, grid.to_pixel(xy)) < top_m[:, None, None] - gripper.min_depth_m
        )
        ended = drop.all(axis=2)  # (M, S): nothing across the spread stands up to the top
        ends.append((ended.any(axis=1), steps[ended.argmax(axis=1)] - r / 2))
    return ends


def gripper_opening(
    height: np.ndarray,
    grid: HeightmapGrid,
    contact_bin: np.ndarray,
    theta_rad: np.ndarray,
    gripper: TwoFingerGripper,
) -> GripperOpening:
    """Measure M grasps across their closing lines on the bin's heightmap.

    From the contact point outward along +-closing direction, the part ends where the surface
    under the whole finger width (the highest point across it, so a part turned against the
    closing line is measured at its widest) first drops `min_depth_m` below the contact's
    height. The fingertips reach down beside the part, stopping GRIPPER_TIP_CLEARANCE_M above
    the highest surface under either finger's footprint (GRIPPER_SUPPORT_TIP_HEIGHT_M above the
    support where that surface is within SUPPORT_CLEARANCE_M of it), at most the finger depth.
    Where the fingers press (finger_faces) gives the faces' angles: a finger closing on a face
    turned or sloping beyond the friction cone slides off it.

    height: (rows, cols) metres, +inf where unknown; contact_bin: (M, 3); theta_rad: (M,).
    """
    r = grid.resolution_m
    half = gripper.max_opening_m / 2
    steps = np.arange(1, int(np.ceil(half / r)) + 1) * r  # (S,)
    w = gripper.finger_width_m
    across = np.linspace(-w / 2, w / 2, max(3, int(np.ceil(w / r)) + 1))  # (A,)
    d = closing_direction(theta_rad)[:, :2]  # (M, 2)
    q = np.c_[-d[:, 1], d[:, 0]]  # across the closing line
    top = contact_bin[:, 2]

    def highest(centres: np.ndarray) -> np.ndarray:
        """(M, K) highest surface across the finger width at (M, K, 2) points."""
        xy = centres[:, :, None, :] + across[None, None, :, None] * q[:, None, None, :]
        return sample_nearest(height, grid.to_pixel(xy)).max(axis=2)

    spread = across[None, :, None] * q[:, None, :]  # (M, A, 2): the finger's width
    ends = _surface_ends(height, grid, contact_bin[:, :2], d, spread, top, gripper, steps)
    minus, plus = (np.where(ended, distance, steps[-1] - r / 2) for ended, distance in ends)
    width = np.minimum(minus + plus + 2 * gripper.clearance_m, gripper.max_opening_m)
    centre_xy = contact_bin[:, :2] + ((plus - minus) / 2)[:, None] * d
    thickness = np.linspace(0.0, gripper.finger_thickness_m, 3)
    floor = np.max(
        [
            highest(
                centre_xy[:, None, :]
                + s * (width[:, None] / 2 + thickness[None, :])[:, :, None] * d[:, None, :]
            ).max(axis=1)
            for s in (-1.0, 1.0)
        ],
        axis=0,
    )  # highest surface under either finger's footprint
    tip = np.where(
        floor <= SUPPORT_CLEARANCE_M,
        GRIPPER_SUPPORT_TIP_HEIGHT_M,  # only the support under the fingers: its height is known
        floor + GRIPPER_TIP_CLEARANCE_M,
    )
    depth = np.clip(top - tip, 0.0, gripper.finger_depth_m)
    known = np.where(
        np.isfinite(height), height, np.max(height, initial=0.0, where=np.isfinite(height)) + 1.0
    )
    angle, tilt = np.full(len(top), np.inf), np.full(len(top), np.inf)
    deep = depth >= gripper.min_depth_m  # elsewhere the grasp fails anyway: not measured
    if deep.any():
        faces = [
            finger_faces(
                known,
                grid,
                centre_xy[deep],
                side * d[deep],
                width[deep] / 2,
                (top - depth)[deep],
                depth[deep],
            )
            for side in (-1.0, 1.0)
        ]
        angle[deep] = np.maximum(faces[0][0], faces[1][0])
        tilt[deep] = np.maximum(faces[0][1], faces[1][1])
    return GripperOpening(np.c_[centre_xy, top - depth], width, depth, angle, tilt)


def finger_faces(
    height: np.ndarray,
    grid: HeightmapGrid,
    centre_xy: np.ndarray,
    outward: np.ndarray,
    reach_m: np.ndarray,
    tip_z: np.ndarray,
    depth_m: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Where one finger presses on the part: (M,) the outline's angle to the finger seen from
    above and (M,) the face's slope from vertical, both inf where the part does not reach the
    finger's lower contact level.

    The finger closes from `reach_m` out along the (M, 2) unit `outward` direction from the
    (M, 2) centres. On seven lines along the closing direction, 2 mm apart across the finger's
    middle, the heightmap (interpolated, no unknown cells) is read in from the finger: the
    part's face at each GRIPPER_CONTACT_LEVELS height above the fingertips `tip_z` is where
    it last stands up to that height. The face's slope is how far the face at the lower level
    stands out beyond the face at the higher one on the middle line, over their height apart;
    the outline's angle is the steeper of two straight lines fitted to the lower faces, one
    each side of the middle line (so a corner under the finger is not averaged square).

    height: (rows, cols) metres, finite; tip_z, depth_m, reach_m: (M,) metres."""
    step = grid.resolution_m / 4
    out = np.arange(0.0, float(reach_m.max()) + step, step)  # (S,) from the centre
    lines = np.arange(-3, 4) * grid.resolution_m  # (A,) across the closing direction
    across = np.c_[-outward[:, 1], outward[:, 0]]
    xy = (
        centre_xy[:, None, None, :]
        + lines[None, :, None, None] * across[:, None, None, :]
        + out[None, None, :, None] * outward[:, None, None, :]
    )  # (M, A, S, 2)
    profile = sample_bilinear(height, grid.to_pixel(xy))
    within = out[None, None, :] <= reach_m[:, None, None]
    low, high = (
        _face_position(profile, out, within, tip_z + fraction * depth_m)
        for fraction in GRIPPER_CONTACT_LEVELS
    )  # (M, A) distance out from the centre, NaN where the part never reaches the level
    middle = len(lines) // 2
    rise = (GRIPPER_CONTACT_LEVELS[1] - GRIPPER_CONTACT_LEVELS[0]) * depth_m
    run = np.clip(low[:, middle] - high[:, middle], 0.0, None)
    tilt = np.arctan2(run, np.maximum(rise, 1e-9))
    sides = [
        _line_angle(lines[part], low[:, part])
        for part in (slice(None, middle + 1), slice(middle, None))
    ]
    angle = np.fmax(*sides)  # NaN only where both sides are
    reached = np.isfinite(low[:, middle])
    return (
        np.where(reached & np.isfinite(angle), angle, np.inf),
        np.where(reached & np.isfinite(high[:, middle]), tilt, np.inf),
    )


def _face_position(
    profile: np.ndarray, out: np.ndarray, within: np.ndarray, level: np.ndarray
) -> np.ndarray:
    """(M, A) how far out along (M, A, S) height profiles sampled at `out` the surface last
    stands up to the (M,) `level` within the finger's reach, interpolated between samples;
    NaN where it never does."""
    up = (profile >= level[:, None, None]) & within
    n = len(out)
    last = n - 1 - np.argmax(up[:, :, ::-1], axis=2)  # (M, A) outermost sample standing up
    beyond = np.minimum(last + 1, n - 1)
    h_last = np.take_along_axis(profile, last[..., None], axis=2)[..., 0]
    h_beyond = np.take_along_axis(profile, beyond[..., None], axis=2)[..., 0]
    fraction = np.clip((h_last - level[:, None]) / np.maximum(h_last - h_beyond, 1e-9), 0.0, 1.0)
    position = out[last] + np.where(beyond > last, fraction * (out[1] - out[0]), 0.0)
    return np.where(up.any(axis=2), position, np.nan)


def _line_angle(offsets: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """(M,) angle from square of the least-squares line through (M, A) face positions
    against their lines' offsets across the finger; NaN where fewer than two are known."""
    known = np.isfinite(positions).astype(np.float64)
    p = np.nan_to_num(positions)
    n = np.maximum(known.sum(axis=1, keepdims=True), 1.0)
    a = offsets[None, :] - (known * offsets[None, :]).sum(axis=1, keepdims=True) / n
    e = p - (known * p).sum(axis=1, keepdims=True) / n
    var = (known * a * a).sum(axis=1)
    slope = (known * a * e).sum(axis=1) / np.where(var > 0, var, 1.0)
    return np.where(known.sum(axis=1) >= 2, np.arctan(np.abs(slope)), np.nan)


def inside_walls(
    xy_bin: np.ndarray, bin_size_m: tuple[float, float, float], margin_m: float = 0.0
) -> np.ndarray:
    """(...,) True where (..., 2) bin x, y lie inside the inner walls by `margin_m`."""
    L, W, _ = bin_size_m
    return (np.abs(xy_bin[..., 0]) <= L / 2 - margin_m) & (
        np.abs(xy_bin[..., 1]) <= W / 2 - margin_m
    )


def suction_clear_of_walls(
    contact_bin: np.ndarray,
    rotations: np.ndarray,
    bin_size_m: tuple[float, float, float],
    cup: SuctionCup,
) -> np.ndarray:
    """(M,) True where the cup's rim and the tool's shaft (a cylinder of the cup's diameter
    along the approach, up to 10 cm above the rim) stay inside the walls."""
    H = bin_size_m[2]
    radius = cup.diameter_m / 2
    phi = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    ring = radius * np.stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)], axis=1)  # tool
    ring_bin = np.einsum("mij,kj->mki", rotations, ring)  # (M, 12, 3)
    approach = rotations[:, :, 2]
    up = np.maximum(H + 0.1 - contact_bin[:, 2], 0.0) / np.maximum(-approach[:, 2], 1e-3)
    along = np.linspace(0.0, 1.0, 8)[None, :] * up[:, None]  # (M, 8) distance back along shaft
    shaft = contact_bin[:, None, :] - along[:, :, None] * approach[:, None, :]  # (M, 8, 3)
    pts = shaft[:, :, None, :] + ring_bin[:, None, :, :]  # (M, 8, 12, 3)
    below_rim = pts[..., 2] <= H
    return np.all(inside_walls(pts[..., :2], bin_size_m) | ~below_rim, axis=(1, 2))


def gripper_clear_of_walls(
    centre_bin: np.ndarray,
    theta_rad: np.ndarray,
    width_m: np.ndarray,
    bin_size_m: tuple[float, float, float],
    gripper: TwoFingerGripper,
) -> np.ndarray:
    """(M,) True where both fingers' footprints (thickness x width, at the opening) lie
    inside the walls."""
    d = closing_direction(theta_rad)[:, :2]
    q = np.c_[-d[:, 1], d[:, 0]]
    t, w = gripper.finger_thickness_m, gripper.finger_width_m
    ok = np.ones(len(centre_bin), dtype=bool)
    for side in (-1.0, 1.0):
        middle = centre_bin[:, :2] + side * (width_m / 2 + t / 2)[:, None] * d
        for a in (-t / 2, t / 2):
            for b in (-w / 2, w / 2):
                ok &= inside_walls(middle + a * d + b * q, bin_size_m)
    return ok


def spread_out(positions: np.ndarray, order: np.ndarray, min_distance_m: float, k: int) -> list:
    """Spatial non-maximum suppression: walking `order` (best first), keep an index unless a
    kept one lies within `min_distance_m`; stop at k. positions: (M, 3)."""
    kept: list[int] = []
    for i in order:
        if len(kept) == k:
            break
        if kept and np.min(np.linalg.norm(positions[kept] - positions[i], axis=1)) < min_distance_m:
            continue
        kept.append(int(i))
    return kept
