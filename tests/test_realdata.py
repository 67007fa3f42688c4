"""Real SR300 scenes (../shared/realdata): loading, fusion and localization cope with real noise."""

from __future__ import annotations

import json

import numpy as np

from service.core.config import PreprocessConfig
from service.core.geometry import invert, transform_points
from service.core.scene import load_scene
from service.perception.pipeline import crop_to_bin, depth_to_points, preprocess


def test_arc_twocam_views_load_fuse_and_localize(realdata):
    folder = realdata / "arc-twocam"
    scene = load_scene(folder)
    assert len(scene.views) == 2
    result = preprocess(scene)
    reference = np.array(
        json.loads((folder / "scene.json").read_text())["reference"]["bin_middle_bottom_world"]
    )
    T = result.T_world_bin
    # The reference is approximate, and the two views alone put the bin 2.3 cm apart across and
    # 8 cm apart in height (their calibration): the fused fit lies between them and says so.
    footprint_error = np.linalg.norm(T[:2, 3] - reference[:2])
    assert footprint_error < 0.06, footprint_error
    assert result.bin_fit.suspect
    x = T[:3, 0]
    yaw = np.degrees(np.arctan2(x[1], x[0]))
    assert min(abs(yaw), 180 - abs(yaw)) < 5.0, yaw
    # Both views see into the bin: each gives a good share of the points inside it.
    for view in scene.views:
        points, _ = depth_to_points(view, 4.0)
        inside = crop_to_bin(
            transform_points(invert(T), points), result.bin_size_m, PreprocessConfig()
        )
        assert inside.mean() > 0.25, inside.mean()
    assert result.bin_fit.measured == (False, False, True)


def test_arc_suction_localizes_a_bin_of_plausible_size(realdata):
    result = preprocess(load_scene(realdata / "arc-suction"))
    length, width, height = result.bin_size_m
    assert 0.3 <= length <= 0.8 and 0.2 <= width <= 0.6 and 0.1 <= height <= 0.4
    assert result.bin_fit.measured == (True, True, True)
    assert result.T_world_bin[2, 2] < -0.7  # bin up points back towards the overhead camera
    assert result.num_points["outliers"] > 8192
