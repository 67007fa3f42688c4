"""Labelled scenes: a scene folder (format v1) plus `labels.json` naming the annotation files.

The same layout holds generated scenes and users' own annotated cells:

    scene.json, view.color.png, view.depth.png   the scene (service.core.scene)
    view.color_mask.png, config.json             suction: Pixel Annotation Tool id mask
    view.parts.png                               generated scenes: the part each pixel shows
    heightmap.png, heightmap.depth.png           the bin-frame heightmap the lines are drawn on
    gripper_via.json                             gripper: VGG Image Annotator lines
    labels.json                                  which files hold what, and the bin frame used

`graspd-data heightmap SCENE` makes the heightmap and a `labels.json` for a user's scene; the
user then annotates with the two tools and the scene trains as it is.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from PIL import Image
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from service.core.config import EndEffectorConfig, PreprocessConfig
from service.core.errors import describe_validation_error
from service.core.geometry import invert, is_rigid, transform_points
from service.core.scene import Scene, encode_depth_png, load_scene
from service.perception.heightmap import HeightmapGrid, fill_holes, heightmap
from service.perception.pipeline import PreprocessResult, fuse_views
from training.data.annotation_tools import (
    BAD,
    GOOD,
    AnnotationError,
    PixelLine,
    pat_mask_name,
    read_pat_mask,
    read_via_lines,
    via_export,
)
from training.data.dense_labels import dense_gripper_labels
from training.data.labels_3d import (
    GripperLine,
    gripper_point_labels,
    lines_from_pixels,
    lines_to_pixels,
    suction_point_labels,
    view_point_values,
)
from training.sim.truth import TRUTH_FILE, SceneTruth

LABELS_FILE = "labels.json"
PART_IMAGE = "view.parts.png"
LabelMode = Literal["scene", "paper"]
LABEL_MODES: dict[str, str] = {
    "scene": "whole-scene truth: the container, its floor and everything outside it are bad "
    "for both end effectors (where the scene has part images; otherwise as annotated)",
    "paper": "the paper's: only what the annotators marked on parts counts; the container, "
    "floor and background are neutral",
}
"""How points become classes; `scene` is the default, `paper` reproduces the paper's
benchmark."""
HEIGHTMAP_IMAGE = "heightmap.png"
HEIGHTMAP_DEPTH = "heightmap.depth.png"
VIA_FILE = "gripper_via.json"


class SuctionLabels(BaseModel):
    """Suction masks per view index, as Pixel Annotation Tool saved them."""

    model_config = ConfigDict(extra="forbid")

    tool: Literal["pixel-annotation-tool"] = "pixel-annotation-tool"
    masks: dict[int, str]
    config: str | None = "config.json"


class GripperLabels(BaseModel):
    """Gripper lines drawn in VGG Image Annotator on the heightmap image."""

    model_config = ConfigDict(extra="forbid")

    tool: Literal["via"] = "via"
    file: str = VIA_FILE
    image: str = HEIGHTMAP_IMAGE
    attribute: str = "grasp"
    resolution_m: float = Field(0.002, gt=0)
    bin_size_m: tuple[float, float, float]
    T_world_bin: list[list[float]]
    """The bin frame the heightmap was made in."""

    @field_validator("T_world_bin")
    @classmethod
    def _rigid(cls, value: list[list[float]]) -> list[list[float]]:
        if np.asarray(value).shape != (4, 4) or not is_rigid(np.asarray(value, dtype=float)):
            raise ValueError("expected a rigid 4x4 transform")
        return value

    @property
    def grid(self) -> HeightmapGrid:
        return HeightmapGrid(self.bin_size_m[0], self.bin_size_m[1], self.resolution_m)


class LabelsSpec(BaseModel):
    """The contents of labels.json."""

    model_config = ConfigDict(extra="forbid")

    format: Literal["labels/v1"] = "labels/v1"
    source: str = "user"
    suction: SuctionLabels | None = None
    gripper: GripperLabels | None = None
    end_effectors: EndEffectorConfig | None = None
    part_images: dict[int, str] | None = None
    """Per view, a 16-bit PNG of the part each pixel shows (part index + 1; 0: container,
    floor, ground or nothing): what a simulator knows and whole-scene labels use."""


@dataclass(frozen=True)
class LabelledScene:
    """A decoded scene with its annotations."""

    scene: Scene
    spec: LabelsSpec
    suction_masks: dict[int, np.ndarray]
    """View index -> (H, W) uint8 classes."""
    gripper_lines: list[GripperLine]
    """In the bin frame of spec.gripper.T_world_bin."""
    folder: Path
    part_images: dict[int, np.ndarray]
    """View index -> (H, W) int part index, -1 where no part is seen."""


@dataclass(frozen=True)
class PointLabels:
    """Per-point classes of a preprocessed labelled scene; None where it has no such
    annotation."""

    suction: np.ndarray | None
    """(N,) uint8."""
    gripper: np.ndarray | None
    """(16, N) uint8."""
    off_part: np.ndarray | None
    """(N,) bool: the point shows no part (container, floor, ground); None without part
    images."""
    gripper_dense: np.ndarray | None = None
    """(16, N) uint8: `gripper` with every point on top of a part judged at every angle
    (training.data.dense_labels); generated scenes under whole-scene labels only."""


def read_labels_spec(folder: str | Path) -> LabelsSpec:
    path = Path(folder) / LABELS_FILE
    try:
        return LabelsSpec.model_validate_json(path.read_text())
    except FileNotFoundError:
        raise AnnotationError(f"{path}: no such file (a labelled scene needs one)") from None
    except ValidationError as exc:
        raise AnnotationError(f"{path}: {describe_validation_error(exc)}") from None


def load_labelled_scene(folder: str | Path) -> LabelledScene:
    """Read a labelled scene; errors name the file and what is wrong."""
    folder = Path(folder)
    spec = read_labels_spec(folder)
    scene = load_scene(folder)
    for view in spec.suction.masks if spec.suction else ():
        if not 0 <= view < len(scene.views):
            raise AnnotationError(
                f"{folder / LABELS_FILE}: suction mask for view {view}, "
                f"but the scene has {len(scene.views)} views"
            )
    masks, drawn = _read_annotations(folder, spec)
    lines = lines_from_pixels(drawn, spec.gripper.grid) if spec.gripper else []
    parts = {
        view: read_part_image(folder / name) for view, name in (spec.part_images or {}).items()
    }
    return LabelledScene(scene, spec, masks, lines, folder, parts)


def annotated_good(folder: str | Path) -> dict[str, bool]:
    """Per end effector the scene is annotated for, whether some grasp of it is marked good: a
    suction pixel in any view's mask, a gripper line. Reads only labels.json and the label
    files, not the images."""
    folder = Path(folder)
    spec = read_labels_spec(folder)
    masks, drawn = _read_annotations(folder, spec)
    good = {}
    if spec.suction:
        good["suction"] = any(bool((mask == GOOD).any()) for mask in masks.values())
    if spec.gripper:
        good["gripper"] = any(line.label == GOOD for line in drawn)
    return good


def _read_annotations(
    folder: Path, spec: LabelsSpec
) -> tuple[dict[int, np.ndarray], list[PixelLine]]:
    """The suction masks by view ((H, W) uint8 classes) and the gripper lines as drawn on the
    heightmap image, as labels.json names them (empty where it names none)."""
    masks = {}
    if spec.suction:
        config = folder / spec.suction.config if spec.suction.config else None
        masks = {view: read_pat_mask(folder / n, config) for view, n in spec.suction.masks.items()}
    drawn: list[PixelLine] = []
    if spec.gripper:
        g = spec.gripper
        drawn = read_via_lines(folder / g.file, g.image, g.attribute)
    return masks, drawn


def point_labels(
    labelled: LabelledScene, result: PreprocessResult, mode: LabelMode = "scene"
) -> PointLabels:
    """Per-point classes of a preprocessed labelled scene (see `LABEL_MODES`). Points are taken
    from the pipeline's bin frame to the world and into the frame the annotation was made in;
    points no view with a part image sees count as parts (left as annotated)."""
    points_world = transform_points(result.T_world_bin, result.points_bin.astype(np.float64))
    suction = gripper = off_part = gripper_dense = None
    if labelled.suction_masks:
        suction = suction_point_labels(points_world, labelled.scene.views, labelled.suction_masks)
    if labelled.spec.gripper:
        T = np.asarray(labelled.spec.gripper.T_world_bin)
        gripper, _ = gripper_point_labels(
            transform_points(invert(T), points_world), labelled.gripper_lines
        )
    if labelled.part_images:
        part = view_point_values(
            points_world, labelled.scene.views, labelled.part_images, -2, np.int64, "part image"
        )
        off_part = part == -1
        if mode == "scene":
            if suction is not None:
                suction[off_part] = BAD
            if gripper is not None:
                gripper[:, off_part] = BAD
                gripper_dense = _dense(labelled, points_world, part >= 0, gripper)
    return PointLabels(suction, gripper, off_part, gripper_dense)


def _dense(
    labelled: LabelledScene, points_world: np.ndarray, on_part: np.ndarray, gripper: np.ndarray
) -> np.ndarray | None:
    """The scene's gripper labels with the truth's verdict at every point it judges; None for a
    scene without the simulator's truth (a user's)."""
    if not (labelled.folder / TRUTH_FILE).exists():
        return None
    end_effectors = labelled.spec.end_effectors or EndEffectorConfig()
    truth = SceneTruth.from_folder(labelled.folder)
    verdicts, judged = dense_gripper_labels(points_world, on_part, truth, end_effectors.gripper)
    dense = gripper.copy()
    dense[:, judged] = verdicts[:, judged]
    return dense


def write_part_image(path: Path, part_index: np.ndarray) -> None:
    """(H, W) int part index (-1: no part) as a 16-bit PNG of index + 1."""
    Image.fromarray((part_index + 1).astype(np.uint16)).save(path)


def read_part_image(path: Path) -> np.ndarray:
    """(H, W) int64 part index, -1 where no part is seen."""
    try:
        with Image.open(path) as image:
            return np.asarray(image).astype(np.int64) - 1
    except FileNotFoundError:
        raise AnnotationError(f"{path}: no such part image") from None
    except OSError as exc:
        raise AnnotationError(f"{path}: not a readable image ({exc})") from None


def write_heightmap_images(
    folder: Path, scene: Scene, T_world_bin: np.ndarray, grid: HeightmapGrid
) -> None:
    """The colour heightmap to annotate on, and its heights (16-bit PNG, 0.1 mm, 0 = none)."""
    cloud = fuse_views(scene.views, PreprocessConfig().max_range_m)
    points_bin = transform_points(invert(T_world_bin), cloud.points)
    height, color = fill_holes(*heightmap(points_bin, cloud.colors, grid))
    Image.fromarray((np.clip(color, 0, 1) * 255).astype(np.uint8)).save(folder / HEIGHTMAP_IMAGE)
    (folder / HEIGHTMAP_DEPTH).write_bytes(encode_depth_png(np.where(height > 0, height, 0.0)))


def write_labels(
    folder: Path,
    spec: LabelsSpec,
    gripper_lines: list[GripperLine] | None = None,
) -> None:
    """Write labels.json (and the VIA file of `gripper_lines` when given)."""
    if gripper_lines is not None and spec.gripper:
        g = spec.gripper
        drawn: list[PixelLine] = lines_to_pixels(gripper_lines, g.grid)
        size = (folder / g.image).stat().st_size
        export = via_export(drawn, g.image, size, g.attribute)
        (folder / g.file).write_text(json.dumps(export, indent=1) + "\n")
    (folder / LABELS_FILE).write_text(spec.model_dump_json(indent=2) + "\n")


def user_labels_spec(
    color_images: list[str],
    T_world_bin: np.ndarray,
    bin_size_m: tuple[float, float, float],
    resolution_m: float,
) -> LabelsSpec:
    """labels.json for a user's scene: the files the two tools will save to."""
    return LabelsSpec(
        source="user",
        suction=SuctionLabels(
            masks={i: pat_mask_name(name) for i, name in enumerate(color_images)}
        ),
        gripper=GripperLabels(
            bin_size_m=tuple(bin_size_m),
            T_world_bin=T_world_bin.tolist(),
            resolution_m=resolution_m,
        ),
    )
