"""Grasp pose geometry: tool frames, quaternions, gripper opening, walls, spreading out."""

from __future__ import annotations

import numpy as np
import pytest

from service.api.schemas import AvoidRegion, Vector3
from service.core.config import (
    GRIPPER_SUPPORT_TIP_HEIGHT_M,
    GRIPPER_TIP_CLEARANCE_M,
    OVERSHADOW_CELL_M,
    OVERSHADOW_RADIUS_M,
    OVERSHADOW_SCALE_M,
    PILE_TOP_WEIGHT_ON_FLOOR,
    SUPPORT_CLEARANCE_M,
    SuctionCup,
    TwoFingerGripper,
)
from service.core.geometry import (
    make_transform,
    outside_balls,
    quaternion_xyzw,
    rotation_from_quaternion,
    rotation_z,
)
from service.grasping.detector import avoided_in_bin
from service.grasping.grasp_geometry import (
    cup_patches,
    cup_shifts,
    grip_offset_m,
    gripper_clear_of_walls,
    gripper_opening,
    gripper_rotation,
    spread_out,
    suction_clear_of_walls,
    suction_rotations,
)
from service.grasping.gripper_angles import closing_direction
from service.perception.heightmap import HeightmapGrid
from service.perception.pointcloud import voxel_downsample

BIN = (0.6, 0.4, 0.2)


def test_quaternion_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(200):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        R = rotation_from_quaternion(q)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        back = quaternion_xyzw(R)
        assert back[3] >= 0
        np.testing.assert_allclose(back, q if q[3] >= 0 else -q, atol=1e-9)


def test_suction_tool_approaches_against_the_normal():
    rng = np.random.default_rng(1)
    normals = rng.normal(size=(100, 3))
    normals[:, 2] = np.abs(normals[:, 2])
    normals[0] = [1.0, 0.0, 0.0]  # approach along x: the tool's x falls back to the bin's y
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    R = suction_rotations(normals)
    np.testing.assert_allclose(R[:, :, 2], -normals, atol=1e-12)
    np.testing.assert_allclose(np.einsum("mji,mjk->mik", R, R), np.tile(np.eye(3), (100, 1, 1)),
                               atol=1e-12)  # fmt: skip
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)


@pytest.mark.parametrize("k", range(16))
def test_gripper_tool_closes_along_its_angle(k):
    theta = 2 * np.pi * k / 16
    R = gripper_rotation(theta)
    np.testing.assert_allclose(R[:, 1], closing_direction(theta), atol=1e-12)
    np.testing.assert_allclose(R[:, 2], [0, 0, -1], atol=1e-12)
    assert np.isclose(np.linalg.det(R), 1.0)


def _box_heightmap(width_m: float, height_m: float, centre_y: float = 0.0):
    """Floor at 0 with a box 10 cm long along x and `width_m` along y standing on it."""
    grid = HeightmapGrid(BIN[0], BIN[1])
    xy = grid.centres()
    box = (np.abs(xy[..., 0]) < 0.05) & (np.abs(xy[..., 1] - centre_y) < width_m / 2)
    return grid, np.where(box, height_m, 0.0).astype(np.float32)


def test_gripper_opening_measures_the_part_across_the_closing_line():
    gripper = TwoFingerGripper()
    grid, height = _box_heightmap(0.03, 0.05, centre_y=0.01)
    contact = np.array([[0.0, 0.0, 0.05], [0.0, 0.0, 0.05]])  # off-centre on the box's top
    theta = np.array([0.0, np.pi / 2])  # closing along y (across 3 cm), along x (10 cm)
    opening = gripper_opening(height, grid, contact, theta, gripper)
    centre, width, depth = opening.centre_bin, opening.width_m, opening.depth_m
    assert width[0] == pytest.approx(0.03 + 2 * gripper.clearance_m, abs=0.004)
    assert opening.face_angle_rad[0] == pytest.approx(0.0, abs=1e-9), "square to the box"
    assert centre[0, 1] == pytest.approx(0.01, abs=0.002), "centred between the box's faces"
    assert depth[0] == pytest.approx(gripper.finger_depth_m)
    assert centre[0, 2] == pytest.approx(0.05 - gripper.finger_depth_m)
    assert width[1] == gripper.max_opening_m, "10 cm does not fit: clipped to the maximum"


