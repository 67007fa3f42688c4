"""What is kept of one answered request: its summary (pydantic, stored as JSON) and its scored
points (compressed arrays), built from the response and the detection's trace."""

from __future__ import annotations

import io

import numpy as np
from pydantic import BaseModel, Field

from service.api.schemas import BinInfo, EndEffector, Pose, ScorerInfo, Vector3
from service.grasping.detector import DetectionTrace, pose_message
from service.grasping.grasp_geometry import GraspPose

PICTURE_NAME = "picture.png"
"""Name under which the console serves a request's drawn picture (never an uploaded file's)."""


class RecordedGrasp(BaseModel):
    """A returned grasp as the console shows it: always in the bin frame."""

    rank: int
    score: float
    end_effector: EndEffector
    pose_bin: Pose
    contact_bin: Vector3
    angle_index: int | None = None
    width_m: float | None = None
    pick_rate: float | None = Field(
        default=None, description="the scorer's pick calibration at its score, when it had one"
    )


class RequestSummary(BaseModel):
    """One answered request, as recorded."""

    request_id: str
    cell: str
    created_at: float = Field(description="unix seconds")
    interface: str
    latency_ms: float
    grasps: list[RecordedGrasp]
    bin: BinInfo
    bin_size_m: tuple[float, float, float]
    T_world_bin: list[list[float]]
    timings_ms: dict[str, float]
    scorers: dict[str, ScorerInfo]
    warnings: list[str]
    dropped: dict[str, dict[str, int]] = Field(
        description="end effector -> candidates examined, dropped per test, and spacing"
    )
    scene: dict | None = Field(
        default=None, description="the scene.json it ran on, when its images were kept"
    )
    images: list[str] = Field(default_factory=list, description="uploaded files kept")
    images_note: str = Field("", description="why its images were not kept, if they were not")


def recorded_grasp(rank: int, grasp: GraspPose, pick_rate: float | None) -> RecordedGrasp:
    c = [round(float(v), 5) for v in grasp.contact_bin]
    return RecordedGrasp(
        rank=rank,
        score=round(min(max(grasp.score, 0.0), 1.0), 5),
        end_effector=grasp.end_effector,
        pose_bin=pose_message(grasp.T_bin_tool),
        contact_bin=Vector3(x=c[0], y=c[1], z=c[2]),
        angle_index=grasp.angle_index,
        width_m=None if grasp.width_m is None else round(grasp.width_m, 5),
        pick_rate=pick_rate,
    )


def encode_cloud(trace: DetectionTrace) -> bytes:
    """The trace's scored points, compressed: points (M, 3) float16 metres, colours (M, 3)
    uint8, one (M,) float16 score array per end effector."""
    buffer = io.BytesIO()
    np.savez_compressed(
        buffer,
        points_bin=trace.points_bin.astype(np.float16),
        colors=np.clip(np.asarray(trace.colors) * 255, 0, 255).astype(np.uint8),
        **{f"scores_{e}": s.astype(np.float16) for e, s in trace.scores.items()},
    )
    return buffer.getvalue()


def decode_cloud(data: bytes) -> dict[str, np.ndarray]:
    """encode_cloud's arrays by name (never pickled objects)."""
    with np.load(io.BytesIO(data), allow_pickle=False) as arrays:
        return {name: arrays[name] for name in arrays.files}
