"""Model cards: what a shipped ONNX affordance network is, what it is fed, how it was trained and
how well it scored. The service finds and loads networks only through their cards
(`<name>.json` beside `<name>.onnx`), which pin the file by sha256 and the preprocessing it was
trained on, so the service builds its pipeline from the cards, not from its own defaults."""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from service.core.config import DEFAULT_NUM_POINTS, PipelineConfig, PreprocessConfig
from service.core.errors import GraspdError, describe_validation_error
from service.grasping.pick_calibration import CalibratedScorer, PickCalibration

CARD_FORMAT = "graspd.model-card/v2"
"""v2 added `preprocessing`; a v1 card is refused (it cannot say what its network was fed)."""
Feature = Literal["x", "y", "z", "r", "g", "b", "nx", "ny", "nz"]
"""A point feature a network reads: bin-frame position (m), colour (0-1), unit normal."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Architecture(_Strict):
    """The DeepGCN's shape (paper Sec. 3.3, Fig. 9)."""

    family: Literal["DeepGCN"] = "DeepGCN"
    layers: int = Field(ge=1, description="EdgeConv layers: the head and L - 1 residual blocks")
    k: int = Field(ge=1, description="neighbours per point")
    channels: int = Field(ge=1, description="filters per EdgeConv layer")
    graph: str = Field(description="how the neighbour graph is built")
    dilation: str
    fusion_channels: int
    prediction_channels: list[int]
    dropout: float
    parameters: int = Field(ge=1)


class TensorSpec(_Strict):
    """One ONNX input or output: name, shape (symbolic names for dynamic axes), meaning."""

    name: str
    shape: list[int | str]
    description: str


class Metric(_Strict):
    """A figure over sampling runs; None where no run chose a labelled point."""

    mean: float | None
    std: float | None
    runs: list[float | None] = Field(description="the figure of each sampling run")
    empty_runs: int = Field(0, ge=0, description="runs in which nothing was counted")
    counted: float | None = Field(
        None, description="events (or points) counted per run: the precision's denominator"
    )
    interval95: tuple[float, float] | None = Field(
        None, description="95 % Wilson interval of the mean, one run's count as sample size"
    )


class SplitMetrics(_Strict):
    """The paper's precision figures on one test set (Sec. 3.4), over several samplings."""

    scenes: int = Field(ge=0)
    top1: Metric
    top1_percent: Metric = Field(description="the points in the 99th percentile")
    curve: dict[str, Metric] = Field(description="precision of the best p % of points, by p")
    top1_of_all: Metric | None = Field(
        None, description="good best points over all events: neutral ones count as misses"
    )
    top1_neutral_share: Metric | None = Field(None, description="events whose best is neutral")
    top1_off_part_share: Metric | None = Field(
        None, description="events whose best point shows no part (container, floor, ground)"
    )
    labels: str | None = Field(None, description="the label mode scored against: scene, paper")


class Evaluation(_Strict):
    """How the ONNX file itself (through onnxruntime) scored on the dataset's test sets."""

    runs: int = Field(ge=1, description="samplings per scene; figures are mean +- std")
    points: int = Field(ge=1)
    test1: SplitMetrics = Field(description="known parts, held-out scenes")
    test2: SplitMetrics = Field(description="novel parts")
    wall_time_s: float


class TrainingData(_Strict):
    """The generated dataset the network was trained on."""

    format: str
    generator_seeds: dict[str, int] = Field(description="base seed per part set")
    scenes: dict[str, int] = Field(description="scenes per split")
    parts: dict[str, list[str]] = Field(description="part names per part set")
    code_version: str
    labels: str | None = Field(
        None, description="how points became classes: scene (whole-scene truth) or paper"
    )


class Training(_Strict):
    """The training run: its settings, length, time and machine; reductions from the paper."""

    steps: int
    batch: int
    points: int
    lr: float
    decay_every: int
    seed: int
    wall_time_s: float
    hardware: str
    data: TrainingData
    deviations_from_paper: list[str]


class OnnxFile(_Strict):
    file: str = Field(description="file name, beside the card")
    sha256: str = Field(pattern="^[0-9a-f]{64}$")
    bytes: int = Field(ge=1)
    opset: int = Field(ge=17)


