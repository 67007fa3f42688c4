"""Training of the DeepGCN affordance networks as the paper (Sec. 3.3, Fig. 10): Adam, step
decay, a fresh random point sample every step, the neutral class at zero loss, a random
rotation about z for suction only (the rotation carries the gripper's angle). Checkpoints and
resume; metrics logged to CSV."""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path

import numpy as np
import torch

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
from training.gcn.deepgcn import DeepGCN, gripper_model, suction_model
from training.gcn.train_config import TrainConfig
from training.progress import Progress

CHECKPOINT = "checkpoint.pt"
METRICS = "metrics.csv"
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


def features(
    scene: CachedScene, sample: np.ndarray, effector: str, rotation: int | None, angle: float
) -> np.ndarray:
    """(M, 9) suction features [xyz, rgb, normal] turned by `angle` about z, or (M, 6) gripper
    features [xyz, rgb] of gripper rotation `rotation`."""
    xyz, rgb, normals = scene.points_bin[sample], scene.colors[sample], scene.normals_bin[sample]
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
    22.5 degrees apart."""
    xs, ys = [], []
    for _ in range(config.batch_size()):
        scene = scenes[int(rng.integers(len(scenes)))]
        sample, _ = sample_indices(len(scene.points_bin), config.points, int(rng.integers(2**31)))
        if config.effector == "suction":
            x = features(scene, sample, "suction", None, float(rng.uniform(0, 2 * np.pi)))
            y = scene.suction[sample]
        else:
            k = int(rng.integers(GRIPPER_ANGLES))
            x = features(scene, sample, "gripper", k, 0.0)
            if config.head == "multi-angle":
                shifted = (np.arange(GRIPPER_ANGLES) + k) % GRIPPER_ANGLES
                y = scene.gripper[shifted][:, sample].T
            else:
                y = scene.gripper[k, sample]
        xs.append(x)
        ys.append(to_model_classes(y))
    return torch.from_numpy(np.stack(xs)), torch.from_numpy(np.stack(ys))


def train(data: Path, out: Path, config: TrainConfig, workers: int = 1) -> dict:
    """Train (or resume) a run in `out`; returns the last logged figures."""
    out.mkdir(parents=True, exist_ok=True)
    folders = folders_by_split(data).get("train", [])
    if not folders:
        raise ValueError(f"{data}: no train scenes")
    pipeline = PipelineConfig(preprocess=config.preprocess)
    scenes = cached_scenes(folders, data / "cache", pipeline, workers, config.labels)
    torch.manual_seed(config.seed)
    model = make_model(config)
    optimiser = torch.optim.Adam(model.parameters(), lr=config.lr, betas=(config.beta1, 0.999))
    schedule = torch.optim.lr_scheduler.StepLR(optimiser, config.decay_steps(), config.decay)
    step, elapsed = 0, 0.0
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
    (out / "config.json").write_text(config.model_dump_json(indent=2) + "\n")
    loss_fn = torch.nn.CrossEntropyLoss(ignore_index=MODEL_NEUTRAL)
    new_log = not (out / METRICS).exists()
    log = (out / METRICS).open("a", newline="")
    writer = csv.writer(log)
    if new_log:
        writer.writerow(["step", "loss", "lr", "labelled_points", "seconds"])
    progress = Progress(config.steps, f"{config.effector} steps", done=step)
    model.train()
    last = {}
    while step < config.steps:
        start = time.perf_counter()
        rng = np.random.default_rng([config.seed, step])
        x, y = training_batch(scenes, config, rng)
        labelled = int((y != MODEL_NEUTRAL).sum())
        logits = model(x)
        loss = loss_fn(logits.reshape(-1, logits.shape[-1]), y.reshape(-1)) if labelled else None
        optimiser.zero_grad()
        if loss is not None:
            loss.backward()
            optimiser.step()
        schedule.step()
        step += 1
        elapsed += time.perf_counter() - start
        last = {
            "step": step,
            "loss": None if loss is None else loss.item(),
            "lr": schedule.get_last_lr()[0],
            "labelled_points": labelled,
            "seconds": round(elapsed, 2),
        }
        writer.writerow(last.values())
        progress.step()
        if step % config.checkpoint_every == 0 or step == config.steps:
            log.flush()
            _save(checkpoint, model, optimiser, schedule, step, elapsed, config)
    progress.close()
    log.close()
    if last:
        last.update(hardware=hardware(), code_version=code_version())
        (out / "summary.json").write_text(json.dumps(last, indent=2) + "\n")
    return json.loads((out / "summary.json").read_text())


def hardware() -> str:
    """The machine training runs on, as a model card states it."""
    cpu = cpu_model()
    device = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no accelerator"
    return f"{cpu}, {torch.get_num_threads()} torch threads, {device}, torch {torch.__version__}"


def _save(path: Path, model, optimiser, schedule, step: int, elapsed: float, config) -> None:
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
        },
        temp,
    )
    temp.rename(path)


def _identity(config: dict) -> dict:
    """What makes a run the same run: everything but how long it goes and how often it saves
    (a run may be continued for more steps)."""
    return {k: v for k, v in config.items() if k not in ("steps", "checkpoint_every")}


def load_model(run: Path) -> tuple[DeepGCN, TrainConfig]:
    """The trained network of a run folder, in eval mode."""
    state = torch.load(run / CHECKPOINT, weights_only=False)
    config = TrainConfig.model_validate(state["config"])
    model = make_model(config)
    model.load_state_dict(state["model"])
    return model.eval(), config
