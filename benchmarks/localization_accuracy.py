"""Bin localization on the hard cases of real cells (training.sim.hard_cases), 30 rendered
scenes per condition with fixed seeds, and the fit of the two real scenes. Prints, per
condition, the share localized within 1 cm / 1 degree, refused, wrong with a bin_fit_suspect
warning, imprecise (1-2 cm or 1-2 degrees) without one, silently wrong (off by more than 2 cm
or 2 degrees with no warning), localized right but warned (false alarms), and the
localization's median milliseconds. A flat
surface is fitted under a rough workspace pose (height off by up to 5 cm, tilt by up to 3
degrees), as a cell profile gives it; a divided bin is given as a mesh of its inner surfaces.
Bins get no prior, or with --prior a cell profile's commissioned pose from which the bin has
since moved up to 2 cm and turned up to 2 degrees. Run:

    python benchmarks/localization_accuracy.py [--scenes 30] [--conditions NAME ...] [--prior]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import open3d as o3d
from scipy.spatial.transform import Rotation

from service.core.bin_mesh import BinMesh
from service.core.cell import PosePriorSpec
from service.core.config import SQUARE_BIN_M, LocalizationConfig, PreprocessConfig
from service.core.errors import BinNotFoundError
from service.core.geometry import make_transform, rotation_angle_rad, rotation_z
from service.core.scene import PosePrior, load_scene
from service.perception.localization.mesh_model import load_bin_mesh
from service.perception.pipeline import fuse_views, localize_container
from training.sim.hard_cases import CONDITIONS, hard_case
from training.sim.render import BinGeometry, inner_surface_mesh

REALDATA = Path(__file__).resolve().parents[1].parent / "shared" / "realdata"
OK_MM, OK_DEG = 10.0, 1.0
SILENT_MM, SILENT_DEG = 20.0, 2.0
IN_VIEW = 2 / 3
"""Targets apply to scenes with at least this share of the opening in view."""


def pose_error(
    T: np.ndarray, T_true: np.ndarray, size=(1.0, 0.0), symmetric: bool = True
) -> tuple[float, float]:
    """(mm, degrees), modulo the bin's half-turn symmetry (a quarter turn if square; none for
    a container that is not `symmetric`, as a divided bin)."""
    errors = []
    quarter = abs(size[0] - size[1]) < SQUARE_BIN_M
    for turns in (0,) if not symmetric else (0, 1, 2, 3) if quarter else (0, 2):
        R_true = T_true[:3, :3] @ rotation_z(np.pi / 2 * turns)
        errors.append(
            (
                1000 * float(np.linalg.norm(T[:3, 3] - T_true[:3, 3])),
                float(np.degrees(rotation_angle_rad(T[:3, :3], R_true))),
            )
        )
    return min(errors, key=lambda e: e[1])


def localize(scene, T_prior: np.ndarray | None = None, prior: PosePrior | None = None, mesh=None):
    """(fit or None if refused, milliseconds); a surface is fitted under the pose `T_prior`,
    a bin (or its `mesh`) near the cell's `prior` if one is given."""
    cloud = fuse_views(scene.views, PreprocessConfig().max_range_m)
    surface = scene.container == "surface"
    framed = replace(
        scene,
        T_world_bin=T_prior if surface else None,
        pose_prior=None if surface else prior,
        bin_mesh=mesh,
    )
    start = time.perf_counter()
    try:
        fit = localize_container(cloud, framed, LocalizationConfig())
    except BinNotFoundError:
        fit = None
    return fit, (time.perf_counter() - start) * 1000


def rough_prior(T_true: np.ndarray, seed: int) -> np.ndarray:
    """A workspace pose as a cell profile would give it: right on the surface's xy and yaw,
    its height off by up to 5 cm and its tilt by up to 3 degrees."""
    rng = np.random.default_rng(seed)
    heading = rng.uniform(0, 2 * np.pi)
    rotvec = np.array([np.cos(heading), np.sin(heading), 0.0]) * np.radians(rng.uniform(0, 3))
    tilt = make_transform(Rotation.from_rotvec(rotvec).as_matrix(), np.zeros(3))
    return T_true @ tilt @ make_transform(np.eye(3), [0.0, 0.0, rng.uniform(-0.05, 0.05)])


MOVED_M, TURNED_RAD = 0.02, np.radians(2)
"""How far the bin has drifted from a cell profile's commissioned pose in the --prior runs: a
tote swapped or nudged between refills, within the profile's default window."""


def container_mesh(geometry: BinGeometry, folder: Path) -> BinMesh | None:
    """A divided bin's mesh as a cell profile would name it (written to a PLY file and read
    back, as the server does); None for the others."""
    if geometry.divider is None:
        return None
    path = folder / "container.ply"
    o3d.io.write_triangle_mesh(str(path), inner_surface_mesh(geometry))
    return load_bin_mesh(path)


