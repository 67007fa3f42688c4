"""The FCN baseline's inputs and labels, read from a labelled scene folder (the same files the
GCN's labels come from).

- Suction: the camera's colour and depth image (optionally downscaled), labels = the suction
  mask at full resolution.
- Gripper: the annotation heightmap (colour and height, bin frame, 2 mm per pixel) padded to a
  square and turned so that closing direction k lies along the image's +u (horizontal grasps,
  as Zeng et al.), for each of the 16 angles; labels = the pixels within each line's length of
  its centre, in the rotations of its angle and its opposite (the GCN's rule, on pixels).

Under whole-scene labels (`LABEL_MODES`, the GCN's default) every pixel whose surface shows no
part in the scene's part images is bad as well, as the GCN's points are; scenes without part
images (a user's) keep their annotations as they are.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from PIL import Image
from torch.nn import functional as F

from service.core.geometry import transform_points
from service.core.scene import PNG_DEPTH_UNIT_M, load_scene
from service.grasping.gripper_angles import GRIPPER_ANGLES, angle_index
from training.data.annotation_tools import (
    BAD,
    GOOD,
    NEUTRAL,
    PixelLine,
    read_pat_mask,
    read_via_lines,
)
from training.data.labelled_scene import (
    HEIGHTMAP_DEPTH,
    LabelMode,
    LabelsSpec,
    read_labels_spec,
    read_part_image,
)
from training.data.labels_3d import view_point_values

HEIGHT_SCALE_M = 0.1
"""Heights and depths are fed in units of 10 cm."""


@dataclass(frozen=True)
class SuctionImage:
    color: np.ndarray
    """(3, h, w) float32, colour / 255 - 0.5, at the network's scale."""
    depth: np.ndarray
    """(3, h, w) float32: depth minus its median, in 10 cm, 0 where no reading; replicated."""
    labels: np.ndarray
    """(H, W) uint8 classes at the camera's full resolution."""


def suction_image(
    folder: Path, scale: float = 1.0, labels_mode: LabelMode = "scene"
) -> SuctionImage:
    """View 0 of a labelled scene and its suction mask (under whole-scene labels, bad wherever
    view 0's part image shows no part)."""
    spec = read_labels_spec(folder)
    scene = load_scene(folder)
    view = scene.views[0]
    config = folder / spec.suction.config if spec.suction.config else None
    labels = read_pat_mask(folder / spec.suction.masks[0], config)
    if labels_mode == "scene" and 0 in (spec.part_images or {}):
        labels[read_part_image(folder / spec.part_images[0]) == -1] = BAD
    h, w = view.size
    size = (max(16, round(w * scale)), max(16, round(h * scale)))
    color = np.asarray(Image.fromarray(view.color).resize(size, Image.BILINEAR), np.float32)
    depth = np.asarray(Image.fromarray(view.depth_m).resize(size, Image.NEAREST), np.float32)
    valid = np.isfinite(depth) & (depth > 0)
    centre = float(np.median(depth[valid])) if valid.any() else 0.0
    depth = np.where(valid, (depth - centre) / HEIGHT_SCALE_M, 0.0).astype(np.float32)
    return SuctionImage(
        color=(color / 255.0 - 0.5).transpose(2, 0, 1).copy(),
        depth=np.repeat(depth[None], 3, axis=0),
        labels=labels,
    )


@dataclass(frozen=True)
class GripperHeightmap:
    """The annotation heightmap padded to a square of side `size` (the image in its middle)."""

    color: np.ndarray
    """(3, S, S) float32, colour / 255 - 0.5; 0 in the padding."""
    height: np.ndarray
    """(S, S) float32 heights in 10 cm; 0 where unknown and in the padding."""
    inside: np.ndarray
    """(S, S) bool: pixels of the heightmap (not padding)."""
    labels: np.ndarray
    """(16, S, S) uint8 classes per rotation, before turning."""


def gripper_heightmap(
    folder: Path, multiple: int = 16, labels_mode: LabelMode = "scene"
) -> GripperHeightmap:
    """The annotation heightmap of a labelled scene, padded to a square whose side is a
    multiple of `multiple`, with its per-rotation labels."""
    spec = read_labels_spec(folder)
    g = spec.gripper
    color = np.asarray(Image.open(folder / g.image).convert("RGB"), np.float32) / 255.0 - 0.5
    height = np.asarray(Image.open(folder / HEIGHTMAP_DEPTH), np.float32) * PNG_DEPTH_UNIT_M
    rows, cols = height.shape
    side = int(np.ceil(np.hypot(rows, cols) / multiple) * multiple)
    top, left = (side - rows) // 2, (side - cols) // 2
    canvas = np.zeros((3, side, side), np.float32)
    canvas[:, top : top + rows, left : left + cols] = color.transpose(2, 0, 1)
    heights = np.zeros((side, side), np.float32)
    heights[top : top + rows, left : left + cols] = height / HEIGHT_SCALE_M
    inside = np.zeros((side, side), bool)
    inside[top : top + rows, left : left + cols] = True
    lines = read_via_lines(folder / g.file, g.image, g.attribute)
    labels = line_labels(lines, (side, side), (left, top))
    if labels_mode == "scene" and spec.part_images:
        off_part = np.zeros((side, side), bool)
        off_part[top : top + rows, left : left + cols] = heightmap_off_part(folder, spec, height)
        labels[:, off_part] = BAD
    labels[:, ~inside] = NEUTRAL
    return GripperHeightmap(canvas, heights, inside, labels)


