"""The FCN baseline: it learns, its labels and rotations follow the GCN's conventions, and its
evaluation is the GCN's metric code."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from service.core.config import PipelineConfig
from service.core.geometry import invert, transform_points
from service.core.scene import load_scene
from service.grasping.gripper_angles import GRIPPER_ANGLES, closing_direction
from service.perception.heightmap import HeightmapGrid, heightmap
from training.data.annotation_tools import BAD, GOOD, PixelLine
from training.data.cache import cached_scenes
from training.data.dataset import folders_by_split
from training.data.labelled_scene import read_labels_spec, read_part_image
from training.eval.fcn_at_points import gripper_maps_at_points, suction_map_at_points
from training.eval.precision import Precision, mean_std
from training.fcn.fcn_inputs import (
    gripper_heightmap,
    gripper_rotation,
    heightmap_off_part,
    line_labels,
    suction_image,
    turn,
)
from training.fcn.train_fcn import (
    FcnConfig,
    evaluate_fcn,
    gripper_angle_maps,
    load_fcn,
    suction_scores,
    train_fcn,
)
from training.fcn.two_stream_fcn import TwoStreamFCN

pytestmark = pytest.mark.slow


def test_fcn_shapes_for_both_trunks():
    for depth in (18, 101):
        model = TwoStreamFCN(depth).eval()
        with torch.no_grad():
            out = model(torch.zeros(1, 3, 64, 96), torch.zeros(1, 3, 64, 96))
        assert out.shape == (1, 3, 64, 96)


def test_fcn_loss_falls_and_evaluation_is_the_shared_metric(tiny_dataset, tmp_path):
    splits = folders_by_split(tiny_dataset)
    config = FcnConfig(effector="suction", steps=40, scale=0.25, seed=0)
    summary = train_fcn(config, splits["train"], tmp_path / "fcn")
    losses = summary["losses"]
    assert np.mean(losses[-10:]) < 0.7 * np.mean(losses[:10]), losses
    figures = evaluate_fcn(tmp_path / "fcn", splits["test1"])
    _, model = load_fcn(tmp_path / "fcn")
    precision = Precision()
    for folder in splits["test1"]:
        scores, labels = suction_scores(model, folder, config.scale)
        precision.add(scores.ravel(), labels.ravel())
    expected = mean_std([precision.summary()])
    figures.pop("seconds")
    assert json.dumps(figures, sort_keys=True) == json.dumps(expected, sort_keys=True)


def test_line_labels_take_the_angle_and_its_opposite():
    k = 3
    theta = 2 * np.pi * k / GRIPPER_ANGLES
    du, dv = -np.sin(theta), -np.cos(theta)
    line = PixelLine(50 - 5 * du, 40 - 5 * dv, 50 + 5 * du, 40 + 5 * dv, GOOD)
    labels = line_labels([line], (80, 100), (0, 0))
    rows = {int(r) for r in np.nonzero(labels.reshape(GRIPPER_ANGLES, -1).max(axis=1))[0]}
    assert rows == {k, k + 8}
    assert labels[k, 40, 50] == GOOD and labels[k, 40, 61] == 0  # within the line's length


@pytest.mark.parametrize("k", [0, 2, 5, 11])
def test_turn_lays_the_closing_direction_along_u(k):
    side = 97
    image = np.zeros((1, 1, side, side), np.float32)
    d = closing_direction(2 * np.pi * k / GRIPPER_ANGLES)
    du, dv = d[0], -d[1]  # pixel v grows along the bin's -y
    for t in np.linspace(-30, 30, 121):
        image[0, 0, round(48 + t * dv), round(48 + t * du)] = 1.0
    turned = turn(torch.from_numpy(image), torch.tensor([k]))
    v, u = np.nonzero(turned[0, 0].numpy() > 0.3)
    assert np.ptp(u) > 50 and np.ptp(v) <= 4
    back = turn(turned, torch.tensor([k]), back=True)[0, 0].numpy()
    line = image[0, 0] > 0
    assert np.mean(back[line] > 0.2) > 0.8, "turning back restores the line"


def test_heightmap_round_trips_against_the_cloud():
    rng = np.random.default_rng(0)
    points = np.c_[rng.uniform(-0.29, 0.29, (5000, 2)), rng.uniform(0, 0.2, 5000)]
    grid = HeightmapGrid(0.6, 0.4)
    height, _ = heightmap(points, np.zeros_like(points), grid)
    uv = np.floor(grid.to_pixel(points[:, :2]) + 0.5).astype(int)
    inside = (uv[:, 1] >= 0) & (uv[:, 1] < grid.shape[0]) & (uv[:, 0] < grid.shape[1])
    for (u, v), z in zip(uv[inside][:500], points[inside][:500, 2], strict=True):
        assert height[v, u] >= z - 1e-6
    filled = np.argwhere(np.isfinite(height))
    centres = grid.to_bin(filled[:, ::-1].astype(float))
    np.testing.assert_allclose(grid.to_pixel(centres), filled[:, ::-1], atol=1e-9)
    tops = {}
    for (u, v), z in zip(uv[inside], points[inside, 2], strict=True):
        tops[(v, u)] = max(tops.get((v, u), -1), z)
    assert all(abs(height[v, u] - z) < 1e-6 for (v, u), z in tops.items())


def test_a_heightmap_pixel_takes_the_colour_of_the_last_of_its_highest_points():
    """Points at equal heights in one pixel (a coarse grid of heights): the pixel's colour is
    the last given of them, whatever order the cloud comes in."""
    rng = np.random.default_rng(1)
    points = np.c_[rng.uniform(-0.05, 0.05, (3000, 2)), rng.integers(0, 3, 3000) * 0.01]
    colors = rng.uniform(0, 1, (3000, 3)).astype(np.float32)
    grid = HeightmapGrid(0.1, 0.1, 0.01)
    height, color = heightmap(points, colors, grid)
    uv = np.floor(grid.to_pixel(points[:, :2]) + 0.5).astype(int)
    last = {}
    for i, ((u, v), z) in enumerate(zip(uv, points[:, 2], strict=True)):
        inside = 0 <= u < grid.shape[1] and 0 <= v < grid.shape[0]
        if inside and ((v, u) not in last or z >= points[last[(v, u)], 2]):
            last[(v, u)] = i
    assert len(last) == grid.shape[0] * grid.shape[1]
    for (v, u), i in last.items():
        assert height[v, u] == np.float32(points[i, 2])
        assert np.array_equal(color[v, u], colors[i])


def test_gripper_heightmap_of_a_generated_scene(tiny_dataset):
    folder = folders_by_split(tiny_dataset)["train"][0]
    hm = gripper_heightmap(folder)
    side = hm.inside.shape[0]
    assert side % 16 == 0 and hm.labels.shape == (GRIPPER_ANGLES, side, side)
    assert (hm.labels[:, ~hm.inside] == 0).all(), "no labels in the padding"
    assert (hm.labels == GOOD).any()


def _figures(top1: float) -> dict:
    stat = {"mean": top1, "std": 0.0, "runs": [top1]}
    return {"top1": stat, "top1_percent": stat, "curve": {"1": stat}, "scenes": 1}


def test_verdicts_name_the_winner_and_compare_the_gcn_with_the_fcn_on_the_same_points():
    from training.eval.gcn_vs_fcn import verdicts

    methods = {
        "FCN ResNet-18, its pixels": {"test1": _figures(0.70), "test2": _figures(0.45)},
        "FCN ResNet-18, at the sampled points": {"test1": _figures(0.60), "test2": _figures(0.50)},
        "GCN fast": {"test1": _figures(0.75), "test2": _figures(0.40)},
        "non-learned baseline": {"test1": _figures(0.20), "test2": _figures(float("nan"))},
    }
    lines = verdicts({"methods": {"gripper": methods}})
    assert (
        "GCN fast leads on top-1 with 0.750, 5.0 points ahead of FCN ResNet-18, its pixels"
        in (lines[0])
    )
    assert "Best GCN vs FCN on the same points: +15.0 points" in lines[0]
    assert "1.7 points" in lines[0]
    assert "FCN ResNet-18, at the sampled points leads on top-1 with 0.500" in lines[1]
    assert "on the same points: -10.0 points" in lines[1] and "FCN generalizes better" in lines[1]


def test_a_budget_stops_fcn_training_before_its_steps(tiny_dataset, tmp_path):
    config = FcnConfig(effector="suction", steps=50, scale=0.25, budget_minutes=1e-5)
    summary = train_fcn(config, folders_by_split(tiny_dataset)["train"], tmp_path / "fcn")
    assert summary["steps"] == 1 and summary["stopped"] == "budget"
    assert (tmp_path / "fcn" / "fcn.pt").exists()


def test_whole_scene_labels_make_every_pixel_that_shows_no_part_bad(tiny_dataset):
    """As the GCN's points: under `scene` labels a pixel of the camera image or of the
    heightmap whose surface shows no part is bad; on parts the annotations stay as they are."""
    folder = folders_by_split(tiny_dataset)["train"][0]
    spec = read_labels_spec(folder)
    off_part = read_part_image(folder / spec.part_images[0]) == -1
    scene, paper = (suction_image(folder, 0.25, mode).labels for mode in ("scene", "paper"))
    assert off_part.mean() > 0.5 and (paper[off_part] != BAD).any()
    assert (scene[off_part] == BAD).all()
    np.testing.assert_array_equal(scene[~off_part], paper[~off_part])
    scene, paper = (gripper_heightmap(folder, labels_mode=mode) for mode in ("scene", "paper"))
    height = scene.height[scene.inside].reshape(spec.gripper.grid.shape) * 0.1
    floor = np.zeros_like(scene.inside)
    floor[scene.inside] = heightmap_off_part(folder, spec, height).ravel()
    assert 0.3 < floor[scene.inside].mean() < 1.0
    assert (scene.labels[:, floor] == BAD).all() and (paper.labels[:, floor] != BAD).any()
    on_part = scene.inside & ~floor
    np.testing.assert_array_equal(scene.labels[:, on_part], paper.labels[:, on_part])
    assert (scene.labels[:, ~scene.inside] == 0).all(), "the padding stays neutral"


def test_a_stopped_fcn_run_resumes_to_the_weights_of_one_unbroken_run(tiny_dataset, tmp_path):
    """Three steps, then the same command for six: the network and the losses are those of
    one run of six steps (the batches drawn on from the same random state), and both sittings
    are recorded; a run with other settings in that folder is refused."""
    folders = folders_by_split(tiny_dataset)["train"]
    settings = {"effector": "suction", "scale": 0.25, "checkpoint_every": 2}
    whole = train_fcn(FcnConfig(steps=6, **settings), folders, tmp_path / "whole")
    first = train_fcn(FcnConfig(steps=3, **settings), folders, tmp_path / "parts")
    assert first["steps"] == 3 and first["stopped"] == "steps"
    parts = train_fcn(FcnConfig(steps=6, **settings), folders, tmp_path / "parts")
    assert parts["steps"] == 6 and parts["losses"] == whole["losses"]
    assert [(s["from_step"], s["to_step"]) for s in parts["sittings"]] == [(0, 3), (3, 6)]
    assert parts["wall_time_s"] > first["wall_time_s"]
    again = train_fcn(FcnConfig(steps=6, **settings), folders, tmp_path / "parts")
    assert again["sittings"] == parts["sittings"], "a sitting that trained nothing is not one"
    trained = [load_fcn(tmp_path / run)[1].state_dict() for run in ("whole", "parts")]
    for name, tensor in trained[0].items():
        assert torch.equal(tensor, trained[1][name]), name
    with pytest.raises(ValueError, match="other settings"):
        train_fcn(FcnConfig(steps=8, **{**settings, "lr": 0.01}), folders, tmp_path / "parts")


def test_graspd_train_fcn_trains_into_the_folder_the_benchmark_reads(tiny_dataset, tmp_path):
    from training.cli.graspd_train_fcn import main

    out = tmp_path / "fcn" / "suction-r18"
    argv = ["suction", "--data", str(tiny_dataset), "--out", str(out), "--steps", "2"]
    assert main([*argv, "--scale", "0.25"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == 2 and (out / "fcn.pt").exists()
    assert main([*argv, "--scale", "0.5"]) == 2, "another run's folder is refused"
    assert main(["suction", "--data", str(tmp_path), "--out", str(out)]) == 2, "no train scenes"


def test_the_benchmark_refuses_an_fcn_folder_that_holds_another_run(tiny_dataset, tmp_path, capsys):
    """A stopped run (its checkpoint, no network yet) at another input scale than the
    benchmark would train: refused with the folder named, not resumed as another run."""
    from training.cli.graspd_eval import main

    run = tmp_path / "fcn" / "suction-r18"
    folders = folders_by_split(tiny_dataset)["train"]
    train_fcn(FcnConfig(effector="suction", steps=1, scale=0.25), folders, run)
    (run / "fcn.pt").unlink()
    argv = ["benchmark", "--data", str(tiny_dataset), "--fcn", str(tmp_path / "fcn")]
    argv += ["--fcn-steps", "2", "2", "--out", str(tmp_path / "docs")]
    assert main(argv) == 2
    assert f"{run / 'checkpoint.pt'} is a run with other settings" in capsys.readouterr().err


def test_an_fcn_run_from_before_the_labels_setting_reads_as_trained_on_the_papers(
    tiny_dataset, tmp_path
):
    folders = folders_by_split(tiny_dataset)["train"]
    train_fcn(FcnConfig(effector="suction", steps=1, scale=0.25), folders, tmp_path / "run")
    assert load_fcn(tmp_path / "run")[0].labels == "scene"
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    del summary["config"]["labels"]
    (tmp_path / "run" / "summary.json").write_text(json.dumps(summary))
    assert load_fcn(tmp_path / "run")[0].labels == "paper"


def test_an_fcn_is_not_trained_on_scenes_without_its_end_effectors_annotations(
    tiny_dataset, tmp_path
):
    folders = []
    for folder in folders_by_split(tiny_dataset)["train"][:2]:
        copy = tmp_path / folder.name
        shutil.copytree(folder, copy)
        folders.append(copy)
    labels = json.loads((folders[1] / "labels.json").read_text())
    (folders[1] / "labels.json").write_text(json.dumps({**labels, "gripper": None}))
    with pytest.raises(ValueError, match=f"{folders[1]}: no gripper annotations.*1 of the 2"):
        train_fcn(FcnConfig(effector="gripper", steps=1), folders, tmp_path / "run")
    assert not (tmp_path / "run").exists()


def _paper_labelled(tiny_dataset, tmp_path):
    folder = folders_by_split(tiny_dataset)["test1"][0]
    (scene,) = cached_scenes([folder], tmp_path / "cache", PipelineConfig(), labels="paper")
    points_world = transform_points(scene.T_world_bin, scene.points_bin.astype(np.float64))
    return folder, scene, points_world


def test_a_perfect_suction_map_read_at_the_points_gives_their_labels(tiny_dataset, tmp_path):
    """The FCN's map of view 0 at the GCN's points: a map that is 1 exactly on the mask's good
    pixels must give 1 exactly on the points labelled good (the cache's localized bin frame
    taken back to the world)."""
    folder, scene, points_world = _paper_labelled(tiny_dataset, tmp_path)
    mask = suction_image(folder).labels
    scores = suction_map_at_points(
        (mask == GOOD).astype(np.float32), load_scene(folder).views, points_world
    )
    assert (scene.suction == GOOD).sum() > 20
    np.testing.assert_array_equal(scores == 1.0, scene.suction == GOOD)


def test_a_perfect_gripper_fcn_read_at_the_points_agrees_with_their_labels(tiny_dataset, tmp_path):
    """A network that outputs each rotation's turned labels exactly, turned back and read at
    the points in the annotation's bin frame, finds the points the lines label good at their
    angle, and far fewer at the neighbouring angle."""
    folder, scene, points_world = _paper_labelled(tiny_dataset, tmp_path)
    heightmap = gripper_heightmap(folder)
    turned = torch.stack([gripper_rotation(heightmap, k)[2] for k in range(GRIPPER_ANGLES)])
    logits = torch.stack([torch.zeros_like(turned, dtype=torch.float32)] * 3, dim=1)
    logits[:, GOOD] = 20.0 * (turned == GOOD)

    def perfect(color, height):
        return logits

    maps = gripper_angle_maps(perfect, heightmap)
    spec = read_labels_spec(folder).gripper
    points = transform_points(invert(np.asarray(spec.T_world_bin)), points_world)
    scores = gripper_maps_at_points(maps, heightmap.inside, spec.grid, points)
    good = scene.gripper == GOOD
    assert good.sum() > 50
    assert np.mean(scores[good] > 0.5) > 0.9
    shifted = np.roll(scores, 1, axis=0)
    assert np.mean(shifted[good] > 0.5) < 0.5 * np.mean(scores[good] > 0.5)
