"""The scene pipeline: RGB-D views -> localized bin -> bin-frame cloud -> the sampled points.

Stages (each a pure function, each timed by `preprocess`):
1. points:   depth -> points per view, invalid readings dropped, colours attached, to world;
             several calibrated views fuse by concatenation in the world frame;
2. localize: `T_world_bin` (localization module; a cell's mesh by localization.mesh_fit),
             near a cell's commissioned pose if it has one, or the pose the caller gave; a
             flat surface's support plane (localization.surface), under the given or
             commissioned pose if any;
3. crop:     to the bin frame, cropped to the inner volume;
4. voxel:    2 mm voxel downsampling (mean position and colour);
5. outliers: statistical outlier removal; the points it removes at edges and thin parts (within
             GEOMETRY_OUTLIER_FLOOR_M of their neighbours) are kept aside for the gripper;
6. normals:  from the neighbours within 5 cm, facing the camera that saw the point (up and out
             of the surface);
7. sample:   seeded random sample of `num_points` points with indices into the cloud.

What stages 1 and 3-6 do is set by a PreprocessConfig, which every model card pins: the service
feeds each network exactly the preprocessing it was trained on.
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from service.core.config import (
    GEOMETRY_OUTLIER_FLOOR_M,
    LocalizationConfig,
    PipelineConfig,
    PreprocessConfig,
)
from service.core.deadline import Checkpoint, no_deadline
from service.core.errors import BinNotFoundError
from service.core.geometry import invert, transform_columns, transform_points
from service.core.scene import Scene, View
from service.perception.localization.localize import (
    BinFit,
    bin_size_in_frame,
    localize_bin,
    tray_config,
)
from service.perception.localization.mesh_fit import localize_mesh
from service.perception.localization.surface import localize_surface
from service.perception.pointcloud import (
    estimate_normals,
    outlier_masks,
    voxel_downsample,
)


@dataclass(frozen=True)
class WorldCloud:
    """All views' valid readings fused in the world frame."""

    points: np.ndarray
    """(N, 3) float64 metres, world frame."""
    colors: np.ndarray
    """(N, 3) float32 RGB in 0..1."""
    view_ids: np.ndarray
    """(N,) int view index of each point."""


def depth_to_points(view: View, max_range_m: float) -> tuple[np.ndarray, np.ndarray]:
    """One view's valid depth readings as world points (N, 3) and their colours (N, 3) in 0..1.

    Invalid readings (0, negative, NaN, inf, beyond `max_range_m`) are dropped.
    """
    depth = view.depth_m
    valid = np.isfinite(depth) & (depth > 0) & (depth <= max_range_m)
    pixels = np.flatnonzero(valid)
    v, u = np.divmod(pixels, depth.shape[1])
    K = view.K
    # x, y, z rows computed in place, (u - cx) z / fx and so on: no temporaries and no stacked
    # copy, each of which a worker thread's memory would fault in anew
    xyz = np.empty((3, len(pixels)))
    xyz[2] = depth.reshape(-1)[pixels]
    for row, index, centre, focal in ((0, u, K[0, 2], K[0, 0]), (1, v, K[1, 2], K[1, 1])):
        np.subtract(index, centre, out=xyz[row])
        xyz[row] *= xyz[2]
        xyz[row] /= focal
    colors = view.color.reshape(-1, 3)[pixels].astype(np.float32)
    colors /= 255.0
    return transform_columns(view.T_world_camera, xyz), colors


def fuse_views(
    views: list[View], max_range_m: float, checkpoint: Checkpoint = no_deadline
) -> WorldCloud:
    """Depth -> world points for every view, concatenated (views are calibrated);
    `checkpoint` is passed before each view."""
    parts = []
    for view in views:
        checkpoint("points")
        parts.append(depth_to_points(view, max_range_m))
    return WorldCloud(
        points=np.concatenate([p for p, _ in parts]),
        colors=np.concatenate([c for _, c in parts]),
        view_ids=np.concatenate(
            [np.full(len(p), i, dtype=np.int64) for i, (p, _) in enumerate(parts)]
        ),
    )