def bin_prior(T_true: np.ndarray, seed: int) -> PosePrior:
    """The commissioned pose of a cell whose bin has since moved up to MOVED_M horizontally and
    turned up to TURNED_RAD, with the profile's default window."""
    rng = np.random.default_rng([seed, 1])
    heading = rng.uniform(0, 2 * np.pi)
    shift = MOVED_M * np.sqrt(rng.uniform()) * np.array([np.cos(heading), np.sin(heading), 0])
    turn = rotation_z(rng.uniform(-TURNED_RAD, TURNED_RAD))
    window = PosePriorSpec.model_fields
    return PosePrior(
        T_world_bin=make_transform(turn @ T_true[:3, :3], T_true[:3, 3] + shift),
        window_m=window["window_m"].default,
        window_rad=window["window_rad"].default,
    )


def outcome(fit, T_true: np.ndarray, size, symmetric: bool = True) -> tuple[str, float, float]:
    if fit is None:
        return "refused", np.nan, np.nan
    mm, deg = pose_error(fit.T_world_bin, T_true, size, symmetric)
    if mm <= OK_MM and deg <= OK_DEG:
        return "localized", mm, deg
    if fit.suspect:
        return "wrong, warned", mm, deg
    if mm <= SILENT_MM and deg <= SILENT_DEG:
        return "imprecise", mm, deg
    return "SILENTLY WRONG", mm, deg


KINDS = ("localized", "refused", "wrong, warned", "imprecise", "SILENTLY WRONG")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=30, help="scenes per condition (30)")
    parser.add_argument("--conditions", nargs="*", default=list(CONDITIONS), help="subset")
    parser.add_argument(
        "--prior",
        action="store_true",
        help="give each bin a cell profile's prior: the true pose moved up to 2 cm, turned up "
        "to 2 degrees",
    )
    args = parser.parse_args()

    print(
        "| condition | scenes (>= 2/3 in view) | localized <= 1 cm / 1 deg | refused | "
        "wrong, warned | imprecise, unwarned | silently wrong | localized but warned | "
        "median error of localized | localization ms (median) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    scratch = tempfile.mkdtemp()
    for name in args.conditions:
        counts = dict.fromkeys(KINDS, 0)
        in_view, in_view_ok, errors, ms, notes, alarms = 0, 0, [], [], [], 0
        for seed in range(args.scenes):
            rendered = hard_case(name, seed)
            cell = bin_prior(rendered.T_world_bin, seed) if args.prior else None
            mesh = container_mesh(rendered.geometry, Path(scratch))
            fit, elapsed = localize(
                rendered.scene, rough_prior(rendered.T_world_bin, seed), cell, mesh
            )
            ms.append(elapsed)
            kind, mm, deg = outcome(
                fit, rendered.T_world_bin, rendered.scene.bin_size_m, mesh is None
            )
            counts[kind] += 1
            seen = rendered.opening_in_view >= IN_VIEW
            in_view += seen
            in_view_ok += seen and kind == "localized"
            if kind == "localized":
                errors.append((mm, deg))
                alarms += fit.suspect
            elif kind != "refused":
                notes.append(f"seed {seed}: {mm:.0f} mm / {deg:.1f} deg")
        n = args.scenes
        share = f"{counts['localized'] / n:.0%}"
        mm, deg = np.median(errors, axis=0) if errors else (np.nan, np.nan)
        median = f"{mm:.1f} mm / {deg:.2f} deg" if errors else "-"
        print(
            f"| {name} | {n} ({in_view}) | {share} ({in_view_ok / max(in_view, 1):.0%} of those in "
            f"view) | "
            + " | ".join(f"{counts[k] / n:.0%}" for k in KINDS[1:])
            + f" | {alarms / n:.0%} | {median} | {np.median(ms):.0f} |"
        )
        if notes:
            print(f"|  ↳ not localized: {'; '.join(notes)} ||||||||||")
    for folder in ("arc-twocam", "arc-suction"):
        if (REALDATA / folder).is_dir():
            scene = load_scene(REALDATA / folder)
            fit, elapsed = localize(scene)
            if fit is None:
                print(f"{folder}: refused")
                continue
            parts = ", ".join(f"{k} {v:.2f}" for k, v in fit.part_quality.items())
            print(
                f"{folder}: confidence {fit.confidence:.2f}{' (suspect)' if fit.suspect else ''}, "
                f"parts {parts}, size {' x '.join(f'{s:.3f}' for s in fit.size_m)} m, "
                f"{elapsed:.0f} ms"
            )


if __name__ == "__main__":
    main()
