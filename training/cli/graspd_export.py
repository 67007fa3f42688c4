"""`graspd-export`: a trained run -> a shipped model: the ONNX file, evaluated through
onnxruntime on the dataset's test sets exactly as the service will run it, and its model card."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from service.core.config import PipelineConfig
from service.core.errors import GraspdError
from service.grasping.inference import GRIPPER_FEATURES, SUCTION_FEATURES, AffordanceModel
from service.grasping.model_card import (
    Architecture,
    Evaluation,
    ModelCard,
    OnnxFile,
    SplitMetrics,
    TensorSpec,
    Training,
    TrainingData,
    sha256_of,
)
from training.cli.graspd_eval import write_report
from training.cli.workers import add_workers_option
from training.data.cache import cached_scenes
from training.data.labelled_scene import MANIFEST_FILE
from training.data.stats import folders_by_split
from training.eval.evaluate import evaluate, onnx_scorer
from training.gcn.onnx_export import OPSET, export, store_half
from training.gcn.train_gcn import TrainConfig, load_model

PAPER_POINTS = 8192


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="graspd-export",
        description="Export a graspd-train run to ONNX (opset 18, dynamic point count, weight "
        "matrices stored as float16 to halve the file), score "
        "the ONNX file with onnxruntime on Test 1 and Test 2 as the paper does (top-1, "
        "top-1 %, mean +- std over runs), and write OUT/NAME.onnx with its model card "
        "OUT/NAME.json; the table and plots go to --report.",
    )
    parser.add_argument("run", type=Path, help="training run folder (graspd-train --out)")
    parser.add_argument("--data", type=Path, required=True, help="the dataset it was trained on")
    parser.add_argument("--out", type=Path, default=Path("models"), help="default models/")
    parser.add_argument("--name", help="file stem (default: the end effector)")
    parser.add_argument("--runs", type=int, default=5, help="samplings per scene (default 5)")
    parser.add_argument(
        "--report", type=Path, help="folder for eval.md and plots (default eval-NAME)"
    )
    parser.add_argument(
        "--hardware",
        help="training machine, for runs whose summary.json does not record it",
    )
    parser.add_argument(
        "--threads", type=int, default=0, help="onnxruntime threads (default 0: all cores)"
    )
    add_workers_option(parser, "preprocessing")
    return parser


def deviations(config: TrainConfig, model_variant: str) -> list[str]:
    """How this run and its file depart from the paper's training (Fig. 10), in words."""
    out = ["weights stored as float16 in the ONNX file (arithmetic in float32)"]
    if config.points != PAPER_POINTS:
        out.append(f"{config.points} points per cloud instead of {PAPER_POINTS} (CPU time)")
    if config.steps < config.decay_steps():
        out.append(f"{config.steps} steps (CPU budget; the learning rate never decayed)")
    if model_variant == "fast":
        out.append("fast variant: one dilated xyz k-NN graph shared by all layers")
    if config.head == "multi-angle":
        out.append("multi-angle head: one pass predicts all 16 angles (paper: 16 passes)")
    return out


def architecture(model) -> Architecture:
    graph = (
        "one dilated k-NN graph on xyz, shared by every layer"
        if model.variant == "fast"
        else "k-NN on xyz for the head, rebuilt in feature space for every block"
    )
    return Architecture(
        layers=model.layers,
        k=model.k,
        channels=model.head.linear.out_features,
        graph=graph,
        dilation="1, 1, 2, ..., L-1; stochastic (epsilon 0.2) while training",
        fusion_channels=model.fusion[0].out_features,
        prediction_channels=[model.prediction[0].out_features, model.prediction[3].out_features],
        dropout=model.prediction[6].p,
        parameters=sum(p.numel() for p in model.parameters()),
    )


def tensors(config: TrainConfig) -> tuple[TensorSpec, TensorSpec, list[str]]:
    rows = "row k: probability of a good grasp per point at gripper angle k"
    if config.effector == "suction":
        features = SUCTION_FEATURES
        shape_in, text = [1, "points", 9], "one bin-frame cloud"
        shape_out, rows = [1, "points"], "probability of a good suction grasp per point"
    elif config.head == "multi-angle":
        features = GRIPPER_FEATURES
        shape_in, text, shape_out = (
            [1, "points", 6],
            "one bin-frame cloud, unrotated",
            [16, "points"],
        )
    else:
        features = GRIPPER_FEATURES
        shape_in, shape_out = [16, "points", 6], [16, "points"]
        text = (
            "the cloud turned by -k * 22.5 degrees about z for k = 0..15 "
            "(service.grasping.grasp_geometry)"
        )
    return (
        TensorSpec(name="features", shape=shape_in, description=text),
        TensorSpec(name="affordance", shape=shape_out, description=rows),
        features,
    )


