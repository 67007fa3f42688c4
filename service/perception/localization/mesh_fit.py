"""Localization of a container given as a mesh (odd bins, compartments): from a cell's
commissioned pose by ICP when that fit is sure, else a global registration (FPFH features
matched by RANSAC, open3d) refined by ICP; judged against the depth images like the box model,
with the same confidence, refusals and bin_fit_suspect warnings."""

from __future__ import annotations

import numpy as np
import open3d as o3d

from service.core.bin_mesh import BinMesh
from service.core.config import LocalizationConfig
from service.core.deadline import Checkpoint, no_deadline
from service.core.errors import BinNotFoundError
from service.core.geometry import invert, make_transform, rotation_z, transform_points
from service.core.scene import PosePrior, View
from service.perception.localization.bin_model import BinModel
from service.perception.localization.localize import (
    BinFit,
    Hypothesis,
    answer,
    judge,
    within_window,
)
from service.perception.localization.mesh_model import mesh_model
from service.perception.localization.quality import judge_model
from service.perception.localization.refine import icp_to_model, model_target
from service.perception.pointcloud import nearby_normals, voxel_downsample

Size = tuple[float, float, float]
QUARTER_TURNS = [make_transform(rotation_z(k * np.pi / 2), np.zeros(3)) for k in range(4)]
"""Each registration is also refined turned about the container's vertical: features of a
box-like container match turned as readily as not, and the judge tells them apart."""


def localize_mesh(
    points_world: np.ndarray,
    view_ids: np.ndarray,
    views: list[View],
    mesh: BinMesh,
    config: LocalizationConfig | None = None,
    prior: PosePrior | None = None,
    checkpoint: Checkpoint = no_deadline,
) -> BinFit:
    """Find `T_world_bin` of a mesh container in a fused cloud (points_world (N, 3) metres,
    view_ids (N,) into `views`); only a placement within a cell's `prior` window is an
    answer. Raises BinNotFoundError when nothing fits well enough; `checkpoint` is passed
    before each hypothesis is refined."""
    config = config or LocalizationConfig()
    stricter = max(config.suspect_confidence, config.mesh.suspect_confidence)
    config = config.model_copy(update={"suspect_confidence": stricter})
    model = mesh_model(mesh, config.mesh)
    size = mesh.size_m
    if prior is not None:
        near = _refine(points_world, view_ids, views, model, prior.T_world_bin, size, config, True)
        sure = near.confidence >= config.suspect_confidence and not near.doubts
        if sure and within_window(near.T_world_bin, prior, size):
            return answer(near, near.doubts, views, config)
    fits = []
    for T_first in _register(points_world, view_ids, views, mesh, size, config, prior):
        for turn in QUARTER_TURNS:
            checkpoint("localize")
            fits.append(
                _refine(points_world, view_ids, views, model, T_first @ turn, size, config, False)
            )
    fit = max(fits, key=lambda f: f.confidence)
    if prior is not None and not within_window(fit.T_world_bin, prior, size):
        raise BinNotFoundError(
            f"the container of {mesh.source} is not found within the cell profile's window "
            "(moved, or out of view): check the cell with `graspd cell check`"
        )
    return answer(fit, fit.doubts, views, config)


