"""Affordance inference with onnxruntime: the network input a card describes (its features, in
its order), built from a bin-frame cloud, and the per-point probabilities of a good grasp.
Training builds its inputs with the same functions, so what a network learnt on is what the
service feeds it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnxruntime as ort

from service.core.errors import GraspdError
from service.grasping.gripper_angles import GRIPPER_ANGLES, rotate_for_angle
from service.grasping.model_card import Feature, ModelCard
from service.grasping.neighbour_graph import NEIGHBOURS_FILE, NEIGHBOURS_INPUT, NeighbourGraph

SUCTION_FEATURES: list[Feature] = ["x", "y", "z", "r", "g", "b", "nx", "ny", "nz"]
"""What graspd-train feeds a suction network (and its card records)."""
GRIPPER_FEATURES: list[Feature] = ["x", "y", "z", "r", "g", "b"]
"""What graspd-train feeds a gripper network (and its card records)."""
FEATURE_COLUMNS: dict[str, int] = {f: i for i, f in enumerate(SUCTION_FEATURES)}
"""Column of each feature in [xyz, rgb, normal]."""


def default_features(effector: str) -> list[Feature]:
    """The features graspd-train feeds a network of `effector`."""
    return SUCTION_FEATURES if effector == "suction" else GRIPPER_FEATURES


def point_features(
    points_bin: np.ndarray, colors: np.ndarray, normals_bin: np.ndarray, features: list[str]
) -> np.ndarray:
    """(M, len(features)) float32 columns of M points, in the order `features` names them:
    x, y, z (m, bin frame), r, g, b (0-1), nx, ny, nz (unit normal)."""
    every = np.c_[points_bin, colors, normals_bin]
    return every[:, [FEATURE_COLUMNS[f] for f in features]].astype(np.float32)


def rotated_features(
    points_bin: np.ndarray,
    colors: np.ndarray,
    normals_bin: np.ndarray,
    features: list[str],
    rotation: int,
) -> np.ndarray:
    """point_features of the cloud turned so that gripper closing direction `rotation` is +y
    (service.grasping.gripper_angles): what a gripper network reads for that angle."""
    turned = rotate_for_angle(points_bin, rotation), rotate_for_angle(normals_bin, rotation)
    return point_features(turned[0], colors, turned[1], features)


def network_input(
    effector: str,
    head: str,
    features: list[str],
    points_bin: np.ndarray,
    colors: np.ndarray,
    normals_bin: np.ndarray,
) -> np.ndarray:
    """The `features` tensor of a network (its card's effector, head and features) for one
    cloud: (1, M, C) suction, (16, M, C) per-rotation gripper, (1, M, C) multi-angle gripper."""
    cloud = points_bin, colors, normals_bin
    if effector == "suction":
        return point_features(*cloud, features)[None]
    if head == "multi-angle":
        return rotated_features(*cloud, features, 0)[None]
    return np.stack([rotated_features(*cloud, features, k) for k in range(GRIPPER_ANGLES)])


CUDA_PROVIDER = "CUDAExecutionProvider"
ALLOW_SPINNING = "0"
"""onnxruntime's intra-op threads sleep between operators instead of spinning: spinning threads
took the cores from the other worker's request and from this request's next stages (open3d,
numpy); whole detections were 6-17 % faster without it (in-process, alternating the two:
docs/benchmarks.md, Latency)."""


def providers(device: str) -> list[str]:
    """onnxruntime execution providers for `device`: cpu, cuda, or auto (CUDA when this
    onnxruntime build has it, as onnxruntime-gpu does). For CUDA, the CUDA and cuDNN libraries
    of onnxruntime-gpu's pip extras are loaded first (`onnxruntime.preload_dlls`), so that no
    system-wide CUDA install is needed."""
    has_cuda = CUDA_PROVIDER in ort.get_available_providers()
    if device == "cuda" and not has_cuda:
        raise RuntimeError(
            "device cuda asked for, but this onnxruntime has no CUDAExecutionProvider "
            "(install onnxruntime-gpu)"
        )
    if device in ("cuda", "auto") and has_cuda:
        if hasattr(ort, "preload_dlls"):
            ort.preload_dlls()
        return [CUDA_PROVIDER, "CPUExecutionProvider"]
    return ["CPUExecutionProvider"]


def check_device(device: str, asked: list[str], got: list[str]) -> None:
    """Refuse a session that asked for CUDA with `device` cuda and did not get it: onnxruntime
    then runs on the CPU, saying so only in its own log (no GPU visible, no driver, or a CUDA
    or cuDNN library missing)."""
    if device == "cuda" and CUDA_PROVIDER in asked and CUDA_PROVIDER not in got:
        raise RuntimeError(
            "device cuda asked for, but onnxruntime could not start its CUDA provider (no GPU "
            "visible, no NVIDIA driver, or a CUDA / cuDNN library missing: onnxruntime's log "
            f"above says which); the session got {got}. Serve with --device auto or cpu to "
            "run on the CPU"
        )


class AffordanceModel:
    """One ONNX network loaded once; `scores` is safe to call from several threads."""

    def __init__(
        self,
        path: Path,
        effector: str,
        head: str,
        features: list[str] | None = None,
        threads: int = 0,
        device: str = "cpu",
        graph_path: Path | None = None,
    ) -> None:
        """`features`: the input channels in order (the card's); default: graspd-train's.
        `graph_path`: what ranks a fast network's neighbour lists (default: the
        NEIGHBOURS_FILE beside `path`)."""
        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        options.add_session_config_entry("session.intra_op.allow_spinning", ALLOW_SPINNING)
        self.effector, self.head = effector, head
        self.features = features or default_features(effector)
        asked = providers(device)
        self.session = ort.InferenceSession(str(path), options, providers=asked)
        self.providers = self.session.get_providers()
        check_device(device, asked, self.providers)
        self.cuda_fell_back = CUDA_PROVIDER in asked and CUDA_PROVIDER not in self.providers
        """True when CUDA was asked for (device auto) and onnxruntime ran on the CPU instead."""
        inputs = self.session.get_inputs()
        self.input_name = inputs[0].name
        self.graph_size: int | None = None
        """Neighbours per point the network's `neighbours` input takes; None: the network
        ranks them itself (the paper variant)."""
        self.graph: NeighbourGraph | None = None
        self.graph_path: Path | None = None
        """The file `graph` ranks with."""
        graph_input = next((i for i in inputs if i.name == NEIGHBOURS_INPUT), None)
        if graph_input is not None:
            self.graph_size = int(graph_input.shape[-1])
            graph_path = graph_path or path.parent / NEIGHBOURS_FILE
            if not graph_path.exists():
                raise GraspdError(
                    f"{path} takes its points' neighbour lists, but {graph_path}, which ranks "
                    "them, is not there"
                )
            self.graph = NeighbourGraph(graph_path, options, self.providers)
            self.graph_path = graph_path

    @classmethod
    def from_card(
        cls, card: ModelCard, folder: Path, threads: int = 0, device: str = "cpu"
    ) -> AffordanceModel:
        """The network a (loaded, checked) card in `folder` describes."""
        graph = None if card.graph is None else folder / card.graph.file
        return cls(
            folder / card.onnx.file, card.effector, card.head, card.features, threads, device, graph
        )

    def scores(
        self,
        points_bin: np.ndarray,
        colors: np.ndarray,
        normals_bin: np.ndarray,
        neighbours: np.ndarray | None = None,
    ) -> np.ndarray:
        """(M,) suction or (16, M) gripper probabilities of "good" for M points. `neighbours`:
        the points' sorted neighbour lists (1, M, >= graph_size), as `NeighbourGraph.lists`
        ranks them, when another network of the same cloud ranked them already."""
        x = network_input(self.effector, self.head, self.features, points_bin, colors, normals_bin)
        feed = {self.input_name: x}
        if self.graph_size is not None:
            if neighbours is None:
                neighbours = self.rank_neighbours(points_bin)
            feed[NEIGHBOURS_INPUT] = np.ascontiguousarray(neighbours[..., : self.graph_size])
        out = self.session.run(None, feed)[0]
        return out[0] if self.effector == "suction" else out

    def rank_neighbours(self, points_bin: np.ndarray) -> np.ndarray:
        """(1, M, graph_size) the sorted neighbour lists of M points this network reads (a
        network with a smaller graph reads the first of them: the same lists)."""
        if self.graph is None or self.graph_size is None:
            raise ValueError(f"the {self.effector} network ranks its neighbours itself")
        return self.graph.lists(points_bin, self.graph_size)
