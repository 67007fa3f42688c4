"""Cell profile format v1: what a commissioned robot cell knows, one JSON file per cell
(`cells/NAME.json`; the cell's name is the file's). A request that names its cell may send only
its images: the profile gives the cameras, the container, where the bin should be and the end
effectors' geometry. Written by `graspd cell init`, read by `graspd serve --cells`."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from service.core.bin_mesh import BinMesh
from service.core.config import EndEffectorConfig
from service.core.errors import CellProfileError, describe_validation_error, parse_json_model
from service.core.scene import (
    FORMAT,
    BinSpec,
    PosePrior,
    SceneSpec,
    ViewSpec,
    check_rigid,
)

CELL_FORMAT = "cell/v1"
MESH_SUFFIXES = (".stl", ".obj", ".ply")
CELL_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
"""A cell's name (its profile's file name without .json): letters, digits, `_ . -`, at most
64, so it is safe in a URL, a log line and a file name."""


class PosePriorSpec(BaseModel):
    """Where the bin was commissioned, and how far it may since have moved."""

    model_config = ConfigDict(extra="forbid")

    T_world_bin: list[list[float]] = Field(description="4x4 bin -> world as commissioned")
    fixed: bool = Field(
        False,
        description="use the pose as it is, without localization (a bin in a fixture that "
        "cannot move)",
    )
    window_m: float = Field(
        0.05,
        gt=0,
        le=1,
        allow_inf_nan=False,
        description="a bin found farther than this from the commissioned pose is refused (a "
        "tote swapped or nudged between refills moves a few cm)",
    )
    window_rad: float = Field(
        math.radians(5),
        gt=0,
        le=math.pi,
        allow_inf_nan=False,
        description="... or turned more than this about its vertical",
    )

    _rigid = field_validator("T_world_bin", mode="after")(check_rigid)

    def prior(self) -> PosePrior:
        return PosePrior(np.asarray(self.T_world_bin, float), self.window_m, self.window_rad)


class Workspace(BaseModel):
    """A box in the bin frame (metres) outside which no grasp is returned: the part of the
    container the robot may reach."""

    model_config = ConfigDict(extra="forbid")

    min_m: tuple[float, float, float] = Field(description="lowest x, y, z corner, bin frame")
    max_m: tuple[float, float, float] = Field(description="highest x, y, z corner, bin frame")

    @model_validator(mode="after")
    def _ordered(self) -> Workspace:
        if not all(math.isfinite(v) for v in (*self.min_m, *self.max_m)):
            raise ValueError("workspace corners must be finite")
        if not all(lo < hi for lo, hi in zip(self.min_m, self.max_m, strict=True)):
            raise ValueError(f"workspace min_m {self.min_m} must lie below max_m {self.max_m}")
        return self

    def contains(self, points_bin: np.ndarray) -> np.ndarray:
        """(N,) bool: which of (N, 3) bin-frame points lie inside."""
        return np.all((points_bin >= self.min_m) & (points_bin <= self.max_m), axis=1)


class Commissioning(BaseModel):
    """How the profile was made (by `graspd cell init`), for the engineer who reads it later."""

    model_config = ConfigDict(extra="forbid")

    scene: str = Field(description="the scene folder it was commissioned from")
    date: str = Field(description="ISO 8601 time of commissioning")
    confidence: float = Field(ge=0, le=1, description="the localization's confidence then")


class Recording(BaseModel):
    """What the server keeps of a request besides its summary (service.records): its scored
    points always, its uploaded image files if asked (within a size cap), for a while: what
    the console shows of the scene."""

    model_config = ConfigDict(extra="forbid")

    images: bool = Field(False, description="keep each request's uploaded image files")
    max_image_mb: float = Field(
        16.0,
        gt=0,
        le=512,
        allow_inf_nan=False,
        description="a request whose image files are larger together keeps none of them",
    )
    scene_retention_days: float = Field(
        7.0,
        gt=0,
        le=3650,
        allow_inf_nan=False,
        description="a request's scored points and kept images are deleted after it (its "
        "summary and reports stay for --retention-days)",
    )


class CellProfile(BaseModel):
    """The contents of a cell's profile. Unknown keys are refused: a typo in a commissioned
    cell must not pass silently."""

    model_config = ConfigDict(extra="forbid")

    format: Literal["cell/v1"]
    description: str = Field("", max_length=500)
    depth_unit_m: float | None = Field(default=None, gt=0, le=1, allow_inf_nan=False)
    cameras: list[ViewSpec] = Field(
        min_length=1,
        max_length=16,
        description="the cell's cameras as scene.json's views: the image file names a request "
        "uploads, intrinsics, camera_to_world",
    )
    container: BinSpec = Field(description="bin (or tray) size, or a flat surface's workspace")
    pose: PosePriorSpec | None = Field(
        default=None, description="where the bin is expected; none: searched in the whole view"
    )
    mesh: str | None = Field(
        default=None,
        description="an STL, OBJ or PLY file beside the profile of the container's inner "
        "surfaces in the bin frame (origin at the inner floor's centre, x along the length, "
        "z up; metres): registered (FPFH features, RANSAC, ICP) in place of the box model",
    )
    workspace: Workspace | None = None
    end_effectors: EndEffectorConfig = Field(default_factory=EndEffectorConfig)
    recording: Recording = Field(default_factory=Recording)
    commissioning: Commissioning | None = None

    @field_validator("mesh")
    @classmethod
    def _mesh_beside(cls, name: str | None) -> str | None:
        if name is None:
            return name
        path = PurePosixPath(name.replace("\\", "/"))
        if not name or path.is_absolute() or ".." in path.parts:
            raise ValueError("expected a file name in the profile's folder")
        if path.suffix.lower() not in MESH_SUFFIXES:
            raise ValueError(f"expected a mesh file ({', '.join(MESH_SUFFIXES)})")
        return name

    @model_validator(mode="after")
    def _cameras_make_a_scene(self) -> CellProfile:
        try:
            SceneSpec.model_validate(self.scene_json({}))
        except ValidationError as exc:
            raise ValueError(describe_validation_error(exc)) from None
        return self

    def scene_json(self, scene: dict | None) -> dict:
        """A request's scene.json completed from the profile: the views, the depth unit, the
        container and (when fixed) the bin pose it leaves out; what it gives wins."""
        raw = dict(scene or {})
        raw.setdefault("format", FORMAT)
        if "views" not in raw:
            raw["views"] = [c.model_dump(exclude_none=True) for c in self.cameras]
            if self.depth_unit_m is not None:
                raw.setdefault("depth_unit_m", self.depth_unit_m)
        raw.setdefault("bin", self.container.model_dump(exclude_none=True))
        if self.pose is not None and self.pose.fixed:
            raw.setdefault("bin_pose", self.pose.T_world_bin)
        return raw

    def prior(self) -> PosePrior | None:
        """The pose localization starts from, unless fixed (then it is the pose)."""
        return None if self.pose is None or self.pose.fixed else self.pose.prior()


@dataclass(frozen=True)
class Cell:
    """A loaded cell: its name, its profile and, if the profile names one, its mesh sampled."""

    name: str
    profile: CellProfile
    mesh: BinMesh | None = None


def cell_name(path: Path) -> str:
    """The name of the cell whose profile is `path`; CellProfileError if it is not a valid
    name."""
    if path.suffix != ".json" or not CELL_NAME.match(path.stem):
        raise CellProfileError(
            f"{path}: a cell profile is NAME.json, NAME of letters, digits, '_', '.', '-' "
            "(at most 64)"
        )
    return path.stem


def parse_cell(raw: bytes | str, where: str) -> CellProfile:
    """Validate a profile's content; CellProfileError names `where`, the field and the
    problem."""
    return parse_json_model(raw, where, CellProfile, CellProfileError)


def load_cell(path: str | Path) -> CellProfile:
    """Read and validate one profile file."""
    path = Path(path)
    cell_name(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise CellProfileError(f"{path}: cannot be read ({exc.strerror})") from exc
    return parse_cell(raw, str(path))


def write_cell(path: str | Path, profile: CellProfile) -> Path:
    """Write a profile as indented JSON."""
    path = Path(path)
    cell_name(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = profile.model_dump_json(indent=2, exclude_none=True)
    path.write_text(_NUMBER_ROW.sub(lambda m: f"[{' '.join(m.group(1).split())}]", text) + "\n")
    return path


_NUMBER_ROW = re.compile(r"\[\s*((?:-?[\d.eE+-]+,\s*)*-?[\d.eE+-]+)\s*\]")
"""A list of numbers, written on one line so a matrix reads as its rows."""
