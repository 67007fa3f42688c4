"""Dense gripper labels: the annotator's verdict at every point on top of a part, on a
hand-built scene with known answers and on a generated scene beside its lines."""

import shutil

import numpy as np
import pytest

from service.core.config import EndEffectorConfig, PipelineConfig
from service.core.geometry import make_transform, rotation_z, transform_points
from service.grasping.gripper_angles import angle_index
from service.perception.pipeline import preprocess
from training.data.annotation_tools import BAD, GOOD, NEUTRAL
from training.data.dense_labels import DENSE_TOP_TOLERANCE_M, dense_gripper_labels
from training.data.generate import GeneratorConfig, generate_scene
from training.data.labelled_scene import load_labelled_scene, point_labels
from training.sim.parts import part_set
from training.sim.truth import TRUTH_FILE, SceneTruth

GRIPPER = EndEffectorConfig().gripper
ROD = next(p for p in part_set("known") if p.name == "rod-20x120")
R_LYING = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
"""Turns the rod's axis onto the bin's x."""


def test_a_lying_rod_is_good_across_and_bad_along_at_every_angle_pair():
    T_world_bin = make_transform(rotation_z(0.7), np.array([0.3, -0.2, 0.5]))
    truth = SceneTruth(
        parts=[ROD],
        T_bin_parts=make_transform(R_LYING, np.array([0.0, 0.0, 0.01]))[None],
        pinned=np.zeros(1, bool),
        T_world_bin=T_world_bin,
        bin_size_m=(0.6, 0.4, 0.23),
    )
    points_bin = np.array(
        [
            [0.0, 0.0, 0.0199],  # on top of the rod, its middle
            [0.03, 0.0, 0.0199],  # on top, off the middle
            [0.0, 0.005, 0.0187 - 2 * DENSE_TOP_TOLERANCE_M],  # the rod's underside (top: 18.7 mm)
            [0.2, 0.15, 0.0],  # the floor
        ]
    )
    on_part = np.array([True, True, True, False])
    labels, judged = dense_gripper_labels(
        transform_points(T_world_bin, points_bin), on_part, truth, GRIPPER
    )
    assert labels.shape == (16, 4) and judged.tolist() == [True, True, False, False]
    across, along = int(angle_index(0.0)), int(angle_index(np.pi / 2))
    for point in (0, 1):
        assert labels[across, point] == labels[across + 8, point] == GOOD
        assert labels[along, point] == labels[(along + 8) % 16, point] == BAD
    assert (labels[:, 2:] == NEUTRAL).all()


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    folder = tmp_path_factory.mktemp("dense") / "s"
    generate_scene(folder, 3, "known", GeneratorConfig())
    labelled = load_labelled_scene(folder)
    return folder, labelled, preprocess(labelled.scene, PipelineConfig())


def test_dense_labels_agree_with_the_lines_and_add_good_points(generated):
    _, labelled, result = generated
    labels = point_labels(labelled, result, "scene")
    lines, dense = labels.gripper, labels.gripper_dense
    assert dense.shape == lines.shape
    np.testing.assert_array_equal(dense[:8], dense[8:])  # a grasp is theta and theta + 180
    assert (dense[:, labels.off_part] == BAD).all()  # the container stays bad
    assert (dense == GOOD).sum() > 3 * (lines == GOOD).sum()
    on_good_lines = dense[lines == GOOD]
    assert (on_good_lines == GOOD).mean() > 0.8 and (on_good_lines == BAD).mean() < 0.05
    assert point_labels(labelled, result, "paper").gripper_dense is None


def test_a_scene_without_the_simulators_truth_has_no_dense_labels(generated, tmp_path):
    folder, _, result = generated
    copy = tmp_path / "user-like"
    shutil.copytree(folder, copy)
    (copy / TRUTH_FILE).unlink()
    labels = point_labels(load_labelled_scene(copy), result, "scene")
    assert labels.gripper is not None and labels.gripper_dense is None
