"""A trained run -> a shipped model: the ONNX file, evaluated through onnxruntime on the
dataset's test sets exactly as the service will run it, and its model card (architecture,
preprocessing, training, figures, deviations from the paper)."""

from __future__ import annotations

import json
import time
from pathlib import Path

from service.core.config import PAPER_NUM_POINTS
from service.core.errors import GraspdError
from service.grasping.gripper_angles import GRIPPER_ANGLES
from service.grasping.inference import AffordanceModel, default_features
from service.grasping.model_card import (
    Architecture,
    Evaluation,
    ModelCard,
    SplitMetrics,
    TensorSpec,
    Training,
    TrainingData,
    onnx_file,
)
from training.data.dataset import MANIFEST_FILE, SPLIT_NAMES, folders_by_split, generator_seeds
from training.eval.evaluate import evaluate_on_splits, onnx_method
from training.eval.precision_report import write_report
from training.gcn.onnx_export import OPSET, export, store_half
from training.gcn.train_config import TrainConfig
from training.gcn.train_gcn import load_model


def deviations(config: TrainConfig, model_variant: str) -> list[str]:
    """How this run and its file depart from the paper's training (Fig. 10), in words."""
    out = ["weights stored as float16 in the ONNX file (arithmetic in float32)"]
    if config.points != PAPER_NUM_POINTS:
        out.append(f"{config.points} points per cloud instead of {PAPER_NUM_POINTS} (CPU time)")
    if config.schedule == "cosine":
        out.append(
            f"learning rate: {config.warmup_steps} warm-up steps, then a cosine to 0 at step "
            f"{config.steps} (the paper: step decay)"
        )
    elif config.steps < config.decay_steps():
        out.append(f"{config.steps} steps (CPU budget; the learning rate never decayed)")
    if config.validate_every:
        out.append("the weights of the step that scored best on the val split, every "
                   f"{config.validate_every} steps")  # fmt: skip
    if model_variant == "fast":
        out.append("fast variant: one dilated xyz k-NN graph shared by all layers")
    if config.head == "multi-angle":
        out.append("multi-angle head: one pass predicts all 16 angles (paper: 16 passes)")
    if config.labels == "scene":
        out.append("whole-scene labels: container, floor and outside are bad (paper: neutral)")
    if config.gripper_labels == "dense":
        out.append("dense gripper labels: every point on top of a part judged at every angle "
                   "on the generated scene's truth (paper: annotated lines)")  # fmt: skip
    if config.class_weights == "balanced":
        out.append("class-balanced loss: good and bad points weigh the same in total "
                   "(paper: unweighted)")  # fmt: skip
    if config.colour_augment == "jitter":
        out.append("colour jitter: each sample's channels reordered, scaled and at times "
                   "greyed (paper: colours as captured)")  # fmt: skip
    return out


def shipped_step(summary: dict) -> int:
    """The step whose weights are exported: the best validated one (best.pt), else the last."""
    best = summary.get("best")
    return best["step"] if best else summary["step"]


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
    """The ONNX input and output as the card states them, and the features graspd-train fed."""
    features = default_features(config.effector)
    channels, angles = len(features), GRIPPER_ANGLES
    rows = "row k: probability of a good grasp per point at gripper angle k"
    if config.effector == "suction":
        shape_in, text = [1, "points", channels], "one bin-frame cloud"
        shape_out, rows = [1, "points"], "probability of a good suction grasp per point"
    elif config.head == "multi-angle":
        shape_in, text = [1, "points", channels], "one bin-frame cloud, unrotated"
        shape_out = [angles, "points"]
    else:
        shape_in, shape_out = [angles, "points", channels], [angles, "points"]
        text = (
            "the cloud turned by -k * 22.5 degrees about z for k = 0..15 "
            "(service.grasping.gripper_angles)"
        )
    return (
        TensorSpec(name="features", shape=shape_in, description=text),
        TensorSpec(name="affordance", shape=shape_out, description=rows),
        features,
    )


def ship(
    run: Path,
    data: Path,
    out: Path,
    name: str | None = None,
    runs: int = 5,
    report: Path | None = None,
    hardware: str | None = None,
    threads: int = 0,
    workers: int = 1,
) -> ModelCard:
    """Export `run` to OUT/NAME.onnx, score the file through onnxruntime on DATA's Test 1 and
    Test 2 (eval.md and plots into `report`, default eval-NAME) and write its card OUT/NAME.json.
    `hardware` names the training machine when the run's summary.json does not."""
    if not (run / "checkpoint.pt").exists():
        raise GraspdError(f"{run}: no checkpoint.pt; is it a graspd-train --out folder?")
    manifest_path = data / MANIFEST_FILE
    if not manifest_path.exists():
        raise GraspdError(f"{manifest_path}: no such file; --data must be a graspd-data folder")
    summary = json.loads((run / "summary.json").read_text())
    hardware = summary.get("hardware") or hardware
    if not hardware:
        raise GraspdError(f"{run}/summary.json does not say where it ran: give --hardware")
    model, config = load_model(run)
    name = name or config.effector
    out.mkdir(parents=True, exist_ok=True)
    onnx_path = store_half(export(model, config.effector, out / f"{name}.onnx"))

    tensor_in, tensor_out, features = tensors(config)
    network = AffordanceModel(onnx_path, config.effector, config.head, features, threads)
    by_split = folders_by_split(data)
    start = time.perf_counter()
    figures = evaluate_on_splits(
        data, onnx_method(network, config.preprocess), list(SPLIT_NAMES), runs, config.points,
        workers,
    )  # fmt: skip
    measured = {s: {k: v for k, v in f.items() if k != "seconds"} for s, f in figures.items()}
    evaluation = Evaluation(
        runs=runs,
        points=config.points,
        test1=SplitMetrics.model_validate(measured["test1"]),
        test2=SplitMetrics.model_validate(measured["test2"]),
        wall_time_s=round(time.perf_counter() - start, 1),
    )

    manifest = json.loads(manifest_path.read_text())
    trained_on = TrainingData(
        format=manifest["format"],
        generator_seeds=generator_seeds(data),
        scenes={k: len(v) for k, v in sorted(by_split.items())},
        parts={k: v["parts"] for k, v in manifest["sets"].items()},
        code_version=manifest["code_version"],
        labels=config.labels,
    )
    card = ModelCard(
        name=name,
        effector=config.effector,
        variant=config.variant,
        head=config.head,
        points=config.points,
        preprocessing=config.preprocess,
        architecture=architecture(model),
        input=tensor_in,
        output=tensor_out,
        features=features,
        normalization="none: xyz in metres in the bin frame (origin at the floor's centre, z "
        "up), rgb in 0-1, unit normals from the service's preprocessing",
        onnx=onnx_file(onnx_path, OPSET),
        graph=onnx_file(network.graph_path, OPSET) if network.graph_path else None,
        training=Training(
            steps=shipped_step(summary),
            batch=config.batch_size(),
            points=config.points,
            lr=config.lr,
            decay_every=config.decay_steps(),
            seed=config.seed,
            wall_time_s=summary["seconds"],
            hardware=hardware,
            data=trained_on,
            deviations_from_paper=deviations(config, model.variant),
        ),
        evaluation=evaluation,
    )
    (out / f"{name}.json").write_text(card.model_dump_json(indent=2) + "\n")
    report = report or Path(f"eval-{name}")
    results = {
        "method": f"{name}.onnx (onnxruntime)",
        "runs": runs,
        "points": config.points,
        "results": {config.effector: figures},
    }
    write_report(results, report)
    return card