def test_a_grip_near_one_end_of_a_long_part_is_far_from_its_middle():
    """A bar 200 mm long along x, 20 mm wide and high, closed across its width: at its middle
    the part reaches as far either way along the fingers' width; 20 mm from one end it reaches
    20 mm one way and 180 mm the other, 80 mm off its middle, or 15 mm within a 5 cm reach."""
    gripper = TwoFingerGripper()
    grid = HeightmapGrid(BIN[0], BIN[1])
    xy = grid.centres()
    bar = (np.abs(xy[..., 0]) < 0.1) & (np.abs(xy[..., 1]) < 0.01)
    height = np.where(bar, 0.02, 0.0).astype(np.float32)
    centres = np.array([[0.0, 0.0, 0.005], [0.08, 0.0, 0.005]])
    theta, width, top = np.zeros(2), np.full(2, 0.026), np.full(2, 0.02)
    offset = grip_offset_m(height, grid, centres, theta, width, top, gripper, 0.2)
    np.testing.assert_allclose(offset, [0.0, 0.08], atol=0.002)
    near = grip_offset_m(height, grid, centres, theta, width, top, gripper, 0.05)
    np.testing.assert_allclose(near, [0.0, 0.015], atol=0.002)


def test_gripper_opening_measures_a_turned_part_at_its_widest_under_the_finger():
    """A 100 x 20 mm bar turned 30 degrees from the x axis, closed along y: through its centre
    it is 23 mm across, but under a 16 mm wide finger it reaches 16 mm from the centre on
    each side (the bar's centre line is 4.6 mm off at the finger's edge)."""
    gripper = TwoFingerGripper()
    grid = HeightmapGrid(BIN[0], BIN[1])
    xy = grid.centres()
    a = np.radians(30.0)
    u = xy[..., 0] * np.cos(a) + xy[..., 1] * np.sin(a)
    v = -xy[..., 0] * np.sin(a) + xy[..., 1] * np.cos(a)
    height = np.where((np.abs(u) < 0.05) & (np.abs(v) < 0.01), 0.03, 0.0).astype(np.float32)
    opening = gripper_opening(height, grid, np.array([[0.0, 0.0, 0.03]]), np.zeros(1), gripper)
    width, depth = opening.width_m, opening.depth_m
    reach = 0.01 / np.cos(a) + 0.008 * np.tan(a)  # 16.1 mm
    assert width[0] >= 2 * (reach + gripper.clearance_m) - 0.004  # a 2 mm cell each side
    assert depth[0] == pytest.approx(gripper.finger_depth_m)
    # its edge meets the fingers at 30 degrees: beyond the friction cone (26.6 degrees)
    assert opening.face_angle_rad[0] == pytest.approx(a, abs=np.radians(6))
    assert opening.face_angle_rad[0] > np.arctan(gripper.friction)


def test_bilinear_sampling_interpolates_between_pixel_centres():
    from service.perception.heightmap import sample_bilinear

    image = np.array([[0.0, 1.0], [2.0, 3.0]])
    uv = np.array([[0.0, 0.0], [1.0, 1.0], [0.5, 0.0], [0.5, 0.5], [-3.0, 9.0]])
    np.testing.assert_allclose(sample_bilinear(image, uv), [0.0, 3.0, 0.5, 1.5, 2.0])


def _turned_box(angle_rad: float, size_m: float = 0.04, height_m: float = 0.04):
    """A square box of `size_m` turned `angle_rad` about z, centred at the origin."""
    grid = HeightmapGrid(BIN[0], BIN[1])
    xy = grid.centres()
    u = xy[..., 0] * np.cos(angle_rad) + xy[..., 1] * np.sin(angle_rad)
    v = -xy[..., 0] * np.sin(angle_rad) + xy[..., 1] * np.cos(angle_rad)
    inside = (np.abs(u) < size_m / 2) & (np.abs(v) < size_m / 2)
    return grid, np.where(inside, height_m, 0.0).astype(np.float32)


def test_a_corner_under_the_finger_is_not_measured_square():
    """A 40 mm box turned 45 degrees and closed along y through its centre: each finger meets
    a corner, where the faces either side run at 45 degrees to it. A fit across the whole
    finger would average the two sides to square; the finger's faces say 45. (Within 10
    degrees: on 2 mm cells a turned edge is a staircase.)"""
    gripper = TwoFingerGripper()
    grid, height = _turned_box(np.radians(45.0))
    opening = gripper_opening(height, grid, np.array([[0.0, 0.0, 0.04]]), np.zeros(1), gripper)
    assert opening.face_angle_rad[0] == pytest.approx(np.radians(45.0), abs=np.radians(10))
    assert not opening.holds(gripper.friction)[0]
    grid, height = _turned_box(np.radians(10.0))
    opening = gripper_opening(height, grid, np.array([[0.0, 0.0, 0.04]]), np.zeros(1), gripper)
    assert opening.face_angle_rad[0] == pytest.approx(np.radians(10.0), abs=np.radians(10))
    assert opening.face_tilt_rad[0] < np.radians(5), "a box's faces are vertical"
    assert opening.holds(gripper.friction)[0]


