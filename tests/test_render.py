"""The test renderer: geometry where it should be, noise and dropouts when asked."""

import numpy as np

from service.core.geometry import invert, make_transform, transform_points
from service.perception.pipeline import depth_to_points
from training.sim.render import NO_NOISE, DepthNoise, box_mesh, look_at, render_view


def test_depth_of_a_plane_seen_straight_down():
    plane = box_mesh(
        (2.0, 2.0, 0.01), make_transform(np.eye(3), np.array([0, 0, -0.005])), (0.5, 0.5, 0.5)
    )
    T = look_at(np.array([0.0, 0.0, 1.2]), np.zeros(3), 0.0)
    K = np.array([[300.0, 0, 79.5], [0, 300.0, 59.5], [0, 0, 1]])
    view = render_view([plane], K, T, 160, 120, NO_NOISE)
    np.testing.assert_allclose(view.depth_m, 1.2, atol=1e-5)
    points, _ = depth_to_points(view, 4.0)
    np.testing.assert_allclose(points[:, 2], 0.0, atol=1e-5)
    assert np.allclose(transform_points(invert(T), points)[:, 2], 1.2, atol=1e-5)


def test_noise_and_dropouts():
    plane = box_mesh((2.0, 2.0, 0.01), np.eye(4), (0.5, 0.5, 0.5))
    T = look_at(np.array([0.0, 0.0, 1.0]), np.zeros(3), 0.3)
    K = np.array([[300.0, 0, 79.5], [0, 300.0, 59.5], [0, 0, 1]])
    noise = DepthNoise(sigma_m_at_1m=0.002, dropout=0.1)
    view = render_view([plane], K, T, 160, 120, noise, np.random.default_rng(0))
    valid = view.depth_m > 0
    assert 0.85 < valid.mean() < 0.95
    assert 0.0015 < np.std(view.depth_m[valid]) < 0.0025
