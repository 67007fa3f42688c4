"""Training and scoring of the FCN baseline as the paper lists it (Sec. 4.3): SGD, constant
learning rate 0.001, momentum 0.99, batch 1 (suction) or 2 (gripper), neutral pixels at zero
loss. Scores are the softmax probability of "good" per pixel, evaluated by the metric code the
GCN uses (training.eval.precision.Precision) on pixels instead of points. A run checkpoints
as it goes and resumes where it stopped, its budget summed over the sittings, so that a budget
longer than one sitting can be spent in several."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field
from torch.nn import functional as F

from service.core.version import cpu_model
from service.grasping.gripper_angles import GRIPPER_ANGLES
from training.data.annotation_tools import BAD, GOOD
from training.data.labelled_scene import LabelMode, read_labels_spec
from training.eval.precision import Precision, mean_std
from training.fcn.fcn_inputs import (
    GripperHeightmap,
    gripper_heightmap,
    gripper_rotation,
    suction_image,
    turn,
)
from training.fcn.two_stream_fcn import TwoStreamFCN, parameters
from training.progress import Progress

IGNORE = -100


class FcnRefusedError(ValueError):
    """train_fcn will not train: its folder holds a run of other settings, or scenes lack the
    end effector's annotations. The message names the folder."""


CHECKPOINT = "checkpoint.pt"
"""A run's last saved state (network, optimizer, random states, steps, time spent)."""