def test_a_finger_on_a_sloping_face_slips():
    """A ridge 40 mm high whose sides slope 45 degrees from vertical, closed across it: seen
    from above its outline is square to the fingers, but the faces they press on slope past
    the friction cone; a ridge with sides 10 degrees from vertical holds."""
    gripper = TwoFingerGripper()
    grid = HeightmapGrid(BIN[0], BIN[1])
    y = np.abs(grid.centres()[..., 1])
    for slope_deg, held in ((45.0, False), (10.0, True)):
        ridge = 0.04 - np.maximum(y - 0.005, 0.0) / np.tan(np.radians(slope_deg))
        height = np.clip(ridge, 0.0, None).astype(np.float32)
        contact = np.array([[0.0, 0.0, 0.04]])
        opening = gripper_opening(height, grid, contact, np.zeros(1), gripper)
        assert opening.face_angle_rad[0] < np.radians(5), "square seen from above"
        assert opening.face_tilt_rad[0] == pytest.approx(np.radians(slope_deg), abs=np.radians(8))
        assert bool(opening.holds(gripper.friction)[0]) is held


def test_the_friction_margin_falls_from_square_faces_to_the_cones_edge():
    """A box square to the fingers has its faces well inside the friction cone (margin near
    1); turned 15 degrees it holds with less margin; turned 45 degrees (a corner under each
    finger, beyond the 26.6 degree cone) it has none. A grasp too shallow to be measured has
    none either."""
    gripper = TwoFingerGripper()
    margins = []
    for angle_deg in (0.0, 15.0, 45.0):
        grid, height = _turned_box(np.radians(angle_deg))
        contact = np.array([[0.0, 0.0, 0.04]])
        opening = gripper_opening(height, grid, contact, np.zeros(1), gripper)
        margins.append(float(opening.friction_margin(gripper.friction)[0]))
    assert margins[0] > 0.9
    assert 0.0 < margins[1] < margins[0]
    assert margins[2] == 0.0
    grid, height = _turned_box(0.0, height_m=0.004)  # shallower than the least grip depth
    opening = gripper_opening(height, grid, np.array([[0.0, 0.0, 0.004]]), np.zeros(1), gripper)
    assert opening.friction_margin(gripper.friction)[0] == 0.0


def test_fingertips_stop_above_the_surface_under_them():
    gripper = TwoFingerGripper()
    grid, height = _box_heightmap(0.03, 0.05)
    beside = np.abs(grid.centres()[..., 1] - 0.024) < 0.006  # a 30 mm part right beside it
    height = np.where(beside & (np.abs(grid.centres()[..., 0]) < 0.05), 0.04, height)
    depth = gripper_opening(height, grid, np.array([[0, 0, 0.05]]), np.zeros(1), gripper).depth_m
    assert depth[0] == pytest.approx(0.05 - 0.04 - GRIPPER_TIP_CLEARANCE_M, abs=1e-6)


def test_gripper_depth_is_limited_by_what_is_under_the_fingers():
    gripper = TwoFingerGripper()
    grid, height = _box_heightmap(0.03, 0.004)  # a 4 mm plate: fingers reach 4 mm at most
    depth = gripper_opening(height, grid, np.array([[0, 0, 0.004]]), np.zeros(1), gripper).depth_m
    assert depth[0] == pytest.approx(0.004 - GRIPPER_SUPPORT_TIP_HEIGHT_M, abs=1e-6)
    assert depth[0] < gripper.min_depth_m


def test_fingertips_beside_a_short_part_go_down_to_the_support_not_to_its_noise():
    """A 9 mm bar on a floor whose cells read up to 3 mm high (depth noise): the fingers stop
    GRIPPER_SUPPORT_TIP_HEIGHT_M above the support, deep enough to hold it; over a 6 mm part
    beside the bar (above the support guard) they stop above that part, as before."""
    gripper = TwoFingerGripper()
    grid, height = _box_heightmap(0.02, 0.009)
    rng = np.random.default_rng(0)
    noisy = np.where(height > 0, height, rng.uniform(-0.003, 0.003, height.shape))
    contact = np.array([[0.0, 0.0, 0.009]])
    depth = gripper_opening(noisy, grid, contact, np.zeros(1), gripper).depth_m
    assert depth[0] == pytest.approx(0.009 - GRIPPER_SUPPORT_TIP_HEIGHT_M, abs=1e-6)
    assert depth[0] >= gripper.min_depth_m, "deep enough to hold the bar"
    beside = (np.abs(grid.centres()[..., 1] - 0.02) < 0.006) & (
        np.abs(grid.centres()[..., 0]) < 0.05
    )
    depth = gripper_opening(np.where(beside, 0.006, noisy), grid, contact, np.zeros(1), gripper)
    assert depth.depth_m[0] == pytest.approx(0.009 - 0.006 - GRIPPER_TIP_CLEARANCE_M, abs=1e-6)