def _register(
    points_world: np.ndarray,
    view_ids: np.ndarray,
    views: list[View],
    mesh: BinMesh,
    size: Size,
    config: LocalizationConfig,
    prior: PosePrior | None,
) -> list[np.ndarray]:
    """First T_world_bin guesses by global registration: FPFH features of the mesh's samples and of
    the data (near the prior's window when there is one), matched by RANSAC."""
    c = config.mesh
    if prior is not None:
        margin = prior.window_m + c.near_margin_m
        points_world, view_ids = _in_box(points_world, view_ids, prior.T_world_bin, size, margin)
    centres = np.array([v.T_world_camera[:3, 3] for v in views])
    data = voxel_downsample(points_world, c.voxel_m, view_ids=view_ids)
    if len(data.points) < 50:
        raise BinNotFoundError(
            f"bin not found: only {len(data.points)} points where the container of "
            f"{mesh.source} should be"
        )
    data_normals = nearby_normals(data.points, c.normal_radius_m, 30, centres[data.view_ids])
    model = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(mesh.points))
    model.normals = o3d.utility.Vector3dVector(mesh.normals)
    model = model.voxel_down_sample(c.voxel_m)
    model.normalize_normals()
    target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(data.points))
    target.normals = o3d.utility.Vector3dVector(data_normals)
    search = o3d.geometry.KDTreeSearchParamHybrid(
        radius=c.feature_radius_m, max_nn=c.feature_max_nn
    )
    features = [o3d.pipelines.registration.compute_fpfh_feature(p, search) for p in (model, target)]
    registration = o3d.pipelines.registration
    firsts = []
    for run in range(c.ransac_runs):
        o3d.utility.random.seed(c.seed + run)
        with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
            result = registration.registration_ransac_based_on_feature_matching(
                model,
                target,
                features[0],
                features[1],
                True,
                c.ransac_distance_m,
                registration.TransformationEstimationPointToPoint(False),
                3,
                [
                    registration.CorrespondenceCheckerBasedOnEdgeLength(c.edge_length_ratio),
                    registration.CorrespondenceCheckerBasedOnDistance(c.ransac_distance_m),
                ],
                registration.RANSACConvergenceCriteria(c.ransac_iterations, c.ransac_confidence),
            )
        if len(result.correspondence_set) >= 3:
            firsts.append(np.asarray(result.transformation))
    if not firsts:
        raise BinNotFoundError(f"bin not found: nothing in view matches {mesh.source}")
    return firsts


def _refine(
    points_world: np.ndarray,
    view_ids: np.ndarray,
    views: list[View],
    model: BinModel,
    T_world_bin: np.ndarray,
    size: Size,
    config: LocalizationConfig,
    from_prior: bool,
) -> Hypothesis:
    """ICP of the mesh's samples from a first pose (twice from a prior, as for a box), on a
    seeded sample of the data in the container, then the fit judged."""
    stride = config.mesh.fit_stride
    near_points, near_ids = _in_box(
        points_world[::stride], view_ids[::stride], T_world_bin, size, config.mesh.near_margin_m
    )
    centres = np.array([v.T_world_camera[:3, 3] for v in views])
    fine = voxel_downsample(near_points, config.fine_voxel_m, view_ids=near_ids)
    rng = np.random.default_rng(config.mesh.seed)
    keep = np.arange(len(fine.points))
    if len(keep) > config.mesh.icp_max_points:
        keep = np.sort(rng.choice(keep, config.mesh.icp_max_points, replace=False))
    points = fine.points[keep]
    normals = nearby_normals(
        points, config.refine.normal_radius_m, config.refine.normal_neighbors,
        centres[fine.view_ids[keep]],
    )  # fmt: skip
    for k in range(config.prior_passes if from_prior else 1):
        target = model_target(points, normals, T_world_bin, model, config)
        distances = config.refine.icp_distances_m[1 if k else 0 :]
        T_world_bin = icp_to_model(T_world_bin, model, points[target], config, distances)
    check = judge_model(T_world_bin, model, views, config)
    confidence, doubts = judge(check, config)
    return Hypothesis(T_world_bin, size, 0.0, (False, False, False), check, [], confidence, doubts)


def _in_box(
    points_world: np.ndarray,
    view_ids: np.ndarray,
    T_world_bin: np.ndarray,
    size: Size,
    margin_m: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The points (and their view ids) within `margin_m` of the container's box at a pose."""
    L, W, H = size
    p = transform_points(invert(T_world_bin), points_world)
    inside = (
        (np.abs(p[:, 0]) < L / 2 + margin_m)
        & (np.abs(p[:, 1]) < W / 2 + margin_m)
        & (p[:, 2] > -margin_m)
        & (p[:, 2] < H + margin_m)
    )
    return points_world[inside], view_ids[inside]
