"""Training of the DeepGCN affordance networks as the paper (Sec. 3.3, Fig. 10): Adam, step
decay, a fresh random point sample every step, the neutral class at zero loss, a random
rotation about z for suction only (the rotation carries the gripper's angle). Checkpoints and
resume; metrics logged to CSV."""

from __future__ import annotations

import csv
import json
import math
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from scipy.spatial import cKDTree

from service.core.config import PipelineConfig
from service.core.geometry import rotation_z
from service.core.version import code_version, cpu_model
from service.grasping.gripper_angles import GRIPPER_ANGLES
from service.grasping.inference import (
    GRIPPER_FEATURES,
    SUCTION_FEATURES,
    point_features,
    rotated_features,
)
from service.perception.pipeline import sample_indices
from training.data.annotation_tools import BAD, GOOD
from training.data.cache import CachedScene, cached_scenes
from training.data.dataset import folders_by_split
from training.eval.evaluate import evaluate, model_method
from training.gcn.deepgcn import DeepGCN, gripper_model, suction_model
from training.gcn.train_config import TrainConfig
from training.progress import Progress

CHECKPOINT = "checkpoint.pt"
BEST = "best.pt"
"""The weights that scored best on the val split (--validate-every)."""
METRICS = "metrics.csv"
VALIDATION = "validation.csv"
MODEL_GOOD, MODEL_BAD, MODEL_NEUTRAL = 0, 1, 2
"""Output channels: the affordance is the first (the paper's Eq. 1)."""


def make_model(config: TrainConfig) -> DeepGCN:
    if config.effector == "suction":
        return suction_model(config.variant)
    return gripper_model(config.variant, config.head)


def to_model_classes(labels: np.ndarray) -> np.ndarray:
    """Dataset classes (neutral 0, good 1, bad 2) -> output channels (good, bad, neutral)."""
    out = np.full(labels.shape, MODEL_NEUTRAL, dtype=np.int64)
    out[labels == GOOD] = MODEL_GOOD
    out[labels == BAD] = MODEL_BAD
    return out


COLOUR_GAIN = (0.6, 1.4)
"""jitter_colours: the range of each channel's random gain."""
GREY_SHARE = 0.2
"""jitter_colours: the share of samples whose colours are greyed."""


