"""Model cards: what a shipped ONNX affordance network is, how it was trained and how well it
scored. The service finds and loads networks only through their cards (`<name>.json` beside
`<name>.onnx`), which pin the file by sha256."""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from service.core.errors import GraspdError, describe_validation_error

CARD_FORMAT = "graspd.model-card/v1"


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
    """A precision over sampling runs; None where no run chose a labelled point."""

    mean: float | None
    std: float | None
    runs: list[float | None] = Field(description="the figure of each sampling run")


class SplitMetrics(_Strict):
    """The paper's precision figures on one test set (Sec. 3.4), over several samplings."""

    scenes: int = Field(ge=0)
    top1: Metric
    top1_percent: Metric = Field(description="the points in the 99th percentile")
    curve: dict[str, Metric] = Field(description="precision of the best p % of points, by p")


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

    format: Literal["graspd.model-card/v1"] = CARD_FORMAT
    name: str
    effector: Literal["suction", "gripper"]
    variant: Literal["paper", "fast"]
    head: Literal["per-rotation", "multi-angle"]
    points: int = Field(ge=1, description="points per cloud the network was trained and scored on")
    architecture: Architecture
    input: TensorSpec
    output: TensorSpec
    features: list[str] = Field(description="input channels, in order")
    normalization: str
    onnx: OnnxFile
    training: Training
    evaluation: Evaluation


class ModelCardError(GraspdError):
    """A card that does not parse, or an ONNX file that is missing or not the one it names."""

    kind = "model_card"


def sha256_of(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def load_card(path: Path) -> ModelCard:
    """The card at `path`, after checking that its ONNX file is there and has its sha256."""
    try:
        card = ModelCard.model_validate_json(path.read_text())
    except OSError as exc:
        raise ModelCardError(f"{path}: cannot read ({exc.strerror})") from exc
    except ValidationError as exc:
        raise ModelCardError(f"{path}: {describe_validation_error(exc)}") from exc
    onnx_path = path.parent / card.onnx.file
    if not onnx_path.exists():
        raise ModelCardError(f"{path}: names {card.onnx.file}, which is not beside it")
    if sha256_of(onnx_path) != card.onnx.sha256:
        raise ModelCardError(
            f"{path}: {card.onnx.file} is not the file the card describes (sha256)"
        )
    return card


def find_cards(folder: Path) -> dict[str, ModelCard]:
    """The valid cards in `folder`, by end effector (one each; a second raises)."""
    cards: dict[str, ModelCard] = {}
    for path in sorted(folder.glob("*.json")):
        card = load_card(path)
        if card.effector in cards:
            raise ModelCardError(f"{folder}: more than one {card.effector} model card")
        cards[card.effector] = card
    return cards
