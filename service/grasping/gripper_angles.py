"""The gripper's 16 vertical angles: the one convention shared by labels, training, inference
and the poses the service returns. Pure functions, bin frame.

A vertical grasp closes its fingers along a horizontal direction of the bin frame. Angle theta
is measured about the bin's +z from its +y axis: closing direction (-sin theta, cos theta, 0).
The gripper model sees the cloud rotated so that the closing direction of rotation k lies along
+y (the paper: "the y axis indicates the orientation of the gripper").
"""

from __future__ import annotations

import numpy as np

from service.core.geometry import rotation_z

GRIPPER_ANGLES = 16
"""Discrete vertical grasp angles, 360/16 degrees apart (paper Sec. 3.2.1)."""


def gripper_angle_rad(k: int | np.ndarray, n: int = GRIPPER_ANGLES) -> np.ndarray:
    """Angle of rotation index k."""
    return 2.0 * np.pi * np.asarray(k) / n


def closing_direction(theta_rad: float | np.ndarray) -> np.ndarray:
    """(..., 3) unit closing direction in the bin frame for angle theta."""
    theta = np.asarray(theta_rad, dtype=np.float64)
    return np.stack([-np.sin(theta), np.cos(theta), np.zeros_like(theta)], axis=-1)


def angle_index(theta_rad: float | np.ndarray, n: int = GRIPPER_ANGLES) -> np.ndarray:
    """Nearest rotation index of angle theta."""
    return np.mod(np.rint(np.asarray(theta_rad) / (2.0 * np.pi / n)), n).astype(np.int64)


def rotate_for_angle(points_bin: np.ndarray, k: int, n: int = GRIPPER_ANGLES) -> np.ndarray:
    """(N, 3) bin-frame points as the gripper model sees them for rotation k: turned by
    -theta_k about z, so that closing direction k becomes +y."""
    R = rotation_z(-float(gripper_angle_rad(k, n)))
    return np.einsum("ij,nj->ni", R, points_bin)