def crop_to_bin(
    points_bin: np.ndarray, size_m: tuple[float, float, float], config: PreprocessConfig
) -> np.ndarray:
    """(N,) bool: points inside the bin's inner volume (walls excluded)."""
    L, W, H = size_m
    m = config.crop_margin_m
    return (
        (np.abs(points_bin[:, 0]) <= L / 2 - m)
        & (np.abs(points_bin[:, 1]) <= W / 2 - m)
        & (points_bin[:, 2] >= -m)
        & (points_bin[:, 2] <= H + config.crop_above_rim_m)
    )


def sample_indices(num_available: int, num_points: int, seed: int) -> tuple[np.ndarray, bool]:
    """`num_points` random indices into a cloud of `num_available`; with replacement (and True)
    only when there are too few points."""
    rng = np.random.default_rng(seed)
    replace = num_available < num_points
    return rng.choice(num_available, size=num_points, replace=replace), replace


@dataclass
class PreprocessResult:
    """The bin-frame cloud, the network inputs and how each stage went."""

    T_world_bin: np.ndarray
    """(4, 4) bin -> world."""
    bin_fit: BinFit | None
    """The localization's result; None when the caller gave the bin pose."""
    bin_size_m: tuple[float, float, float]
    bin_size_measured: tuple[bool, bool, bool]
    """Parts of `bin_size_m` measured from the data: those the scene left out."""
    points_bin: np.ndarray
    """(M, 3) float32 metres, bin frame, after voxel and outlier filtering."""
    colors: np.ndarray
    """(M, 3) float32 RGB in 0..1."""
    normals_bin: np.ndarray
    """(M, 3) float32 unit normals, bin frame, facing the camera."""
    sample: np.ndarray
    """(num_points,) int64 indices into `points_bin`."""
    sampled_with_replacement: bool
    num_points: dict[str, int]
    """Points after each stage."""
    timings_ms: dict[str, float]
    """Milliseconds per stage, plus `total`."""
    edge_points_bin: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))
    """(E, 3) float32 metres, bin frame: points the outlier filter removed whose neighbours lie
    within GEOMETRY_OUTLIER_FLOOR_M (edges, steep sides, thin parts). The gripper's geometry
    reads them with `points_bin`; the networks never do."""
    warnings: list[str] = field(default_factory=list)

    @cached_property
    def geometry_points_bin(self) -> np.ndarray:
        """(M + E, 3) float32: `points_bin`, then `edge_points_bin`: the surfaces the fingers
        are measured against."""
        return np.concatenate([self.points_bin, self.edge_points_bin])


def localize_container(
    world: WorldCloud,
    scene: Scene,
    config: LocalizationConfig,
    checkpoint: Checkpoint = no_deadline,
) -> BinFit:
    """The scene's container localized, as its kind says: a surface's support plane (under the
    given or commissioned pose, if any), a mesh container, a tray (levelled on its floor) or a
    bin, near the cell's prior when the scene has one."""
    if scene.container == "surface":
        prior = scene.pose_prior
        T_near = scene.T_world_bin if prior is None else prior.T_world_bin
        return localize_surface(world.points, scene.views, scene.bin_size_m, T_near, config)
    if scene.bin_mesh is not None:
        return localize_mesh(
            world.points,
            world.view_ids,
            scene.views,
            scene.bin_mesh,
            config,
            scene.pose_prior,
            checkpoint,
        )
    if scene.container == "tray":
        config = tray_config(config)
    return localize_bin(
        world.points,
        world.view_ids,
        scene.views,
        scene.bin_size_m,
        config,
        scene.pose_prior,
        checkpoint,
    )