def jitter_colours(rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(M, 3) colours in [0, 1] of one sample, altered alike for all its points: the channels
    in a random order, each scaled by a gain in COLOUR_GAIN, and greyed (each point its
    channels' mean) in GREY_SHARE of samples; clipped to [0, 1]."""
    out = rgb[:, rng.permutation(3)] * rng.uniform(*COLOUR_GAIN, size=3)
    if rng.random() < GREY_SHARE:
        out = np.repeat(out.mean(axis=1, keepdims=True), 3, axis=1)
    return np.clip(out, 0.0, 1.0)


def features(
    scene: CachedScene,
    sample: np.ndarray,
    effector: str,
    rotation: int | None,
    angle: float,
    colours: np.ndarray | None = None,
) -> np.ndarray:
    """(M, 9) suction features [xyz, rgb, normal] turned by `angle` about z, or (M, 6) gripper
    features [xyz, rgb] of gripper rotation `rotation`; `colours` (M, 3) in place of the
    scene's."""
    xyz, normals = scene.points_bin[sample], scene.normals_bin[sample]
    rgb = scene.colors[sample] if colours is None else colours
    if effector == "suction":
        R = rotation_z(angle)
        return point_features(xyz @ R.T, rgb, normals @ R.T, SUCTION_FEATURES)
    return rotated_features(xyz, rgb, normals, GRIPPER_FEATURES, rotation)


def training_batch(
    scenes: list[CachedScene], config: TrainConfig, rng: np.random.Generator
) -> tuple[torch.Tensor, torch.Tensor]:
    """A batch of fresh samples: (B, M, C) features and (B, M) output-channel labels, or
    (B, M, 16) for the multi-angle head. The multi-angle head sees the cloud turned to a random
    one of the 16 rotations with its labels shifted to match: exact, since the angles are
    22.5 degrees apart. Colour jitter draws from its own generator (seeded by the sample's
    seed), so the batch's clouds, angles and labels are those of an unjittered run."""
    xs, ys = [], []
    for _ in range(config.batch_size()):
        scene = scenes[int(rng.integers(len(scenes)))]
        seed = int(rng.integers(2**31))
        sample, _ = sample_indices(len(scene.points_bin), config.points, seed)
        colours = None
        if config.colour_augment == "jitter":
            colours = jitter_colours(scene.colors[sample], np.random.default_rng([seed, 1]))
        if config.effector == "suction":
            angle = float(rng.uniform(0, 2 * np.pi))
            x = features(scene, sample, "suction", None, angle, colours)
            y = scene.suction[sample]
        else:
            k = int(rng.integers(GRIPPER_ANGLES))
            x = features(scene, sample, "gripper", k, 0.0, colours)
            labels = gripper_training_labels(scene, config)
            if config.head == "multi-angle":
                shifted = (np.arange(GRIPPER_ANGLES) + k) % GRIPPER_ANGLES
                y = labels[shifted][:, sample].T
            else:
                y = labels[k, sample]
        xs.append(x)
        ys.append(to_model_classes(y))
    return torch.from_numpy(np.stack(xs)), torch.from_numpy(np.stack(ys))


def gripper_training_labels(scene: CachedScene, config: TrainConfig) -> np.ndarray:
    """(16, N) the gripper classes the run learns from (--gripper-labels)."""
    if config.gripper_labels == "dense":
        if scene.gripper_dense is None:
            raise ValueError(
                f"{scene.name}: no dense gripper labels (not a generated scene with truth.json); "
                "use --gripper-labels lines"
            )
        return scene.gripper_dense
    return scene.gripper


def class_weights(scenes: list[CachedScene], config: TrainConfig) -> torch.Tensor | None:
    """(3,) loss weights per output channel (--class-weights balanced: good and bad each
    weigh half of the training split's labelled points; neutral never counts), or None."""
    if config.class_weights == "none":
        return None
    counts = np.zeros(3)
    for scene in scenes:
        labels = (
            scene.suction
            if config.effector == "suction"
            else gripper_training_labels(scene, config)
        )
        counts += np.bincount(to_model_classes(labels).ravel(), minlength=3)
    labelled = counts[MODEL_GOOD] + counts[MODEL_BAD]
    if counts[MODEL_GOOD] == 0 or counts[MODEL_BAD] == 0:
        raise ValueError("class-weights: balanced needs good and bad points in the train split")
    weights = np.zeros(3)
    weights[[MODEL_GOOD, MODEL_BAD]] = labelled / (2 * counts[[MODEL_GOOD, MODEL_BAD]])
    return torch.tensor(weights, dtype=torch.float32)


PHASES = ("batch", "knn", "forward", "backward", "optimiser")
"""The parts of a training step, in order (benchmarks/train_speed.py times each)."""


def xyz_graph(xyz: torch.Tensor, count: int) -> torch.Tensor:
    """(B, N, count) indices of each point's `count` nearest points in xyz (B, N, 3), itself
    first, by a k-d tree: DeepGCN.graph's lists (which rank a full distance matrix, float32
    rounding included) at a fraction of its cost."""
    lists = [
        cKDTree(cloud).query(cloud, k=min(count, len(cloud)), workers=torch.get_num_threads())[1]
        for cloud in xyz.detach().numpy()
    ]
    return torch.from_numpy(np.stack(lists).astype(np.int64))


def train_step(
    model: DeepGCN,
    optimiser: torch.optim.Optimizer,
    loss_fn: torch.nn.Module,
    scenes: list[CachedScene],
    config: TrainConfig,
    rng: np.random.Generator,
    clock: Callable[[str], None] | None = None,
) -> tuple[float | None, int]:
    """One step on a fresh batch: its loss (None when no point of it is labelled) and its
    labelled points. `clock(phase)` is called as each of PHASES ends (the paper variant builds
    its graphs inside the forward pass, so its "knn" is only the fast variant's shared graph)."""
    tick = clock or (lambda _phase: None)
    x, y = training_batch(scenes, config, rng)
    tick("batch")
    graph = xyz_graph(x[..., :3], model.graph_size) if model.variant == "fast" else None
    tick("knn")
    labelled = int((y != MODEL_NEUTRAL).sum())
    logits = model(x, graph)
    loss = loss_fn(logits.reshape(-1, logits.shape[-1]), y.reshape(-1)) if labelled else None
    tick("forward")
    optimiser.zero_grad()
    if loss is not None:
        loss.backward()
    tick("backward")
    if loss is not None:
        optimiser.step()
    tick("optimiser")
    return (None if loss is None else loss.item()), labelled


def train(data: Path, out: Path, config: TrainConfig, workers: int = 1) -> dict:
    """Train (or resume) a run in `out` until --steps or --budget-minutes; returns the last
    logged figures. With --validate-every, the val split scores the network every so many
    steps and the best weights are kept as best.pt."""
    out.mkdir(parents=True, exist_ok=True)
    by_split = folders_by_split(data)
    if not by_split.get("train"):
        raise ValueError(f"{data}: no train scenes")
    if config.validate_every and not by_split.get("val"):
        raise ValueError(f"{data}: no val scenes to validate on (--validate-every)")
    pipeline = PipelineConfig(preprocess=config.preprocess)
    scenes = cached_scenes(by_split["train"], data / "cache", pipeline, workers, config.labels)
    val_scenes = (
        cached_scenes(by_split["val"], data / "cache", pipeline, workers, config.labels)
        if config.validate_every
        else []
    )
    if config.effector == "gripper":
        for scene in scenes:
            gripper_training_labels(scene, config)  # refuses before training, not at a step
        val_scenes = [  # scored on the labels it learns from: dense ones count 7-17x the events
            replace(scene, gripper=gripper_training_labels(scene, config)) for scene in val_scenes
        ]
    torch.manual_seed(config.seed)
    model = make_model(config)
    optimiser = torch.optim.Adam(model.parameters(), lr=config.lr, betas=(config.beta1, 0.999))
    schedule = make_schedule(optimiser, config)
    step, elapsed, validation_s, best = 0, 0.0, 0.0, None
    checkpoint = out / CHECKPOINT
    if checkpoint.exists():
        state = torch.load(checkpoint, weights_only=False)
        saved = TrainConfig.model_validate(state["config"]).model_dump()  # new fields: defaults
        if _identity(saved) != _identity(config.model_dump()):
            raise ValueError(f"{checkpoint} is a run with other settings; use another --out")
        model.load_state_dict(state["model"])
        optimiser.load_state_dict(state["optimiser"])
        schedule.load_state_dict(state["schedule"])
        torch.set_rng_state(state["torch_rng"])
        step, elapsed = state["step"], state["elapsed_s"]
        validation_s, best = state.get("validation_s", 0.0), state.get("best")
    (out / "config.json").write_text(config.model_dump_json(indent=2) + "\n")
    weights = class_weights(scenes, config)
    loss_fn = torch.nn.CrossEntropyLoss(weight=weights, ignore_index=MODEL_NEUTRAL)
    new_log = not (out / METRICS).exists()
    log = (out / METRICS).open("a", newline="")
    writer = csv.writer(log)
    if new_log:
        writer.writerow(["step", "loss", "lr", "labelled_points", "seconds"])
    budget_s = None if config.budget_minutes is None else 60 * config.budget_minutes
    progress = Progress(
        config.steps,
        f"{config.effector} steps",
        done=step,
        budget_s=budget_s,
        spent_s=elapsed + validation_s,
    )
    model.train()
    last, stopped = {}, "steps"
    while step < config.steps:
        if budget_s is not None and elapsed + validation_s >= budget_s:
            stopped = "budget"
            break
        start = time.perf_counter()
        rng = np.random.default_rng([config.seed, step])
        loss, labelled = train_step(model, optimiser, loss_fn, scenes, config, rng)
        schedule.step()
        step += 1
        elapsed += time.perf_counter() - start
        last = {
            "step": step,
            "loss": loss,
            "lr": schedule.get_last_lr()[0],
            "labelled_points": labelled,
            "seconds": round(elapsed, 2),
        }
        writer.writerow(last.values())
        progress.step()
        validate_now = config.validate_every and (
            step % config.validate_every == 0 or step == config.steps
        )
        if validate_now:
            start = time.perf_counter()
            top1 = validation_top1(model, config, val_scenes)
            validation_s += time.perf_counter() - start
            _log_validation(out, step, top1)
            if top1 is not None and (best is None or top1 >= best["top1"]):
                best = {"step": step, "top1": top1}
                _save(out / BEST, model, optimiser, schedule, step, elapsed, config)
        if validate_now or step % config.checkpoint_every == 0 or step == config.steps:
            log.flush()
            _save(checkpoint, model, optimiser, schedule, step, elapsed, config,
                  validation_s=validation_s, best=best)  # fmt: skip
    progress.close()
    log.close()
    if stopped == "budget" and last:
        _save(checkpoint, model, optimiser, schedule, step, elapsed, config,
              validation_s=validation_s, best=best)  # fmt: skip
    if last:
        last.update(
            stopped=stopped,
            class_weights=None if weights is None else [round(float(w), 4) for w in weights],
            validation_s=round(validation_s, 2),
            best=best,
            hardware=hardware(),
            code_version=code_version(),
        )
        (out / "summary.json").write_text(json.dumps(last, indent=2) + "\n")
    return json.loads((out / "summary.json").read_text())


def make_schedule(
    optimiser: torch.optim.Optimizer, config: TrainConfig
) -> torch.optim.lr_scheduler.LRScheduler:
    """The paper's step decay, or a linear warm-up and a cosine to 0 at config.steps."""
    if config.schedule == "step":
        return torch.optim.lr_scheduler.StepLR(optimiser, config.decay_steps(), config.decay)
    warmup, total = config.warmup_steps, config.steps

    def factor(step: int) -> float:
        if step < warmup:
            return (step + 1) / warmup
        done = min((step - warmup) / max(total - warmup, 1), 1.0)
        return 0.5 * (1 + math.cos(math.pi * done))

    return torch.optim.lr_scheduler.LambdaLR(optimiser, factor)


def validation_top1(model: DeepGCN, config: TrainConfig, scenes: list[CachedScene]) -> float | None:
    """Top-1 precision of the network on the validation scenes (one seeded sampling of each,
    the labels the run trains on: under whole-scene labels a floor pick is a miss); the
    model is back in training mode afterwards."""
    method = model_method(model, config)
    figures = evaluate(scenes, config.effector, method.scorer, runs=1, num_points=config.points)
    model.train()
    return figures["top1"]["mean"]


def _log_validation(out: Path, step: int, top1: float | None) -> None:
    path = out / VALIDATION
    new = not path.exists()
    with path.open("a", newline="") as f:
        writer = csv.writer(f)
        if new:
            writer.writerow(["step", "val_top1"])
        writer.writerow([step, "" if top1 is None else round(top1, 4)])


def hardware() -> str:
    """The machine training runs on, as a model card states it."""
    cpu = cpu_model()
    device = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no accelerator"
    return f"{cpu}, {torch.get_num_threads()} torch threads, {device}, torch {torch.__version__}"


def _save(path: Path, model, optimiser, schedule, step: int, elapsed: float, config, **extra):
    temp = path.with_suffix(".tmp")
    torch.save(
        {
            "model": model.state_dict(),
            "optimiser": optimiser.state_dict(),
            "schedule": schedule.state_dict(),
            "step": step,
            "elapsed_s": elapsed,
            "config": config.model_dump(),
            "torch_rng": torch.get_rng_state(),
            **extra,
        },
        temp,
    )
    temp.rename(path)


def _identity(config: dict) -> dict:
    """What makes a run the same run: everything but how long it goes and how often it saves
    or validates (a run may be continued for more steps, unless its cosine schedule ends at
    its --steps)."""
    free = {"checkpoint_every", "budget_minutes", "validate_every"}
    if config.get("schedule", "step") == "step":
        free.add("steps")
    return {k: v for k, v in config.items() if k not in free}


def load_model(run: Path) -> tuple[DeepGCN, TrainConfig]:
    """The trained network of a run folder, in eval mode: its best validated weights
    (best.pt) when it was validated, else its last; or of one weights file of a run
    (RUN/checkpoint.pt: the last step's, whether or not it was validated)."""
    best = run / BEST
    path = run if run.is_file() else best if best.exists() else run / CHECKPOINT
    state = torch.load(path, weights_only=False)
    config = TrainConfig.model_validate(state["config"])
    model = make_model(config)
    model.load_state_dict(state["model"])
    return model.eval(), config
