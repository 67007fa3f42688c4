"""`graspd-eval`: the paper's precision figures for a method on the dataset's test sets."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from PIL import Image

from service.core.config import PipelineConfig
from service.core.errors import GraspdError
from training.cli.workers import add_workers_option
from training.data.cache import cached_scenes
from training.data.labelled_scene import dataset_end_effectors
from training.data.pictures import line_chart
from training.data.stats import folders_by_split
from training.eval.evaluate import baseline_scorer, evaluate, model_scorer
from training.eval.precision import TOP_PERCENT

SPLIT_NAMES = {"test1": "Test 1 (known parts)", "test2": "Test 2 (novel parts)"}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="graspd-eval",
        description="Evaluate grasp scoring as the paper does (Sec. 3.4): top-1 and top-1 % "
        "precision (99th percentile) and the precision over the best p % of points, pooled over "
        "a test split, mean +- std over runs with different point samplings. Scenes are "
        "preprocessed by the service's pipeline once and cached under DATA/cache.",
    )
    parser.add_argument("--data", type=Path, required=True, help="dataset folder (manifest.json)")
    parser.add_argument(
        "--method",
        choices=["baseline", "model"],
        default="baseline",
        help="scorer: baseline = the service's non-learned scorer (default); model = a trained "
        "network (--model)",
    )
    parser.add_argument("--model", type=Path, help="training run folder (graspd-train --out)")
    parser.add_argument(
        "--effector",
        nargs="+",
        choices=["suction", "gripper"],
        default=["suction", "gripper"],
        help="end effectors (default both)",
    )
    parser.add_argument(
        "--splits",
        nargs="+",
        choices=sorted(SPLIT_NAMES),
        default=sorted(SPLIT_NAMES),
        help="test splits (default test1 test2)",
    )
    parser.add_argument("--runs", type=int, default=5, help="samplings per scene (default 5)")
    parser.add_argument("--points", type=int, default=8192, help="points sampled (default 8192)")
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("eval"),
        help="folder for eval.json, eval.md and the plots (default eval)",
    )
    add_workers_option(parser, "preprocessing")
    return parser


def run(args: argparse.Namespace) -> dict:
    end_effectors = dataset_end_effectors(args.data)
    by_split = folders_by_split(args.data)
    results: dict = {
        "method": args.method,
        "runs": args.runs,
        "points": args.points,
        "end_effectors": end_effectors.model_dump(),
        "results": {},
    }
    scorers = {e: baseline_scorer(e, end_effectors) for e in args.effector}
    if args.method == "model":
        if args.model is None or not (args.model / "checkpoint.pt").exists():
            raise GraspdError("--method model needs --model RUN (a folder with checkpoint.pt)")
        effector, scorer = model_scorer(args.model)
        scorers = {effector: scorer}
        results["model"] = str(args.model)
    for split in args.splits:
        folders = by_split.get(split, [])
        if not folders:
            raise GraspdError(f"{args.data}: no {split} scenes")
        scenes = cached_scenes(folders, args.data / "cache", PipelineConfig(), args.workers)
        for effector, scorer in scorers.items():
            start = time.perf_counter()
            figures = evaluate(scenes, effector, scorer, args.runs, args.points)
            figures["seconds"] = time.perf_counter() - start
            results["results"].setdefault(effector, {})[split] = figures
    return results


def markdown(results: dict) -> str:
    lines = [
        f"Method: {results['method']}; {results['runs']} runs of {results['points']} sampled "
        "points per scene; precision pooled over each test set, mean ± std over runs.",
        "",
        "| end effector | test set | scenes | top-1 | top-1 % | "
        + " | ".join(f"top {p} %" for p in TOP_PERCENT[1:])
        + " |",
        "|---|---|---|---|---|" + "---|" * (len(TOP_PERCENT) - 1),
    ]
    for effector, splits in results["results"].items():
        for split, f in splits.items():
            cells = [_pm(f["top1"]), _pm(f["top1_percent"])]
            cells += [_pm(f["curve"][str(p)]) for p in TOP_PERCENT[1:]]
            count = f["scenes"] if effector == "suction" else f"{f['scenes'] // 16} x 16"
            lines.append(
                f"| {effector} | {SPLIT_NAMES[split]} | {count} | " + " | ".join(cells) + " |"
            )
    return "\n".join(lines) + "\n"


def write_report(results: dict, folder: Path) -> str:
    """eval.json, eval.md and the plots in `folder`; returns the Markdown table."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "eval.json").write_text(json.dumps(results, indent=2) + "\n")
    table = markdown(results)
    (folder / "eval.md").write_text(table)
    write_plots(results, folder)
    return table


def write_plots(results: dict, folder: Path) -> None:
    """precision-EFFECTOR.png: precision over the best p % of points, per test set (the
    paper's Figs. 11, 13, 16, 18)."""
    for effector, splits in results["results"].items():
        series = {
            SPLIT_NAMES[s]: (list(TOP_PERCENT), [f["curve"][str(p)]["mean"] for p in TOP_PERCENT])
            for s, f in splits.items()
        }
        chart = line_chart(
            series,
            f"{effector}: precision of the best p % of points ({results['method']})",
            "best p % of each scene's points",
            "precision",
        )
        Image.fromarray(chart).save(folder / f"precision-{effector}.png")


def _pm(stat: dict) -> str:
    return f"{stat['mean']:.3f} ± {stat['std']:.3f}"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["benchmark"]:
        from training.eval import gcn_vs_fcn as benchmark

        parser = argparse.ArgumentParser(prog="graspd-eval")
        benchmark.add_parser(parser.add_subparsers(dest="command", required=True))
        args = parser.parse_args(argv)
        try:
            return args.run(args)
        except GraspdError as exc:
            print(f"graspd-eval benchmark: {exc}", file=sys.stderr)
            return 2
    args = build_parser().parse_args(argv)
    try:
        results = run(args)
    except GraspdError as exc:
        print(f"graspd-eval: {exc}", file=sys.stderr)
        return 2
    table = write_report(results, args.out)
    print(table)
    print(f"wrote {args.out / 'eval.json'}, {args.out / 'eval.md'} and the plots")
    return 0


if __name__ == "__main__":
    sys.exit(main())
