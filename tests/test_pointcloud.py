"""Point-cloud primitives on clouds whose answer is known."""

import numpy as np

from service.perception.pointcloud import (
    ball_sums,
    estimate_normals,
    orient_normals,
    outlier_masks,
    voxel_downsample,
)


def test_voxel_downsample_averages_points_and_colours():
    points = np.array([[0.0001, 0.0001, 0.0], [0.0009, 0.0009, 0.0], [0.0051, 0.0, 0.0]])
    colors = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    result = voxel_downsample(points, 0.002, colors, np.array([1, 0, 2]))
    order = np.argsort(result.points[:, 0])
    np.testing.assert_allclose(result.points[order], [[0.0005, 0.0005, 0.0], [0.0051, 0, 0]])
    np.testing.assert_allclose(result.colors[order], [[0.5, 0.0, 0.5], [0.0, 1.0, 0.0]])
    assert sorted(result.view_ids.tolist()) == [1, 2]


def test_voxel_downsample_keeps_each_voxels_mean_and_first_view_in_key_order():
    rng = np.random.default_rng(3)
    points = rng.uniform(-0.02, 0.02, (5000, 3))
    views = rng.integers(0, 4, len(points))
    result = voxel_downsample(points, 0.004, view_ids=views)
    groups: dict[tuple[int, ...], list[int]] = {}
    for i, key in enumerate(map(tuple, np.floor(points / 0.004).astype(int))):
        groups.setdefault(key, []).append(i)
    keys = sorted(groups)
    np.testing.assert_allclose(result.points, [points[groups[k]].mean(axis=0) for k in keys])
    assert result.view_ids.tolist() == [views[groups[k][0]] for k in keys]


def test_normals_of_a_tilted_plane_and_a_sphere():
    rng = np.random.default_rng(0)
    u, v = rng.uniform(-0.2, 0.2, (2, 20000))
    normal = np.array([0.0, np.sin(0.3), np.cos(0.3)])
    e1 = np.array([1.0, 0.0, 0.0])
    e2 = np.cross(normal, e1)
    plane = u[:, None] * e1 + v[:, None] * e2
    n = estimate_normals(plane, 0.05, viewpoints=np.array([0.0, 0.0, 2.0]))
    assert np.degrees(np.arccos(np.clip(n @ normal, -1, 1))).max() < 1.0

    d = rng.normal(size=(30000, 3))
    sphere = 0.3 * d / np.linalg.norm(d, axis=1, keepdims=True)
    n = estimate_normals(sphere, 0.05, viewpoints=sphere * 2)
    radial = sphere / 0.3
    assert np.median(np.degrees(np.arccos(np.clip(np.sum(n * radial, 1), -1, 1)))) < 3.0


def test_ball_sums_add_every_occupied_cell_within_the_ball():
    """Against the sum over all pairs of cells, on a grid with cells at its edges."""
    rng = np.random.default_rng(3)
    dims, r = np.array([12, 9, 7]), 3
    linear = rng.choice(int(np.prod(dims)), 300, replace=False)
    cells = np.unravel_index(linear, dims)
    values = rng.normal(size=(300, 4))
    ijk = np.stack(cells, axis=1)
    within = ((ijk[:, None, :] - ijk[None, :, :]) ** 2).sum(axis=2) <= r * r
    np.testing.assert_allclose(ball_sums(values, cells, dims, r), within @ values, atol=1e-12)
    alone = ball_sums(np.ones((1, 1)), (np.array([0]), np.array([0]), np.array([0])), dims, r)
    assert alone.tolist() == [[1.0]]


def test_normals_face_their_viewpoint():
    points = np.zeros((2, 3))
    normals = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    viewpoints = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    np.testing.assert_array_equal(orient_normals(points, normals, viewpoints)[:, 2], [1, -1])
    np.testing.assert_array_equal(orient_normals(points, -normals, None)[:, 2], [1, 1])


def test_statistical_outliers_are_removed():
    rng = np.random.default_rng(1)
    cloud = np.c_[rng.uniform(0, 0.2, (5000, 2)), np.zeros(5000)]
    cloud = np.r_[cloud, [[0.1, 0.1, 0.5], [0.5, 0.5, 0.5]]]
    keep = outlier_masks(cloud, 20, 2.0, 0.0)[0]
    assert not keep[-2:].any()
    assert keep[:-2].mean() > 0.95


