"""A container's mesh (STL, OBJ or PLY of its inner surfaces, bin frame, metres) read and
sampled into the points localization registers, and those points as a model whose parts the
fit is judged by."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import open3d as o3d

from service.core.bin_mesh import BinMesh
from service.core.config import MeshConfig
from service.core.errors import CellProfileError
from service.perception.localization.bin_model import FLOOR, WALL, BinModel

MAX_MESH_SIZE_M = 5.0
"""A container larger than this is not a bin in a robot cell: a mesh in millimetres, most
likely."""


def load_bin_mesh(path: Path, config: MeshConfig | None = None) -> BinMesh:
    """Read a mesh file and sample its surfaces; CellProfileError saying what is wrong. The
    normals are the triangles' (their winding), turned all together if the floor faces down:
    the inner faces of a solid bin's CAD model face into the container, as needed."""
    config = config or MeshConfig()
    if not path.is_file():
        raise CellProfileError(f"{path}: mesh file not found")
    mesh = o3d.io.read_triangle_mesh(str(path))
    vertices = np.asarray(mesh.vertices)
    if len(mesh.triangles) == 0 or not np.isfinite(vertices).all():
        raise CellProfileError(f"{path}: not a readable triangle mesh (STL, OBJ or PLY)")
    extent = vertices.max(axis=0) - vertices.min(axis=0)
    if extent.max() > MAX_MESH_SIZE_M:
        raise CellProfileError(
            f"{path}: spans {extent.max():g} units; expected metres (a mesh in millimetres?)"
        )
    count = int(min(mesh.get_surface_area() / config.spacing_m**2, config.max_points))
    if count < 100:
        raise CellProfileError(f"{path}: its surfaces are too small to localize by")
    mesh.compute_triangle_normals()
    o3d.utility.random.seed(config.seed)
    cloud = mesh.sample_points_uniformly(count, use_triangle_normal=True)
    points, normals = np.asarray(cloud.points), np.asarray(cloud.normals)
    low = points[:, 2] < points[:, 2].min() + config.floor_band_m
    if np.mean(normals[low, 2]) < 0:
        normals = -normals
    return BinMesh(points=points, normals=normals, source=str(path))


def mesh_model(mesh: BinMesh, config: MeshConfig) -> BinModel:
    """The mesh's samples as a model: up-facing ones are floor (where parts rest), the rest
    walls."""
    up = mesh.normals[:, 2] > config.floor_min_normal_cos
    return BinModel(
        points=mesh.points,
        normals=mesh.normals,
        part=np.where(up, FLOOR, WALL),
        station=np.full(len(mesh.points), -1),
    )
