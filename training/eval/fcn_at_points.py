"""The FCN read at the GCN's candidates: its score maps looked up at each scene's sampled points,
so that the FCN, the GCN and the baseline are ranked over the same points against the same
per-point labels (the paper's comparison scores the FCN on every pixel, 30-150 times more
candidates than the GCN's 2048 points).

- Suction: the probability map of view 0 (the FCN's input) at the pixel each point projects
  to, where the view's depth reading agrees — the rule the suction labels are made by; 0 for
  points that view does not see.
- Gripper: the 16 per-angle maps on the annotation heightmap, turned back, at each point's
  pixel (the point taken into the frame the heightmap was made in); 0 outside the heightmap.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from service.core.config import PreprocessConfig
from service.core.geometry import invert, transform_points
from service.core.scene import View, load_scene
from service.perception.heightmap import HeightmapGrid
from training.data.cache import CachedScene
from training.data.labelled_scene import read_labels_spec
from training.data.labels_3d import view_point_values
from training.eval.evaluate import Method
from training.fcn.fcn_inputs import gripper_heightmap
from training.fcn.train_fcn import gripper_angle_maps, load_fcn, suction_scores


def suction_map_at_points(
    score_map: np.ndarray, views: list[View], points_world: np.ndarray
) -> np.ndarray:
    """(N,) float32: the (H, W) score map of view 0 at (N, 3) world points; 0 where view 0
    does not see a point."""
    return view_point_values(points_world, views, {0: score_map}, 0.0, np.float32, "score map")


def gripper_maps_at_points(
    angle_maps: np.ndarray, inside: np.ndarray, grid: HeightmapGrid, points_bin: np.ndarray
) -> np.ndarray:
    """(16, N) float32: per-angle (16, S, S) maps of a padded heightmap (`inside` (S, S) marks
    the heightmap's own pixels, laid out by `grid`) at (N, 3) points in the heightmap's bin
    frame; 0 for points outside it."""
    rows, cols = np.nonzero(inside)
    top, left = rows.min(), cols.min()
    uv = np.rint(grid.to_pixel(points_bin[:, :2].astype(np.float64))).astype(np.int64)
    height, width = grid.shape
    on = (uv[:, 0] >= 0) & (uv[:, 0] < width) & (uv[:, 1] >= 0) & (uv[:, 1] < height)
    scores = np.zeros((len(angle_maps), len(points_bin)), np.float32)
    scores[:, on] = angle_maps[:, top + uv[on, 1], left + uv[on, 0]]
    return scores


def fcn_point_method(
    run: Path, folders: list[Path], preprocess: PreprocessConfig | None = None
) -> Method:
    """A trained FCN (its run folder) as a scorer of the sampled points of `folders`' scenes,
    on the preprocessing the compared GCN reads. Each scene's maps are computed once and read
    at all its points, so that every sampling only indexes."""
    config, model = load_fcn(run)
    by_name = {folder.name: folder for folder in folders}
    every_point: dict[str, np.ndarray] = {}

    def all_points(scene: CachedScene) -> np.ndarray:
        folder = by_name[scene.name]
        points_world = transform_points(scene.T_world_bin, scene.points_bin.astype(np.float64))
        if config.effector == "suction":
            score_map, _ = suction_scores(model, folder, config.scale)
            return suction_map_at_points(score_map, load_scene(folder).views, points_world)
        labels = read_labels_spec(folder).gripper
        heightmap = gripper_heightmap(folder)
        points_annotation = transform_points(invert(np.asarray(labels.T_world_bin)), points_world)
        maps = gripper_angle_maps(model, heightmap)
        return gripper_maps_at_points(maps, heightmap.inside, labels.grid, points_annotation)

    def score(scene: CachedScene, sample: np.ndarray) -> np.ndarray:
        if scene.name not in every_point:
            every_point[scene.name] = all_points(scene)
        return every_point[scene.name][..., sample]

    return Method(config.effector, score, preprocess or PreprocessConfig())