def _rough_surface(seed: int, n: int) -> np.ndarray:
    """A wavy 20 x 20 cm surface with millimetre noise and a few stray points above it."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0, 0.2, (n, 2))
    z = 0.02 * np.sin(30 * xy[:, 0]) * np.cos(20 * xy[:, 1]) + rng.normal(0, 0.001, n)
    stray = np.c_[rng.uniform(0, 0.2, (20, 2)), rng.uniform(0.05, 0.1, 20)]
    return np.r_[np.c_[xy, z], stray]


def test_the_outlier_filter_keeps_what_open3d_keeps():
    """The same statistic as open3d's filter (the point itself the first of its neighbours,
    the sample standard deviation): the same mask."""
    import open3d as o3d

    cloud = _rough_surface(2, 8000)
    _, kept = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud)).remove_statistical_outlier(
        nb_neighbors=20, std_ratio=2.0
    )
    expected = np.zeros(len(cloud), bool)
    expected[np.asarray(kept)] = True
    mask = outlier_masks(cloud, 20, 2.0, 0.0)[0]
    assert (~mask).sum() >= 20  # the stray points
    np.testing.assert_array_equal(mask, expected)


def test_an_edge_the_outlier_filter_takes_from_a_clean_cloud_is_kept_aside():
    """On a clean 2 mm floor, a 4 mm wide rib 10 mm up (a thin flange seen from above) is
    sparser than the floor, so the statistical filter takes all of it with three stray readings;
    the rib, whose neighbours lie within GEOMETRY_OUTLIER_FLOOR_M, is kept aside (all but its
    ends), the stray readings are not, and the filter's own mask is open3d's."""
    import open3d as o3d

    from service.core.config import GEOMETRY_OUTLIER_FLOOR_M

    x, y = np.meshgrid(np.arange(0.0, 0.2, 0.002), np.arange(0.0, 0.2, 0.002))
    floor = np.c_[x.ravel(), y.ravel(), np.zeros(x.size)]
    x, y = np.meshgrid(np.arange(0.05, 0.15, 0.002), [0.1, 0.102])
    rib = np.c_[x.ravel(), y.ravel(), np.full(x.size, 0.01)]
    stray = np.array([[0.03, 0.03, 0.03], [0.17, 0.05, 0.05], [0.1, 0.17, 0.04]])
    cloud = np.concatenate([floor, rib, stray])
    inliers, edges = outlier_masks(cloud, 20, 2.0, GEOMETRY_OUTLIER_FLOOR_M)
    _, kept = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud)).remove_statistical_outlier(
        nb_neighbors=20, std_ratio=2.0
    )
    np.testing.assert_array_equal(np.flatnonzero(inliers), np.sort(np.asarray(kept)))
    on_rib = slice(len(floor), len(floor) + len(rib))
    assert not inliers[on_rib].any() and edges[on_rib].mean() > 0.9
    assert not (inliers[-3:] | edges[-3:]).any()
    assert (inliers | edges)[: len(floor)].all()  # the floor's corners are taken too
    assert not (inliers & edges).any()
    assert not outlier_masks(cloud, 20, 2.0, 0.0)[1].any()


def test_the_outlier_filter_leaves_the_gil():
    """A thread ticking every millisecond keeps ticking while the outlier filter runs: open3d's
    held the GIL for its whole run (50-130 ms on the bundled and real scenes), stalling the
    server's event loop and the other worker's request."""
    import threading
    import time

    cloud = _rough_surface(5, 200_000)
    ticks, done = [], threading.Event()

    def tick():
        while not done.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.001)

    ticker = threading.Thread(target=tick)
    ticker.start()
    start = time.perf_counter()
    outlier_masks(cloud, 20, 2.0, 0.0)[0]
    took = time.perf_counter() - start
    done.set()
    ticker.join()
    during = [t for t in ticks if start < t < start + took]
    assert took > 0.05 and len(during) >= 10, (took, len(during))


def test_in_box_finds_the_points_inside_a_box_edges_included():
    """in_box narrows one axis at a time; it must find what comparing all three does, the
    points on the box's faces included, in ascending order."""
    from service.core.geometry import in_box

    rng = np.random.default_rng(3)
    points = np.round(rng.uniform(-1, 1, (20000, 3)), 2)  # many exactly on the faces
    low, high = np.array([-0.3, -0.2, 0.1]), np.array([0.3, 0.25, 0.5])
    expected = np.flatnonzero(np.all((points >= low) & (points <= high), axis=1))
    assert np.array_equal(in_box(points, low, high), expected)
    assert (
        len(expected) > 100 and np.any(points[expected] == low) and np.any(points[expected] == high)
    )
    assert len(in_box(points, high, low)) == 0


def test_one_transformed_axis_is_that_column_of_the_transform_to_the_bit():
    from scipy.spatial.transform import Rotation

    from service.core.geometry import make_transform, transform_points, transformed_axis

    rng = np.random.default_rng(5)
    T = make_transform(Rotation.from_rotvec([0.3, -1.2, 0.7]).as_matrix(), [0.4, -0.2, 1.1])
    points = rng.normal(size=(5000, 3))
    full = transform_points(T, points)
    for axis in range(3):
        assert np.array_equal(transformed_axis(T, points, axis), full[:, axis])


def test_transforms_sum_each_coordinate_in_one_order_and_keep_the_dtype():
    """((v0 R_j0 + v1 R_j1) + v2 R_j2) + t_j per element, to the bit (what every cached scene
    and shipped figure was computed with), and close to the matrix product."""
    from scipy.spatial.transform import Rotation

    from service.core.geometry import (
        make_transform,
        rotate_vectors,
        transform_columns,
        transform_points,
    )

    rng = np.random.default_rng(6)
    T = make_transform(Rotation.from_rotvec([-0.8, 0.4, 2.1]).as_matrix(), [0.3, 0.5, -0.9])
    R, t = T[:3, :3], T[:3, 3]
    for points in (rng.normal(size=(4000, 3)), rng.normal(size=(4000, 3)).astype(np.float32)):
        rotated = points[:, :1] * R[:, 0]
        rotated += points[:, 1:2] * R[:, 1]
        rotated += points[:, 2:3] * R[:, 2]
        assert np.array_equal(rotate_vectors(T, points), rotated)
        assert np.array_equal(transform_points(T, points), rotated + t)
        assert np.array_equal(transform_columns(T, np.ascontiguousarray(points.T)), rotated + t)
        assert transform_points(T, points).dtype == np.float64
        np.testing.assert_allclose(transform_points(T, points), points @ R.T + t, atol=1e-12)
    assert transform_points(T, np.zeros((0, 3))).shape == (0, 3)
