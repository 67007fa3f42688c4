"""ONNX export of the affordance networks, for the service (which runs them with onnxruntime and
never needs torch).

Inputs and outputs, float32:
- suction: `features` (1, N, 9) = bin-frame xyz (m), rgb (0-1), normal -> `affordance` (1, N),
  the probability of "good" per point;
- gripper: `features` (16, N, 6) = the 16 rotated clouds' xyz (m) and rgb, rotation k turned
  by -k * 22.5 degrees about z (service.grasping.gripper_angles) -> `affordance` (16, N). The
  fast variant builds its xyz graph once, from the first cloud, for all 16 (rotation about z
  leaves it unchanged);
- gripper, multi-angle head: `features` (1, N, 6), the unrotated cloud -> `affordance` (16, N),
  row k the probability of "good" for gripper angle k.
A fast network also takes `neighbours` (1, N, graph size) int64: each point's sorted nearest
points, ranked by the distances of a graph written beside it as its own file (NEIGHBOURS_FILE:
`xyz` (1, N, 3) -> `distances` (1, N, N); the service sorts them), so that two networks of one
cloud rank it once. N is dynamic: at least the graph size (208 for a suction network, 96 for a
gripper network).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
import torch
from onnx import numpy_helper
from torch import nn

from service.core.config import DEFAULT_NUM_POINTS
from service.grasping.inference import default_features
from service.grasping.neighbour_graph import DISTANCES_OUTPUT, NEIGHBOURS_FILE, NEIGHBOURS_INPUT
from training.gcn.deepgcn import DeepGCN, sorted_neighbours
from training.gcn.train_gcn import MODEL_GOOD

OPSET = 18


class Affordance(nn.Module):
    """A network with its output reduced to the probability of "good", on one cloud (the
    gripper's 16 rotated copies of it for the per-rotation head); the fast variant reads its
    graph from `neighbours` (1, N, graph_size), ranked from the first copy's xyz when not given
    (rotation about z leaves it unchanged)."""

    def __init__(self, model: DeepGCN) -> None:
        super().__init__()
        self.model = model.eval()

    def forward(
        self, features: torch.Tensor, neighbours: torch.Tensor | None = None
    ) -> torch.Tensor:
        graph = None
        if self.model.variant == "fast":
            if neighbours is None:
                neighbours = sorted_neighbours(features[:1, :, :3], self.model.graph_size)
            graph = neighbours.expand(features.shape[0], -1, -1)
        good = torch.softmax(self.model(features, graph), dim=-1)[..., MODEL_GOOD]
        return good[0].T if self.model.angles > 1 else good


class NeighbourDistances(nn.Module):
    """The fast variant's graph on its own: xyz (1, N, 3) -> (1, N, N) the distances its
    sorted neighbours are ranked by (`sorted_neighbours`' arithmetic; the service sorts)."""

    def forward(self, xyz: torch.Tensor) -> torch.Tensor:
        return torch.cdist(xyz, xyz)


def export(model: DeepGCN, effector: str, path: Path, points: int = DEFAULT_NUM_POINTS) -> Path:
    """Write `model` as ONNX (opset 18, dynamic point count; `points` is the traced example's);
    for the fast variant, its neighbour ranking beside it (`export_neighbours`)."""
    wrapper = Affordance(model).eval()  # the exporter restores the wrapper's mode afterwards:
    # a training-mode wrapper would leave `model` training
    batch = 16 if effector == "gripper" and model.angles == 1 else 1
    channels = len(default_features(effector))
    example = torch.rand(batch, points, channels)
    inputs, names, axes = (example,), ["features"], {"features": {1: "points"}}
    if model.variant == "fast":
        inputs += (sorted_neighbours(example[:1, :, :3], model.graph_size),)
        names.append(NEIGHBOURS_INPUT)
        axes[NEIGHBOURS_INPUT] = {1: "points"}
        export_neighbours(path.parent)
    path.parent.mkdir(parents=True, exist_ok=True)
    with torch.no_grad():
        torch.onnx.export(
            wrapper,
            inputs,
            str(path),
            input_names=names,
            output_names=["affordance"],
            dynamic_axes=axes | {"affordance": {1: "points"}},
            opset_version=OPSET,
            dynamo=False,
        )
    return path


def export_neighbours(folder: Path) -> Path:
    """Write the fast variant's graph to FOLDER/NEIGHBOURS_FILE: the distances the networks'
    neighbours were ranked by when exported, for any number of points; the service ranks them
    (service.grasping.neighbour_graph), one file for every network and graph size."""
    path = folder / NEIGHBOURS_FILE
    folder.mkdir(parents=True, exist_ok=True)
    with torch.no_grad():
        torch.onnx.export(
            NeighbourDistances(),
            (torch.rand(1, 400, 3),),
            str(path),
            input_names=["xyz"],
            output_names=[DISTANCES_OUTPUT],
            dynamic_axes={"xyz": {1: "points"}, DISTANCES_OUTPUT: {1: "points", 2: "points"}},
            opset_version=OPSET,
            dynamo=False,
        )
    onnx.checker.check_model(onnx.load(str(path)))
    return path


def store_half(path: Path) -> Path:
    """Rewrite `path` with its weight matrices stored as float16 and cast back to float32 when
    the session loads (onnxruntime folds the casts): half the file, float32 arithmetic."""
    graph_model = onnx.load(str(path))
    graph = graph_model.graph
    casts, kept = [], []
    for init in graph.initializer:
        array = numpy_helper.to_array(init)
        if array.dtype != np.float32 or array.ndim < 2:
            kept.append(init)
            continue
        half = numpy_helper.from_array(array.astype(np.float16), f"{init.name}.float16")
        kept.append(half)
        casts.append(
            onnx.helper.make_node(
                "Cast",
                [half.name],
                [init.name],
                to=onnx.TensorProto.FLOAT,
                name=f"{init.name}.cast",
            )
        )
    del graph.initializer[:]
    graph.initializer.extend(kept)
    nodes = casts + list(graph.node)
    del graph.node[:]
    graph.node.extend(nodes)
    onnx.checker.check_model(graph_model)
    onnx.save(graph_model, str(path))
    return path