class ModelCard(_Strict):
    """Everything the service and a reader need to know about one shipped network."""

    format: Literal["graspd.model-card/v2"] = CARD_FORMAT
    name: str
    effector: Literal["suction", "gripper"]
    variant: Literal["paper", "fast"]
    head: Literal["per-rotation", "multi-angle"]
    points: int = Field(ge=1, description="points per cloud the network was trained and scored on")
    preprocessing: PreprocessConfig = Field(
        description="the preprocessing of the clouds it was trained on; the service feeds it the "
        "same (service.perception.pipeline)"
    )
    architecture: Architecture
    input: TensorSpec
    output: TensorSpec
    features: list[Feature] = Field(description="input channels, in order")
    normalization: str
    onnx: OnnxFile
    graph: OnnxFile | None = Field(
        None,
        description="the file that ranks the fast variant's `neighbours` input from xyz "
        "(service.grasping.neighbour_graph), beside the card; none: the network ranks its "
        "neighbours itself",
    )
    training: Training
    evaluation: Evaluation
    pick_calibration: dict[CalibratedScorer, PickCalibration] = Field(
        default_factory=dict,
        description="per scorer, its raw score as a measured pick rate (graspd-eval calibrate); "
        "absent: the network's scores are not comparable with another end effector's",
    )

    @model_validator(mode="after")
    def _features_fill_the_input(self) -> ModelCard:
        if self.input.shape[-1] != len(self.features):
            raise ValueError(
                f"features: {len(self.features)} named, but the input has "
                f"{self.input.shape[-1]} channels"
            )
        return self


class ModelCardError(GraspdError):
    """A card that does not parse, or an ONNX file that is missing or not the one it names."""


def sha256_of(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def load_card(path: Path, graph_pinned: bool = True) -> ModelCard:
    """The card at `path`, after checking that its ONNX files are there and have their sha256
    (the ranking graph's only with `graph_pinned`: a regraph writes that file anew, and the
    cards beside it share it)."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise ModelCardError(f"{path}: cannot read ({exc.strerror})") from exc
    if '"graspd.model-card/v1"' in text:
        raise ModelCardError(
            f"{path}: a graspd.model-card/v1 card, which does not record the preprocessing its "
            "network was trained on, so the service cannot feed it the same; export the run "
            "again with graspd-export (the cards in models/ are v2)"
        )
    try:
        card = ModelCard.model_validate_json(text)
    except ValidationError as exc:
        raise ModelCardError(f"{path}: {describe_validation_error(exc)}") from exc
    for pinned in (card.onnx, card.graph if graph_pinned else None):
        if pinned is None:
            continue
        onnx_path = path.parent / pinned.file
        if not onnx_path.exists():
            raise ModelCardError(f"{path}: names {pinned.file}, which is not beside it")
        if sha256_of(onnx_path) != pinned.sha256:
            raise ModelCardError(
                f"{path}: {pinned.file} is not the file the card describes (sha256)"
            )
    return card


def onnx_file(path: Path, opset: int) -> OnnxFile:
    """The card's pin of the ONNX file at `path`."""
    return OnnxFile(file=path.name, sha256=sha256_of(path), bytes=path.stat().st_size, opset=opset)


def find_cards(folder: Path) -> dict[str, ModelCard]:
    """The valid cards in `folder`, by end effector (one each; a second raises)."""
    cards: dict[str, ModelCard] = {}
    for path in sorted(folder.glob("*.json")):
        card = load_card(path)
        if card.effector in cards:
            raise ModelCardError(f"{folder}: more than one {card.effector} model card")
        cards[card.effector] = card
    return cards


def pipeline_for(cards: dict[str, ModelCard], num_points: int | None = None) -> PipelineConfig:
    """The one pipeline that feeds every network of `cards` what it was trained on: their
    preprocessing and point count (`num_points`, or DEFAULT_NUM_POINTS, when no card says).
    Refuses cards that disagree, and a `num_points` a card contradicts."""
    if not cards:
        return PipelineConfig(num_points=num_points or DEFAULT_NUM_POINTS)
    (first, card), *others = sorted(cards.items())
    for name, other in others:
        if (other.preprocessing, other.points) != (card.preprocessing, card.points):
            raise ModelCardError(
                f"the {first} and {name} networks were trained on different preprocessing "
                f"({card.points} vs {other.points} points; {card.preprocessing} vs "
                f"{other.preprocessing}), but one scene is preprocessed once for both: serve "
                "networks trained alike, or one of them with the baseline"
            )
    if num_points is not None and num_points != card.points:
        raise ModelCardError(
            f"--num-points {num_points}, but the {first} network was trained on {card.points} "
            "points and is fed what it was trained on: leave --num-points unset"
        )
    return PipelineConfig(preprocess=card.preprocessing, num_points=card.points)