class FcnConfig(BaseModel):
    """One FCN training run."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    effector: Literal["suction", "gripper"]
    depth: Literal[18, 50, 101] = Field(18, description="ResNet trunk depth (paper: 101)")
    steps: int = Field(5000, ge=1, description="paper: 5000 suction, 20000 gripper")
    budget_minutes: float | None = Field(
        None,
        gt=0,
        description="stop once training has run this long, summed over resumes, before "
        "--steps (after one step at least)",
    )
    checkpoint_every: int = Field(
        100, ge=1, description="steps between checkpoints (a stopped run resumes from the last)"
    )
    lr: float = Field(0.001, gt=0)
    momentum: float = Field(0.99, ge=0, lt=1)
    batch: int | None = Field(None, ge=1, description="paper: 1 suction, 2 gripper")
    scale: float = Field(0.5, gt=0, le=1, description="suction input scale (paper: 1)")
    labels: LabelMode = Field(
        "scene",
        description="pixel labels: scene (whole-scene truth: pixels showing no part are bad, "
        "as the GCN's points) or paper (only the annotations count)",
    )
    seed: int = 0
    threads: int = Field(0, ge=0)

    @property
    def batch_size(self) -> int:
        return self.batch or (1 if self.effector == "suction" else 2)


def _targets(labels: torch.Tensor) -> torch.Tensor:
    """Class indices with neutral ignored."""
    return torch.where((labels == GOOD) | (labels == BAD), labels, torch.full_like(labels, IGNORE))


def _batch(config: FcnConfig, folders: list[Path], rng: np.random.Generator):
    picks = rng.integers(len(folders), size=config.batch_size)
    if config.effector == "suction":
        images = [suction_image(folders[i], config.scale, config.labels) for i in picks]
        color = torch.from_numpy(np.stack([s.color for s in images]))
        depth = torch.from_numpy(np.stack([s.depth for s in images]))
        labels = torch.stack(
            [
                F.interpolate(
                    torch.from_numpy(s.labels)[None, None].float(),
                    size=color.shape[-2:],
                    mode="nearest",
                )[0, 0].long()
                for s in images
            ]
        )
        return color, depth, _targets(labels)
    parts = [
        gripper_rotation(
            gripper_heightmap(folders[i], labels_mode=config.labels),
            int(rng.integers(GRIPPER_ANGLES)),
        )
        for i in picks
    ]
    color, height, labels, inside = (torch.stack(x) for x in zip(*parts, strict=True))
    return color, height, _targets(torch.where(inside, labels, torch.zeros_like(labels)))


def train_fcn(config: FcnConfig, folders: list[Path], out: Path) -> dict:
    """Train on the labelled scene folders, or resume the run OUT/checkpoint.pt holds, until
    --steps or the budget; writes fcn.pt and summary.json to `out`. Refuses, before it
    starts, scenes that lack the end effector's annotations."""
    unlabelled = [f for f in folders if getattr(read_labels_spec(f), config.effector) is None]
    if unlabelled:
        raise FcnRefusedError(
            f"{unlabelled[0]}: no {config.effector} annotations in its labels.json "
            f"({len(unlabelled)} of the {len(folders)} scenes lack them)"
        )
    if config.threads:
        torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    model = TwoStreamFCN(config.depth)
    optimizer = torch.optim.SGD(model.parameters(), lr=config.lr, momentum=config.momentum)
    steps, elapsed, losses, sittings = 0, 0.0, [], []
    checkpoint = out / CHECKPOINT
    if checkpoint.exists():
        state = torch.load(checkpoint, weights_only=False)
        if _identity(state["config"]) != _identity(config.model_dump()):
            raise FcnRefusedError(f"{checkpoint} is a run with other settings; use another folder")
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        rng.bit_generator.state = state["numpy_rng"]
        torch.set_rng_state(state["torch_rng"])
        steps, elapsed, losses, sittings = (
            state[k] for k in ("steps", "elapsed_s", "losses", "sittings")
        )
    out.mkdir(parents=True, exist_ok=True)
    sitting = {"hardware": hardware(), "from_step": steps}

    def all_sittings() -> list[dict]:
        """The earlier sittings and this one, if it has trained."""
        sitting["to_step"] = steps
        return [*sittings, sitting] if steps > sitting["from_step"] else sittings

    def save() -> None:
        _save(checkpoint, {
            "model": model.state_dict(), "optimizer": optimizer.state_dict(),
            "numpy_rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state(),
            "steps": steps, "elapsed_s": elapsed, "losses": losses,
            "sittings": all_sittings(), "config": config.model_dump(),
        })  # fmt: skip

    model.train()
    budget_s = None if config.budget_minutes is None else 60 * config.budget_minutes
    progress = Progress(
        config.steps, f"FCN {config.effector} steps", done=steps, budget_s=budget_s, spent_s=elapsed
    )
    while steps < config.steps and (steps == 0 or budget_s is None or elapsed < budget_s):
        start = time.perf_counter()
        color, depth, target = _batch(config, folders, rng)
        logits = model(color, depth)
        if (target != IGNORE).any():
            loss = F.cross_entropy(logits, target, ignore_index=IGNORE)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            losses.append(float(loss.detach()))
        steps += 1
        elapsed += time.perf_counter() - start
        progress.step()
        if steps % config.checkpoint_every == 0:
            save()
    progress.close()
    save()
    torch.save(model.state_dict(), out / "fcn.pt")
    sittings = all_sittings()
    summary = {
        "config": config.model_dump(),
        "parameters": parameters(model),
        "steps": steps,
        "stopped": "steps" if steps >= config.steps else "budget",
        "losses": losses,
        "wall_time_s": elapsed,
        "hardware": "; ".join(dict.fromkeys(s["hardware"] for s in sittings)),
        "sittings": sittings,
    }
    (out / "summary.json").write_text(json.dumps(summary))
    return summary


def hardware() -> str:
    """The machine a sitting of training ran on."""
    return f"{cpu_model()}, {torch.get_num_threads()} torch threads"


def _identity(config: dict) -> dict:
    """What makes a run the same run: everything but how long it goes, how often it saves
    and how many threads it has."""
    free = {"steps", "budget_minutes", "checkpoint_every", "threads"}
    return {k: v for k, v in FcnConfig.model_validate(config).model_dump().items() if k not in free}


def _save(path: Path, state: dict) -> None:
    """torch.save to a temporary file and then its name, so a killed run leaves the last
    whole checkpoint."""
    temp = path.with_suffix(".tmp")
    torch.save(state, temp)
    temp.rename(path)


def load_fcn(out: Path) -> tuple[FcnConfig, TwoStreamFCN]:
    """A trained FCN run's settings and network, in eval mode. A run from before the labels
    were a setting learned from the paper's."""
    summary = json.loads((out / "summary.json").read_text())
    config = FcnConfig.model_validate({"labels": "paper", **summary["config"]})
    model = TwoStreamFCN(config.depth)
    model.load_state_dict(torch.load(out / "fcn.pt", weights_only=True))
    return config, model.eval()


