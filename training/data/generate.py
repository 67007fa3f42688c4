"""Simulated, automatically annotated bin-picking scenes: drop parts (MuJoCo), render the bin
from an overhead structured-light-like camera, annotate for suction and gripper, write a
labelled scene. Many scenes: parallel over the cores, resumable, deterministic per seed."""

from __future__ import annotations

import json
import multiprocessing
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from service.core.config import EndEffectorConfig
from service.core.geometry import invert, make_transform, rotation_z
from service.core.scene import Scene, View, write_scene
from service.core.version import code_version
from service.perception.heightmap import HeightmapGrid
from training.data.annotation_tools import write_pat
from training.data.auto_labels import BinTop, PartStatus, bin_top, gripper_lines, suction_mask
from training.data.dataset import MANIFEST_FILE
from training.data.labelled_scene import (
    PART_IMAGE,
    GripperLabels,
    LabelsSpec,
    SuctionLabels,
    write_heightmap_images,
    write_labels,
    write_part_image,
)
from training.data.labels_3d import GripperLine
from training.progress import Progress
from training.sim.parts import Part, part_set
from training.sim.physics import PhysicsConfig, Settled, drop
from training.sim.render import (
    BinGeometry,
    DepthNoise,
    Mesh,
    RayHits,
    SurfaceProbe,
    bin_in_view,
    cast_pinhole,
    photoneo_like_intrinsics,
    random_camera,
    sensor_view,
    settled_scene_meshes,
)
from training.sim.truth import TRUTH_FILE

SET_CODES = {"known": 1, "novel": 2, "calibration": 3}
WHOLE_SET_SPLITS = {"novel": "test2", "calibration": "calibration"}
"""Part sets whose every scene is one split (the known parts' are split by `split_of`)."""
_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