def test_tools_that_would_hit_the_walls_are_dropped():
    cup = SuctionCup()
    contact = np.array([[0.0, 0.0, 0.05], [0.295, 0.0, 0.05], [0.25, 0.0, 0.05]])
    up = suction_rotations(np.array([[0, 0, 1.0]] * 3))
    assert suction_clear_of_walls(contact, up, BIN, cup).tolist() == [True, False, True]
    tilted = suction_rotations(np.array([[0.6, 0, 0.8]] * 3))  # the shaft leans towards +x
    assert suction_clear_of_walls(contact, tilted, BIN, cup).tolist() == [True, False, False]

    gripper = TwoFingerGripper()
    centre = np.array([[0.0, 0.18, 0.05], [0.0, 0.18, 0.05]])
    theta = np.array([0.0, np.pi / 2])  # along y: a finger beyond the +y wall; along x: fine
    width = np.array([0.04, 0.04])
    assert gripper_clear_of_walls(centre, theta, width, BIN, gripper).tolist() == [False, True]


def test_outside_balls_counts_the_surface_as_inside():
    points = np.array([[0, 0, 0], [0.03, 0, 0], [0.0300001, 0, 0], [0, 0.2, 0]])
    centres, radii = np.array([[0, 0, 0], [0, 0.25, 0]]), np.array([0.03, 0.01])
    assert outside_balls(points, centres, radii).tolist() == [False, False, True, True]
    assert outside_balls(points, np.zeros((0, 3)), np.zeros(0)).all()


def test_avoid_regions_apply_to_their_end_effectors_in_the_bin_frame():
    T_world_bin = make_transform(rotation_z(np.pi / 2), np.array([1.0, 2.0, 0.5]))
    regions = [
        AvoidRegion(position_world=Vector3(x=1.0, y=2.1, z=0.5), end_effectors=["suction"]),
        AvoidRegion(position_world=Vector3(x=1.0, y=2.0, z=0.6), radius_m=0.01),
    ]
    suction = avoided_in_bin(regions, "suction", T_world_bin)
    np.testing.assert_allclose(suction.centres_bin, [[0.1, 0, 0], [0, 0, 0.1]], atol=1e-12)
    np.testing.assert_allclose(suction.radii_m, [0.03, 0.01])  # the default, then the one given
    gripper = avoided_in_bin(regions, "gripper", T_world_bin)
    np.testing.assert_allclose(gripper.centres_bin, [[0, 0, 0.1]], atol=1e-12)
    assert gripper.outside(np.array([[0, 0, 0.105], [0.1, 0, 0]])).tolist() == [False, True]
    assert avoided_in_bin([], "gripper", T_world_bin).outside(np.zeros((2, 3))) is None


def test_spread_out_keeps_the_best_of_each_neighbourhood():
    positions = np.array([[0, 0, 0], [0.01, 0, 0], [0.05, 0, 0], [0.055, 0, 0], [0.2, 0, 0.0]])
    order = np.array([1, 0, 3, 2, 4])  # best first
    assert spread_out(positions, order, 0.02, 10) == [1, 3, 4]
    assert spread_out(positions, order, 0.02, 2) == [1, 3]
    assert spread_out(positions, order, 0.0, 10) == [1, 0, 3, 2, 4]


def test_cup_patches_fit_the_surface_under_the_cup():
    x, y = np.meshgrid(np.arange(-0.05, 0.05, 0.002), np.arange(-0.05, 0.05, 0.002))
    x, y = x.ravel(), y.ravel()
    tilted = np.c_[x, y, 0.05 + 0.5 * x]  # a face tilted 26.6 degrees about y
    centres = np.array([[0.0, 0.0, 0.05]])
    patch = cup_patches(tilted, centres, 0.01)
    assert patch.rms_m[0] < 1e-9 and patch.count[0] >= 8 and patch.lip_m[0] < 1e-9
    expected = np.array([-0.5, 0, 1]) / np.hypot(0.5, 1)
    np.testing.assert_allclose(patch.normal[0], expected, atol=1e-9)
    edge = np.c_[x, y, np.where(x < 0.0, 0.05, 0.02)]  # a box's edge with the floor beside it
    assert cup_patches(edge, centres, 0.01).rms_m[0] > SuctionCup().seal_tolerance_m
    assert np.isinf(cup_patches(tilted, np.array([[0.5, 0.5, 0.0]]), 0.01).rms_m[0])  # no points


