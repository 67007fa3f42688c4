"""Scene format v1: a folder with `scene.json` plus colour and depth images.

The one interchange format of the CLI, HTTP uploads, datasets and tests. Readers validate
everything and raise `SceneError` naming the file, the field and what was expected.
"""

from __future__ import annotations

import io
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path, PurePosixPath
from typing import Literal

import numpy as np
from PIL import Image, UnidentifiedImageError
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from service.core.bin_mesh import BinMesh
from service.core.errors import SceneError, parse_json_model
from service.core.geometry import is_rigid

SCENE_FILE = "scene.json"
FORMAT = "scene/v1"
PNG_DEPTH_UNIT_M = 0.0001
"""Unit of the 16-bit depth PNGs we write: 0.1 mm, so 6.5535 m at most."""
MAX_PIXELS = 4096 * 3072
"""Largest image accepted (12.6 MP): real RGB-D cameras give 0.3-2 MP aligned images, and a
highly compressible PNG must not decode into gigabytes."""


MAX_TRANSLATION_M = 1e4
"""Farthest a camera or a bin may be from the world origin: a cell is metres across, and far
beyond this float64 points lose the millimetres (a rim histogram over 1e30 m would be
exabytes)."""


class Intrinsics(BaseModel):
    """Pinhole intrinsics in pixels."""

    model_config = ConfigDict(extra="ignore")

    fx: float = Field(gt=0, allow_inf_nan=False)
    fy: float = Field(gt=0, allow_inf_nan=False)
    cx: float = Field(allow_inf_nan=False)
    cy: float = Field(allow_inf_nan=False)

    def matrix(self) -> np.ndarray:
        """3x3 camera matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


def check_rigid(value: list[list[float]] | None) -> list[list[float]] | None:
    """A pydantic validator: None, or a 4x4 rigid transform."""
    if value is None:
        return value
    T = np.asarray(value, dtype=float)
    if T.shape != (4, 4):
        raise ValueError(f"expected a 4x4 matrix (4 rows of 4 numbers), got shape {T.shape}")
    if not is_rigid(T):
        raise ValueError(
            "expected a rigid transform: finite, orthonormal right-handed rotation, "
            "last row [0, 0, 0, 1]"
        )
    if np.abs(T[:3, 3]).max() > MAX_TRANSLATION_M:
        raise ValueError(
            f"translation {T[:3, 3].tolist()} m is beyond {MAX_TRANSLATION_M:g} m: a cell is "
            "metres across (were millimetres given?)"
        )
    return value


def _check_relative_path(value: str) -> str:
    path = PurePosixPath(value.replace("\\", "/"))
    if not value or path.is_absolute() or ".." in path.parts:
        raise ValueError("expected a file name inside the scene folder")
    return value


class ViewSpec(BaseModel):
    """One camera: image file names, intrinsics, optional extrinsics."""

    model_config = ConfigDict(extra="ignore")

    color: str
    depth: str
    intrinsics: Intrinsics
    camera_to_world: list[list[float]] | None = None

    check_paths = field_validator("color", "depth")(_check_relative_path)
    check_rigid = field_validator("camera_to_world", mode="after")(check_rigid)


Container = Literal["bin", "tray", "surface"]
"""What holds the parts: a bin (walls and a rim), a tray (a shallow bin, whose fit is always
levelled on its floor) or a flat surface (table, conveyor, pallet top: a support plane, no
walls)."""


class BinSpec(BaseModel):
    """The container: its kind and inner size; any part of the size left out is measured from
    the data (a surface's height: the tallest part plus a margin)."""

    model_config = ConfigDict(extra="ignore")

    kind: Container = "bin"

    length_m: float | None = Field(default=None, gt=0, le=5, allow_inf_nan=False)
    width_m: float | None = Field(default=None, gt=0, le=5, allow_inf_nan=False)
    height_m: float | None = Field(default=None, gt=0, le=5, allow_inf_nan=False)


class SceneSpec(BaseModel):
    """The contents of `scene.json`. Unknown keys (such as `reference`) are ignored."""

    model_config = ConfigDict(extra="ignore")

    format: Literal["scene/v1"]
    depth_unit_m: float | None = Field(default=None, gt=0, le=1, allow_inf_nan=False)
    views: list[ViewSpec] = Field(min_length=1, max_length=16)
    bin: BinSpec | None = None
    bin_pose: list[list[float]] | None = None

    check_rigid = field_validator("bin_pose", mode="after")(check_rigid)

    @model_validator(mode="after")
    def _extrinsics_for_several_views(self) -> SceneSpec:
        if len(self.views) > 1:
            missing = [i for i, v in enumerate(self.views) if v.camera_to_world is None]
            if missing:
                raise ValueError(
                    f"views {missing} have no camera_to_world: it is required when a scene has "
                    "several views"
                )
        return self


@dataclass(frozen=True)
class View:
    """One decoded camera view."""

    color: np.ndarray
    """(H, W, 3) uint8 RGB, pixel-aligned with `depth_m`."""
    depth_m: np.ndarray
    """(H, W) float32 metres; 0 or non-finite means no reading."""
    K: np.ndarray
    """(3, 3) camera matrix in pixels."""
    T_world_camera: np.ndarray
    """(4, 4) camera -> world; identity when the scene gives no extrinsics."""

    @property
    def size(self) -> tuple[int, int]:
        """(height, width) in pixels."""
        return self.depth_m.shape[0], self.depth_m.shape[1]


@dataclass(frozen=True)
class PosePrior:
    """Where a commissioned cell expects its bin (service.core.cell): localization starts there
    and answers only within the window."""

    T_world_bin: np.ndarray
    """(4, 4) bin -> world as commissioned."""
    window_m: float
    """The bin may have moved this far from it ..."""
    window_rad: float
    """... and turned this much about its vertical."""


@dataclass(frozen=True)
class Scene:
    """A decoded, validated scene."""

    views: list[View]
    bin_size_m: tuple[float | None, float | None, float | None] = (None, None, None)
    """Inner (length, width, height) as given; None where it must be measured."""
    T_world_bin: np.ndarray | None = None
    """(4, 4) bin -> world when the caller gave it; a bin's localization is then skipped, a
    surface's plane still sets its height and tilt."""
    container: Container = "bin"
    pose_prior: PosePrior | None = None
    """Where a cell profile expects the bin when no pose is given: localization starts there."""
    bin_mesh: BinMesh | None = None
    """The cell's container as a mesh: registered in place of the box model."""
    source: str = "scene"
    extra: dict = field(default_factory=dict)
    """Keys of scene.json this reader ignores (e.g. `reference`), kept for tests and tools."""


def sample_scene_dir() -> Path:
    """The bundled sample scene (a rendered bin, size given)."""
    return Path(str(resources.files("service") / "samples" / "bin-scene"))


def parse_scene_spec(raw: bytes | str | dict, where: str = SCENE_FILE) -> SceneSpec:
    """Validate scene.json content; `where` names it in errors."""
    return parse_json_model(raw, where, SceneSpec, SceneError)


def decode_color(data: bytes, where: str) -> np.ndarray:
    """8-bit RGB (PNG or JPEG; RGBA loses alpha, grey is replicated) -> (H, W, 3) uint8."""
    image = _open_image(data, where)
    if image.mode not in ("RGB", "RGBA", "L"):
        raise SceneError(f"{where}: expected an 8-bit RGB colour image, got mode {image.mode!r}")
    return np.asarray(image.convert("RGB"), dtype=np.uint8)


def decode_depth(data: bytes, where: str, depth_unit_m: float | None) -> np.ndarray:
    """16-bit PNG (x depth_unit_m) or .npy float metres, (H, W) or (H, W, 1) -> (H, W) float32 m."""
    if where.lower().endswith(".npy"):
        _check_npy_header(data, where)
        try:
            array = np.load(io.BytesIO(data), allow_pickle=False)
        except (ValueError, OSError, EOFError) as exc:
            raise SceneError(f"{where}: not a readable .npy array ({exc})") from exc
        if array.dtype.kind != "f":
            raise SceneError(f"{where}: expected float32 metres, got dtype {array.dtype}")
        if array.ndim == 3 and array.shape[2] == 1:
            array = array[:, :, 0]
        if array.ndim != 2:
            raise SceneError(f"{where}: expected shape HxW or HxWx1, got {array.shape}")
        return array.astype(np.float32)
    image = _open_image(data, where)
    if image.format != "PNG" or image.mode not in ("I;16", "I;16B", "I;16L"):
        raise SceneError(
            f"{where}: expected a 16-bit single-channel PNG depth image (or .npy float32 metres), "
            f"got {image.format} mode {image.mode!r}"
        )
    if depth_unit_m is None:
        raise SceneError(f"{SCENE_FILE}: depth_unit_m is required for the 16-bit PNG {where}")
    return np.asarray(image, dtype=np.uint16).astype(np.float32) * np.float32(depth_unit_m)


def npy_shape(data: bytes, where: str) -> tuple[tuple[int, ...], np.dtype]:
    """The shape and dtype an .npy file's header declares, read without loading the array."""
    buffer = io.BytesIO(data)
    try:
        version = np.lib.format.read_magic(buffer)
        read = (
            np.lib.format.read_array_header_1_0
            if version == (1, 0)
            else np.lib.format.read_array_header_2_0
        )
        shape, _fortran, dtype = read(buffer)
    except (ValueError, OSError, EOFError, SyntaxError) as exc:
        raise SceneError(f"{where}: not a readable .npy array ({exc})") from exc
    return shape, dtype


def _check_npy_header(data: bytes, where: str) -> None:
    """Refuse an .npy whose header claims what an image may not be (_npy_header) or more
    bytes than it carries, before numpy allocates what the header says."""
    shape, dtype = _npy_header(data, where)
    needed = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    if needed > len(data):
        raise SceneError(
            f"{where}: the header declares {shape} {dtype} ({needed} bytes) but the file has "
            f"{len(data)} bytes"
        )


def _open_image(data: bytes, where: str) -> Image.Image:
    try:
        image = Image.open(io.BytesIO(data))
        _check_pixels(image.width, image.height, where)
        image.load()
    except UnidentifiedImageError as exc:
        raise SceneError(f"{where}: not a decodable image (unknown or corrupt format)") from exc
    except (OSError, ValueError, Image.DecompressionBombError) as exc:
        raise SceneError(f"{where}: not a decodable image ({exc})") from exc
    return image


def _check_intrinsics(spec: Intrinsics, height: int, width: int, where: str) -> None:
    if not (0 <= spec.cx <= width and 0 <= spec.cy <= height):
        raise SceneError(
            f"{where}: principal point ({spec.cx:g}, {spec.cy:g}) lies outside the "
            f"{width}x{height} image"
        )
    for name, f in (("fx", spec.fx), ("fy", spec.fy)):
        if not 0.05 * width <= f <= 50 * width:
            raise SceneError(
                f"{where}: {name}={f:g} px is implausible for a {width} px wide image "
                f"(expected {0.05 * width:g}..{50 * width:g})"
            )


def build_scene(
    spec: SceneSpec, read_file: Callable[[str], bytes], source: str, extra: dict | None = None
) -> Scene:
    """Decode the images a validated spec names; `read_file(name)` returns a file's bytes."""
    views = []
    for i, v in enumerate(spec.views):
        color = decode_color(_read(read_file, v.color, source), f"{source}/{v.color}")
        depth = decode_depth(
            _read(read_file, v.depth, source), f"{source}/{v.depth}", spec.depth_unit_m
        )
        if color.shape[:2] != depth.shape:
            raise SceneError(
                f"{source}: views[{i}]: colour {v.color} is {color.shape[1]}x{color.shape[0]} but "
                f"depth {v.depth} is {depth.shape[1]}x{depth.shape[0]}; they must be pixel-aligned"
            )
        if depth.shape[0] < 8 or depth.shape[1] < 8:
            raise SceneError(f"{source}/{v.depth}: image of {depth.shape} is too small")
        _check_intrinsics(
            v.intrinsics,
            depth.shape[0],
            depth.shape[1],
            f"{source}/{SCENE_FILE}: views[{i}].intrinsics",
        )
        T = np.eye(4) if v.camera_to_world is None else np.asarray(v.camera_to_world, float)
        views.append(View(color=color, depth_m=depth, K=v.intrinsics.matrix(), T_world_camera=T))
    b = spec.bin or BinSpec()
    return Scene(
        views=views,
        bin_size_m=(b.length_m, b.width_m, b.height_m),
        T_world_bin=None if spec.bin_pose is None else np.asarray(spec.bin_pose, float),
        container=b.kind,
        source=source,
        extra=extra or {},
    )


def declared_pixels(spec: SceneSpec, read_file: Callable[[str], bytes], source: str) -> int:
    """Pixels of all the views together, from their images' headers alone (a PNG's, a JPEG's
    or an .npy's), so that a request's cost is known, and an image that is not one or a
    colour image not the size of its depth image is refused, before anything is decoded."""
    total = 0
    for i, v in enumerate(spec.views):
        colour = _header_size(_read(read_file, v.color, source), f"{source}/{v.color}")
        depth = _header_size(_read(read_file, v.depth, source), f"{source}/{v.depth}")
        if colour != depth:
            raise SceneError(
                f"{source}: views[{i}]: colour {v.color} is {colour[0]}x{colour[1]} but depth "
                f"{v.depth} is {depth[0]}x{depth[1]}; they must be pixel-aligned"
            )
        total += depth[0] * depth[1]
    return total


def _header_size(data: bytes, where: str) -> tuple[int, int]:
    """(width, height) an image file's header declares, within the pixels an image may have."""
    if where.lower().endswith(".npy"):
        shape, _dtype = _npy_header(data, where)
        return int(shape[1]), int(shape[0])
    try:
        width, height = Image.open(io.BytesIO(data)).size
    except (OSError, ValueError, Image.DecompressionBombError) as exc:
        raise SceneError(f"{where}: not a decodable image ({exc})") from exc
    _check_pixels(width, height, where)
    return width, height


def _npy_header(data: bytes, where: str) -> tuple[tuple[int, ...], np.dtype]:
    """An .npy header's shape and dtype, refused when it is not an image's: objects (which
    would need unpickling), a shape not HxW or HxWx1, more pixels than an image may have."""
    shape, dtype = npy_shape(data, where)
    if dtype.hasobject:
        raise SceneError(
            f"{where}: an array of Python objects, which would need unpickling: refused "
            "(allow_pickle is never on); expected float32 metres"
        )
    if len(shape) not in (2, 3):
        raise SceneError(f"{where}: expected shape HxW or HxWx1, got {shape}")
    _check_pixels(int(shape[1]), int(shape[0]), where)
    return shape, dtype


def _check_pixels(width: int, height: int, where: str) -> None:
    if width * height > MAX_PIXELS:
        raise SceneError(
            f"{where}: {width}x{height} is over the {MAX_PIXELS} pixels an image may have"
        )


def _read(read_file: Callable[[str], bytes], name: str, source: str) -> bytes:
    try:
        return read_file(name)
    except (FileNotFoundError, KeyError) as exc:
        raise SceneError(f"{source}/{name}: file not found (named in {SCENE_FILE})") from exc
    except IsADirectoryError as exc:
        raise SceneError(f"{source}/{name}: is a folder, expected an image file") from exc


def load_scene(folder: str | Path) -> Scene:
    """Read and validate a scene folder."""
    folder = Path(folder)
    path = folder / SCENE_FILE
    if not path.is_file():
        raise SceneError(f"{folder}: no {SCENE_FILE} (a scene is a folder with {SCENE_FILE})")
    raw_text = path.read_bytes()
    spec = parse_scene_spec(raw_text, str(path))
    raw = json.loads(raw_text)
    known = set(SceneSpec.model_fields)
    return build_scene(
        spec,
        lambda name: (folder / name).read_bytes(),
        str(folder),
        {k: v for k, v in raw.items() if k not in known},
    )


def encode_depth_png(depth_m: np.ndarray) -> bytes:
    """(H, W) metres -> 16-bit PNG in units of PNG_DEPTH_UNIT_M; non-finite or out-of-range -> 0."""
    units = np.where(np.isfinite(depth_m), depth_m / PNG_DEPTH_UNIT_M, 0.0)
    units = np.where((units > 0) & (units < 65535.5), np.rint(units), 0).astype(np.uint16)
    buffer = io.BytesIO()
    Image.fromarray(units).save(buffer, format="PNG")
    return buffer.getvalue()


def write_scene(folder: str | Path, scene: Scene, extra: dict | None = None) -> Path:
    """Write a scene folder (PNG colour, 16-bit PNG depth); `extra` keys go into scene.json."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    several = len(scene.views) > 1
    views = []
    for i, view in enumerate(scene.views):
        stem = f"view{i}" if several else "view"
        Image.fromarray(view.color).save(folder / f"{stem}.color.png")
        (folder / f"{stem}.depth.png").write_bytes(encode_depth_png(view.depth_m))
        K = view.K
        entry = {
            "color": f"{stem}.color.png",
            "depth": f"{stem}.depth.png",
            "intrinsics": {"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2]},
        }
        if several or not np.allclose(view.T_world_camera, np.eye(4)):
            entry["camera_to_world"] = np.asarray(view.T_world_camera).tolist()
        views.append(entry)
    content: dict = {"format": FORMAT, "depth_unit_m": PNG_DEPTH_UNIT_M, "views": views}
    size = dict(zip(("length_m", "width_m", "height_m"), scene.bin_size_m, strict=True))
    if any(v is not None for v in size.values()) or scene.container != "bin":
        content["bin"] = {k: v for k, v in size.items() if v is not None}
        if scene.container != "bin":
            content["bin"]["kind"] = scene.container
    if scene.T_world_bin is not None:
        content["bin_pose"] = np.asarray(scene.T_world_bin).tolist()
    content.update(extra or {})
    (folder / SCENE_FILE).write_text(json.dumps(content, indent=2, allow_nan=False) + "\n")
    return folder
