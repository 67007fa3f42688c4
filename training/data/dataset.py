"""A dataset folder: `manifest.json` (its scenes, seeds, splits and generator settings) and
`scenes/*/` labelled scenes; or any folder holding labelled scenes (`labels.json`)."""

from __future__ import annotations

import json
from pathlib import Path

from service.core.config import EndEffectorConfig
from service.core.errors import GraspdError
from training.data.labelled_scene import LABELS_FILE

MANIFEST_FILE = "manifest.json"
"""A dataset folder's record of its scenes, seeds, splits and generator settings."""
SPLIT_NAMES = {"test1": "Test 1 (known parts)", "test2": "Test 2 (novel parts)"}
"""The test splits, by name, and what people call them (the paper's Test 1 and Test 2)."""
EVAL_SPLITS = {
    "val": "validation (known parts, kept from training)",
    "calibration": "calibration (parts of other families, for pick rates)",
    **SPLIT_NAMES,
}
"""Every split a method may be scored on: validation for choices, the tests for figures."""


def scene_folders(root: Path) -> list[tuple[Path, str]]:
    """(folder, split) of every labelled scene under `root`, in manifest order when there is one."""
    manifest = root / MANIFEST_FILE
    if manifest.exists():
        content = json.loads(manifest.read_text())
        found = []
        for parts in content["sets"].values():
            for s in parts["scenes"]:
                folder = root / "scenes" / s["id"]
                if (folder / LABELS_FILE).exists():
                    found.append((folder, s["split"]))
        return found
    if (root / LABELS_FILE).exists():
        return [(root, "-")]
    return [(p.parent, "-") for p in sorted(root.glob("**/" + LABELS_FILE))]


def folders_by_split(root: Path) -> dict[str, list[Path]]:
    """The labelled scene folders under `root` grouped by split (train, test1, test2, ...)."""
    groups: dict[str, list[Path]] = {}
    for folder, split in scene_folders(root):
        groups.setdefault(split, []).append(folder)
    return groups


def dataset_end_effectors(data: Path) -> EndEffectorConfig:
    """The end effectors a dataset folder was annotated for (its manifest's generator)."""
    manifest = data / MANIFEST_FILE
    if not manifest.exists():
        raise GraspdError(f"{manifest}: no such file; --data must be a graspd-data folder")
    return EndEffectorConfig.model_validate(
        json.loads(manifest.read_text())["generator"]["end_effectors"]
    )


def generator_seeds(data: Path) -> dict[str, int]:
    """The base seed of each part set a dataset folder was generated with (its manifest's);
    empty for a folder without one."""
    manifest = data / MANIFEST_FILE
    if not manifest.exists():
        return {}
    return {name: int(s["seed"]) for name, s in json.loads(manifest.read_text())["sets"].items()}