def test_a_cup_over_an_edge_the_camera_cannot_see_beside_has_no_lip_there():
    """A box's top whose edge is 6 mm from the cup's centre, nothing seen beyond it (the
    shadow a tall part casts): every point under the cup is on one plane, but the lip hangs
    over the edge."""
    x, y = np.meshgrid(np.arange(-0.05, 0.05, 0.002), np.arange(-0.05, 0.05, 0.002))
    top = np.c_[x.ravel(), y.ravel(), np.full(x.size, 0.05)]
    top = top[top[:, 0] < 0.006]
    centres = np.array([[0.0, 0.0, 0.05], [-0.02, 0.0, 0.05]])
    patch = cup_patches(top, centres, 0.01)
    assert patch.rms_m.max() < 1e-9, "flat inside the cup either way"
    assert np.isinf(patch.lip_m[0]), "the lip over the edge finds no surface"
    assert patch.lip_m[1] < 1e-9, "14 mm in from the edge the whole lip rests on the top"


def test_a_lip_just_past_the_edge_of_a_voxelized_face_finds_no_surface():
    """A face voxelized at 2 mm up to its edge (x = 0), nothing seen beyond it: the outermost
    voxel averages its points 1 mm inside the edge, so a cup 9 mm in from the edge, hanging
    1 mm over it, still found a point near its lip; 11.5 mm in, the whole lip rests on it."""
    x, y = np.meshgrid(np.arange(-0.04, 0.0, 0.00025), np.arange(-0.03, 0.03, 0.00025))
    dense = np.c_[x.ravel() + 0.000125, y.ravel() + 0.000125, np.full(x.size, 0.02)]
    face = voxel_downsample(dense, 0.002).points
    assert np.isclose(face[:, 0].max(), -0.001)
    centres = np.array([[-0.009, 0.0, 0.02], [-0.0115, 0.0, 0.02]])
    patch = cup_patches(face, centres, SuctionCup().diameter_m / 2)
    assert np.isinf(patch.lip_m[0]), "1 mm over the edge"
    assert patch.lip_m[1] < 1e-9, "1.5 mm in from the edge"


def test_a_curved_surface_lifts_the_lip_off_the_fitted_plane():
    """A cylinder of 20 mm radius lying along y: the 20 mm cup's lip stands 2.7 mm off its
    tangent plane at the sides, and some 1.7 mm off the best-fit plane of the points under
    it; a cylinder of 100 mm radius stays within the seal tolerance."""
    x, y = np.meshgrid(np.arange(-0.015, 0.015, 0.001), np.arange(-0.015, 0.015, 0.001))
    x, y = x.ravel(), y.ravel()
    centres = np.array([[0.0, 0.0, 0.05]])
    tolerance = SuctionCup().seal_tolerance_m
    for radius, seals in ((0.02, False), (0.1, True)):
        cloud = np.c_[x, y, 0.05 + np.sqrt(radius**2 - x**2) - radius]
        assert bool(cup_patches(cloud, centres, 0.01).lip_m[0] <= tolerance) is seals


def _plate_on_floor(length_m: float, width_m: float) -> np.ndarray:
    """A 2 mm grid seen from above: a plate 20 mm high, `length_m` along x and `width_m` along
    y, centred, on a floor (z = 0) hidden under it."""
    x, y = np.meshgrid(np.arange(-0.05, 0.05, 0.002), np.arange(-0.05, 0.05, 0.002))
    x, y = x.ravel() + 0.001, y.ravel() + 0.001
    on_plate = (np.abs(x) < length_m / 2) & (np.abs(y) < width_m / 2)
    return np.c_[x, y, np.where(on_plate, 0.02, 0.0)]


