"""`graspd-export`: a trained run -> models/NAME.onnx, scored by onnxruntime, and its card."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from service.core.errors import EXIT_REFUSED, GraspdError
from training.cli.workers import add_workers_option


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="graspd-export",
        description="Export a graspd-train run to ONNX (opset 18, dynamic point count, weight "
        "matrices stored as float16 to halve the file), score "
        "the ONNX file with onnxruntime on Test 1 and Test 2 as the paper does (top-1, "
        "top-1 %, mean +- std over runs), and write OUT/NAME.onnx with its model card "
        "OUT/NAME.json (which pins the file and the preprocessing the run trained on); the "
        "table and plots go to --report.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument(
        "run", type=Path, nargs="?", help="training run folder (graspd-train --out)"
    )
    parser.add_argument("--data", type=Path, help="the dataset it was trained on")
    parser.add_argument(
        "--regraph",
        type=Path,
        nargs="+",
        metavar="CARD",
        help="instead of a run: rewrite these shipped models' ONNX files with today's exporter "
        "(weights read back from each file), kept only where onnxruntime gives the same "
        "probabilities; their cards keep their figures and pin the new files",
    )
    parser.add_argument("--out", type=Path, default=Path("models"), help="models folder")
    parser.add_argument("--name", help="file stem (default: the end effector)")
    parser.add_argument("--runs", type=int, default=5, help="samplings per scene")
    parser.add_argument(
        "--report", type=Path, help="folder for eval.md and plots (default eval-NAME)"
    )
    parser.add_argument(
        "--hardware",
        help="training machine, for runs whose summary.json does not record it",
    )
    parser.add_argument("--threads", type=int, default=0, help="onnxruntime threads (0: all)")
    add_workers_option(parser, "preprocessing")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.regraph:
        return _regraph(args.regraph)
    if args.run is None or args.data is None:
        parser.error("a run folder and --data are required (or --regraph CARD ...)")
    from training.gcn.shipping import ship

    try:
        card = ship(
            args.run,
            args.data,
            args.out,
            args.name,
            args.runs,
            args.report,
            args.hardware,
            args.threads,
            args.workers,
        )
    except GraspdError as exc:
        print(f"graspd-export: {exc}", file=sys.stderr)
        return EXIT_REFUSED
    e = card.evaluation
    print(
        f"{args.out / card.onnx.file} ({card.onnx.bytes / 1e6:.1f} MB): top-1 "
        f"Test 1 {e.test1.top1.mean:.3f} ± {e.test1.top1.std:.3f}, "
        f"Test 2 {e.test2.top1.mean:.3f} ± {e.test2.top1.std:.3f}; card {card.name}.json"
    )
    return 0


def _regraph(cards: list[Path]) -> int:
    from training.gcn.regraph import REGRAPH_TOLERANCE, regraph

    for path in cards:
        try:
            card, worst = regraph(path)
        except GraspdError as exc:
            print(f"graspd-export: {exc}", file=sys.stderr)
            return EXIT_REFUSED
        print(
            f"{path}: {card.onnx.file} rewritten (sha256 {card.onnx.sha256[:12]}); largest "
            f"probability difference {worst:.1e} (tolerance {REGRAPH_TOLERANCE:g})"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
