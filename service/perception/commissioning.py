"""Commissioning a cell from one scene: the bin's fit without any prior, and the cell profile
it gives (cameras, container with the measured size, the fitted pose as the prior). Shared by
`graspd cell init` and the console's commissioning page."""

from __future__ import annotations

from dataclasses import replace
from datetime import UTC, datetime

import numpy as np

from service.core.bin_mesh import BinMesh
from service.core.cell import CellProfile, Commissioning, PosePriorSpec
from service.core.config import LocalizationConfig, PreprocessConfig
from service.core.scene import BinSpec, Scene, SceneSpec
from service.perception.localization.localize import BinFit
from service.perception.pipeline import fuse_views, localize_container

POSE_DECIMALS = 6
"""The commissioned pose is written to 1 micrometre and 1e-6: exact enough, and readable."""


def unaided_fit(scene: Scene, mesh: BinMesh | None = None) -> BinFit:
    """The fit of a scene's container (its mesh, if given), without a prior."""
    cloud = fuse_views(scene.views, PreprocessConfig().max_range_m)
    unaided = replace(scene, T_world_bin=None, pose_prior=None, bin_mesh=mesh)
    return localize_container(cloud, unaided, LocalizationConfig())


def rounded_pose(T: np.ndarray) -> list[list[float]]:
    return np.round(T, POSE_DECIMALS).tolist()


def commissioned_profile(
    spec: SceneSpec,
    fit: BinFit,
    source: str,
    fixed: bool = False,
    window_m: float | None = None,
    mesh: str | None = None,
) -> CellProfile:
    """The profile of a cell commissioned from the scene `spec` (read from `source`) and
    its fit."""
    length, width, height = (round(float(s), 4) for s in fit.size_m)
    given = spec.bin or BinSpec()
    window = {} if window_m is None else {"window_m": window_m}
    return CellProfile(
        format="cell/v1",
        depth_unit_m=spec.depth_unit_m,
        cameras=spec.views,
        container=BinSpec(kind=given.kind, length_m=length, width_m=width, height_m=height),
        mesh=mesh,
        pose=PosePriorSpec(T_world_bin=rounded_pose(fit.T_world_bin), fixed=fixed, **window),
        commissioning=Commissioning(
            scene=source,
            date=datetime.now(UTC).isoformat(timespec="seconds"),
            confidence=round(fit.confidence, 4),
        ),
    )