class GeneratorConfig(BaseModel):
    """What a generated dataset depends on besides its seed; recorded in the manifest."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    parts_per_scene: tuple[int, int] = (3, 25)
    bin_size_m: tuple[float, float, float] = (0.6, 0.4, 0.23)
    image_size: tuple[int, int] = (640, 480)
    camera_distance_m: tuple[float, float] = Field(
        (0.85, 1.15), description="camera to a point inside the bin: a PhoXi M's working range"
    )
    camera_max_tilt_deg: float = 20.0
    heightmap_resolution_m: float = 0.002
    test_fraction: float = Field(0.2, description="share of known-part scenes held out (Test 1)")
    validation_fraction: float = Field(
        0.1,
        description="share of known-part scenes kept from training to choose steps, variants "
        "and thresholds on, so that Test 1 and Test 2 are touched only for final figures",
    )
    end_effectors: EndEffectorConfig = EndEffectorConfig()


@dataclass(frozen=True)
class SceneTimings:
    physics_s: float
    render_s: float
    annotate_s: float
    write_s: float


def scene_seed(base_seed: int, parts: str, index: int) -> int:
    """The seed of scene `index` of a set: independent of order and of other scenes."""
    return int(np.random.SeedSequence([base_seed, SET_CODES[parts], index]).generate_state(1)[0])


@dataclass(frozen=True)
class AnnotatedScene:
    """A rendered scene with its automatic annotation."""

    view: View
    hits: RayHits
    suction: np.ndarray
    """(H, W) uint8 classes of the view."""
    part_image: np.ndarray
    """(H, W) int: index of the part each pixel shows, -1 for the container, ground or
    nothing."""
    lines: list[GripperLine]
    """Gripper lines in the bin frame."""
    status: PartStatus
    top: BinTop
    render_s: float
    annotate_s: float


def render_settled(
    parts: list[Part],
    settled: Settled,
    T_world_bin: np.ndarray,
    T_world_camera: np.ndarray,
    config: GeneratorConfig,
    rng: np.random.Generator,
    noise: DepthNoise | None = None,
) -> tuple[View, RayHits, list[Mesh], np.ndarray]:
    """The settled parts in the bin seen by one camera with sensor noise: the view, what each
    ray hit, the world-frame meshes and (M,) the part of each mesh (-1: bin and ground)."""
    geometry = BinGeometry(*config.bin_size_m)
    meshes, mesh_part = settled_scene_meshes(parts, settled.T_bin_parts, T_world_bin, geometry)
    width, height = config.image_size
    K = photoneo_like_intrinsics(width, height)
    hits = cast_pinhole(meshes, K, T_world_camera, width, height, threads=1)
    view = sensor_view(
        hits, meshes, K, T_world_camera, DepthNoise() if noise is None else noise, rng
    )
    return view, hits, meshes, mesh_part


def annotate_scene(
    parts: list[Part],
    settled: Settled,
    T_world_bin: np.ndarray,
    T_world_camera: np.ndarray,
    config: GeneratorConfig,
    rng: np.random.Generator,
    noise: DepthNoise | None = None,
) -> AnnotatedScene:
    """Render the settled parts in the bin from one camera and annotate the scene."""
    start = time.perf_counter()
    view, hits, meshes, mesh_part = render_settled(
        parts, settled, T_world_bin, T_world_camera, config, rng, noise
    )
    rendered = time.perf_counter()

    status = part_status(parts, settled)
    ee = config.end_effectors
    probe = SurfaceProbe(meshes, T_world_bin, threads=1)
    mask = suction_mask(
        hits,
        mesh_part,
        probe,
        invert(T_world_bin),
        config.bin_size_m,
        status,
        ee.suction,
    )
    top = bin_top(
        meshes, mesh_part, T_world_bin, config.bin_size_m, config.heightmap_resolution_m, probe
    )
    lines = gripper_lines(top, status, ee.gripper, rng)
    done = time.perf_counter()
    part_image = np.append(mesh_part, -1)[hits.mesh_ids]
    return AnnotatedScene(
        view, hits, mask, part_image, lines, status, top, rendered - start, done - rendered
    )


@dataclass(frozen=True)
class DrawnBin:
    """A bin of settled parts, placed in the world, and the camera above it."""

    parts: list[Part]
    settled: Settled
    T_world_bin: np.ndarray
    T_world_camera: np.ndarray


def draw_bin(
    rng: np.random.Generator,
    parts: str,
    config: GeneratorConfig,
    count: tuple[int, int] | None = None,
) -> DrawnBin:
    """Parts drawn from a set (`count` or the config's range of them), dropped into the bin
    and settled; the bin placed at random; an overhead camera that sees its rim."""
    catalogue = part_set(parts)
    low, high = count or config.parts_per_scene
    chosen = [catalogue[i] for i in rng.integers(0, len(catalogue), rng.integers(low, high + 1))]
    settled = drop(chosen, rng, config.bin_size_m, PhysicsConfig())
    T_world_bin = make_transform(
        rotation_z(rng.uniform(0, 2 * np.pi)), rng.uniform([-0.2, -0.2, 0.0], [0.2, 0.2, 0.1])
    )
    return DrawnBin(chosen, settled, T_world_bin, overhead_camera(rng, T_world_bin, config))


def generate_scene(folder: Path, seed: int, parts: str, config: GeneratorConfig) -> SceneTimings:
    """Simulate, render, annotate and write one labelled scene into `folder`."""
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    drawn = draw_bin(rng, parts, config)
    t1 = time.perf_counter()
    annotated = annotate_scene(
        drawn.parts, drawn.settled, drawn.T_world_bin, drawn.T_world_camera, config, rng
    )
    t2 = time.perf_counter()
    write_generated(folder, seed, drawn.parts, drawn.settled, annotated, drawn.T_world_bin, config)
    return SceneTimings(t1 - t0, annotated.render_s, annotated.annotate_s, time.perf_counter() - t2)


def write_generated(
    folder: Path,
    seed: int,
    parts: list[Part],
    settled: Settled,
    annotated: AnnotatedScene,
    T_world_bin: np.ndarray,
    config: GeneratorConfig,
) -> None:
    """Write a generated scene as a labelled scene, plus `truth.json` (what the simulator knew)."""
    folder.mkdir(parents=True, exist_ok=True)
    L, W, _ = config.bin_size_m
    scene = Scene(views=[annotated.view], bin_size_m=config.bin_size_m)
    reference = {
        "T_world_bin": T_world_bin.tolist(),
        "bin_size_m": list(config.bin_size_m),
        "note": "generated by graspd-data; reference is ground truth, not an input",
    }
    write_scene(folder, scene, {"reference": reference})
    files = write_pat(annotated.suction, folder, "view.color.png")
    write_heightmap_images(
        folder, scene, T_world_bin, HeightmapGrid(L, W, config.heightmap_resolution_m)
    )
    write_part_image(folder / PART_IMAGE, annotated.part_image)
    spec = LabelsSpec(
        source=f"graspd-data generate (seed {seed})",
        suction=SuctionLabels(masks={0: files["mask"]}, config=files["config"]),
        part_images={0: PART_IMAGE},
        gripper=GripperLabels(
            bin_size_m=config.bin_size_m,
            T_world_bin=T_world_bin.tolist(),
            resolution_m=config.heightmap_resolution_m,
        ),
        end_effectors=config.end_effectors,
    )
    truth = {
        "parts": [p.name for p in parts],
        "T_bin_parts": np.round(settled.T_bin_parts, 6).tolist(),
        "mass_kg": np.round(annotated.status.mass_kg, 5).tolist(),
        "pinned": annotated.status.pinned.tolist(),
        "supports": np.argwhere(settled.supports).tolist(),
        "touches_wall": settled.touches_wall.tolist(),
        "settled": settled.settled,
        "sim_time_s": round(settled.sim_time_s, 3),
    }
    (folder / TRUTH_FILE).write_text(json.dumps(truth) + "\n")
    write_labels(folder, spec, annotated.lines)  # last: its presence marks the scene complete


def overhead_camera(
    rng: np.random.Generator, T_world_bin: np.ndarray, config: GeneratorConfig
) -> np.ndarray:
    """A random overhead camera that sees the whole rim, as a cell's camera is installed
    (the first of up to 50 draws that does; the last draw otherwise)."""
    geometry = BinGeometry(*config.bin_size_m)
    K = photoneo_like_intrinsics(*config.image_size)
    for _ in range(50):
        T_world_camera = random_camera(
            rng,
            T_world_bin,
            geometry,
            config.camera_distance_m,
            np.radians(config.camera_max_tilt_deg),
        )
        if bin_in_view(K, T_world_camera, T_world_bin, geometry, config.image_size):
            break
    return T_world_camera


def part_status(parts: list[Part], settled: Settled) -> PartStatus:
    """Masses and which parts carry another one (more than 1 g of load)."""
    pinned = settled.supports.any(axis=1) & (settled.load_n > 0.01)
    return PartStatus(np.array([p.mass_kg for p in parts]), pinned)


def split_of(
    parts: str, count: int, base_seed: int, test_fraction: float, validation_fraction: float
) -> list[str]:
    """Test 1 = a seeded test_fraction of the known-part scenes, validation the next
    validation_fraction of them, the rest train; Test 2 = all novel ones; the calibration
    parts' scenes are all the calibration split."""
    if parts in WHOLE_SET_SPLITS:
        return [WHOLE_SET_SPLITS[parts]] * count
    order = np.random.default_rng([base_seed, 0]).permutation(count)
    splits = ["train"] * count
    n_test = round(test_fraction * count)
    n_val = round(validation_fraction * count)
    for i in order[:n_test]:
        splits[int(i)] = "test1"
    for i in order[n_test : n_test + n_val]:
        splits[int(i)] = "val"
    return splits


def plan(out: Path, count: int, parts: str, base_seed: int, config: GeneratorConfig) -> dict:
    """Merge this set into the dataset manifest (refusing to mix parameters)."""
    path = out / MANIFEST_FILE
    manifest = (
        json.loads(path.read_text()) if path.exists() else {"format": "dataset/v1", "sets": {}}
    )
    generator = json.loads(config.model_dump_json())
    if manifest.get("generator", generator) != generator:
        raise ValueError(f"{path} was generated with other generator settings; use another --out")
    previous = manifest["sets"].get(parts)
    if previous and (previous["seed"] != base_seed or previous["count"] != count):
        raise ValueError(
            f"{path} holds {previous['count']} {parts}-part scenes of seed {previous['seed']}; "
            f"to resume give the same --scenes and --seed, or use another --out"
        )
    splits = split_of(parts, count, base_seed, config.test_fraction, config.validation_fraction)
    manifest["generator"] = generator
    manifest["code_version"] = code_version()
    manifest["sets"][parts] = {
        "seed": base_seed,
        "count": count,
        "parts": [p.name for p in part_set(parts)],
        "scenes": [
            {"id": f"{parts}-{i:05d}", "seed": scene_seed(base_seed, parts, i), "split": splits[i]}
            for i in range(count)
        ],
    }
    out.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(manifest, indent=1) + "\n")
    return manifest


