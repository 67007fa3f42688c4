"""The paper's 2D -> 3D label conversion, the heightmap grid and the gripper angle convention."""

import numpy as np
import pytest

from service.core.geometry import make_transform
from service.core.scene import View
from service.grasping.gripper_angles import (
    GRIPPER_ANGLES,
    angle_index,
    closing_direction,
    rotate_for_angle,
)
from service.perception.heightmap import HeightmapGrid, fill_holes, heightmap
from training.data.annotation_tools import BAD, GOOD, NEUTRAL, PixelLine
from training.data.labels_3d import (
    GripperLine,
    gripper_point_labels,
    lines_from_pixels,
    lines_to_pixels,
    suction_point_labels,
)

GRID = HeightmapGrid(0.6, 0.4, 0.002)


def test_grid_pixels_and_bin_coordinates():
    assert GRID.shape == (200, 300)
    np.testing.assert_allclose(GRID.to_bin(np.array([0.0, 0.0])), [-0.299, 0.199])
    xy = np.random.default_rng(0).uniform(-0.2, 0.2, (50, 2))
    np.testing.assert_allclose(GRID.to_bin(GRID.to_pixel(xy)), xy)
    padded = HeightmapGrid(0.6, 0.4, 0.002, margin_m=0.03)
    assert padded.shape == (230, 330)
    np.testing.assert_allclose(padded.to_bin(padded.to_pixel(xy)), xy)


def test_heightmap_keeps_the_top_point_and_round_trips_to_the_cloud():
    rng = np.random.default_rng(1)
    points = np.c_[rng.uniform([-0.29, -0.19], [0.29, 0.19], (5000, 2)), rng.uniform(0, 0.1, 5000)]
    colors = rng.uniform(0, 1, (5000, 3))
    height, color = heightmap(points, colors, GRID)
    filled = np.isfinite(height)
    uv = np.floor(GRID.to_pixel(points[:, :2]) + 0.5).astype(int)
    for i in rng.choice(5000, 200, replace=False):
        u, v = uv[i]
        same = (uv[:, 0] == u) & (uv[:, 1] == v)
        top = np.argmax(np.where(same, points[:, 2], -1))
        assert height[v, u] == pytest.approx(points[top, 2], abs=1e-6)
        np.testing.assert_allclose(color[v, u], colors[top], atol=1e-6)
        assert np.abs(GRID.to_bin(np.array([u, v], float)) - points[i, :2]).max() <= 0.001 + 1e-9
    assert not filled.all()


def test_fill_holes_closes_pinholes_only():
    height = np.full((20, 20), 0.05, dtype=np.float32)
    height[5, 5] = np.nan
    height[10:18, 10:18] = np.nan
    color = np.ones((20, 20, 3), dtype=np.float32)
    out, out_color = fill_holes(height, color, passes=2)
    assert out[5, 5] == pytest.approx(0.05) and out_color[5, 5, 0] == 1.0
    assert np.isnan(out[13:15, 13:15]).all()  # a real gap stays a gap


def _fill_holes_pixel_by_pixel(height, color, passes):
    """The rule, one pixel at a time: an empty pixel takes the height and colour of its
    highest filled 8-neighbour, the first in row-major order where two are as high."""
    height, color = height.copy(), color.copy()
    rows, cols = height.shape
    for _ in range(passes):
        before = height.copy()
        for v, u in zip(*np.nonzero(np.isnan(before)), strict=True):
            best = None
            for dv in (-1, 0, 1):
                for du in (-1, 0, 1):
                    y, x = v + dv, u + du
                    if (dv, du) == (0, 0) or not (0 <= y < rows and 0 <= x < cols):
                        continue
                    if not np.isnan(before[y, x]) and (best is None or before[y, x] > before[best]):
                        best = (y, x)
            if best is not None:
                height[v, u], color[v, u] = before[best], color[best]
    return height, color


def test_fill_holes_takes_the_first_of_equally_high_neighbours():
    """Heights on a coarse ladder, so that many empty pixels have two or more equally high
    neighbours, and holes of every size: the filter gives what the pixel-by-pixel rule does,
    heights and colours to the bit."""
    rng = np.random.default_rng(7)
    height = (np.round(rng.random((40, 50)) * 3) / 100).astype(np.float32)
    height[rng.random(height.shape) < 0.55] = np.nan
    height[20:32, 20:32] = np.nan  # too large for two passes
    color = rng.random((40, 50, 3)).astype(np.float32)
    out, out_color = fill_holes(height, color, passes=2)
    expected, expected_color = _fill_holes_pixel_by_pixel(height, color, passes=2)
    assert np.array_equal(out, expected, equal_nan=True)
    assert np.array_equal(out_color, expected_color)
    assert np.isnan(height).sum() > np.isnan(out).sum() > 0


