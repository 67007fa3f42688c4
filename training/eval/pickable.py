"""Which parts the end effectors could pick at all: each part dropped alone into the empty bin
a few times and annotated by the automatic annotator (training.data.auto_labels). A clearing
run is read against this ceiling, since some parts (a 3 mm washer; a 6 mm steel plate, too
heavy for the cup and too thin for the fingers) no tool here picks however well it is aimed."""

from __future__ import annotations

import zlib

import numpy as np

from training.data.annotation_tools import GOOD
from training.data.auto_labels import grasp_verdicts
from training.data.generate import GeneratorConfig, annotate_scene, overhead_camera
from training.sim.parts import Part
from training.sim.physics import PhysicsConfig, drop

ALONE_DROPS = 4
"""Rest poses tried per part: a plate lands flat, a profile on either face."""
GRIPPER_ANGLES_TRIED = 8
"""Closing directions tried at every cell of the part's top (a line has no direction: half of
the service's 16)."""


def pickable_alone(
    part: Part, tools: list[str], generator: GeneratorConfig, drops: int = ALONE_DROPS
) -> float:
    """Share of `drops` rest poses of `part`, alone in the empty bin, in which the annotator
    finds a grasp GOOD for one of `tools` (suction, gripper): a point of the part the cup seals
    on within its payload and reach, or a vertical grip that holds it. Seeded by the part's
    name, so a part gets the same answer in every run."""
    effectors = generator.end_effectors
    picked = 0
    for k in range(drops):
        rng = np.random.default_rng([zlib.crc32(part.name.encode()), k])
        T_world_bin = np.eye(4)
        settled = drop([part], rng, generator.bin_size_m, PhysicsConfig())
        camera = overhead_camera(rng, T_world_bin, generator)
        scene = annotate_scene([part], settled, T_world_bin, camera, generator, rng)
        if "suction" in tools and (scene.suction == GOOD).any():
            picked += 1
            continue
        if "gripper" in tools:
            rows, cols = np.nonzero(scene.top.part_map >= 0)
            uv = np.repeat(np.c_[cols, rows].astype(np.float64), GRIPPER_ANGLES_TRIED, axis=0)
            theta = np.tile(
                np.pi * np.arange(GRIPPER_ANGLES_TRIED) / GRIPPER_ANGLES_TRIED, len(rows)
            )
            verdicts = grasp_verdicts(scene.top, uv, theta, scene.status, effectors.gripper)
            picked += bool((verdicts == GOOD).any())
    return picked / drops
