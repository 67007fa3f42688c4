"""Automatic annotation on hand-built scenes whose right answers are known."""

import numpy as np
import pytest

from service.core.geometry import make_transform
from training.data.annotation_tools import BAD, GOOD, NEUTRAL
from training.data.auto_labels import grasp_verdicts
from training.data.generate import GeneratorConfig, annotate_scene
from training.sim.parts import Part, cylinder, part_set
from training.sim.physics import settle_in_place
from training.sim.render import NO_NOISE, look_at

CONFIG = GeneratorConfig()
PARTS = {p.name: p for p in part_set("known")}
R_LYING = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
"""Turns a part's z axis onto the bin's x: a rod or tube lying along x."""


def placed(*items):
    """Annotate parts placed by hand: (name, rotation, centre in the bin frame) each."""
    parts = [PARTS[name] if isinstance(name, str) else name for name, _, _ in items]
    poses = np.array([make_transform(R, np.array(c, dtype=float)) for _, R, c in items])
    settled = settle_in_place(parts, poses, CONFIG.bin_size_m)
    camera = look_at(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 0.0]), 0.0)
    rng = np.random.default_rng(0)
    return annotate_scene(parts, settled, np.eye(4), camera, CONFIG, rng, NO_NOISE), settled


def pixel(annotated, point_bin):
    """(row, col) where the overhead camera sees a bin-frame point."""
    K, T = annotated.view.K, annotated.view.T_world_camera
    p = np.linalg.inv(T) @ np.append(point_bin, 1.0)
    return round(K[1, 1] * p[1] / p[2] + K[1, 2]), round(K[0, 0] * p[0] / p[2] + K[0, 2])


def verdict(annotated, xy, theta):
    uv = annotated.top.grid.to_pixel(np.array([xy], dtype=float))
    return grasp_verdicts(
        annotated.top,
        uv,
        np.array([theta]),
        annotated.status,
        CONFIG.end_effectors.gripper,
    )[0]


def test_lone_box_top_is_good_suction_and_its_edges_bad():
    a, settled = placed(("box-carton-120", np.eye(3), (0.0, 0.0, 0.03)))
    assert not settled.supports.any()
    top = 0.06
    assert a.suction[pixel(a, (0.0, 0.0, top))] == GOOD
    assert a.suction[pixel(a, (0.02, -0.015, top))] == GOOD
    for edge in [(0.058, 0.0, top), (-0.058, 0.0, top), (0.0, 0.043, top), (0.0, -0.043, top)]:
        assert a.suction[pixel(a, edge)] == BAD, edge
    assert a.suction[pixel(a, (0.2, 0.15, 0.0))] == NEUTRAL  # bin floor
    assert a.suction[5, 5] == NEUTRAL  # outside the bin


def test_part_under_another_is_bad_and_the_one_on_top_good():
    a, settled = placed(
        ("box-long-160", np.eye(3), (0.0, 0.0, 0.02)),
        ("box-cube-40", np.eye(3), (0.0, 0.0, 0.06)),
    )
    assert settled.supports[0, 1] and a.status.pinned[0] and not a.status.pinned[1]
    lower = a.hits.mesh_ids == 6  # ground + 5 bin meshes come first
    assert lower.sum() > 1000
    assert (a.suction[lower] == BAD).all()
    assert a.suction[pixel(a, (0.0, 0.0, 0.08))] == GOOD
    assert verdict(a, (0.06, 0.0), 0.0) == BAD  # a gripper on the pinned box: bad as well


def test_lying_cylinder_is_a_good_grasp_across_its_axis_and_bad_along_it():
    a, _ = placed(("rod-20x120", R_LYING, (0.0, 0.0, 0.01)))
    across, along = 0.0, np.pi / 2  # closing along the bin's y / x; the rod lies along x
    assert verdict(a, (0.0, 0.0), across) == GOOD
    assert verdict(a, (0.03, 0.0), across) == GOOD
    assert verdict(a, (0.0, 0.0), along) == BAD
    good = [line for line in a.lines if line.label == GOOD]
    bad = [line for line in a.lines if line.label == BAD]
    assert good and bad
    assert all(abs(np.sin(line.theta_rad)) < 0.5 for line in good)  # all close across the rod
    assert any(abs(np.sin(line.theta_rad)) > 0.9 for line in bad)


def test_part_wider_than_the_opening_is_bad_either_way():
    a, _ = placed(("box-carton-120", np.eye(3), (0.0, 0.0, 0.03)))  # 120 x 90 mm, 70 mm opening
    assert verdict(a, (0.0, 0.0), 0.0) == BAD
    assert verdict(a, (0.0, 0.0), np.pi / 2) == BAD
    assert not [line for line in a.lines if line.label == GOOD]


def test_the_opening_decides_a_rod():
    a, _ = placed(("rod-20x120", R_LYING, (0.0, 0.0, 0.01)))
    uv = a.top.grid.to_pixel(np.array([[0.0, 0.0]]))
    gripper = CONFIG.end_effectors.gripper
    for opening, expected in ((0.07, GOOD), (0.02, NEUTRAL), (0.015, BAD)):
        narrow = gripper.model_copy(update={"max_opening_m": opening})
        got = grasp_verdicts(a.top, uv, np.zeros(1), a.status, narrow)
        assert got[0] == expected, opening


def test_part_touching_the_wall_leaves_no_finger_clearance_on_that_side():
    W = CONFIG.bin_size_m[1]
    a, _settled = placed(("box-cube-40", np.eye(3), (0.0, W / 2 - 0.0201, 0.02)))
    assert verdict(a, (0.0, W / 2 - 0.02), 0.0) == BAD  # fingers along y: one would hit the wall
    assert verdict(a, (0.0, W / 2 - 0.02), np.pi / 2) == GOOD  # along the wall: free
    free, _ = placed(("box-cube-40", np.eye(3), (0.0, 0.0, 0.02)))
    assert verdict(free, (0.0, 0.0), 0.0) == GOOD


def test_too_heavy_for_the_cup_is_bad_suction():
    a, _ = placed(("plate-2holes-140", np.eye(3), (0.0, 0.0, 0.003)))
    assert PARTS["plate-2holes-140"].mass_kg > CONFIG.end_effectors.suction.max_payload_kg
    plate = a.hits.mesh_ids == 6
    assert (a.suction[plate] == BAD).all()


def test_a_gently_curved_face_seals_and_a_tight_one_does_not():
    drum = Part("drum", "test", cylinder(0.08, 0.1), 50.0, (0.8, 0.8, 0.8))  # foam, r = 80 mm
    a, _ = placed((drum, R_LYING, (0.0, 0.0, 0.08)))
    assert a.suction[pixel(a, (0.0, 0.0, 0.16))] == GOOD
    thin, _ = placed(("rod-20x120", R_LYING, (0.0, 0.0, 0.01)))  # 10 mm radius
    rod = thin.hits.mesh_ids == 6
    assert not (thin.suction[rod] == GOOD).any()
    assert thin.suction[pixel(thin, (0.0, 0.007, 0.017))] == BAD


@pytest.mark.parametrize("name", ["washer-24", "rod-8x80"])
def test_small_parts_give_no_good_suction(name):
    R = R_LYING if name.startswith("rod") else np.eye(3)
    a, _ = placed((name, R, (0.0, 0.0, 0.004)))
    part = a.hits.mesh_ids == 6
    assert part.sum() > 20
    assert not (a.suction[part] == GOOD).any()