@torch.no_grad()
def suction_scores(
    model: TwoStreamFCN, folder: Path, scale: float, labels_mode: LabelMode = "scene"
) -> tuple[np.ndarray, np.ndarray]:
    """(H, W) probability of good at full resolution, and the (H, W) labels."""
    image = suction_image(folder, scale, labels_mode)
    logits = model(torch.from_numpy(image.color)[None], torch.from_numpy(image.depth)[None])
    probs = F.softmax(logits, dim=1)[:, GOOD : GOOD + 1]
    full = F.interpolate(probs, size=image.labels.shape, mode="bilinear", align_corners=False)
    return full[0, 0].numpy(), image.labels


def _all_rotations(heightmap) -> tuple[torch.Tensor, torch.Tensor]:
    """The 16 turned colour and (replicated) height images of a heightmap, as a batch."""
    ks = torch.arange(GRIPPER_ANGLES)
    color = turn(torch.from_numpy(heightmap.color)[None].expand(GRIPPER_ANGLES, -1, -1, -1), ks)
    height = turn(
        torch.from_numpy(heightmap.height)[None, None].expand(GRIPPER_ANGLES, -1, -1, -1), ks
    ).expand(-1, 3, -1, -1)
    return color, height


@torch.no_grad()
def gripper_scores(
    model: TwoStreamFCN, folder: Path, labels_mode: LabelMode = "scene"
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per rotation: (M,) probabilities of good and (M,) labels of the heightmap's pixels."""
    heightmap = gripper_heightmap(folder, labels_mode=labels_mode)
    probs = F.softmax(model(*_all_rotations(heightmap)), dim=1)[:, GOOD]
    out = []
    for k in range(GRIPPER_ANGLES):
        _, _, labels, inside = gripper_rotation(heightmap, k)
        out.append((probs[k][inside].numpy(), labels[inside].numpy().astype(np.uint8)))
    return out


@torch.no_grad()
def gripper_angle_maps(model: TwoStreamFCN, heightmap: GripperHeightmap) -> np.ndarray:
    """(16, S, S) probability of good per closing angle on the padded heightmap itself (each
    rotation's output turned back)."""
    probs = F.softmax(model(*_all_rotations(heightmap)), dim=1)[:, GOOD : GOOD + 1]
    return turn(probs, torch.arange(GRIPPER_ANGLES), back=True)[:, 0].numpy()


def gripper_score_map(model: TwoStreamFCN, folder: Path) -> np.ndarray:
    """(rows, cols) best probability of good over the 16 angles on the heightmap itself."""
    heightmap = gripper_heightmap(folder)
    best = gripper_angle_maps(model, heightmap).max(axis=0)
    ys, xs = np.nonzero(heightmap.inside)
    return best[ys.min() : ys.max() + 1, xs.min() : xs.max() + 1]


def evaluate_fcn(out: Path, folders: list[Path], labels_mode: LabelMode | None = None) -> dict:
    """The paper's figures of a trained FCN on a test split, on its pixels against
    `labels_mode` (default: the labels it was trained on); deterministic: one run."""
    config, model = load_fcn(out)
    labels_mode = labels_mode or config.labels
    precision = Precision()
    start = time.perf_counter()
    progress = Progress(len(folders), f"FCN {config.effector} scenes scored")
    for folder in folders:
        if config.effector == "suction":
            scores, labels = suction_scores(model, folder, config.scale, labels_mode)
            precision.add(scores.ravel(), labels.ravel())
        else:
            for scores, labels in gripper_scores(model, folder, labels_mode):
                precision.add(scores, labels)
        progress.step()
    progress.close()
    figures = mean_std([precision.summary()])
    figures["seconds"] = time.perf_counter() - start
    return figures


def step_seconds(config: FcnConfig, folders: list[Path], steps: int = 3) -> float:
    """Median wall time of one training step (batch loading included) of a fresh network."""
    rng = np.random.default_rng(config.seed)
    model = TwoStreamFCN(config.depth).train()
    optimizer = torch.optim.SGD(model.parameters(), lr=config.lr, momentum=config.momentum)
    times = []
    for _ in range(steps):
        start = time.perf_counter()
        color, depth, target = _batch(config, folders, rng)
        loss = F.cross_entropy(model(color, depth), target, ignore_index=IGNORE)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        times.append(time.perf_counter() - start)
    return float(np.median(times))
