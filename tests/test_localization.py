"""Bin localization on rendered scenes with known truth: accuracy, measurement, clear refusals."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from service.core.config import LocalizationConfig
from service.core.errors import BinNotFoundError
from service.core.geometry import rotation_angle_rad, rotation_z
from service.perception.localization.localize import localize_bin
from service.perception.pipeline import fuse_views
from training.sim.render import BinGeometry


def pose_error(T: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """(metres, degrees) between two bin poses, modulo the bin's 180-degree symmetry."""
    errors = []
    for turns in (0, 1):
        R_true = T_true[:3, :3] @ rotation_z(np.pi * turns)
        errors.append(
            (
                float(np.linalg.norm(T[:3, 3] - T_true[:3, 3])),
                float(np.degrees(rotation_angle_rad(T[:3, :3], R_true))),
            )
        )
    return min(errors, key=lambda e: e[1])


def localize(rendered_scene, size=None, config=None):
    scene = rendered_scene.scene
    cloud = fuse_views(scene.views, 4.0)
    return localize_bin(
        cloud.points,
        cloud.view_ids,
        scene.views,
        scene.bin_size_m if size is None else size,
        config,
    )


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(20))
def test_localization_accuracy_over_random_cameras(rendered, seed):
    """Cameras tilted up to 30 degrees, 0.8-1.5 m away, structured-light noise and dropouts;
    even seeds give no extrinsics (world = camera frame)."""
    r = rendered(seed, world_is_camera=seed % 2 == 0)
    fit = localize(r)
    metres, degrees = pose_error(fit.T_world_bin, r.T_world_bin)
    assert metres <= 0.003 and degrees <= 0.5, (metres, degrees)
    assert fit.fit_quality > 0.8
    z = fit.T_world_bin[:3, 2]
    assert z @ r.T_world_bin[:3, 2] > 0.99  # up, out of the bin