def test_a_cup_at_a_faces_edge_is_moved_over_onto_the_face():
    """A 20 mm cup 5 mm from the edge of a 32 mm bar hangs over it and does not seal; a shift
    of the ring moves it onto the bar, far enough in to seal. On a bar narrower than the cup
    nothing seals. A shift never takes the cup off its candidate's face: on a 24 mm square
    plate the one centre that seals holds a stray reading 6 mm above the face, and it is not
    used (the plane under it would still seal: one point among some 80)."""
    from scipy.spatial import cKDTree

    cup = SuctionCup()
    tolerance, radius = cup.seal_tolerance_m, cup.diameter_m / 2
    bar = _plate_on_floor(1.0, 0.032)
    at_edge = np.array([[0.001, 0.011, 0.02]])
    before = cup_patches(bar, at_edge, radius)
    assert max(before.rms_m[0], before.lip_m[0]) > tolerance
    centres, patch = cup_shifts(bar, at_edge, radius, cKDTree(bar[:, :2]))
    assert patch.rms_m[0] <= tolerance and patch.lip_m[0] <= tolerance
    assert centres[0, 2] == 0.02 and abs(centres[0, 1]) <= 0.016 - radius
    assert np.hypot(*(centres[0, :2] - at_edge[0, :2])) <= 0.0085

    narrow = _plate_on_floor(1.0, 0.016)
    centres, patch = cup_shifts(narrow, at_edge - [0, 0.01, 0], radius, cKDTree(narrow[:, :2]))
    assert max(patch.rms_m[0], patch.lip_m[0]) > tolerance

    square = _plate_on_floor(0.024, 0.024)
    near_edge = np.array([[0.001, 0.009, 0.02]])
    centres, patch = cup_shifts(square, near_edge, radius, cKDTree(square[:, :2]))
    np.testing.assert_allclose(centres[0], [0.001, 0.001, 0.02], atol=1e-9)  # the one that seals
    stray = np.flatnonzero(np.all(np.abs(square - centres[0]) < 1e-9, axis=1))
    square[stray, 2] += 0.006
    assert cup_patches(square, square[stray], radius).rms_m[0] <= tolerance
    centres, patch = cup_shifts(square, near_edge, radius, cKDTree(square[:, :2]))
    assert centres[0, 2] == 0.02, "the stray reading is not taken as the contact"
    assert max(patch.rms_m[0], patch.lip_m[0]) > tolerance

    lone = np.array([[0.5, 0.5, 0.0]])  # nothing under any shift: kept, unfitted
    centres, patch = cup_shifts(square, lone, radius, cKDTree(square[:, :2]))
    np.testing.assert_array_equal(centres, lone)
    assert np.isinf(patch.rms_m[0]) and patch.count[0] == 0


def test_a_cup_shifted_down_onto_the_support_is_not_returned():
    """The support test holds for where the cup ends up, not only for the point it was
    scored at: a stray reading 4.6 mm up on a floor read 2 mm high (a fit's height error) is
    sampled, its cup hangs over a shadow and leaks, and the shift that seals sets it on the
    floor itself. That grasp picks nothing (the pick judge's off_part), so it is dropped, and
    the detector says why."""
    from service.core.deadline import no_deadline
    from service.grasping.detector import Avoided, Detector
    from service.perception.pipeline import PreprocessResult

    x, y = np.meshgrid(np.arange(-0.05, 0.05, 0.002), np.arange(-0.05, 0.0, 0.002))
    floor = np.c_[x.ravel() + 0.001, y.ravel() + 0.001, np.full(x.size, 0.002)]  # y < 0: seen
    stray = np.array([[0.001, -0.003, 0.0046]])  # beside the shadow at y >= 0
    points = np.concatenate([stray, floor]).astype(np.float32)
    up = np.tile(np.float32([0.0, 0.0, 1.0]), (len(points), 1))
    result = PreprocessResult(
        T_world_bin=np.eye(4),
        bin_fit=None,
        bin_size_m=BIN,
        bin_size_measured=(False, False, False),
        points_bin=points,
        colors=np.full_like(points, 0.5),
        normals_bin=up,
        sample=np.array([0]),
        sampled_with_replacement=False,
        num_points={},
        timings_ms={},
    )
    assert stray[0, 2] > SUPPORT_CLEARANCE_M
    cup = SuctionCup()
    detector = Detector(None, {"suction": "random", "gripper": "baseline"})
    nowhere = Avoided(np.zeros((0, 3)), np.zeros(0))
    poses, _, dropped = detector._suction(result, cup, None, nowhere, 5, 0.02, no_deadline, None)
    assert poses == []
    assert dropped["support"] == 1 and dropped["examined"] == 1


def test_candidates_measured_in_batches_give_the_grasps_of_one_batch(monkeypatch):
    """The detector measures cup patches and gripper openings best-first in batches and stops
    once top_k grasps are kept; the answer is the one a single batch of every candidate
    gives."""
    from pathlib import Path

    from service.client import load_request
    from service.core.scene import sample_scene_dir
    from service.grasping import detector as detector_module

    models = Path(__file__).resolve().parent.parent / "models"
    detector = detector_module.Detector(models, {"suction": "auto", "gripper": "baseline"})
    request = load_request(sample_scene_dir())
    monkeypatch.setattr(detector_module, "CANDIDATE_BATCH", 3)  # many batches
    batched = detector.detect(request)
    monkeypatch.setattr(detector_module, "CANDIDATE_BATCH", 10**6)
    whole = detector.detect(request)
    assert [g.poses.bin for g in batched.grasps] == [g.poses.bin for g in whole.grasps]
    assert [g.width_m for g in batched.grasps] == [g.width_m for g in whole.grasps]
    for effector in ("suction", "gripper"):
        assert len([g for g in batched.grasps if g.end_effector == effector]) > 1


