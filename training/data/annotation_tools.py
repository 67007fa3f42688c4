"""The two annotation tools the paper used, read and written as they store their work.

- Pixel Annotation Tool (suction): for an image `NAME.png` it saves `NAME_mask.png`, an 8-bit
  image whose value is the label id of each pixel, `NAME_color_mask.png` for people, and
  keeps its labels in a `config.json`: `{"labels": {KEY: {"name", "id", "color", ...}}}`.
- VGG Image Annotator 2 (gripper): lines are `polyline` regions; the JSON export maps
  `FILENAME+SIZE` to `{"filename", "size", "regions": [...], "file_attributes"}`, a saved
  project keeps the same entries under `_via_img_metadata`, VIA 1 kept regions in a dict.

Classes: labels named "good" and "bad" (any case) are those classes; every other label is
neutral, as the paper's annotators left everything they did not mark.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from service.core.errors import GraspdError

NEUTRAL, GOOD, BAD = 0, 1, 2
CLASS_NAMES = {NEUTRAL: "neutral", GOOD: "good", BAD: "bad"}
PAT_COLORS = {NEUTRAL: (0, 0, 0), GOOD: (0, 255, 0), BAD: (255, 0, 0)}


class AnnotationError(GraspdError):
    """An annotation file that cannot be used; the message names the file and the problem."""

    kind = "annotation"


@dataclass(frozen=True)
class PixelLine:
    """A line drawn on an image: from (u0, v0) to (u1, v1) in pixels, with its class."""

    u0: float
    v0: float
    u1: float
    v1: float
    label: int


def pat_mask_name(image_name: str) -> str:
    """The file Pixel Annotation Tool writes the label ids of `image_name` to."""
    return f"{Path(image_name).stem}_mask.png"


def read_pat_mask(mask_path: str | Path, config_path: str | Path | None = None) -> np.ndarray:
    """(H, W) uint8 classes from a Pixel Annotation Tool id mask and its label config.

    Without a config, ids 0, 1, 2 mean neutral, good, bad."""
    mask_path = Path(mask_path)
    try:
        image = Image.open(io.BytesIO(mask_path.read_bytes()))
        image.load()
    except FileNotFoundError:
        raise AnnotationError(f"{mask_path}: no such mask file") from None
    except (UnidentifiedImageError, OSError) as exc:
        raise AnnotationError(f"{mask_path}: not a readable image ({exc})") from None
    ids = np.asarray(image)
    if ids.ndim == 3:
        if not (ids[..., :3] == ids[..., :1]).all():
            raise AnnotationError(
                f"{mask_path}: has colours, so it looks like a *_color_mask.png; give the "
                "*_mask.png, whose grey values are the label ids"
            )
        ids = ids[..., 0]
    if ids.dtype != np.uint8 and ids.max(initial=0) > 255:
        raise AnnotationError(f"{mask_path}: label ids above 255; expected an 8-bit id mask")
    ids = ids.astype(np.int64)
    table = _pat_classes(Path(config_path)) if config_path else dict(CLASS_NAMES)
    known = np.array(sorted(table))
    unknown = np.setdiff1d(np.unique(ids), known)
    if len(unknown):
        raise AnnotationError(
            f"{mask_path}: pixel values {unknown[:10].tolist()} are not label ids of "
            f"{config_path or 'the default classes (0 neutral, 1 good, 2 bad)'}"
        )
    lookup = np.zeros(int(known.max()) + 1, dtype=np.uint8)
    for label_id, name in table.items():
        lookup[label_id] = {"good": GOOD, "bad": BAD}.get(name.lower(), NEUTRAL)
    return lookup[ids]


def _pat_classes(config_path: Path) -> dict[int, str]:
    raw = _read_json(config_path)
    labels = raw.get("labels") if isinstance(raw, dict) else None
    if not isinstance(labels, dict) or not labels:
        raise AnnotationError(f'{config_path}: expected {{"labels": {{NAME: {{"id": ...}}}}}}')
    table: dict[int, str] = {}
    for key, entry in labels.items():
        if not isinstance(entry, dict) or not isinstance(entry.get("id"), int):
            raise AnnotationError(f"{config_path}: labels.{key}: expected an object with an int id")
        if not 0 <= entry["id"] <= 255:
            raise AnnotationError(f"{config_path}: labels.{key}.id: expected 0..255")
        table[entry["id"]] = str(entry.get("name", key))
    names = {n.lower() for n in table.values()}
    if not {"good", "bad"} <= names:
        raise AnnotationError(
            f"{config_path}: needs labels named 'good' and 'bad' (has {sorted(names)})"
        )
    return table


def write_pat(mask: np.ndarray, folder: str | Path, image_name: str) -> dict[str, str]:
    """Write classes as Pixel Annotation Tool does for `image_name`: id mask, colour mask and
    the label config. Returns the file names written."""
    folder = Path(folder)
    stem = Path(image_name).stem
    Image.fromarray(mask.astype(np.uint8)).save(folder / f"{stem}_mask.png")
    palette = np.array([PAT_COLORS[c] for c in sorted(PAT_COLORS)], dtype=np.uint8)
    Image.fromarray(palette[mask]).save(folder / f"{stem}_color_mask.png")
    labels = {
        name: {
            "categorie": "grasp",
            "color": list(PAT_COLORS[c]),
            "id": c,
            "id_categorie": 0,
            "name": name,
        }
        for c, name in CLASS_NAMES.items()
    }
    (folder / "config.json").write_text(json.dumps({"labels": labels}, indent=2) + "\n")
    return {"mask": f"{stem}_mask.png", "config": "config.json"}


def read_via_lines(path: str | Path, image_name: str, attribute: str = "grasp") -> list[PixelLine]:
    """The good and bad lines drawn on `image_name` in a VIA JSON export or project file.

    A line is a polyline region (its first and last points); its class is the region attribute
    `attribute`: a text value or a dropdown/checkbox choice "good" or "bad"."""
    path = Path(path)
    raw = _read_json(path)
    entries = raw.get("_via_img_metadata", raw) if isinstance(raw, dict) else None
    if not isinstance(entries, dict):
        raise AnnotationError(f"{path}: expected a VIA export object keyed by image")
    wanted = Path(image_name).name
    found = [
        e
        for e in entries.values()
        if isinstance(e, dict) and Path(str(e.get("filename"))).name == wanted
    ]
    if not found:
        names = sorted(str(e.get("filename")) for e in entries.values() if isinstance(e, dict))
        raise AnnotationError(f"{path}: no annotations of {wanted!r} (has {names[:10]})")
    regions = found[0].get("regions", [])
    if isinstance(regions, dict):  # VIA 1
        regions = list(regions.values())
    lines = []
    for i, region in enumerate(regions):
        where = f"{path}: {wanted} region {i}"
        shape = region.get("shape_attributes", {}) if isinstance(region, dict) else {}
        if shape.get("name") != "polyline":
            raise AnnotationError(
                f"{where}: shape {shape.get('name')!r}; grasps are drawn as lines (polyline)"
            )
        xs, ys = shape.get("all_points_x"), shape.get("all_points_y")
        if not (isinstance(xs, list) and isinstance(ys, list) and len(xs) == len(ys) >= 2):
            raise AnnotationError(f"{where}: expected all_points_x/y with at least two points")
        try:
            u0, v0, u1, v1 = float(xs[0]), float(ys[0]), float(xs[-1]), float(ys[-1])
        except (TypeError, ValueError):
            raise AnnotationError(f"{where}: point coordinates must be numbers") from None
        if (u0, v0) == (u1, v1):
            raise AnnotationError(f"{where}: the line has no length")
        lines.append(PixelLine(u0, v0, u1, v1, _via_class(region, attribute, where)))
    return lines


def _via_class(region: dict, attribute: str, where: str) -> int:
    value = region.get("region_attributes", {}).get(attribute)
    if isinstance(value, dict):  # checkbox: {"good": true}
        chosen = [k for k, v in value.items() if v]
        value = chosen[0] if len(chosen) == 1 else None
    label = {"good": GOOD, "bad": BAD}.get(str(value).strip().lower()) if value else None
    if label is None:
        raise AnnotationError(
            f"{where}: region attribute {attribute!r} is {value!r}; expected 'good' or 'bad'"
        )
    return label


def via_export(
    lines: list[PixelLine], image_name: str, image_bytes: int, attribute: str = "grasp"
) -> dict:
    """A VIA 2 JSON export holding `lines` on `image_name` (of `image_bytes` bytes)."""
    regions = [
        {
            "shape_attributes": {
                "name": "polyline",
                "all_points_x": [round(line.u0, 2), round(line.u1, 2)],
                "all_points_y": [round(line.v0, 2), round(line.v1, 2)],
            },
            "region_attributes": {attribute: CLASS_NAMES[line.label]},
        }
        for line in lines
    ]
    entry = {"filename": image_name, "size": image_bytes, "regions": regions, "file_attributes": {}}
    return {f"{image_name}{image_bytes}": entry}


def _read_json(path: Path) -> object:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise AnnotationError(f"{path}: no such file") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise AnnotationError(f"{path}: not valid JSON ({exc})") from None
