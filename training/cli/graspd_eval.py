"""`graspd-eval`: the paper's evaluation and pick success. `precision` gives a method's
precision figures on the dataset's test sets; `benchmark` runs the paper's comparison of the
GCNs, the two-stream FCN and the baseline; `picks` and `clear` judge a running service's grasps
in simulation; `calibrate` turns judged picks into the cards' pick calibrations."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import get_args

from pydantic import ValidationError

from service.api.schemas import DEFAULT_AVOID_RADIUS_M, END_EFFECTORS, AvoidRegion, Vector3
from service.core.config import DEFAULT_NUM_POINTS
from service.core.errors import EXIT_REFUSED, GraspdError
from training.cli.workers import add_workers_option
from training.data.dataset import EVAL_SPLITS, SPLIT_NAMES, dataset_end_effectors
from training.data.labelled_scene import LABEL_MODES
from training.eval.calibrate import CALIBRATION_SPLITS, OTHER_PART_SETS
from training.eval.evaluate import (
    Method,
    baseline_method,
    card_method,
    evaluate_on_splits,
    hybrid_method,
    run_method,
)
from training.eval.picks import PICK_SPLITS, TOOLS
from training.eval.precision_report import write_report
from training.gcn.train_config import GripperLabels


def _precision_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "precision",
        help="a method's top-1 and top-p %% precision on Test 1 and Test 2",
        description="Evaluate grasp scoring as the paper does (Sec. 3.4): top-1 and top-1 % "
        "precision (exactly the best ceil(1 % x N) points, ties broken at random) and the "
        "precision over the best p % of points, each with its denominator, pooled "
        "over a test split, mean +- std over runs with different point samplings. Scenes are "
        "preprocessed by the service's pipeline once and cached under DATA/cache.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--data", type=Path, required=True, help="dataset folder (manifest.json)")
    p.add_argument(
        "--method",
        choices=["baseline", "model", "hybrid"],
        default="baseline",
        help="scorer: baseline = the service's non-learned scorer; model = a trained network "
        "(--model); hybrid = a shipped network's scores times the baseline's (--model CARD.json, "
        "the service's hybrid scorer)",
    )
    p.add_argument(
        "--model",
        type=Path,
        help="a model card (models/suction.json: its ONNX file through onnxruntime, as the "
        "service runs it), a training run folder (graspd-train --out, in torch: its best "
        "validated weights) or one of its weights files (RUN/checkpoint.pt: the last step's)",
    )
    _add_effector_option(p, list(END_EFFECTORS), "end effectors (baseline)")
    p.add_argument(
        "--splits",
        nargs="+",
        choices=sorted(EVAL_SPLITS),
        default=sorted(SPLIT_NAMES),
        help="val: the validation split, for choosing steps, variants and thresholds; Test 1 and "
        "Test 2 are for final figures",
    )
    add_labels_option(p)
    p.add_argument(
        "--gripper-labels",
        choices=get_args(GripperLabels),
        default="lines",
        help="gripper: lines = the annotated lines; dense = every point on top of a part "
        "judged at every angle on a generated scene's truth (training.data.dense_labels; "
        "needs --labels scene): 7-17x the counted top-1 events of the lines on the val split",
    )
    p.add_argument("--runs", type=int, default=5, help="samplings per scene")
    p.add_argument("--points", type=int, default=DEFAULT_NUM_POINTS, help="points sampled")
    p.add_argument(
        "--out", type=Path, default=Path("eval"), help="folder for eval.json, eval.md, the plots"
    )
    add_workers_option(p, "preprocessing")
    p.set_defaults(run=_run_precision)


def _run_precision(args: argparse.Namespace) -> int:
    end_effectors = dataset_end_effectors(args.data)
    if args.gripper_labels == "dense" and args.labels != "scene":
        raise GraspdError("--gripper-labels dense needs --labels scene (the whole-scene truth)")
    results: dict = {
        "method": args.method,
        "labels": args.labels,
        "gripper_labels": args.gripper_labels,
        "runs": args.runs,
        "points": args.points,
        "end_effectors": end_effectors.model_dump(),
        "results": {},
    }
    methods: list[Method] = [baseline_method(e, end_effectors) for e in args.effector]
    if args.method == "model":
        methods = [_model_method(args.model)]
        results["model"] = str(args.model)
    elif args.method == "hybrid":
        if args.model is None or args.model.suffix != ".json" or not args.model.is_file():
            raise GraspdError(
                f"--method hybrid needs --model CARD.json (a shipped model card); got {args.model}"
            )
        methods = [hybrid_method(args.model, end_effectors)]
        results["model"] = str(args.model)
    for method in methods:
        results["results"][method.effector] = evaluate_on_splits(
            args.data,
            method,
            args.splits,
            args.runs,
            args.points,
            args.workers,
            args.labels,
            args.gripper_labels,
        )
    print(write_report(results, args.out))
    print(f"wrote {args.out / 'eval.json'}, {args.out / 'eval.md'} and the plots")
    return 0


def _model_method(model: Path | None) -> Method:
    if model is not None and model.suffix == ".json" and model.is_file():
        return card_method(model)
    if model is not None and (
        (model / "checkpoint.pt").exists() or (model.suffix == ".pt" and model.is_file())
    ):
        return run_method(model)
    raise GraspdError(
        "--method model needs --model CARD.json (a shipped model card), RUN (a graspd-train "
        f"folder with checkpoint.pt) or RUN/checkpoint.pt (its last weights); got {model}"
    )


def _add_server_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--url", required=True, help="the server: http://HOST:PORT or grpc://HOST:PORT")


def _add_effector_option(
    p: argparse.ArgumentParser,
    default: list[str],
    what: str = "end effectors",
    choices: tuple[str, ...] = END_EFFECTORS,
) -> None:
    p.add_argument("--effector", nargs="+", choices=list(choices), default=default, help=what)


def _avoid_radius(text: str) -> float:
    """An avoid radius as the server's schema accepts it, or argparse's error saying why."""
    try:
        radius = float(text)
        return AvoidRegion(position_world=Vector3(x=0, y=0, z=0), radius_m=radius).radius_m
    except ValidationError as exc:
        raise argparse.ArgumentTypeError(f"{text}: {exc.errors()[0]['msg']}") from None
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text}: not a number of metres") from None


def add_labels_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--labels",
        choices=sorted(LABEL_MODES),
        default="scene",
        help="; ".join(f"{k}: {v}" for k, v in LABEL_MODES.items()),
    )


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
    p.add_argument(
        "--fcn-budget-minutes",
        type=float,
        default=None,
        help="stop each FCN's training after this many minutes (to compare with a GCN trained "
        "for the same wall time); the steps still cap it",
    )
    p.add_argument("--runs", type=int, default=5, help="samplings for the baseline")
    p.add_argument(
        "--points", type=int, default=DEFAULT_NUM_POINTS, help="points sampled for the baseline"
    )
    p.add_argument(
        "--labels",
        choices=sorted(LABEL_MODES),
        default="paper",
        help="labels of the points and of the FCN's pixels, and of the FCNs it trains (the "
        "default reproduces the paper): " + "; ".join(f"{k}: {v}" for k, v in LABEL_MODES.items()),
    )
    p.add_argument("--out", type=Path, default=Path("docs"), help="folder of the report")
    p.set_defaults(run=_run_benchmark)


def _run_benchmark(args: argparse.Namespace) -> int:
    from training.eval.gcn_vs_fcn import BenchmarkConfig, run_benchmark
    from training.fcn.train_fcn import FcnRefusedError

    config = BenchmarkConfig(
        data=args.data,
        gcn=args.gcn,
        fcn=args.fcn,
        fcn_depth=args.fcn_depth,
        fcn_steps=tuple(args.fcn_steps),
        fcn_budget_minutes=args.fcn_budget_minutes,
        runs=args.runs,
        points=args.points,
        out=args.out,
        labels=args.labels,
    )
    try:
        path = run_benchmark(config)
    except FcnRefusedError as exc:
        print(f"graspd-eval benchmark: {exc}", file=sys.stderr)
        return EXIT_REFUSED
    print(f"wrote {path}")
    return 0


def _picks_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "picks",
        help="pick success through a running service: top-1 and top-5 grasps judged",
        description="Send each scene of the splits to a running graspd server (HTTP or gRPC), "
        "judge its top-5 grasps per end effector with the pick judge (the annotator's physical "
        "rules plus the approach, then a 10 cm lift in MuJoCo), and write OUT/picks.json and "
        "OUT/picks.md: top-1 success with a 95 % Wilson interval, top-5 success, the share of "
        "scenes with a good grasp annotated (a ceiling estimate), refusals and failure causes; "
        "splits-EFFECTOR.png, those figures as bars per split; and worst-EFFECTOR.jpg, the most "
        "confident failures. The scorer is the "
        "server's: graspd serve --models models for the networks, --suction-scorer baseline for "
        "the non-learned one, --suction-scorer random --gripper-scorer random for the control.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--data", type=Path, required=True, help="dataset folder (manifest.json)")
    _add_server_option(p)
    p.add_argument(
        "--splits",
        nargs="+",
        choices=sorted(PICK_SPLITS),
        default=sorted(SPLIT_NAMES),
        help="splits judged: " + "; ".join(f"{k}: {v}" for k, v in sorted(PICK_SPLITS.items())),
    )
    _add_effector_option(
        p,
        list(END_EFFECTORS),
        "end effectors to judge; both: a cell holding both, judged on the answer's first five "
        "grasps over both (its ranking across end effectors under test)",
        TOOLS,
    )
    p.add_argument("--scenes", type=int, help="the first N scenes of each split (default all)")
    p.add_argument("--out", type=Path, default=Path("eval-picks"), help="report folder")
    p.set_defaults(run=_run_picks)


def _run_picks(args: argparse.Namespace) -> int:
    from training.eval.picks import run_picks, write_picks_report

    report = run_picks(args.data, args.url, args.splits, args.effector, args.scenes)
    print(write_picks_report(report, args.out, args.data))
    print(f"wrote {args.out / 'picks.json'}, {args.out / 'picks.md'} and the worst cases")
    return 0


def _calibrate_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "calibrate",
        help="the served networks' scores as measured pick rates, written into their cards",
        description="Read a graspd-eval picks report (OUT/picks.json) of the validation split, "
        "fit for each end effector a network scored a monotone map from raw score to the share "
        "of judged grasps that picked, and write it into that network's model card in MODELS "
        "under the scorer that ran (model or hybrid). Each score block also counts the grasps "
        "of other part sets in its range (the calibration split: parts of families neither "
        "trained on nor tested, graspd-data generate --parts calibration), which widen the "
        "served low-high but not the rate. A server loading those cards ranks grasps of both "
        "end effectors by pick rate and returns each grasp's rate with where it may lie.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument(
        "--picks",
        type=Path,
        nargs="+",
        required=True,
        help="picks.json of graspd-eval picks; several are read as one (for example the train "
        "split of a dataset of another seed, and this dataset's calibration split), each split "
        "of an end effector in one of them",
    )
    p.add_argument("--models", type=Path, required=True, help="folder of the cards to update")
    p.add_argument(
        "--split",
        choices=list(CALIBRATION_SPLITS),
        default="val",
        help="the split to fit on (Test 1 and Test 2 are kept for the final figures)",
    )
    p.add_argument(
        "--other-parts",
        nargs="*",
        choices=list(CALIBRATION_SPLITS),
        default=list(OTHER_PART_SETS),
        help="splits of other part sets read into the fitted blocks (those the report holds)",
    )
    p.add_argument(
        "--held-out",
        nargs="*",
        choices=sorted(EVAL_SPLITS),
        default=[],
        help="splits of the same report to read the fitted rates against (not fitted on)",
    )
    p.set_defaults(run=_run_calibrate)


def _run_calibrate(args: argparse.Namespace) -> int:
    from training.eval.calibrate import (
        calibrations_from_report,
        held_out,
        markdown,
        merged_reports,
        refuse_learned_scenes,
        write_calibrations,
    )

    reports = []
    for path in args.picks:
        try:
            reports.append((str(path), json.loads(path.read_text())))
        except (OSError, ValueError) as exc:
            raise GraspdError(f"--picks {path}: not a readable picks report ({exc})") from None
    report = merged_reports(reports)
    read_in = sorted({args.split, *args.other_parts} & set(args.held_out))
    if read_in:
        raise GraspdError(f"--held-out {read_in[0]}: a split read into the fit is not held out")
    refuse_learned_scenes(report, args.split, args.models)
    fitted = calibrations_from_report(report, args.split, args.other_parts)
    if not fitted:
        raise GraspdError(
            f"--picks {' '.join(map(str, args.picks))}: no {args.split} scenes scored by a "
            "network (model or hybrid): nothing to calibrate"
        )
    cards = write_calibrations(fitted, args.models)
    held = {
        effector: held_out(report, effector, calibration, [*args.other_parts, *args.held_out])
        for effector, (_, _, calibration) in fitted.items()
    }
    print(markdown(fitted, held))
    print(f"wrote {', '.join(str(args.models / (c.name + '.json')) for c in cards)}")
    return 0


def _clear_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "clear",
        help="bin-clearing runs through a running service",
        description="Generate bins of parts, send each rendered bin to a running graspd server, "
        "execute its top-1 grasp in the simulator (the pick judge, then a 10 cm lift in "
        "MuJoCo), remove the part on success and let the rest settle, render again and repeat "
        "until the bin is empty or five attempts in a row fail; the grasps that failed since "
        "the last pick go back to the server as avoid regions, as a cell should send them. "
        "Writes OUT/clearing.json and "
        "OUT/clearing.md: parts cleared, attempts per part, failures by cause.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    _add_server_option(p)
    p.add_argument("--bins", type=int, default=20, help="bins per part set")
    p.add_argument(
        "--parts",
        nargs="+",
        choices=["known", "novel", "calibration"],
        default=["known", "novel"],
        help="part sets to fill the bins from",
    )
    p.add_argument("--parts-per-bin", type=int, nargs=2, default=[5, 15], metavar=("LOW", "HIGH"))
    _add_effector_option(
        p,
        ["suction"],
        "the cell's tool: one end effector, or both (the answer's top-1 over both)",
        TOOLS,
    )
    p.add_argument(
        "--bin-size",
        type=float,
        nargs=3,
        metavar=("L", "W", "H"),
        help="inner size of the bins in metres (default: the dataset generator's, 0.6 0.4 "
        "0.23; a low H makes a tray or a flat board with a rim)",
    )
    p.add_argument("--seed", type=int, default=0, help="base seed of the bins")
    p.add_argument(
        "--avoid-failed",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="send the grasps that failed since the last pick as avoid regions",
    )
    p.add_argument(
        "--avoid-radius",
        type=_avoid_radius,
        metavar="M",
        help=f"their radius in metres (default: the service's, {DEFAULT_AVOID_RADIUS_M})",
    )
    p.add_argument("--out", type=Path, default=Path("eval-clear"), help="report folder")
    p.set_defaults(run=_run_clear)


def _run_clear(args: argparse.Namespace) -> int:
    from training.data.generate import GeneratorConfig
    from training.eval.clearing import ClearingConfig, run_clearing, write_clearing_report

    config = ClearingConfig(
        args.bins, tuple(args.parts_per_bin), args.seed, args.avoid_failed, args.avoid_radius
    )
    generator = GeneratorConfig(**({"bin_size_m": tuple(args.bin_size)} if args.bin_size else {}))
    report = run_clearing(args.url, args.parts, args.effector, config, generator)
    print(write_clearing_report(report, args.out))
    print(f"wrote {args.out / 'clearing.json'} and {args.out / 'clearing.md'}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="graspd-eval",
        description="Evaluation of grasp scoring on a graspd-data dataset: the paper's "
        "precision figures, its benchmark, and pick success through a running service.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    _precision_parser(sub)
    _benchmark_parser(sub)
    _picks_parser(sub)
    _calibrate_parser(sub)
    _clear_parser(sub)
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
