"""Bin localization on the hard cases of real cells (training.sim.hard_cases), 30 rendered
scenes per condition with fixed seeds, and the fit of the two real scenes. Prints, per
condition, the share localized within 1 cm / 1 degree, refused, wrong with a bin_fit_suspect
warning, imprecise (1-2 cm or 1-2 degrees) without one, and silently wrong (off by more than
2 cm or 2 degrees with no warning), and the localization's median milliseconds. A flat
surface is fitted under a rough workspace pose (height off by up to 5 cm, tilt by up to 3
degrees), as a cell profile gives it; bins get no prior. Run:

    python benchmarks/localization_accuracy.py [--scenes 30] [--conditions NAME ...]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from service.core.config import LocalizationConfig, PreprocessConfig
from service.core.errors import BinNotFoundError
from service.core.geometry import make_transform, rotation_angle_rad, rotation_z
from service.core.scene import load_scene
from service.perception.localization.localize import localize_bin
from service.perception.localization.surface import localize_surface
from service.perception.pipeline import fuse_views
from training.sim.hard_cases import CONDITIONS, hard_case

REALDATA = Path(__file__).resolve().parents[1].parent / "shared" / "realdata"
OK_MM, OK_DEG = 10.0, 1.0
SILENT_MM, SILENT_DEG = 20.0, 2.0
IN_VIEW = 2 / 3
"""Targets apply to scenes with at least this share of the opening in view."""


SQUARE_M = 0.02
"""A bin whose length and width differ by less than this is square to the robot: its pose is
judged modulo a quarter turn (both placements lie within the rival distance)."""


def pose_error(T: np.ndarray, T_true: np.ndarray, size=(1.0, 0.0)) -> tuple[float, float]:
    """(mm, degrees), modulo the bin's half-turn symmetry (a quarter turn if square)."""
    errors = []
    quarter = abs(size[0] - size[1]) < SQUARE_M
    for turns in (0, 1, 2, 3) if quarter else (0, 2):
        R_true = T_true[:3, :3] @ rotation_z(np.pi / 2 * turns)
        errors.append(
            (
                1000 * float(np.linalg.norm(T[:3, 3] - T_true[:3, 3])),
                float(np.degrees(rotation_angle_rad(T[:3, :3], R_true))),
            )
        )
    return min(errors, key=lambda e: e[1])


def localize(scene, T_prior: np.ndarray | None = None):
    """(fit or None if refused, milliseconds); a surface is fitted under the pose prior."""
    cloud = fuse_views(scene.views, PreprocessConfig().max_range_m)
    start = time.perf_counter()
    try:
        if scene.container == "surface":
            fit = localize_surface(
                cloud.points, scene.views, scene.bin_size_m, T_prior, LocalizationConfig()
            )
        else:
            fit = localize_bin(cloud.points, cloud.view_ids, scene.views, scene.bin_size_m)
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


def outcome(fit, T_true: np.ndarray, size) -> tuple[str, float, float]:
    if fit is None:
        return "refused", np.nan, np.nan
    mm, deg = pose_error(fit.T_world_bin, T_true, size)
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
    args = parser.parse_args()

    print(
        "| condition | scenes (>= 2/3 in view) | localized <= 1 cm / 1 deg | refused | "
        "wrong, warned | imprecise, unwarned | silently wrong | median error of localized | "
        "localization ms (median) |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for name in args.conditions:
        counts = dict.fromkeys(KINDS, 0)
        in_view, in_view_ok, errors, ms, notes = 0, 0, [], [], []
        for seed in range(args.scenes):
            rendered = hard_case(name, seed)
            prior = rough_prior(rendered.T_world_bin, seed)
            fit, elapsed = localize(rendered.scene, prior)
            ms.append(elapsed)
            kind, mm, deg = outcome(fit, rendered.T_world_bin, rendered.scene.bin_size_m)
            counts[kind] += 1
            seen = rendered.opening_in_view >= IN_VIEW
            in_view += seen
            in_view_ok += seen and kind == "localized"
            if kind == "localized":
                errors.append((mm, deg))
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
            + f" | {median} | {np.median(ms):.0f} |"
        )
        if notes:
            print(f"|  ↳ not localized: {'; '.join(notes)} |||||||||")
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
