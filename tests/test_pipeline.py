"""Pipeline stages: back-projection, fusion, cropping, sampling, features, end to end."""

from __future__ import annotations

import numpy as np
import pytest

from service.core.config import PipelineConfig
from service.core.errors import BinNotFoundError
from service.core.geometry import invert, make_transform, transform_points
from service.core.scene import Scene, View, load_scene, sample_scene_dir
from service.perception.pipeline import depth_to_points, fuse_views, preprocess, sample_indices


def make_view(depth: np.ndarray, T_world_camera=None) -> View:
    h, w = depth.shape
    K = np.array([[100.0, 0, w / 2], [0, 100.0, h / 2], [0, 0, 1]])
    color = np.full((h, w, 3), 255, np.uint8)
    return View(
        color=color,
        depth_m=depth.astype(np.float32),
        K=K,
        T_world_camera=np.eye(4) if T_world_camera is None else T_world_camera,
    )


def test_depth_to_points_back_projects_and_drops_invalid_readings():
    depth = np.full((4, 6), 2.0)
    depth[0, 0], depth[0, 1], depth[0, 2], depth[0, 3], depth[0, 4] = 0, np.nan, np.inf, -1, 9
    T = make_transform(np.eye(3), np.array([1.0, 2.0, 3.0]))
    points, colors = depth_to_points(make_view(depth, T), max_range_m=4.0)
    assert len(points) == 24 - 5
    # pixel (row 2, col 3) is the principal point: straight ahead at 2 m
    np.testing.assert_allclose(points, transform_points(T, transform_points(invert(T), points)))
    assert np.any(np.all(np.isclose(points, [1.0, 2.0, 5.0]), axis=1))
    assert colors.max() == 1.0 and colors.dtype == np.float32


def test_fusion_concatenates_views_with_their_ids():
    views = [make_view(np.full((4, 4), 1.0)), make_view(np.full((4, 4), 2.0))]
    cloud = fuse_views(views, 4.0)
    assert len(cloud.points) == 32
    np.testing.assert_array_equal(np.bincount(cloud.view_ids), [16, 16])


def test_sampling_is_seeded_and_says_when_it_repeats():
    a, replaced = sample_indices(10000, 8192, seed=4)
    b, _ = sample_indices(10000, 8192, seed=4)
    assert not replaced and len(set(a.tolist())) == 8192
    np.testing.assert_array_equal(a, b)
    c, replaced = sample_indices(100, 8192, seed=4)
    assert replaced and c.max() < 100


@pytest.fixture(scope="module")
def sample_result():
    return preprocess(load_scene(sample_scene_dir()), PipelineConfig(num_points=8192))


def test_preprocess_sample_scene(sample_result):
    r = sample_result
    L, W, _ = r.bin_size_m
    p = r.points_bin
    assert np.all(np.abs(p[:, 0]) <= L / 2) and np.all(np.abs(p[:, 1]) <= W / 2)
    assert p[:, 2].min() > -0.01
    assert list(r.num_points) == ["points", "crop", "voxel", "outliers"]
    counts = list(r.num_points.values())
    assert counts == sorted(counts, reverse=True)
    assert set(r.timings_ms) == {
        "points",
        "localize",
        "crop",
        "voxel",
        "outliers",
        "normals",
        "sample",
        "total",
    }
    assert not r.sampled_with_replacement


def test_features(sample_result):
    from service.grasping.inference import GRIPPER_FEATURES, SUCTION_FEATURES, point_features

    r = sample_result
    cloud = r.points_bin[r.sample], r.colors[r.sample], r.normals_bin[r.sample]
    suction = point_features(*cloud, SUCTION_FEATURES)
    gripper = point_features(*cloud, GRIPPER_FEATURES)
    assert suction.shape == (8192, 9) and gripper.shape == (8192, 6)
    assert suction.dtype == np.float32
    np.testing.assert_array_equal(suction[:, :6], gripper)
    assert suction[:, 3:6].min() >= 0.0 and suction[:, 3:6].max() <= 1.0
    np.testing.assert_allclose(np.linalg.norm(suction[:, 6:9], axis=1), 1.0, atol=1e-4)
    floor = suction[:, 2] < 0.005
    assert floor.sum() > 100
    assert np.median(suction[floor, 8]) > 0.99  # floor normals point up


def test_voxel_grid_is_two_millimetres(sample_result):
    from scipy.spatial import cKDTree

    distances, _ = cKDTree(sample_result.points_bin).query(sample_result.points_bin, k=2)
    assert np.median(distances[:, 1]) >= 0.0015


def test_given_bin_pose_skips_localization(rendered):
    r = rendered(5)
    scene = Scene(views=r.scene.views, bin_size_m=r.scene.bin_size_m, T_world_bin=r.T_world_bin)
    result = preprocess(scene, PipelineConfig(num_points=512))
    assert result.bin_fit is None and result.timings_ms["localize"] < 5
    np.testing.assert_array_equal(result.T_world_bin, r.T_world_bin)


def test_given_bin_pose_with_size_unknown_measures_it(rendered):
    r = rendered(5)
    scene = Scene(views=r.scene.views, T_world_bin=r.T_world_bin)
    result = preprocess(scene, PipelineConfig(num_points=512))
    np.testing.assert_allclose(result.bin_size_m, (0.6, 0.4, 0.23), atol=0.02)
    assert any("measured" in w for w in result.warnings)
    assert result.bin_size_measured == (True, True, True)


def test_two_rendered_views_fuse_in_the_bin_frame(rendered):
    r = rendered(11, num_views=2)
    result = preprocess(r.scene, PipelineConfig(num_points=1024))
    assert result.num_points["points"] > 1.5 * 640 * 480 * 0.5
    error = np.linalg.norm(result.T_world_bin[:3, 3] - r.T_world_bin[:3, 3])
    assert error < 0.005


def test_too_few_points_sample_with_replacement(rendered):
    r = rendered(5)
    result = preprocess(r.scene, PipelineConfig(num_points=200_000))
    assert result.sampled_with_replacement
    assert any("with replacement" in w for w in result.warnings)


@pytest.mark.parametrize("fill", [0.0, np.nan, np.inf])
def test_depth_without_readings_is_a_clear_error(rendered, fill):
    view = rendered(5).scene.views[0]
    empty = View(
        color=view.color,
        depth_m=np.full_like(view.depth_m, fill),
        K=view.K,
        T_world_camera=view.T_world_camera,
    )
    with pytest.raises(BinNotFoundError, match="show almost nothing"):
        preprocess(Scene(views=[empty], bin_size_m=(0.6, 0.4, 0.23)))
