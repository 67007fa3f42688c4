"""Thin parts lying flat against the floor is not a part: a plate of each thickness alone on a
bin's floor (5 rendered scenes each, seeds fixed), detected by the service's detector on the
shipped models. Prints, per thickness, the share of scenes whose best suction grasp is on the
plate, the share with any suction grasp on it, and the grasps on the bare floor (never allowed:
SUPPORT_CLEARANCE_M). Run:

    python benchmarks/thin_parts.py [--scenes 5]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from service.api.schemas import DetectOptions
from service.client import load_request
from service.core.config import SUPPORT_CLEARANCE_M
from service.core.geometry import make_transform, rotation_z, transform_points
from service.core.scene import Scene, write_scene
from service.grasping.detector import Detector, pose_matrix
from training.sim.render import box_mesh, render_bin_scene, render_view

MODELS = Path(__file__).resolve().parents[1] / "models"
THICKNESSES_MM = (2, 3, 4, 5, 6, 8, 10, 15)
PLATE_M = (0.12, 0.08)


def plate_scene(seed: int, thickness_m: float) -> tuple[Scene, np.ndarray]:
    """An empty bin with one plate lying flat on its floor, and the plate's pose in the
    world."""
    rendered = render_bin_scene(seed, num_objects=0)
    rng = np.random.default_rng([seed, 7])
    xy = rng.uniform([-0.15, -0.08], [0.15, 0.08])
    T_bin_plate = make_transform(rotation_z(rng.uniform(0, np.pi)), [xy[0], xy[1], thickness_m / 2])
    plate = box_mesh((*PLATE_M, thickness_m), rendered.T_world_bin @ T_bin_plate, (0.8, 0.6, 0.2))
    views = [
        render_view([*rendered.meshes, plate], v.K, v.T_world_camera, 640, 480)
        for v in rendered.scene.views
    ]
    scene = Scene(views=views, bin_size_m=rendered.scene.bin_size_m)
    return scene, rendered.T_world_bin @ T_bin_plate


def on_plate(contact_world: np.ndarray, T_world_plate: np.ndarray) -> bool:
    """Whether a contact lies on the plate (within 5 mm of its footprint)."""
    local = np.linalg.inv(T_world_plate) @ np.append(contact_world, 1.0)
    return bool(np.all(np.abs(local[:2]) <= np.array(PLATE_M) / 2 + 0.005))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=5, help="scenes per thickness (5)")
    args = parser.parse_args()
    detector = Detector(MODELS, {"suction": "auto", "gripper": "baseline"})
    scorer = detector.scorers()["suction"]
    print(f"suction scorer: {scorer.scorer} {scorer.model}")
    print(
        "| plate thickness | best suction grasp on the plate | any on the plate | "
        "grasps on the floor |"
    )
    print("|---|---|---|---|")
    with tempfile.TemporaryDirectory() as scratch:
        for mm in THICKNESSES_MM:
            best, any_on, floor = 0, 0, 0
            for seed in range(args.scenes):
                scene, T_world_plate = plate_scene(seed, mm / 1000)
                folder = write_scene(Path(scratch) / f"{mm}-{seed}", scene)
                request = load_request(folder, DetectOptions(end_effectors=["suction"]))
                response = detector.detect(request)
                T_world_bin = pose_matrix(response.bin.pose_world)
                contacts = [
                    np.array([g.contact_bin.x, g.contact_bin.y, g.contact_bin.z])
                    for g in response.grasps
                ]
                hits = [
                    on_plate(transform_points(T_world_bin, c[None])[0], T_world_plate)
                    for c in contacts
                ]
                best += bool(hits) and hits[0]
                any_on += any(hits)
                floor += sum(c[2] <= SUPPORT_CLEARANCE_M for c in contacts)
            n = args.scenes
            print(f"| {mm} mm | {best}/{n} | {any_on}/{n} | {floor} |")


if __name__ == "__main__":
    main()
