"""The fast networks' neighbour lists, ranked once per cloud: each sampled point's nearest
sampled points, sorted, ties to the lower index. The suction and the gripper network of one
request read the same sampled xyz, so they share one list instead of each ranking the same
N x N distances. The distances come from a graph of their own (`NEIGHBOURS_FILE`, beside the
cards: the arithmetic the networks were exported with); the ranking is numpy's, a partition and
a sort of each row's nearest, its rows split over RANKING_THREADS (onnxruntime's TopK took
35-53 ms for 2048 points on two threads, this 13-22)."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import onnxruntime as ort

from service.core.errors import GraspdError

NEIGHBOURS_FILE = "neighbours.onnx"
"""The ranking graph's file name, beside the model cards that name it."""
NEIGHBOURS_INPUT = "neighbours"
"""A fast network's second input: (1, N, graph size) int64 sorted neighbour indices."""
DISTANCES_OUTPUT = "distances"
"""The ranking graph's output: (1, N, N) float32 distances between its N points, metres."""
RANKING_THREADS = 2
"""Threads a ranking splits its rows over: numpy's partition and sort leave the GIL, and the
networks that wait for the lists have the cores to themselves meanwhile."""
_RANKING = ThreadPoolExecutor(max_workers=RANKING_THREADS, thread_name_prefix="ranking")
_LOW_32 = np.uint64(0xFFFFFFFF)


def nearest_sorted(distances: np.ndarray, count: int) -> np.ndarray:
    """(M, count) int64: the columns of each row's `count` smallest entries of `distances`
    (M, N) float32, all >= 0, nearest first, equal distances to the lower column (the order of
    onnxruntime's TopK). A non-negative float32's bits order as its value, so one 64-bit key of
    (distance, column) sorts by both at once; a row whose last kept distance also lies beyond
    the partition's pick (a tie across the cut) is ranked again from its whole row."""
    rows = np.arange(len(distances)) * distances.shape[1]  # each row's start, flattened
    part = np.argpartition(distances, count - 1, axis=1)[:, :count]
    ranked = _sorted_by_key(distances.ravel()[part + rows[:, None]], part)
    last = distances.ravel()[ranked[:, -1] + rows]
    tied = np.flatnonzero((distances <= last[:, None]).sum(axis=1) > count)
    if len(tied):  # e.g. a cloud sampled with replacement: its copies tie
        columns = np.broadcast_to(np.arange(distances.shape[1]), (len(tied), distances.shape[1]))
        ranked[tied] = _sorted_by_key(distances[tied], columns)[:, :count]
    return ranked


def _sorted_by_key(values: np.ndarray, columns: np.ndarray) -> np.ndarray:
    """(M, K) `columns` reordered by (value, column) along each row; values (M, K) >= 0."""
    bits = (values + np.float32(0.0)).view(np.uint32)  # + 0: a -0.0 sorts as 0.0
    keys = (bits.astype(np.uint64) << np.uint64(32)) | columns.astype(np.uint64)
    keys.sort(axis=1)
    return (keys & _LOW_32).astype(np.int64)


class NeighbourGraph:
    """The distance graph loaded once; `lists` is safe to call from several threads."""

    def __init__(self, path: Path, options: ort.SessionOptions, providers: list[str]) -> None:
        """`options` and `providers`: the network session's own (threads, spinning, device)."""
        self.session = ort.InferenceSession(str(path), options, providers=providers)
        outputs = [o.name for o in self.session.get_outputs()]
        if outputs != [DISTANCES_OUTPUT]:
            raise GraspdError(
                f"{path}: gives {', '.join(outputs)}, not the '{DISTANCES_OUTPUT}' this service "
                "ranks (a graph written by an earlier exporter): rewrite it with `graspd-export "
                "--regraph CARD.json`"
            )

    def lists(self, points_bin: np.ndarray, graph_size: int) -> np.ndarray:
        """(1, M, graph_size) int64: each of the M points' `graph_size` nearest points (itself
        first), sorted, ties to the lower index; M at least `graph_size`."""
        xyz = np.ascontiguousarray(points_bin[None, :, :3], dtype=np.float32)
        distances = self.session.run(None, {"xyz": xyz})[0][0]
        bounds = np.linspace(0, len(distances), RANKING_THREADS + 1).astype(int)
        parts = _RANKING.map(
            lambda a, b: nearest_sorted(distances[a:b], graph_size), bounds[:-1], bounds[1:]
        )
        return np.concatenate(list(parts))[None]
