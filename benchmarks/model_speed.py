"""Forward-pass latency of the DeepGCN networks on this CPU, both variants, at the paper's
8192 points: suction (14 layers, one cloud) and gripper (7 layers, all 16 rotations), in torch
and, with --onnx, exported and run by onnxruntime as the service will.

    python benchmarks/model_speed.py [--runs 3] [--points 8192] [--onnx]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from training.models import gripper_model, suction_model


def timed(fn, runs: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--points", type=int, default=8192)
    parser.add_argument("--onnx", action="store_true", help="also time onnxruntime")
    args = parser.parse_args()
    torch.manual_seed(0)
    n = args.points
    print(
        f"# torch {torch.__version__}, {torch.get_num_threads()} threads, {n} points, "
        f"median of {args.runs} runs, seconds"
    )
    for variant in ("fast", "paper"):
        s, g = measure(variant, n, args.runs)
        print(f"{variant}: suction {s:.2f}, gripper x16 {g:.2f}, both {s + g:.2f}")
        if args.onnx:
            s, g = measure_onnx(variant, n, args.runs)
            print(f"{variant}, onnxruntime: suction {s:.2f}, gripper x16 {g:.2f}, both {s + g:.2f}")


def measure(variant: str, n: int, runs: int) -> tuple[float, float]:
    """Seconds for one suction pass and for the gripper on all 16 rotations."""
    suction = suction_model(variant).eval()
    gripper = gripper_model(variant).eval()
    cloud = torch.rand(1, n, 9)
    rotations = torch.rand(16, n, 6)

    def all_rotations():
        if variant == "fast":  # one xyz graph serves every rotation
            graph = gripper.graph(rotations[:1, :, :3])
            return gripper(rotations, graph.expand(16, -1, -1))
        return [gripper(rotations[i : i + 1]) for i in range(16)]

    with torch.no_grad():
        return timed(lambda: suction(cloud), runs), timed(all_rotations, runs)


def measure_onnx(variant: str, n: int, runs: int) -> tuple[float, float]:
    """The same through ONNX export and onnxruntime (default CPU threads)."""
    import tempfile
    from pathlib import Path

    import onnxruntime as ort

    from training.export import export

    with tempfile.TemporaryDirectory() as folder:
        times = []
        for effector, model, shape in (
            ("suction", suction_model(variant), (1, n, 9)),
            ("gripper", gripper_model(variant), (16, n, 6)),
        ):
            path = export(model.eval(), effector, Path(folder) / f"{effector}.onnx")
            session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
            x = torch.rand(*shape).numpy()
            times.append(timed(lambda s=session, x=x: s.run(None, {"features": x}), runs))
    return times[0], times[1]


if __name__ == "__main__":
    main()
