"""Affordance inference with onnxruntime: the network input a card describes, built from a
bin-frame cloud, and the per-point probabilities of a good grasp. Training builds its inputs
with the same functions, so what a network learnt on is what the service feeds it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnxruntime as ort

from service.grasping.grasp_geometry import GRIPPER_ANGLES, rotate_for_angle
from service.grasping.model_card import ModelCard

SUCTION_FEATURES = ["x", "y", "z", "r", "g", "b", "nx", "ny", "nz"]
GRIPPER_FEATURES = ["x", "y", "z", "r", "g", "b"]


def suction_features(
    points_bin: np.ndarray, colors: np.ndarray, normals_bin: np.ndarray
) -> np.ndarray:
    """(M, 9) float32 [xyz (m, bin frame), rgb (0-1), unit normal] of M points."""
    return np.c_[points_bin, colors, normals_bin].astype(np.float32)


def gripper_features(points_bin: np.ndarray, colors: np.ndarray, rotation: int) -> np.ndarray:
    """(M, 6) float32 [xyz, rgb] of gripper rotation `rotation`: the cloud turned so that
    closing direction `rotation` is +y (service.grasping.grasp_geometry)."""
    return np.c_[rotate_for_angle(points_bin, rotation), colors].astype(np.float32)


def network_input(
    effector: str,
    head: str,
    points_bin: np.ndarray,
    colors: np.ndarray,
    normals_bin: np.ndarray,
) -> np.ndarray:
    """The `features` tensor of a network (its card's effector and head) for one cloud:
    (1, M, 9) suction, (16, M, 6) per-rotation gripper, (1, M, 6) multi-angle gripper."""
    if effector == "suction":
        return suction_features(points_bin, colors, normals_bin)[None]
    if head == "multi-angle":
        return gripper_features(points_bin, colors, 0)[None]
    return np.stack([gripper_features(points_bin, colors, k) for k in range(GRIPPER_ANGLES)])


def providers(device: str) -> list[str]:
    """onnxruntime execution providers for `device`: cpu, cuda, or auto (CUDA when this
    onnxruntime build has it, as onnxruntime-gpu does)."""
    has_cuda = "CUDAExecutionProvider" in ort.get_available_providers()
    if device == "cuda" and not has_cuda:
        raise RuntimeError(
            "device cuda asked for, but this onnxruntime has no CUDAExecutionProvider "
            "(install onnxruntime-gpu)"
        )
    if device in ("cuda", "auto") and has_cuda:
        return ["CUDAExecutionProvider", "CPUExecutionProvider"]
    return ["CPUExecutionProvider"]


class AffordanceModel:
    """One ONNX network loaded once; `scores` is safe to call from several threads."""

    def __init__(
        self, path: Path, effector: str, head: str, threads: int = 0, device: str = "cpu"
    ) -> None:
        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        self.effector, self.head = effector, head
        self.session = ort.InferenceSession(str(path), options, providers=providers(device))
        self.providers = self.session.get_providers()
        self.input_name = self.session.get_inputs()[0].name

    @classmethod
    def from_card(
        cls, card: ModelCard, folder: Path, threads: int = 0, device: str = "cpu"
    ) -> AffordanceModel:
        """The network a (loaded, checked) card in `folder` describes."""
        return cls(folder / card.onnx.file, card.effector, card.head, threads, device)

    def scores(
        self, points_bin: np.ndarray, colors: np.ndarray, normals_bin: np.ndarray
    ) -> np.ndarray:
        """(M,) suction or (16, M) gripper probabilities of "good" for M points."""
        x = network_input(self.effector, self.head, points_bin, colors, normals_bin)
        out = self.session.run(None, {self.input_name: x})[0]
        return out[0] if self.effector == "suction" else out
