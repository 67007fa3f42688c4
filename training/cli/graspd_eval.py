"""`graspd-eval`: the paper's evaluation. `graspd-eval precision` gives a method's precision
figures on the dataset's test sets; `graspd-eval benchmark` runs the paper's comparison of the
GCNs, the two-stream FCN and the baseline."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from service.core.config import DEFAULT_NUM_POINTS
from service.core.errors import EXIT_REFUSED, GraspdError
from training.cli.workers import add_workers_option
from training.data.dataset import SPLIT_NAMES, dataset_end_effectors
from training.eval.evaluate import Method, baseline_method, evaluate_on_splits, run_method
from training.eval.precision_report import write_report


def _precision_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "precision",
        help="a method's top-1 and top-p %% precision on Test 1 and Test 2",
        description="Evaluate grasp scoring as the paper does (Sec. 3.4): top-1 and top-1 %% "
        "precision (99th percentile) and the precision over the best p %% of points, pooled "
        "over a test split, mean +- std over runs with different point samplings. Scenes are "
        "preprocessed by the service's pipeline once and cached under DATA/cache.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--data", type=Path, required=True, help="dataset folder (manifest.json)")
    p.add_argument(
        "--method",
        choices=["baseline", "model"],
        default="baseline",
        help="scorer: baseline = the service's non-learned scorer; model = a trained network "
        "(--model)",
    )
    p.add_argument("--model", type=Path, help="training run folder (graspd-train --out)")
    p.add_argument(
        "--effector",
        nargs="+",
        choices=["suction", "gripper"],
        default=["suction", "gripper"],
        help="end effectors (baseline)",
    )
    p.add_argument("--splits", nargs="+", choices=sorted(SPLIT_NAMES), default=sorted(SPLIT_NAMES))
    p.add_argument("--runs", type=int, default=5, help="samplings per scene")
    p.add_argument("--points", type=int, default=DEFAULT_NUM_POINTS, help="points sampled")
    p.add_argument(
        "--out", type=Path, default=Path("eval"), help="folder for eval.json, eval.md, the plots"
    )
    add_workers_option(p, "preprocessing")
    p.set_defaults(run=_run_precision)


def _run_precision(args: argparse.Namespace) -> int:
    end_effectors = dataset_end_effectors(args.data)
    results: dict = {
        "method": args.method,
        "runs": args.runs,
        "points": args.points,
        "end_effectors": end_effectors.model_dump(),
        "results": {},
    }
    methods: list[Method] = [baseline_method(e, end_effectors) for e in args.effector]
    if args.method == "model":
        if args.model is None or not (args.model / "checkpoint.pt").exists():
            raise GraspdError("--method model needs --model RUN (a folder with checkpoint.pt)")
        methods = [run_method(args.model)]
        results["model"] = str(args.model)
    for method in methods:
        results["results"][method.effector] = evaluate_on_splits(
            args.data, method, args.splits, args.runs, args.points, args.workers
        )
    print(write_report(results, args.out))
    print(f"wrote {args.out / 'eval.json'}, {args.out / 'eval.md'} and the plots")
    return 0


def _benchmark_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "benchmark",
        help="GCN vs FCN vs baseline on Test 1 and Test 2, written to OUT/gcn-vs-fcn.md",
        description="The paper's benchmark: the non-learned baseline scored here, the GCNs from "
        "their model cards (the figures graspd-export measured on the ONNX files) and the "
        "two-stream FCN (trained unless its run folder already holds one), with the same metric "
        "code; then OUT/gcn-vs-fcn.md with the tables, precision curves, example overlays and "
        "who wins by how much, next to the paper's claims.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--data", type=Path, required=True, help="dataset folder (manifest.json)")
    p.add_argument(
        "--gcn",
        type=Path,
        nargs="+",
        default=[Path("models/suction.json"), Path("models/gripper.json")],
        help="model cards of the GCNs to compare (default: the shipped ones)",
    )
    p.add_argument(
        "--fcn",
        type=Path,
        default=Path("runs/fcn"),
        help="parent of the FCN run folders (EFFECTOR-rDEPTH)",
    )
    p.add_argument(
        "--fcn-depth",
        type=int,
        choices=[18, 50, 101],
        default=18,
        help="ResNet depth of the FCN trunks (paper: 101; 18 fits CPU time)",
    )
    p.add_argument(
        "--fcn-steps",
        type=int,
        nargs=2,
        default=[5000, 20000],
        metavar=("SUCTION", "GRIPPER"),
        help="FCN training steps when its run folder holds none (paper: 5000 and 20000)",
    )
    p.add_argument("--runs", type=int, default=5, help="samplings for the baseline")
    p.add_argument(
        "--points", type=int, default=DEFAULT_NUM_POINTS, help="points sampled for the baseline"
    )
    p.add_argument("--out", type=Path, default=Path("docs"), help="folder of the report")
    p.set_defaults(run=_run_benchmark)


def _run_benchmark(args: argparse.Namespace) -> int:
    from training.eval.gcn_vs_fcn import BenchmarkConfig, run_benchmark

    config = BenchmarkConfig(
        data=args.data,
        gcn=args.gcn,
        fcn=args.fcn,
        fcn_depth=args.fcn_depth,
        fcn_steps=tuple(args.fcn_steps),
        runs=args.runs,
        points=args.points,
        out=args.out,
    )
    print(f"wrote {run_benchmark(config)}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="graspd-eval",
        description="The paper's evaluation of grasp scoring on a graspd-data dataset.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    _precision_parser(sub)
    _benchmark_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except GraspdError as exc:
        print(f"graspd-eval {args.command}: {exc}", file=sys.stderr)
        return EXIT_REFUSED


if __name__ == "__main__":
    sys.exit(main())