def _work(job: tuple[str, int, str, str]) -> tuple[str, SceneTimings]:
    folder, seed, parts, config_json = job
    final = Path(folder)
    temp = final.with_name(f".tmp-{final.name}")
    shutil.rmtree(temp, ignore_errors=True)
    timings = generate_scene(temp, seed, parts, GeneratorConfig.model_validate_json(config_json))
    shutil.rmtree(final, ignore_errors=True)
    temp.rename(final)
    return final.name, timings


def generate(
    out: Path, count: int, parts: str, base_seed: int, config: GeneratorConfig, workers: int
) -> dict[str, float]:
    """Generate (or finish) a set of scenes under out/scenes; returns summed stage seconds."""
    manifest = plan(out, count, parts, base_seed, config)
    scenes_dir = out / "scenes"
    scenes_dir.mkdir(exist_ok=True)
    todo = [
        (str(scenes_dir / s["id"]), s["seed"], parts, config.model_dump_json())
        for s in manifest["sets"][parts]["scenes"]
        if not (scenes_dir / s["id"] / "labels.json").exists()
    ]
    totals = {"physics_s": 0.0, "render_s": 0.0, "annotate_s": 0.0, "write_s": 0.0}
    progress = Progress(count, f"{parts} scenes", done=count - len(todo))
    start = time.perf_counter()
    log = (out / "generate-log.jsonl").open("a")
    if workers > 1 and len(todo) > 1:
        context = multiprocessing.get_context("spawn")
        saved = {k: os.environ.get(k) for k in _THREAD_VARIABLES}
        os.environ.update(dict.fromkeys(_THREAD_VARIABLES, "1"))  # one process per core
        try:
            pool = context.Pool(workers)
        finally:
            for key, value in saved.items():
                if value is None:
                    os.environ.pop(key, None)
                else:
                    os.environ[key] = value
        with pool:
            for name, t in pool.imap_unordered(_work, todo):
                _record(totals, log, name, t)
                progress.step()
    else:
        for job in todo:
            name, t = _work(job)
            _record(totals, log, name, t)
            progress.step()
    progress.close()
    log.close()
    totals["wall_s"] = time.perf_counter() - start
    totals["generated"] = len(todo)
    return totals


def _record(totals: dict, log, name: str, t: SceneTimings) -> None:
    for key, value in t.__dict__.items():
        totals[key] += value
    log.write(json.dumps({"scene": name, **{k: round(v, 3) for k, v in t.__dict__.items()}}) + "\n")
    log.flush()