def test_the_gripper_baseline_prefers_the_top_of_the_pile():
    """Two identical 30 mm bars, one on the floor and one on a 20 mm plate: the same grip,
    but the lower one is what others would lie on, so it scores less (pile_top_weight)."""
    from service.grasping.baseline import gripper_scores_on

    gripper = TwoFingerGripper()
    grid = HeightmapGrid(BIN[0], BIN[1])
    xy = grid.centres()
    bar = (np.abs(xy[..., 1]) < 0.015) & (np.abs(np.abs(xy[..., 0]) - 0.1) < 0.04)
    plate = np.abs(xy[..., 0] - 0.1) < 0.09
    height = np.where(bar, 0.03, 0.0) + np.where(plate, 0.02, 0.0)
    tops = np.array([[-0.1, 0.0, 0.03], [0.1, 0.0, 0.05]])
    low, high = gripper_scores_on(grid, height.astype(np.float32), tops, gripper)[0]
    assert low > 0 and high > 0
    floor = PILE_TOP_WEIGHT_ON_FLOOR
    assert low == pytest.approx(high * (floor + (1 - floor) * 0.03 / 0.05))


def test_a_part_with_another_lying_over_it_is_overshadowed():
    """A 10 mm plate on the floor with a 30 mm bar lying across its middle: the plate beside the
    bar has the bar 30 mm above it (the part a neighbour rests on, often pinned), the plate far
    from the bar and the bar's top have nothing above them; the weight falls with it."""
    from service.grasping.baseline import overshadow_m, overshadow_weight

    xy = np.random.default_rng(0).uniform([-0.25, -0.15], [0.25, 0.15], (40_000, 2))
    on_bar = np.abs(xy[:, 0]) < 0.02
    cloud = np.column_stack([xy, np.where(on_bar, 0.04, 0.01)])
    query = np.array([[0.04, 0.0, 0.01], [0.2, 0.0, 0.01], [0.0, 0.05, 0.04]])
    beside, far, top = overshadow_m(cloud, query, BIN, OVERSHADOW_RADIUS_M, OVERSHADOW_CELL_M)
    assert beside == pytest.approx(0.03)
    assert far == 0.0 and top == 0.0
    weight = overshadow_weight(cloud, query, BIN)
    assert weight[1] == weight[2] == 1.0
    assert weight[0] == pytest.approx(np.exp(-0.03 / OVERSHADOW_SCALE_M))


def test_both_end_effectors_scored_side_by_side_give_what_each_gives_alone():
    """The second end effector is scored on another thread beside the first, each network on
    its one-thread session (BESIDE_THREADS): the answer for both is each one's grasps, merged
    by pick rate then score (both cards carry one), exactly as one at a time gives them on all
    cores."""
    from pathlib import Path

    from service.api.schemas import DetectOptions
    from service.client import load_request
    from service.core.scene import sample_scene_dir
    from service.grasping.detector import BESIDE_THREADS, Detector

    models = Path(__file__).resolve().parent.parent / "models"
    detector = Detector(models, {"suction": "auto", "gripper": "hybrid"})
    for loaded in detector.models.values():
        assert loaded.beside is not loaded.network
        options = loaded.beside.session.get_session_options()
        assert options.intra_op_num_threads == BESIDE_THREADS
        assert loaded.network.session.get_session_options().intra_op_num_threads == 0

    def grasps(*effectors: str) -> list[tuple]:
        request = load_request(sample_scene_dir(), DetectOptions(end_effectors=list(effectors)))
        answer = detector.detect(request)
        return [
            (g.end_effector, g.pick_rate.rate, g.score, g.poses.bin, g.width_m)
            for g in answer.grasps
        ]

    both, suction, gripper = grasps("suction", "gripper"), grasps("suction"), grasps("gripper")
    assert {e for e, *_ in both} == {"suction", "gripper"}
    assert both == sorted(suction + gripper, key=lambda g: (-g[1], -g[2]))
    assert grasps("gripper", "suction") == both


def test_a_failing_end_effector_beside_the_first_fails_the_request(monkeypatch):
    """An error in the end effector scored beside the first is the request's error, raised
    only once both have ended."""
    from pathlib import Path

    from service.client import load_request
    from service.core.scene import sample_scene_dir
    from service.grasping.detector import Detector

    models = Path(__file__).resolve().parent.parent / "models"
    detector = Detector(models, {"suction": "baseline", "gripper": "baseline"})

    def broken(*args, **kwargs):
        raise RuntimeError("gripper stage failed")

    monkeypatch.setattr(detector, "_gripper", broken)
    with pytest.raises(RuntimeError, match="gripper stage failed"):
        detector.detect(load_request(sample_scene_dir()))


