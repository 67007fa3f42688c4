"""Labelled scenes preprocessed once: the service's pipeline output and the per-point labels,
kept as .npz under DIR/cache so that training steps and evaluation runs only sample. A file is
keyed by the settings that shape it and by the source of the code that made it, so neither a
changed setting nor a changed line of that code can serve stale clouds or labels."""

from __future__ import annotations

import functools
import hashlib
import multiprocessing
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from service.core.config import PipelineConfig
from service.core.version import source_digest
from service.perception.pipeline import preprocess
from training.data.labelled_scene import LabelMode, load_labelled_scene, point_labels
from training.progress import Progress


@dataclass(frozen=True)
class CachedScene:
    """One preprocessed labelled scene (N points, bin frame)."""

    name: str
    points_bin: np.ndarray
    """(N, 3) float32 metres."""
    colors: np.ndarray
    """(N, 3) float32 in [0, 1]."""
    normals_bin: np.ndarray
    """(N, 3) float32."""
    bin_size_m: tuple[float, float, float]
    T_world_bin: np.ndarray
    """(4, 4) float64: the bin frame the service localized, in the world."""
    suction: np.ndarray | None
    """(N,) uint8 classes."""
    gripper: np.ndarray | None
    """(16, N) uint8 classes."""
    gripper_dense: np.ndarray | None
    """(16, N) uint8: `gripper` with every point on top of a part judged (generated scenes,
    whole-scene labels)."""
    off_part: np.ndarray | None
    """(N,) bool: shows no part (container, floor, ground); None without part images."""


CACHED_CODE = (
    "service.core",
    "service.perception",
    "service.grasping.gripper_angles",
    "training.data",
    "training.sim.truth",
    "training.sim.render",
    "training.sim.parts",
)
"""The code a cached scene is made by: scene reading, the pipeline, the labels and the cache,
and the rebuilt true surfaces the dense labels are judged on."""


@functools.cache
def _code_digest() -> str:
    return source_digest(*CACHED_CODE)


def _key(config: PipelineConfig, labels: LabelMode) -> str:
    """The settings that shape the cached cloud (not the sampling: the cache holds every
    point), the label mode and the code that made it."""
    shaping = config.model_dump_json(exclude={"num_points", "seed"})
    return hashlib.sha256(f"{shaping}|{labels}|{_code_digest()}".encode()).hexdigest()[:12]


def cache_path(
    cache_dir: Path, folder: Path, config: PipelineConfig, labels: LabelMode = "scene"
) -> Path:
    return cache_dir / f"{folder.name}.{_key(config, labels)}.npz"


def build(folder: Path, path: Path, config: PipelineConfig, labels: LabelMode) -> None:
    """Preprocess `folder` (localizing the bin, as the service does) and store it at `path`."""
    labelled = load_labelled_scene(folder)
    result = preprocess(labelled.scene, config)
    per_point = point_labels(labelled, result, labels)
    suction, gripper = per_point.suction, per_point.gripper
    arrays = {
        "points_bin": result.points_bin,
        "colors": result.colors,
        "normals_bin": result.normals_bin,
        "bin_size_m": np.array(result.bin_size_m),
        "T_world_bin": result.T_world_bin,
    }
    if suction is not None:
        arrays["suction"] = suction
    if gripper is not None:
        arrays["gripper"] = gripper
    if per_point.gripper_dense is not None:
        arrays["gripper_dense"] = per_point.gripper_dense
    if per_point.off_part is not None:
        arrays["off_part"] = per_point.off_part
    path.parent.mkdir(parents=True, exist_ok=True)
    temp = path.with_suffix(".tmp.npz")
    np.savez(temp, **arrays)
    temp.rename(path)


def load(folder: Path, path: Path) -> CachedScene:
    with np.load(path, allow_pickle=False) as z:
        return CachedScene(
            name=folder.name,
            points_bin=z["points_bin"],
            colors=z["colors"],
            normals_bin=z["normals_bin"],
            bin_size_m=tuple(float(v) for v in z["bin_size_m"]),
            T_world_bin=z["T_world_bin"],
            suction=z.get("suction"),
            gripper=z.get("gripper"),
            gripper_dense=z.get("gripper_dense"),
            off_part=z.get("off_part"),
        )


def _build_job(job: tuple[str, str, str, LabelMode]) -> str:
    folder, path, config, labels = job
    build(Path(folder), Path(path), PipelineConfig.model_validate_json(config), labels)
    return folder


def cached_scenes(
    folders: list[Path],
    cache_dir: Path,
    config: PipelineConfig,
    workers: int = 1,
    labels: LabelMode = "scene",
) -> list[CachedScene]:
    """The scenes, preprocessing (in parallel) those not cached yet. Scenes whose bin is not
    found raise: a labelled scene the service cannot localize is worth knowing about."""
    paths = [cache_path(cache_dir, f, config, labels) for f in folders]
    missing = [(f, p) for f, p in zip(folders, paths, strict=True) if not p.exists()]
    if missing:
        jobs = [(str(f), str(p), config.model_dump_json(), labels) for f, p in missing]
        progress = Progress(len(folders), "scenes preprocessed", done=len(folders) - len(missing))
        if workers > 1 and len(jobs) > 1:
            with multiprocessing.get_context("spawn").Pool(workers) as pool:
                for _ in pool.imap_unordered(_build_job, jobs):
                    progress.step()
        else:
            for job in jobs:
                _build_job(job)
                progress.step()
        progress.close()
    return [load(f, p) for f, p in zip(folders, paths, strict=True)]
