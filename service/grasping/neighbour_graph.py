"""The fast networks' neighbour lists, ranked once per cloud: each sampled point's nearest
sampled points, sorted, by the distance and TopK the networks were exported with, cut out into
a file of their own (`NEIGHBOURS_FILE`, beside the cards). The suction and the gripper network
of one request read the same sampled xyz, so they share one list instead of each ranking the
same N x N distances (that ranking was a third of the suction network's time and 45 % of the
gripper network's)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import onnxruntime as ort

NEIGHBOURS_FILE = "neighbours.onnx"
"""The neighbour-ranking graph's file name, beside the model cards that name it."""
NEIGHBOURS_INPUT = "neighbours"
"""A fast network's second input: (1, N, graph size) int64 sorted neighbour indices."""
TOPK_SELECTION_EXPONENT = 0.725
"""onnxruntime's CPU TopK keeps a heap of the k best while log2(k) < 0.725 log2(n) and selects
then sorts above that (on 2048 points, one thread: k = 251 took 1.7x as long as k = 252,
`benchmarks/topk_cost.py`); its answers are the same either way, ties to the lower index."""


def graph_request(graph_size: int, points: int) -> int:
    """How many sorted neighbours to ask TopK for, to keep the first `graph_size` of: where the
    heap is slower than selecting onnxruntime's smallest selection count (from about half that
    count: on one thread, 2048 points, the heap took 86-109 ms for 208 and 59-61 for 128,
    selection 61-62 for 252, the heap 45-46 for 96), that count; else `graph_size`."""
    selection = math.floor(points**TOPK_SELECTION_EXPONENT) + 1
    return selection if graph_size < selection <= 2 * graph_size else graph_size


class NeighbourGraph:
    """The ranking graph loaded once; `lists` is safe to call from several threads."""

    def __init__(self, path: Path, options: ort.SessionOptions, providers: list[str]) -> None:
        """`options` and `providers`: the network session's own (threads, spinning, device)."""
        self.session = ort.InferenceSession(str(path), options, providers=providers)

    def lists(self, points_bin: np.ndarray, graph_size: int) -> np.ndarray:
        """(1, M, graph_size) int64: each of the M points' `graph_size` nearest points (itself
        first), sorted, ties to the lower index; M at least `graph_size`."""
        xyz = np.ascontiguousarray(points_bin[None, :, :3], dtype=np.float32)
        count = np.array([graph_request(graph_size, len(points_bin))], dtype=np.int64)
        return self.session.run(None, {"xyz": xyz, "count": count})[0][..., :graph_size]
