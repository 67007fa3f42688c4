"""Grasp geometry: the 6-DoF tool poses the service returns, the gripper's opening measured on
the heightmap, clearance from the walls, and spreading the grasps out. Pure functions, bin
frame, metres; the gripper's angles are service.grasping.gripper_angles.

Tool frame of every pose: z along the approach (into the part), y along the gripper's closing
line, x = y cross z; origin at the suction cup's contact point or between the fingertips.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.core.config import SuctionCup, TwoFingerGripper
from service.grasping.gripper_angles import closing_direction
from service.perception.heightmap import HeightmapGrid, sample_nearest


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


def gripper_rotation(theta_rad: float) -> np.ndarray:
    """(3, 3) tool -> bin rotation of a vertical grasp closing along angle theta."""
    y = closing_direction(theta_rad)
    z = np.array([0.0, 0.0, -1.0])
    return np.stack([np.cross(y, z), y, z], axis=1)


def gripper_opening(
    height: np.ndarray,
    grid: HeightmapGrid,
    contact_bin: np.ndarray,
    theta_rad: np.ndarray,
    gripper: TwoFingerGripper,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Measure M grasps across their closing lines on the bin's heightmap.

    From the contact point outward along +-closing direction, the part ends where the surface
    first drops `min_depth_m` below the contact's height. Returns (M, 3) centres between those
    edges (at the fingertips' depth), (M,) opening widths (part plus clearance each side,
    clipped to the gripper's maximum) and (M,) fingertip depths below the contact (how far
    both fingers reach down beside the part, at most the finger depth).

    height: (rows, cols) metres, +inf where unknown; contact_bin: (M, 3); theta_rad: (M,).
    """
    r = grid.resolution_m
    half = gripper.max_opening_m / 2
    steps = np.arange(1, int(np.ceil(half / r)) + 1) * r  # (S,)
    d = closing_direction(theta_rad)[:, :2]  # (M, 2)
    top = contact_bin[:, 2]
    edges = []
    for side in (-1.0, 1.0):
        xy = contact_bin[:, None, :2] + side * steps[None, :, None] * d[:, None, :]
        below = sample_nearest(height, grid.to_pixel(xy)) < top[:, None] - gripper.min_depth_m
        first = np.where(below.any(axis=1), below.argmax(axis=1), len(steps) - 1)
        edges.append(steps[first] - r / 2)
    minus, plus = edges
    width = np.minimum(minus + plus + 2 * gripper.clearance_m, gripper.max_opening_m)
    centre_xy = contact_bin[:, :2] + ((plus - minus) / 2)[:, None] * d
    finger_xy = [
        centre_xy + s * (width / 2 + gripper.finger_thickness_m / 2)[:, None] * d
        for s in (-1.0, 1.0)
    ]
    floor = np.max(
        [sample_nearest(height, grid.to_pixel(f)) for f in finger_xy], axis=0
    )  # highest surface under either finger
    depth = np.clip(top - floor, 0.0, gripper.finger_depth_m)
    centre = np.c_[centre_xy, top - depth]
    return centre, width, depth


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