def heightmap_off_part(folder: Path, spec: LabelsSpec, height_m: np.ndarray) -> np.ndarray:
    """(rows, cols) bool: heightmap pixels whose surface point (its centre at its height, the
    floor's 0 where it has none) a view with a part image sees showing no part, as
    `training.data.labelled_scene.point_labels` finds the GCN's off-part points."""
    g = spec.gripper
    rows, cols = height_m.shape
    v, u = np.mgrid[0:rows, 0:cols]
    xy_bin = g.grid.to_bin(np.c_[u.ravel(), v.ravel()].astype(float))
    points_bin = np.c_[xy_bin, height_m.ravel().astype(float)]
    points_world = transform_points(np.asarray(g.T_world_bin), points_bin)
    images = {view: read_part_image(folder / name) for view, name in spec.part_images.items()}
    part = view_point_values(
        points_world, load_scene(folder).views, images, -2, np.int64, "part image"
    )
    return (part == -1).reshape(rows, cols)


def line_labels(
    lines: list[PixelLine], shape: tuple[int, int], offset: tuple[int, int]
) -> np.ndarray:
    """(16, rows, cols) classes: each line's class on the pixels within its length of its
    centre, in the rotation of its angle and the opposite one; good and bad overlapping stay
    neutral. `offset`: (u, v) of the heightmap's corner in the image."""
    v, u = np.mgrid[0 : shape[0], 0 : shape[1]].astype(np.float32)
    good = np.zeros((GRIPPER_ANGLES, *shape), bool)
    bad = np.zeros_like(good)
    for line in lines:
        cu, cv = (line.u0 + line.u1) / 2 + offset[0], (line.v0 + line.v1) / 2 + offset[1]
        du, dv = line.u1 - line.u0, line.v1 - line.v0
        length = np.hypot(du, dv)
        theta = np.arctan2(-du, -dv)  # pixel direction (-sin, -cos) of closing angle theta
        k = int(angle_index(theta))
        near = (u - cu) ** 2 + (v - cv) ** 2 <= length**2
        target = good if line.label == GOOD else bad
        for row in (k, (k + GRIPPER_ANGLES // 2) % GRIPPER_ANGLES):
            target[row] |= near
    labels = np.full(good.shape, NEUTRAL, np.uint8)
    labels[good & ~bad] = GOOD
    labels[bad & ~good] = BAD
    return labels


def turn(
    images: torch.Tensor, k: torch.Tensor, mode: str = "bilinear", back: bool = False
) -> torch.Tensor:
    """(B, C, S, S) square images turned so that closing direction k (per image) lies along
    +u: output pixel at offset (x, y) from the centre samples the input at the closing
    direction's angle alpha: (x cos a - y sin a, x sin a + y cos a). `back`: the inverse turn."""
    theta = 2 * np.pi * k.double() / GRIPPER_ANGLES
    alpha = torch.atan2(-torch.cos(theta), -torch.sin(theta))  # pixel (du, dv) = (-sin, -cos)
    alpha = -alpha if back else alpha
    c, s = torch.cos(alpha).float(), torch.sin(alpha).float()
    zero = torch.zeros_like(c)
    affine = torch.stack([torch.stack([c, -s, zero], 1), torch.stack([s, c, zero], 1)], 1)
    grid = F.affine_grid(affine, list(images.shape), align_corners=False)
    return F.grid_sample(images, grid, mode=mode, padding_mode="zeros", align_corners=False)


def gripper_rotation(
    heightmap: GripperHeightmap, k: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Rotation k of a heightmap: colour (3, S, S), height replicated (3, S, S), labels
    (S, S) int64 and inside (S, S) bool, all turned."""
    ks = torch.tensor([k])
    color = turn(torch.from_numpy(heightmap.color)[None], ks)[0]
    height = turn(torch.from_numpy(heightmap.height)[None, None], ks)[0].expand(3, -1, -1)
    stacked = np.stack([heightmap.labels[k], heightmap.inside]).astype(np.float32)
    turned = turn(torch.from_numpy(stacked)[None], ks, mode="nearest")[0]
    return color, height, turned[0].long(), turned[1] > 0.5
