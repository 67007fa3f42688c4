"""The settings of one training run (what graspd-train takes as flags), without torch: recorded
in the run's checkpoint and config.json, and in the model card it is exported with."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from service.core.config import DEFAULT_NUM_POINTS, PreprocessConfig
from training.data.labelled_scene import LabelMode

Variant = Literal["paper", "fast"]
"""DeepGCN graphs: the paper's dynamic feature-space k-NN, or one xyz graph (training.gcn)."""
GripperHead = Literal["per-rotation", "multi-angle"]
"""Gripper outputs: one pass per rotated cloud (the paper), or all 16 angles in one pass."""
Schedule = Literal["step", "cosine"]
"""Learning-rate schedules: the paper's step decay, or warm-up and cosine over --steps."""
GripperLabels = Literal["lines", "dense"]
"""What the gripper learns from: the annotated lines, or every point on top of a part judged
(training.data.dense_labels; generated scenes only)."""
ClassWeights = Literal["none", "balanced"]
"""The loss's class weights: equal, or good and bad points weighing the same in total."""
ColourAugment = Literal["none", "jitter"]
"""Each training sample's colours as they are, or altered at random (training.gcn.train_gcn:
jitter_colours), so that a part's colour cannot stand for the part."""


class TrainConfig(BaseModel):
    """One training run; defaults are the paper's (its Fig. 10) unless the CPU forces less."""

    model_config = ConfigDict(extra="forbid")

    effector: Literal["suction", "gripper"] = Field(description="the network to train")
    variant: Variant = Field(
        "fast", description="graph: paper = dynamic feature-space k-NN, fast = one xyz graph"
    )
    head: GripperHead = Field(
        "per-rotation",
        description="gripper: per-rotation = the paper's pass per rotated cloud; multi-angle = "
        "one pass predicting all 16 angles",
    )
    steps: int = Field(1000, ge=1, description="total steps (a run may be continued for more)")
    batch: int | None = Field(
        None, ge=1, description="clouds per step (none: 2 suction, 6 gripper)"
    )
    points: int = Field(DEFAULT_NUM_POINTS, ge=16, description="points per cloud")
    lr: float = Field(1e-3, gt=0, description="Adam's learning rate (the paper's)")
    beta1: float = Field(0.9, gt=0, lt=1, description="Adam's beta1 (the paper's)")
    decay_every: int | None = Field(
        None,
        ge=1,
        description="multiply the learning rate by --decay every N steps (none: 20000 suction, "
        "50000 gripper, the paper's)",
    )
    decay: float = Field(0.5, gt=0, le=1, description="the learning rate's step decay factor")
    schedule: Schedule = Field(
        "step",
        description="learning rate: step = the paper's (times --decay every --decay-every "
        "steps); cosine = a linear warm-up over --warmup-steps, then a cosine to 0 at --steps "
        "(for a budget of a few thousand steps, where the paper's decay never comes)",
    )
    warmup_steps: int = Field(50, ge=0, description="cosine schedule: steps of linear warm-up")
    budget_minutes: float | None = Field(
        None,
        gt=0,
        description="stop, with a checkpoint, once the run has spent this long (training and "
        "validation, summed over resumes); --steps still sets the schedule",
    )
    validate_every: int | None = Field(
        None,
        ge=1,
        description="steps between validations on the val split (top-1 precision, one "
        "sampling of every scene); the best is kept as best.pt, which graspd-export ships. "
        "None: no validation, the last step is shipped",
    )
    seed: int = Field(0, description="seed of the weights and of every step's sample")
    checkpoint_every: int = Field(100, ge=1, description="steps between checkpoints")
    labels: LabelMode = Field(
        "scene",
        description="scene: the container, floor and background are bad for both end "
        "effectors; paper: they are neutral (the paper's labels)",
    )
    gripper_labels: GripperLabels = Field(
        "lines",
        description="gripper: lines = the annotated lines (and whole-scene labels); dense = "
        "every point on top of a part with the annotator's verdict at every angle, judged on "
        "the generated scene's truth (and validated on them)",
    )
    class_weights: ClassWeights = Field(
        "none",
        description="loss: none = every labelled point the same; balanced = each class "
        "weighted by the inverse of its share of the training split's labelled points (good "
        "points are ~3 % of suction and <1 % of gripper labels)",
    )
    colour_augment: ColourAugment = Field(
        "none",
        description="none = colours as rendered; jitter = each sample's colour channels "
        "reordered, scaled and now and then greyed at random (parts of colours the training "
        "split lacks)",
    )
    preprocess: PreprocessConfig = Field(
        default_factory=PreprocessConfig,
        description="the preprocessing of the training clouds; recorded in the model card",
    )

    @model_validator(mode="after")
    def _gripper_options_are_for_the_gripper(self) -> TrainConfig:
        if self.effector == "suction" and self.head != "per-rotation":
            raise ValueError("head: multi-angle is a gripper head; suction has one output")
        if self.effector == "suction" and self.gripper_labels != "lines":
            raise ValueError("gripper-labels: dense is for the gripper; suction labels are dense")
        if self.gripper_labels == "dense" and self.labels != "scene":
            raise ValueError("gripper-labels: dense needs --labels scene (the whole-scene truth)")
        return self

    def batch_size(self) -> int:
        return self.batch or (2 if self.effector == "suction" else 6)

    def decay_steps(self) -> int:
        return self.decay_every or (20000 if self.effector == "suction" else 50000)
