"""The paper's precision metrics and the non-learned scorers."""

import math

import numpy as np
import pytest

from service.core.config import EndEffectorConfig
from service.grasping.baseline import gripper_scores, suction_scores
from training.data.annotation_tools import BAD, GOOD, NEUTRAL
from training.eval.precision import Precision, mean_std

EE = EndEffectorConfig()


def test_top1_counts_the_best_point_and_ignores_neutral():
    p = Precision()
    p.add(np.array([0.1, 0.9, 0.5]), np.array([BAD, GOOD, BAD]))  # best is good
    p.add(np.array([0.8, 0.2]), np.array([BAD, GOOD]))  # best is bad
    p.add(np.array([0.7, 0.6]), np.array([NEUTRAL, GOOD]))  # best is neutral: not counted
    assert (p.top1_tp, p.top1_fp) == (1, 1)
    assert p.top1 == 0.5
    assert p.scenes == 3


def test_top1_percent_is_the_99th_percentile_not_the_90th():
    scores = np.arange(1000, dtype=float)
    labels = np.full(1000, BAD)
    labels[-10:] = GOOD  # the best 1 % are good, the next 9 % bad
    p = Precision()
    p.add(scores, labels)
    assert p.top(1) == 1.0
    assert p.top(10) == pytest.approx(0.1)
    assert p.summary()["top1_percent"] == 1.0


def test_precision_is_pooled_over_scenes_before_dividing():
    p = Precision()
    p.add(np.arange(100.0), np.where(np.arange(100) >= 99, GOOD, BAD))  # top 1 %: 1 TP
    labels = np.full(300, BAD)
    p.add(np.arange(300.0), labels)  # top 1 %: 3 FP
    assert p.top(1) == pytest.approx(1 / 4)
    assert math.isnan(Precision().top1)


def test_mean_and_std_over_runs():
    runs = [
        {"top1": 0.5, "top1_percent": 0.4, "curve": {"1": 0.4}, "scenes": 3},
        {"top1": 0.7, "top1_percent": 0.6, "curve": {"1": 0.6}, "scenes": 3},
    ]
    s = mean_std(runs)
    assert s["top1"]["mean"] == pytest.approx(0.6) and s["top1"]["std"] == pytest.approx(0.1)
    assert s["curve"]["1"]["runs"] == [0.4, 0.6]


def scene(box_size=(0.1, 0.03, 0.03)):
    """A 2 mm grid of points: bin floor plus one box lying at the origin; normals up."""
    x, y = np.meshgrid(np.arange(-0.15, 0.15, 0.002), np.arange(-0.1, 0.1, 0.002))
    x, y = x.ravel(), y.ravel()
    lx, ly, lz = box_size
    on_box = (np.abs(x) <= lx / 2) & (np.abs(y) <= ly / 2)
    points = np.c_[x, y, np.where(on_box, lz, 0.0)]
    normals = np.tile([0.0, 0.0, 1.0], (len(points), 1))
    return points, normals


def nearest(points, xyz):
    return int(np.argmin(np.linalg.norm(points - np.asarray(xyz), axis=1)))


def test_suction_baseline_prefers_the_middle_of_a_flat_top_to_its_edge_and_the_floor():
    points, normals = scene(box_size=(0.1, 0.06, 0.03))
    query = np.array(
        [
            nearest(points, (0, 0, 0.03)),
            nearest(points, (0.05, 0, 0.03)),
            nearest(points, (0.12, 0.08, 0)),
        ]
    )
    middle, edge, floor = suction_scores(points, normals, query, EE.suction)
    assert middle > 0.8 and edge < 0.2 and floor == 0.0


def test_gripper_baseline_grips_across_a_narrow_box_not_along_it():
    points, _ = scene(box_size=(0.1, 0.03, 0.03))  # 100 mm along x, 30 mm along y
    query = np.array([nearest(points, (0, 0, 0.03)), nearest(points, (0.12, 0.08, 0))])
    scores = gripper_scores(points, query, (0.3, 0.2, 0.1), EE.gripper)
    assert scores.shape == (16, 2)
    assert scores[0, 0] == pytest.approx(1.0)  # closing along y: fingers beside the box
    assert scores[4, 0] == 0.0  # closing along x: 100 mm does not fit the 70 mm opening
    np.testing.assert_array_equal(scores[:8], scores[8:])
    assert (scores[:, 1] == 0).all()  # the floor is no grasp
