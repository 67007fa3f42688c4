"""The paper's precision metrics and the non-learned scorers."""

import numpy as np
import pytest

from service.core.config import EndEffectorConfig
from service.core.proportion import wilson
from service.grasping.baseline import gripper_scores, suction_scores
from training.data.annotation_tools import BAD, GOOD, NEUTRAL
from training.eval.precision import Precision, mean_std, top_count

EE = EndEffectorConfig()


def test_top1_counts_the_best_point_and_reports_neutral_ones_it_does_not_count():
    p = Precision()
    p.add(np.array([0.1, 0.9, 0.5]), np.array([BAD, GOOD, BAD]))  # best is good
    p.add(np.array([0.8, 0.2]), np.array([BAD, GOOD]))  # best is bad
    p.add(np.array([0.7, 0.6]), np.array([NEUTRAL, GOOD]))  # best is neutral: not counted
    s = p.summary()
    assert s["top1"] == 0.5 and s["top1_counted"] == 2 and s["events"] == 3
    assert s["top1_of_all"] == pytest.approx(1 / 3)  # the neutral pick is a miss here
    assert s["top1_neutral_share"] == pytest.approx(1 / 3)
    assert s["top1_off_part_share"] is None  # these labels do not say where the parts are


def test_best_points_off_the_parts_are_counted_as_such():
    p = Precision()
    floor = np.array([True, False, False])
    p.add(np.array([0.9, 0.5, 0.1]), np.array([BAD, GOOD, BAD]), floor)  # best on the floor
    p.add(np.array([0.1, 0.5, 0.9]), np.array([BAD, GOOD, GOOD]), floor)
    s = p.summary()
    assert s["top1_off_part_share"] == 0.5 and s["top1"] == 0.5


def test_top_p_percent_takes_exactly_ceil_p_n_points_even_when_all_scores_tie():
    labels = np.where(np.arange(2048) < 20, GOOD, BAD)
    p = Precision(seed=1)
    p.add(np.zeros(2048), labels)  # every score the same
    assert p.tp[1] + p.fp[1] == top_count(1, 2048) == 21
    assert p.tp[50] + p.fp[50] == 1024
    # the tie is broken at random, not in index order (which would give 20 of 21 good)
    assert p.tp[1] < 10
    again = Precision(seed=1)
    again.add(np.zeros(2048), labels)
    assert again.tp == p.tp  # seeded: the same order every time


def test_top1_percent_is_the_best_one_percent_not_the_best_ten():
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


def test_nothing_counted_is_no_precision_and_an_empty_run_is_reported_not_dropped():
    empty = Precision()
    empty.add(np.array([0.9, 0.1]), np.array([NEUTRAL, NEUTRAL]))
    assert empty.top1 is None and empty.summary()["top1_of_all"] == 0.0
    full = Precision()
    full.add(np.array([0.9, 0.1]), np.array([GOOD, BAD]))
    s = mean_std([empty.summary(), full.summary()])
    assert s["top1"]["mean"] == 1.0 and s["top1"]["empty_runs"] == 1
    assert s["top1"]["runs"] == [None, 1.0]
    none = mean_std([empty.summary()])
    assert none["top1"]["mean"] is None and none["top1"]["interval95"] is None


def test_mean_std_and_the_wilson_interval():
    a, b = Precision(), Precision()
    for i in range(10):  # 10 events: 5 then 7 good
        a.add(np.array([1.0, 0.0]), np.array([GOOD if i < 5 else BAD, BAD]))
        b.add(np.array([1.0, 0.0]), np.array([GOOD if i < 7 else BAD, BAD]))
    s = mean_std([a.summary(), b.summary()])
    assert s["top1"]["mean"] == pytest.approx(0.6) and s["top1"]["std"] == pytest.approx(0.1)
    assert s["top1"]["counted"] == 10
    low, high = s["top1"]["interval95"]
    assert low == pytest.approx(0.3127, abs=1e-3) and high == pytest.approx(0.8318, abs=1e-3)
    assert wilson(0, 0) is None and wilson(10, 10)[1] == pytest.approx(1.0)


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


def test_the_precision_chart_keeps_a_long_legend_inside_its_frame():
    """A series name longer than the legend's old fixed width is drawn whole, left of the right
    margin, not cut at the image's edge."""
    from training.eval.charts import line_chart

    name = "hybrid: GCN fast x baseline, as the service scores by default"
    image = line_chart({name: ([1, 50], [0.2, 0.1])}, "t", "x", "y", size=(640, 420))
    right, top = 20, 36  # line_chart's right margin and the plot's top row
    beyond = image[top + 1 : top + 30, 640 - right + 4 :]
    assert (beyond == 255).all()
    legend = image[top + 1 : top + 30, 60 : 640 - right]
    assert (legend != 255).any(axis=2).sum() > 100  # the name is drawn
