"""What a generated scene's simulator knew (`truth.json` beside the scene): the parts, their
true poses in the bin frame, which are pinned, and the bin — rebuilt as true surfaces that the
pick judge and the dense labels probe."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from service.core.scene import SCENE_FILE
from training.sim.parts import Part, catalogue
from training.sim.render import BinGeometry, SurfaceProbe, settled_scene_meshes

TRUTH_FILE = "truth.json"


@dataclass
class SceneTruth:
    """What a generated scene's simulator knew: parts, true poses in the bin frame, masses,
    which are pinned, and the bin."""

    parts: list[Part]
    T_bin_parts: np.ndarray
    """(P, 4, 4)."""
    pinned: np.ndarray
    """(P,) bool."""
    T_world_bin: np.ndarray
    bin_size_m: tuple[float, float, float]

    def __post_init__(self) -> None:
        geometry = BinGeometry(*self.bin_size_m)
        self.meshes, self.mesh_part = settled_scene_meshes(
            self.parts, self.T_bin_parts, self.T_world_bin, geometry
        )
        self.probe = SurfaceProbe(self.meshes, self.T_world_bin, threads=1)

    @property
    def mass_kg(self) -> np.ndarray:
        return np.array([p.mass_kg for p in self.parts])

    def part_of(self, mesh_ids: np.ndarray) -> np.ndarray:
        """(N,) part index of mesh ids from the probe, -1 for the container, ground or none."""
        return np.append(self.mesh_part, -1)[np.asarray(mesh_ids)]

    @classmethod
    def from_folder(cls, folder: Path) -> SceneTruth:
        """A graspd-data scene: truth.json and the reference in scene.json."""
        truth = json.loads((folder / TRUTH_FILE).read_text())
        reference = json.loads((folder / SCENE_FILE).read_text())["reference"]
        by_name = {p.name: p for s in catalogue().values() for p in s}
        return cls(
            parts=[by_name[n] for n in truth["parts"]],
            T_bin_parts=np.asarray(truth["T_bin_parts"], dtype=float),
            pinned=np.asarray(truth["pinned"], dtype=bool),
            T_world_bin=np.asarray(reference["T_world_bin"], dtype=float),
            bin_size_m=tuple(reference["bin_size_m"]),
        )
