"""Localization accuracy and fit quality on rendered scenes with known truth, and the fit
quality of the real scenes. Prints the figures the README quotes. Run:

    python benchmarks/localization_accuracy.py [--scenes 20]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from service.core.config import LocalizationConfig, PreprocessConfig
from service.core.errors import BinNotFoundError
from service.core.geometry import rotation_angle_rad, rotation_z
from service.core.scene import load_scene
from service.perception.localization.localize import localize_bin
from service.perception.pipeline import fuse_views
from training.sim.render import BinGeometry, DepthNoise, render_bin_scene

REALDATA = Path(__file__).resolve().parents[1].parent / "shared" / "realdata"
ACCEPT_ALL = LocalizationConfig(min_fit_quality=0.0)
HARDER = {
    "20 parts": {"num_objects": 20},
    "25 parts, 2.5x noise, 5% dropouts": {
        "num_objects": 25,
        "noise": DepthNoise(sigma_m_at_1m=0.002, dropout=0.05),
    },
    "0.8 x 0.5 x 0.3 m bin, 2 cm walls": {"geometry": BinGeometry(0.8, 0.5, 0.3, 0.02)},
    "0.3 x 0.2 x 0.12 m bin, 4 mm walls": {"geometry": BinGeometry(0.3, 0.2, 0.12, 0.004)},
}


def pose_error(T: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """(mm, degrees), modulo the bin's 180-degree symmetry."""
    errors = []
    for turns in (0, 1):
        R_true = T_true[:3, :3] @ rotation_z(np.pi * turns)
        errors.append(
            (
                1000 * float(np.linalg.norm(T[:3, 3] - T_true[:3, 3])),
                float(np.degrees(rotation_angle_rad(T[:3, :3], R_true))),
            )
        )
    return min(errors, key=lambda e: e[1])


def fit(scene, size, config=ACCEPT_ALL):
    cloud = fuse_views(scene.views, PreprocessConfig().max_range_m)
    return localize_bin(cloud.points, cloud.view_ids, scene.views, size, config)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=20, help="rendered scenes (default 20)")
    args = parser.parse_args()

    errors, worst_parts, low_height, refused = [], [], [], []
    for seed in range(args.scenes):
        rendered = render_bin_scene(seed, world_is_camera=seed % 2 == 0)
        try:
            result = fit(rendered.scene, rendered.scene.bin_size_m, LocalizationConfig())
        except BinNotFoundError:
            refused.append(seed)
            continue
        mm, deg = pose_error(result.T_world_bin, rendered.T_world_bin)
        errors.append((mm, deg))
        worst_parts.append(result.fit_quality)
        try:
            wrong = fit(rendered.scene, (0.6, 0.4, 0.12))
            low_height.append(wrong.part_quality.get("floor", float("nan")))
        except BinNotFoundError:
            low_height.append(0.0)
    mm, deg = np.array(errors).T
    print(
        f"rendered, {args.scenes} random cameras (tilt <= 30 deg, 0.8-1.5 m, noise): "
        f"error median {np.median(mm):.2f} mm / {np.median(deg):.3f} deg, "
        f"max {mm.max():.2f} mm / {deg.max():.3f} deg; worst part quality min "
        f"{min(worst_parts):.2f}; refused: {len(refused)} (seeds {refused})"
    )
    print(
        f"rendered, height given 0.12 m for a 0.23 m bin: floor part quality max "
        f"{max(low_height):.2f}"
    )
    print(
        "harder rendered scenes, default settings (ok: <= 3 mm and 0.5 deg; refused: "
        "bin not found; wrong: a pose outside that, returned):"
    )
    for label, kwargs in HARDER.items():
        counts = {"ok": 0, "refused": 0, "wrong": 0}
        wrong = []
        for seed in range(100, 100 + args.scenes // 2):
            rendered = render_bin_scene(seed, **kwargs)
            try:
                result = fit(rendered.scene, rendered.scene.bin_size_m, LocalizationConfig())
            except BinNotFoundError:
                counts["refused"] += 1
                continue
            mm, deg = pose_error(result.T_world_bin, rendered.T_world_bin)
            ok = mm <= 3 and deg <= 0.5
            counts["ok" if ok else "wrong"] += 1
            if not ok:
                wrong.append(f"seed {seed}: {mm:.1f} mm / {deg:.2f} deg")
        print(
            f"  {label}: "
            + ", ".join(f"{k} {v}" for k, v in counts.items())
            + (f" ({'; '.join(wrong)})" if wrong else "")
        )
    for name in ("arc-twocam", "arc-suction"):
        if (REALDATA / name).is_dir():
            scene = load_scene(REALDATA / name)
            result = fit(scene, scene.bin_size_m, LocalizationConfig())
            parts = ", ".join(f"{k} {v:.2f}" for k, v in result.part_quality.items())
            print(
                f"{name}: fit quality {result.fit_quality:.2f} ({parts}), size "
                f"{' x '.join(f'{s:.3f}' for s in result.size_m)} m"
            )


if __name__ == "__main__":
    main()