def test_angle_convention():
    for k in range(GRIPPER_ANGLES):
        theta = 2 * np.pi * k / GRIPPER_ANGLES
        rotated = rotate_for_angle(closing_direction(theta)[None], k)[0]
        np.testing.assert_allclose(rotated, [0.0, 1.0, 0.0], atol=1e-12)
    assert angle_index(np.radians(11.0)) == 0 and angle_index(np.radians(12.0)) == 1
    assert angle_index(np.radians(-5.0)) == 0 and angle_index(np.radians(350.0)) == 0


def test_lines_round_trip_through_heightmap_pixels():
    lines = [GripperLine(0.1, -0.05, t, 0.012, GOOD) for t in np.linspace(0, 2 * np.pi, 9)[:-1]]
    back = lines_from_pixels(lines_to_pixels(lines, GRID), GRID)
    for a, b in zip(lines, back, strict=True):
        assert (b.x_m, b.y_m, b.radius_m) == pytest.approx((a.x_m, a.y_m, a.radius_m))
        assert np.cos(b.theta_rad - a.theta_rad) == pytest.approx(1.0)


def test_a_vertical_line_on_the_heightmap_closes_along_the_bins_y():
    (line,) = lines_from_pixels([PixelLine(100, 50, 100, 56, GOOD)], GRID)
    np.testing.assert_allclose(np.abs(closing_direction(line.theta_rad)), [0, 1, 0], atol=1e-12)
    assert line.radius_m == pytest.approx(0.012)


def plane(z=0.02, step=0.002):
    x, y = np.meshgrid(np.arange(-0.1, 0.1, step), np.arange(-0.1, 0.1, step))
    return np.c_[x.ravel(), y.ravel(), np.full(x.size, z)]


def test_gripper_labels_go_to_the_lines_rotation_and_its_opposite_within_the_radius():
    points = plane()
    lines = [GripperLine(0.05, 0.0, np.radians(22.5), 0.0101, GOOD)]
    labels, dropped = gripper_point_labels(points, lines)
    assert labels.shape == (16, len(points)) and dropped == 0
    near = np.linalg.norm(points - [0.05, 0.0, 0.02], axis=1) <= 0.0101
    for k in range(16):
        expected = np.where(near, GOOD, NEUTRAL) if k in (1, 9) else np.full(len(points), NEUTRAL)
        np.testing.assert_array_equal(labels[k], expected)


def test_overlapping_good_and_bad_lines_leave_the_overlap_neutral_and_lines_off_the_cloud_drop():
    points = plane()
    lines = [
        GripperLine(0.0, 0.0, 0.0, 0.01, GOOD),
        GripperLine(0.01, 0.0, 0.0, 0.01, BAD),
        GripperLine(0.5, 0.5, 0.0, 0.01, GOOD),
    ]
    labels, dropped = gripper_point_labels(points, lines)
    assert dropped == 1
    d_good = np.linalg.norm(points[:, :2] - [0.0, 0.0], axis=1) <= 0.01
    d_bad = np.linalg.norm(points[:, :2] - [0.01, 0.0], axis=1) <= 0.01
    assert (labels[0][d_good & d_bad] == NEUTRAL).all()
    assert (labels[0][d_good & ~d_bad] == GOOD).all()
    assert (labels[0][d_bad & ~d_good] == BAD).all()


def test_suction_labels_come_from_the_pixel_each_point_projects_to_unless_hidden():
    K = np.array([[500.0, 0, 49.5], [0, 500.0, 39.5], [0, 0, 1]])
    T_world_camera = make_transform(np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.0, 1.0]))
    depth = np.full((80, 100), 1.0, dtype=np.float32)
    view = View(np.zeros((80, 100, 3), np.uint8), depth, K, T_world_camera)
    mask = np.zeros((80, 100), np.uint8)
    mask[:, :50], mask[:, 50:] = GOOD, BAD
    points = np.array([[-0.02, 0.0, 0.0], [0.02, 0.0, 0.0], [-0.02, 0.0, 0.2], [5.0, 0.0, 0.0]])
    labels = suction_point_labels(points, [view], {0: mask})
    # left of the optical axis in the image -> good; right -> bad; hidden -> neutral; outside
    np.testing.assert_array_equal(labels, [GOOD, BAD, NEUTRAL, NEUTRAL])
