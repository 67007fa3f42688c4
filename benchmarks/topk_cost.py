"""What onnxruntime's CPU TopK costs for the k-NN list of a cloud, by how many neighbours it is
asked for: the rule `service.grasping.neighbour_graph.graph_request` relies on (a heap of the
k best below onnxruntime's selection count, selection then a sort from it), and whether asking for
more and keeping the first k gives the same list (ties broken towards the lower index either
way, checked on a cloud with many equal distances).

One TopK node (sorted, smallest) and a Slice to `--keep` on the N x N distances of a seeded
cloud in a 0.5 x 0.4 x 0.05 m box, one onnxruntime thread, median of --runs; each row names
the path onnxruntime's rule (`TOPK_SELECTION_EXPONENT`) gives that k, and the timings show
whether it holds; a float32 matmul peak before and after. Run:

    python benchmarks/topk_cost.py [--points 2048] [--keep 208] [--ks 96 128 208 251 252 300]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np
import onnxruntime as ort
from model_speed import matmul_peak  # the calibration every benchmark prints
from onnx import TensorProto, helper, numpy_helper

from service.core.version import cpu_model
from service.grasping.neighbour_graph import TOPK_SELECTION_EXPONENT, graph_request


def topk_graph(points: int, ask: int, keep: int) -> bytes:
    """An ONNX model: the `ask` smallest of each row of a (points, points) input, sorted, the
    first `keep` of their indices."""
    constants = [
        numpy_helper.from_array(np.array([v], np.int64), name)
        for name, v in (("k", ask), ("start", 0), ("stop", keep), ("axis", -1))
    ]
    nodes = [
        helper.make_node("TopK", ["d", "k"], ["values", "indices"], axis=-1, largest=0, sorted=1),
        helper.make_node("Slice", ["indices", "start", "stop", "axis"], ["kept"]),
    ]
    graph = helper.make_graph(
        nodes,
        "topk",
        [helper.make_tensor_value_info("d", TensorProto.FLOAT, [points, points])],
        [helper.make_tensor_value_info("kept", TensorProto.INT64, None)],
        initializer=constants,
    )
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)]).SerializeToString()


def distances(points: int, grid_m: float | None, seed: int = 0) -> np.ndarray:
    """(points, points) float32 distances of a seeded cloud; on a `grid_m` grid when given, so
    that many distances are equal."""
    cloud = np.random.default_rng(seed).random((points, 3)) * [0.5, 0.4, 0.05]
    if grid_m is not None:
        cloud = np.round(cloud / grid_m) * grid_m
    cloud = cloud.astype(np.float32)
    return np.sqrt(((cloud[:, None] - cloud[None]) ** 2).sum(-1)).astype(np.float32)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--points", type=int, default=2048)
    parser.add_argument("--keep", type=int, default=208, help="neighbours kept (suction: 208)")
    parser.add_argument("--ks", type=int, nargs="+", default=[96, 128, 208, 251, 252, 300])
    parser.add_argument("--runs", type=int, default=7)
    args = parser.parse_args()
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    smooth, tied = distances(args.points, None), distances(args.points, 0.01)
    selection = math.floor(args.points**TOPK_SELECTION_EXPONENT) + 1
    print(
        f"# {cpu_model()}; onnxruntime {ort.__version__}, 1 thread; float32 matmul peak "
        f"{matmul_peak():.0f} GFLOP/s (measured now); {args.points} points; selection from k = "
        f"{selection}; the exporter asks for {graph_request(args.keep, args.points)} to keep "
        f"{args.keep}"
    )
    print("| k asked | keeps | ms, median | same first kept as asking for them alone (ties) |")
    print("|---|---|---|---|")
    alone = ort.InferenceSession(topk_graph(args.points, args.keep, args.keep), options)
    want = alone.run(None, {"d": tied})[0]
    for ask in sorted(set(args.ks)):
        keep = min(ask, args.keep)
        session = ort.InferenceSession(topk_graph(args.points, ask, keep), options)
        times = []
        for _ in range(args.runs):
            start = time.perf_counter()
            session.run(None, {"d": smooth})
            times.append(1000 * (time.perf_counter() - start))
        same = np.array_equal(session.run(None, {"d": tied})[0], want[:, :keep])
        path = "selection" if ask >= selection else "heap"
        median = statistics.median(times)
        print(f"| {ask} ({path}) | {keep} | {median:.1f} | {'yes' if same else 'NO'} |")
    print(f"float32 matmul peak at the end: {matmul_peak():.0f} GFLOP/s")


if __name__ == "__main__":
    main()
