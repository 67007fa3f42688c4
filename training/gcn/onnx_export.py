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
N is dynamic: at least the neighbours the graph's TopK asks for (`graph_request`: 252 for a
suction network exported at 2048 points, 96 for a gripper network).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import onnx
import torch
from onnx import numpy_helper
from torch import nn

from service.core.config import DEFAULT_NUM_POINTS
from service.grasping.inference import default_features
from training.gcn.deepgcn import DeepGCN, sorted_neighbours
from training.gcn.train_gcn import MODEL_GOOD

OPSET = 18
TOPK_SELECTION_EXPONENT = 0.725
"""onnxruntime's CPU TopK keeps a heap of the k best while log2(k) < 0.725 log2(n) and selects
then sorts above that (on 2048 points, one thread: k = 251 took 1.7x as long as k = 252,
`benchmarks/topk_cost.py`); its answers are the same either way, ties to the lower index."""


def graph_request(graph_size: int, points: int) -> int:
    """How many sorted neighbours the exported graph asks TopK for, to keep the first
    `graph_size` of: where the heap is slower than selecting onnxruntime's smallest selection
    count (from about half that count: on one thread, 2048 points, the heap took 86-109 ms for
    208 and 59-61 for 128, selection 61-62 for 252, the heap 45-46 for 96), that count; else
    `graph_size`."""
    selection = math.floor(points**TOPK_SELECTION_EXPONENT) + 1
    return selection if graph_size < selection <= 2 * graph_size else graph_size


class Affordance(nn.Module):
    """A network with its output reduced to the probability of "good"; the fast variant's
    graph is the first `graph_size` of `graph_request` sorted neighbours (the same list, at
    onnxruntime's cheaper cost), shared over the batch for the gripper (the rotated copies of
    one cloud)."""

    def __init__(self, model: DeepGCN, share_graph: bool) -> None:
        super().__init__()
        self.model = model.eval()
        self.share_graph = share_graph and model.variant == "fast"

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        graph = None
        if self.model.variant == "fast":
            xyz = features[:1, :, :3] if self.share_graph else features[..., :3]
            size = self.model.graph_size
            graph = sorted_neighbours(xyz, graph_request(size, features.shape[1]))[..., :size]
            graph = graph.expand(features.shape[0], -1, -1)
        good = torch.softmax(self.model(features, graph), dim=-1)[..., MODEL_GOOD]
        return good[0].T if self.model.angles > 1 else good


def export(model: DeepGCN, effector: str, path: Path, points: int = DEFAULT_NUM_POINTS) -> Path:
    """Write `model` as ONNX (opset 18, dynamic point count; `points` is the traced example's)."""
    wrapper = Affordance(model, share_graph=effector == "gripper").eval()  # the exporter
    # restores the wrapper's mode afterwards: a training-mode wrapper would leave `model` training
    batch = 16 if effector == "gripper" and model.angles == 1 else 1
    channels = len(default_features(effector))
    example = torch.rand(batch, points, channels)
    path.parent.mkdir(parents=True, exist_ok=True)
    with torch.no_grad():
        torch.onnx.export(
            wrapper,
            (example,),
            str(path),
            input_names=["features"],
            output_names=["affordance"],
            dynamic_axes={"features": {1: "points"}, "affordance": {1: "points"}},
            opset_version=OPSET,
            dynamo=False,
        )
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
