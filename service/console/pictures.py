"""Pictures of a recorded request from its kept images: the colour image with the fitted bin
and the numbered grasps, and the depth image in false colour (no depth: black)."""

from __future__ import annotations

import io

import numpy as np
from PIL import Image

from service.core.geometry import make_transform, rotation_from_quaternion
from service.core.scene import Scene, build_scene, parse_scene_spec
from service.grasping.drawing import draw_grasps
from service.grasping.grasp_geometry import GraspPose
from service.records.summary import RecordedGrasp, RequestSummary

DEPTH_COLORS = np.array(
    [[48, 18, 59], [70, 134, 251], [26, 228, 182], [164, 252, 60], [250, 186, 57], [122, 4, 3]],
    dtype=float,
)
"""Near (dark blue) to far (dark red): a perceptually ordered ramp, six anchors."""


def recorded_scene(summary: RequestSummary, images: dict[str, bytes]) -> Scene | None:
    """The request's scene from its kept files; None when they were not kept."""
    if summary.scene is None or not images:
        return None
    spec = parse_scene_spec(summary.scene, f"request {summary.request_id}")
    return build_scene(spec, images.__getitem__, f"request {summary.request_id}")


def _png(image: Image.Image) -> bytes:
    buffer = io.BytesIO()
    image.save(buffer, format="PNG")
    return buffer.getvalue()


def grasp_pose(g: RecordedGrasp) -> GraspPose:
    p, q = g.pose_bin.position, g.pose_bin.orientation
    T = make_transform(rotation_from_quaternion([q.x, q.y, q.z, q.w]), [p.x, p.y, p.z])
    c = g.contact_bin
    return GraspPose(
        g.end_effector, g.score, T, np.array([c.x, c.y, c.z]), g.angle_index, g.width_m
    )


def grasps_picture(summary: RequestSummary, scene: Scene, view: int = 0) -> bytes:
    """PNG: the view's colour image with the fitted bin and the grasps, ranked."""
    image = draw_grasps(
        scene.views[view],
        np.asarray(summary.T_world_bin, float),
        summary.bin_size_m,
        [grasp_pose(g) for g in summary.grasps],
    )
    return _png(image)


def depth_picture(scene: Scene, view: int = 0) -> bytes:
    """PNG: the view's depth, nearest valid 2 % to farthest 2 % across the ramp; no depth
    (zero or not finite) black."""
    depth = scene.views[view].depth_m
    valid = np.isfinite(depth) & (depth > 0)
    rgb = np.zeros((*depth.shape, 3), np.uint8)
    if valid.any():
        near, far = np.percentile(depth[valid], [2, 98])
        t = np.clip((depth[valid] - near) / max(far - near, 1e-6), 0, 1) * (len(DEPTH_COLORS) - 1)
        low = np.minimum(t.astype(int), len(DEPTH_COLORS) - 2)
        frac = (t - low)[:, None]
        rgb[valid] = (DEPTH_COLORS[low] * (1 - frac) + DEPTH_COLORS[low + 1] * frac).astype(
            np.uint8
        )
    return _png(Image.fromarray(rgb))