class _Stopwatch:
    """Milliseconds per stage; the checkpoint is passed before each stage starts."""

    def __init__(self, checkpoint: Checkpoint) -> None:
        self.ms: dict[str, float] = {}
        self.checkpoint = checkpoint

    @contextmanager
    def stage(self, name: str):
        self.checkpoint(name)
        start = time.perf_counter()
        yield
        self.ms[name] = (time.perf_counter() - start) * 1000.0


def preprocess(
    scene: Scene, config: PipelineConfig | None = None, checkpoint: Checkpoint = no_deadline
) -> PreprocessResult:
    """Run every stage on a scene; raises BinNotFoundError when the bin cannot be localized,
    and whatever `checkpoint` raises (a request past its deadline) between stages and
    localization hypotheses."""
    config = config or PipelineConfig()
    steps = config.preprocess
    clock = _Stopwatch(checkpoint)
    start = time.perf_counter()
    counts: dict[str, int] = {}
    warnings: list[str] = []

    with clock.stage("points"):
        world = fuse_views(scene.views, steps.max_range_m, checkpoint)
    counts["points"] = len(world.points)

    with clock.stage("localize"):
        if scene.T_world_bin is None or scene.container == "surface":
            fit = localize_container(world, scene, config.localization, checkpoint)
            T_world_bin, size = fit.T_world_bin, fit.size_m
            warnings += fit.warnings
        else:
            fit, T_world_bin = None, scene.T_world_bin
            size = scene.bin_size_m
            if any(s is None for s in size):
                size, more = bin_size_in_frame(world.points, T_world_bin, size, config.localization)
                warnings += more

    with clock.stage("crop"):
        T_bin_world = invert(T_world_bin)
        points_bin = transform_points(T_bin_world, world.points)
        inside = crop_to_bin(points_bin, size, steps)
        points_bin = points_bin[inside]
        colors, view_ids = world.colors[inside], world.view_ids[inside]
    counts["crop"] = len(points_bin)

    with clock.stage("voxel"):
        voxels = voxel_downsample(points_bin, steps.voxel_m, colors, view_ids)
    counts["voxel"] = len(voxels.points)

    with clock.stage("outliers"):
        keep, edges = outlier_masks(
            voxels.points,
            steps.outlier_neighbors,
            steps.outlier_std_ratio,
            GEOMETRY_OUTLIER_FLOOR_M,
        )
        edge_points_bin = voxels.points[edges]
        points_bin, colors = voxels.points[keep], voxels.colors[keep]
        view_ids = voxels.view_ids[keep]
    counts["outliers"] = len(points_bin)

    with clock.stage("normals"):
        cameras_bin = np.array(
            [transform_points(T_bin_world, v.T_world_camera[:3, 3][None])[0] for v in scene.views]
        )
        normals = estimate_normals(
            points_bin, steps.normal_radius_m, steps.normal_cell_m, cameras_bin[view_ids]
        )

    with clock.stage("sample"):
        if len(points_bin) == 0:
            raise BinNotFoundError("the bin was localized but no points lie inside it")
        sample, replaced = sample_indices(len(points_bin), config.num_points, config.seed)
    if replaced:
        warnings.append(
            f"only {len(points_bin)} points in the bin: sampled {config.num_points} "
            "with replacement"
        )

    clock.ms["total"] = (time.perf_counter() - start) * 1000.0
    return PreprocessResult(
        T_world_bin=T_world_bin,
        bin_fit=fit,
        bin_size_m=tuple(float(s) for s in size),
        bin_size_measured=tuple(s is None for s in scene.bin_size_m),
        points_bin=points_bin.astype(np.float32),
        colors=colors.astype(np.float32),
        normals_bin=normals.astype(np.float32),
        sample=sample,
        sampled_with_replacement=replaced,
        num_points=counts,
        timings_ms=clock.ms,
        edge_points_bin=edge_points_bin.astype(np.float32),
        warnings=warnings,
    )
