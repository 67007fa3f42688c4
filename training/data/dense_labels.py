"""Dense gripper labels: the annotator's verdict (training.data.auto_labels.grasp_verdicts) for
a vertical grasp at every point on top of a part, at all 16 angles, from a generated scene's
truth. The lines give a sampled cloud a few good points per angle; this gives every point on
a part its verdict, by the same rules."""

from __future__ import annotations

import numpy as np

from service.core.config import TwoFingerGripper
from service.core.geometry import invert, transform_points
from service.grasping.gripper_angles import GRIPPER_ANGLES, angle_index
from training.data.annotation_tools import NEUTRAL
from training.data.auto_labels import PartStatus, bin_top, grasp_verdicts
from training.sim.truth import SceneTruth

DENSE_RESOLUTION_M = 0.002
"""The grid the verdicts are judged on: the generator's heightmap, where the lines are drawn."""
DENSE_TOP_TOLERANCE_M = 0.005
"""A point this far below the true top at its spot is on a side face or under another part,
not where a vertical grasp centred there closes: it keeps its other label."""


def dense_gripper_labels(
    points_world: np.ndarray, on_part: np.ndarray, truth: SceneTruth, gripper: TwoFingerGripper
) -> tuple[np.ndarray, np.ndarray]:
    """(16, N) uint8 classes of (N, 3) world points and (N,) bool, where they were judged: at
    each point on a part (`on_part`, (N,) bool) and within DENSE_TOP_TOLERANCE_M of the true
    top there, the verdict of the grasp centred at its pixel closing along each angle (a line
    has no direction: angles k and k + 8 share a verdict); NEUTRAL elsewhere."""
    top = bin_top(
        truth.meshes,
        truth.mesh_part,
        truth.T_world_bin,
        truth.bin_size_m,
        DENSE_RESOLUTION_M,
        truth.probe,
    )
    points_bin = transform_points(invert(truth.T_world_bin), points_world)
    rows, cols = top.height.shape
    uv = np.rint(top.grid.to_pixel(points_bin[:, :2])).astype(np.int64)
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < cols) & (uv[:, 1] >= 0) & (uv[:, 1] < rows)
    uv = np.clip(uv, 0, [cols - 1, rows - 1])
    near_top = points_bin[:, 2] >= top.height[uv[:, 1], uv[:, 0]] - DENSE_TOP_TOLERANCE_M
    judged_mask = on_part & inside & near_top
    judged = np.flatnonzero(judged_mask)
    labels = np.full((GRIPPER_ANGLES, len(points_world)), NEUTRAL, dtype=np.uint8)
    if len(judged) == 0:
        return labels, judged_mask
    pixels, point_pixel = np.unique(uv[judged], axis=0, return_inverse=True)
    thetas = np.pi * np.arange(GRIPPER_ANGLES // 2) / (GRIPPER_ANGLES // 2)
    verdicts = grasp_verdicts(
        top,
        np.repeat(pixels.astype(np.float64), len(thetas), axis=0),
        np.tile(thetas, len(pixels)),
        PartStatus(truth.mass_kg, truth.pinned),
        gripper,
    ).reshape(len(pixels), len(thetas))
    for j, theta in enumerate(thetas):
        k = int(angle_index(theta))
        for row in (k, (k + GRIPPER_ANGLES // 2) % GRIPPER_ANGLES):
            labels[row, judged] = verdicts[point_pixel.ravel(), j]
    return labels, judged_mask
