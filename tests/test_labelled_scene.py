"""Generated labelled scenes: deterministic files, the format round trip, and 3D labels; a
user's scene made ready for annotation and read back."""

import json
import shutil

import numpy as np
from PIL import Image

from service.core.config import PipelineConfig
from service.perception.pipeline import preprocess
from training.data.annotation_tools import BAD, GOOD, NEUTRAL, PixelLine, read_pat_mask, via_export
from training.data.generate import GeneratorConfig, generate_scene
from training.data.labelled_scene import annotated_good, load_labelled_scene, point_labels
from training.data.labels_3d import lines_to_pixels

CONFIG = GeneratorConfig()


def test_same_seed_gives_identical_files(tmp_path):
    generate_scene(tmp_path / "a", 11, "known", CONFIG)
    generate_scene(tmp_path / "b", 11, "known", CONFIG)
    generate_scene(tmp_path / "c", 12, "known", CONFIG)
    files = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert files == sorted(p.name for p in (tmp_path / "b").iterdir())
    assert {"scene.json", "labels.json", "view.color_mask.png", "gripper_via.json"} <= set(files)
    for name in files:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    assert (tmp_path / "a" / "view.depth.png").read_bytes() != (
        tmp_path / "c" / "view.depth.png"
    ).read_bytes()


def test_generated_scene_reads_back_and_converts_to_3d_labels(tmp_path):
    folder = tmp_path / "s"
    generate_scene(folder, 3, "known", CONFIG)
    labelled = load_labelled_scene(folder)
    mask = np.asarray(Image.open(folder / "view.color_mask.png"))
    np.testing.assert_array_equal(labelled.suction_masks[0], mask)
    assert labelled.spec.end_effectors == CONFIG.end_effectors
    via = json.loads((folder / "gripper_via.json").read_text())
    (entry,) = via.values()
    assert len(entry["regions"]) == len(labelled.gripper_lines) > 0
    assert {line.label for line in labelled.gripper_lines} == {GOOD, BAD}

    result = preprocess(labelled.scene, PipelineConfig())
    labels = point_labels(labelled, result)
    suction, gripper = labels.suction, labels.gripper
    assert suction.shape == (len(result.points_bin),)
    assert (suction == GOOD).any() and (suction == BAD).any()
    assert gripper.shape == (16, len(result.points_bin))
    np.testing.assert_array_equal(gripper[:8], gripper[8:])  # a line is theta and theta + 180
    assert (gripper == GOOD).any() and (gripper == BAD).any()


def test_whole_scene_labels_make_the_container_bad_and_paper_labels_leave_it_neutral(tmp_path):
    folder = tmp_path / "s"
    generate_scene(folder, 3, "known", CONFIG)
    labelled = load_labelled_scene(folder)
    part = labelled.part_images[0]
    assert (part == -1).any() and (part >= 0).any()
    np.testing.assert_array_equal(labelled.suction_masks[0][part == -1], NEUTRAL)

    result = preprocess(labelled.scene, PipelineConfig())
    scene, paper = point_labels(labelled, result, "scene"), point_labels(labelled, result, "paper")
    off = scene.off_part
    np.testing.assert_array_equal(off, paper.off_part)
    assert 0.05 < off.mean() < 0.95
    floor = result.points_bin[:, 2] < 0.002  # the bin floor (a few edge pixels show a part)
    assert floor.sum() > 1000 and off[floor].mean() > 0.99
    assert (scene.suction[off] == BAD).all() and (scene.gripper[:, off] == BAD).all()
    assert (paper.suction[off] == NEUTRAL).all() and (paper.gripper[:, off] == NEUTRAL).all()
    np.testing.assert_array_equal(scene.suction[~off], paper.suction[~off])
    np.testing.assert_array_equal(scene.gripper[:, ~off], paper.gripper[:, ~off])


def test_users_scene_prepared_annotated_and_read(tmp_path, sample_scene):
    from training.cli.graspd_data import main

    folder = tmp_path / "cell"
    shutil.copytree(sample_scene, folder)
    assert main(["heightmap", str(folder)]) == 0
    spec = json.loads((folder / "labels.json").read_text())
    image = Image.open(folder / "heightmap.png")
    assert image.size == (300, 200)
    # the user paints with Pixel Annotation Tool ...
    color = np.asarray(Image.open(folder / "view.color.png"))
    ids = np.zeros(color.shape[:2], np.uint8)
    ids[200:240, 300:340], ids[250:270, 250:400] = 1, 2
    Image.fromarray(ids).save(folder / "view.color_mask.png")
    config = {
        "labels": {
            n: {"id": i, "name": n, "color": [0, 0, 0], "categorie": "", "id_categorie": 0}
            for n, i in (("void", 0), ("good", 1), ("bad", 2))
        }
    }
    (folder / "config.json").write_text(json.dumps(config))
    # ... and draws lines with VGG Image Annotator
    lines = [PixelLine(150, 100, 150, 106, GOOD), PixelLine(60, 60, 66, 60, BAD)]
    size = (folder / "heightmap.png").stat().st_size
    (folder / spec["gripper"]["file"]).write_text(
        json.dumps(via_export(lines, "heightmap.png", size))
    )

    labelled = load_labelled_scene(folder)
    np.testing.assert_array_equal(
        labelled.suction_masks[0], read_pat_mask(folder / "view.color_mask.png")
    )
    drawn = lines_to_pixels(labelled.gripper_lines, labelled.spec.gripper.grid)
    for a, b in zip(drawn, lines, strict=True):
        np.testing.assert_allclose([a.u0, a.v0, a.u1, a.v1], [b.u0, b.v0, b.u1, b.v1], atol=1e-9)
    result = preprocess(labelled.scene, PipelineConfig())
    labels = point_labels(labelled, result)
    suction, gripper = labels.suction, labels.gripper
    assert (suction == GOOD).sum() > 0 and (suction == BAD).sum() > 0
    assert (gripper[0] == GOOD).sum() > 0 and (gripper[4] == BAD).sum() > 0


def test_a_scene_counts_as_annotated_good_only_for_a_tool_with_a_good_grasp(tmp_path, sample_scene):
    from training.cli.graspd_data import main

    folder = tmp_path / "cell"
    shutil.copytree(sample_scene, folder)
    assert main(["heightmap", str(folder)]) == 0
    spec = json.loads((folder / "labels.json").read_text())
    named = (("void", NEUTRAL), ("good", GOOD), ("bad", BAD))
    config = {"labels": {n: {"id": i, "name": n} for n, i in named}}
    (folder / "config.json").write_text(json.dumps(config))
    ids = np.zeros((480, 640), np.uint8)
    ids[250:270, 250:400] = BAD
    Image.fromarray(ids).save(folder / "view.color_mask.png")
    size = (folder / "heightmap.png").stat().st_size
    via = folder / spec["gripper"]["file"]
    via.write_text(json.dumps(via_export([PixelLine(60, 60, 66, 60, BAD)], "heightmap.png", size)))
    assert annotated_good(folder) == {"suction": False, "gripper": False}

    ids[200:201, 300:301] = GOOD  # one pixel is enough
    Image.fromarray(ids).save(folder / "view.color_mask.png")
    assert annotated_good(folder) == {"suction": True, "gripper": False}
    lines = [PixelLine(60, 60, 66, 60, BAD), PixelLine(150, 100, 150, 106, GOOD)]
    via.write_text(json.dumps(via_export(lines, "heightmap.png", size)))
    assert annotated_good(folder) == {"suction": True, "gripper": True}