def test_the_hybrid_scorer_is_the_network_times_the_baseline():
    """`hybrid`: each sampled point's score is the network's raw score times the baseline's
    (which carries the pile-top weight), for either end effector, the gripper's times its
    overshadow weight; the answer names the scorer and the network, and the grasps are ranked
    by those scores."""
    from pathlib import Path

    from service.client import load_request
    from service.core.scene import sample_scene_dir
    from service.grasping.baseline import gripper_scores_on, overshadow_weight, suction_scores
    from service.grasping.detector import Detector, scene_from_request
    from service.perception.heightmap import occupancy_heightmap
    from service.perception.pipeline import preprocess

    models = Path(__file__).resolve().parent.parent / "models"
    detector = Detector(models, {"suction": "hybrid", "gripper": "hybrid"})
    request = load_request(sample_scene_dir())
    answer, trace = detector.detect_traced(request)
    assert {e: s.scorer for e, s in answer.scorers.items()} == {
        "suction": "hybrid",
        "gripper": "hybrid",
    }
    assert answer.scorers["gripper"].model == detector.models["gripper"].card.name

    result = preprocess(scene_from_request(request, None), detector.pipeline)
    i = result.sample
    points, colors, normals = result.points_bin[i], result.colors[i], result.normals_bin[i]
    cup, gripper = detector.effectors.suction, detector.effectors.gripper
    surface = result.geometry_points_bin  # the gripper's surfaces, edges included
    grid, height = occupancy_heightmap(surface, result.bin_size_m)
    baselines = {
        "suction": suction_scores(result.points_bin, result.normals_bin, i, cup),
        "gripper": gripper_scores_on(grid, height, points, gripper)
        * overshadow_weight(surface, points, result.bin_size_m),
    }
    above = points[:, 2] > SUPPORT_CLEARANCE_M
    for effector, baseline in baselines.items():
        network = detector.models[effector].network.scores(points, colors, normals)
        expected = np.where(above, network * baseline, 0.0)
        if effector == "gripper":
            expected = expected.max(axis=0)
        np.testing.assert_allclose(trace.scores[effector], expected, rtol=1e-6, atol=0)
        assert trace.scores[effector].max() > 0
        returned = [g.score for g in answer.grasps if g.end_effector == effector]
        assert returned and returned == sorted(returned, reverse=True)
        assert returned[0] <= expected.max() + 5e-6  # answers round scores to 5 decimals


def test_two_networks_of_one_request_rank_their_neighbours_once():
    """Both networks served: the sampled points' neighbour lists are ranked once, a stage of its
    own, and each network reads the first of them: the probabilities it gives ranking its own
    lists alone, to the bit. One network: no such stage."""
    from pathlib import Path

    from service.client import load_request
    from service.core.scene import sample_scene_dir
    from service.grasping.detector import Detector, scene_from_request, shared_neighbours
    from service.perception.pipeline import preprocess

    models = Path(__file__).resolve().parent.parent / "models"
    detector = Detector(models, {"suction": "auto", "gripper": "hybrid"})
    request = load_request(sample_scene_dir())
    assert "neighbours" in detector.detect(request).timings_ms
    result = preprocess(scene_from_request(request, None), detector.pipeline)
    i = result.sample
    cloud = result.points_bin[i], result.colors[i], result.normals_bin[i]
    networks = [m.network for m in detector.models.values()]
    shared = shared_neighbours(networks, result)
    assert shared is not None
    assert shared.shape == (1, len(i), max(n.graph_size or 0 for n in networks))
    for loaded in detector.models.values():
        own = loaded.network.scores(*cloud)
        np.testing.assert_array_equal(loaded.beside.scores(*cloud, shared), own)
    alone = Detector(models, {"suction": "auto", "gripper": "baseline"})
    assert "neighbours" not in alone.detect(request).timings_ms


def test_a_second_session_only_where_two_networks_share_the_cores_by_default():
    """One network loaded, or a thread count given: no one-thread session is made."""
    from pathlib import Path

    from service.grasping.detector import Detector

    models = Path(__file__).resolve().parent.parent / "models"
    alone = Detector(models, {"suction": "auto", "gripper": "baseline"}).models["suction"]
    assert alone.beside is alone.network
    given = Detector(models, {"suction": "auto", "gripper": "hybrid"}, threads=2).models
    assert all(m.beside is m.network for m in given.values())