def run(args: argparse.Namespace) -> ModelCard:
    if not (args.run / "checkpoint.pt").exists():
        raise GraspdError(f"{args.run}: no checkpoint.pt; is it a graspd-train --out folder?")
    manifest_path = args.data / MANIFEST_FILE
    if not manifest_path.exists():
        raise GraspdError(f"{manifest_path}: no such file; --data must be a graspd-data folder")
    summary = json.loads((args.run / "summary.json").read_text())
    hardware = summary.get("hardware") or args.hardware
    if not hardware:
        raise GraspdError(f"{args.run}/summary.json does not say where it ran: give --hardware")
    model, config = load_model(args.run)
    name = args.name or config.effector
    args.out.mkdir(parents=True, exist_ok=True)
    onnx_path = store_half(export(model, config.effector, args.out / f"{name}.onnx"))

    network = AffordanceModel(onnx_path, config.effector, config.head, args.threads)
    by_split = folders_by_split(args.data)
    start = time.perf_counter()
    figures = {}
    for split in ("test1", "test2"):
        if not by_split.get(split):
            raise GraspdError(f"{args.data}: no {split} scenes; the card needs Test 1 and Test 2")
        scenes = cached_scenes(by_split[split], args.data / "cache", PipelineConfig(), args.workers)
        figures[split] = evaluate(
            scenes, config.effector, onnx_scorer(network), args.runs, config.points
        )
    evaluation = Evaluation(
        runs=args.runs,
        points=config.points,
        test1=SplitMetrics.model_validate(figures["test1"]),
        test2=SplitMetrics.model_validate(figures["test2"]),
        wall_time_s=round(time.perf_counter() - start, 1),
    )

    manifest = json.loads(manifest_path.read_text())
    data = TrainingData(
        format=manifest["format"],
        generator_seeds={k: v["seed"] for k, v in manifest["sets"].items()},
        scenes={k: len(v) for k, v in sorted(by_split.items())},
        parts={k: v["parts"] for k, v in manifest["sets"].items()},
        code_version=manifest["code_version"],
    )
    tensor_in, tensor_out, features = tensors(config)
    card = ModelCard(
        name=name,
        effector=config.effector,
        variant=config.variant,
        head=config.head,
        points=config.points,
        architecture=architecture(model),
        input=tensor_in,
        output=tensor_out,
        features=features,
        normalization="none: xyz in metres in the bin frame (origin at the floor's centre, z "
        "up), rgb in 0-1, unit normals from the service's preprocessing",
        onnx=OnnxFile(
            file=onnx_path.name,
            sha256=sha256_of(onnx_path),
            bytes=onnx_path.stat().st_size,
            opset=OPSET,
        ),
        training=Training(
            steps=config.steps,
            batch=config.batch_size(),
            points=config.points,
            lr=config.lr,
            decay_every=config.decay_steps(),
            seed=config.seed,
            wall_time_s=summary["seconds"],
            hardware=hardware,
            data=data,
            deviations_from_paper=deviations(config, model.variant),
        ),
        evaluation=evaluation,
    )
    (args.out / f"{name}.json").write_text(card.model_dump_json(indent=2) + "\n")
    report = args.report or Path(f"eval-{name}")
    results = {
        "method": f"{name}.onnx (onnxruntime)",
        "runs": args.runs,
        "points": config.points,
        "results": {config.effector: figures},
    }
    write_report(results, report)
    return card


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        card = run(args)
    except GraspdError as exc:
        print(f"graspd-export: {exc}", file=sys.stderr)
        return 2
    e = card.evaluation
    print(
        f"{args.out / card.onnx.file} ({card.onnx.bytes / 1e6:.1f} MB): top-1 "
        f"Test 1 {e.test1.top1.mean:.3f} ± {e.test1.top1.std:.3f}, "
        f"Test 2 {e.test2.top1.mean:.3f} ± {e.test2.top1.std:.3f}; card {card.name}.json"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