def test_bin_frame_convention(rendered):
    fit = localize(rendered(3))
    R = fit.T_world_bin[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
    assert np.linalg.det(R) > 0
    assert R[0, 0] >= 0  # x chosen along world +x, fixing the 180-degree symmetry


@pytest.mark.parametrize("seed", [1, 4])
def test_unknown_size_is_measured(rendered, seed):
    r = rendered(seed)
    fit = localize(r, size=(None, None, None))
    assert fit.measured == (True, True, True)
    np.testing.assert_allclose(fit.size_m, (0.6, 0.4, 0.23), atol=0.01)
    metres, degrees = pose_error(fit.T_world_bin, r.T_world_bin)
    assert metres <= 0.006 and degrees <= 0.5


def test_other_bin_geometry(rendered):
    """A smaller bin with 5 mm walls, its rim width configured to match."""
    geometry = BinGeometry(length_m=0.45, width_m=0.3, height_m=0.15, wall_m=0.005)
    r = rendered(8, geometry=geometry)
    fit = localize(r, config=LocalizationConfig(rim_width_m=0.005))
    metres, degrees = pose_error(fit.T_world_bin, r.T_world_bin)
    assert metres <= 0.003 and degrees <= 0.5


def test_no_bin_is_a_clear_error(rendered):
    r = rendered(2, with_bin=False)
    with pytest.raises(BinNotFoundError, match="bin not found"):
        localize(r)


@pytest.mark.parametrize(
    "size,expected",
    [
        ((0.45, 0.3, 0.23), "the rim found encloses an opening"),
        ((0.8, 0.55, 0.23), "the rim found encloses an opening"),
        ((0.6, 0.4, 0.12), "leaves its floor off the data"),
    ],
)
def test_wrong_bin_size_is_a_clear_error(rendered, size, expected):
    """Refused, or answered as suspect with a bin_fit_suspect warning saying why."""
    try:
        fit = localize(rendered(4), size=size)
    except BinNotFoundError as error:
        assert expected in str(error) or "confidence" in str(error)
        return
    assert fit.suspect and fit.warnings[0].startswith("bin_fit_suspect")


def test_a_miscalibrated_view_is_reported(rendered):
    r = rendered(11, num_views=2)
    assert not any("disagrees" in w for w in localize(r).warnings)
    shifted = r.scene.views[1].T_world_camera.copy()
    shifted[:3, 3] += [0.0, 0.0, 0.06]
    views = [r.scene.views[0], replace(r.scene.views[1], T_world_camera=shifted)]
    cloud = fuse_views(views, 4.0)
    fit = localize_bin(cloud.points, cloud.view_ids, views, r.scene.bin_size_m)
    assert any(w.startswith("the views disagree") and "camera_to_world" in w for w in fit.warnings)


def test_the_shared_fine_cloud_holds_each_hypothesis_own_voxels(rendered):
    """Every hypothesis fits to one fine cloud made for all of them: each voxel whose points
    all lie near one hypothesis's model is the voxel it would have made from its own data
    alone (only voxels at the edge of its region see the data beyond it)."""
    from service.perception.localization.localize import FirstPose, _near_margin, fine_cloud
    from service.perception.localization.refine import near_model
    from service.perception.pointcloud import voxel_downsample

    r = rendered(4)
    scene, config = r.scene, LocalizationConfig()
    cloud = fuse_views(scene.views, 4.0)
    size = scene.bin_size_m
    lower = r.T_world_bin.copy()  # its band reaches down the inner walls, the true pose's not
    lower[:3, 3] -= 0.08 * r.T_world_bin[:3, 2]
    firsts = [FirstPose(T, size, (False, False, False)) for T in (r.T_world_bin, lower)]
    shared = fine_cloud(cloud.points, cloud.view_ids, scene.views, firsts, config)
    assert len(shared.points) == len(shared.normals)
    found = {tuple(p) for p in shared.points}
    keys = np.floor(cloud.points / config.fine_voxel_m).astype(np.int64)
    group = np.unique(keys, axis=0, return_inverse=True)[1].ravel()
    for first in firsts:
        margin, band = _near_margin(first, config), config.model.wall_band_m
        near = near_model(cloud.points, first.T_world_bin, size, margin, band)
        whole = np.bincount(group, weights=~near) == 0  # voxels with no point outside `near`
        own = voxel_downsample(cloud.points[near & whole[group]], config.fine_voxel_m)
        assert len(own.points) > 500
        assert all(tuple(p) in found for p in own.points)


def test_the_rim_search_ring_share_counts_what_a_cell_by_cell_count_does():
    """_ring_share reads box sums as slices of an edge-padded integral image; near the grid's
    edges the boxes are cut off, and the share is still over the whole ring's cell count."""
    from service.perception.localization.search import _integral, _ring_share

    rng = np.random.default_rng(11)
    mask = rng.random((23, 31)) < 0.4
    grid_m, reach = 0.01, 9
    inner, outer = np.array([0.03, 0.05]), np.array([0.06, 0.085])
    share = _ring_share(_integral(mask, reach), reach, inner, outer, grid_m)
    ri, ro = np.round(inner / grid_m).astype(int), np.round(outer / grid_m).astype(int)
    ring_cells = (2 * ro[0] + 1) * (2 * ro[1] + 1) - (2 * ri[0] + 1) * (2 * ri[1] + 1)
    expected = np.zeros(mask.shape)
    for i in range(mask.shape[0]):
        for j in range(mask.shape[1]):
            di, dj = np.abs(np.arange(mask.shape[0]) - i), np.abs(np.arange(mask.shape[1]) - j)
            in_outer = (di[:, None] <= ro[0]) & (dj[None, :] <= ro[1])
            in_inner = (di[:, None] <= ri[0]) & (dj[None, :] <= ri[1])
            expected[i, j] = (mask & in_outer & ~in_inner).sum() / ring_cells
    assert np.array_equal(share, expected)


def test_no_ring_share_exceeds_the_bound_the_rim_scan_skips_heights_by():
    """rim_matches skips a height whose set cells over the ring's cells cannot pass the least
    share; that is only exact if no centre's share, edges included, is ever above it."""
    from service.perception.localization.search import _integral, _ring_cells, _ring_share

    rng = np.random.default_rng(12)
    grid_m, reach = 0.01, 12
    for density in (0.002, 0.02, 0.3):
        mask = rng.random((40, 57)) < density
        for inner, outer in [((0.05, 0.09), (0.07, 0.11)), ((0.0, 0.0), (0.1, 0.03))]:
            inner, outer = np.array(inner), np.array(outer)
            share = _ring_share(_integral(mask, reach), reach, inner, outer, grid_m)
            assert share.max() <= mask.sum() / _ring_cells(inner, outer, grid_m)
            assert share.max() > 0 or not mask.any()
