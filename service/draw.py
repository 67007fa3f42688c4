"""Pictures for people: the fitted bin drawn over a camera's colour image."""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

from service.geometry import project as project_points
from service.geometry import transform_points
from service.scene import View

RIM_COLOR = (40, 230, 60)
FLOOR_COLOR = (250, 200, 30)
AXES_COLORS = ((230, 40, 40), (40, 230, 60), (40, 120, 250))


def project(view: View, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (N, 2) of world points, and (N,) True where in front of the camera."""
    uv, z = project_points(view.K, view.T_world_camera, points_world)
    return uv, z > 1e-3


def draw_bin(
    view: View, T_world_bin: np.ndarray, size_m: tuple[float, float, float]
) -> Image.Image:
    """The colour image with the bin's opening (green), inner floor (yellow), its corners'
    vertical edges and the bin frame's axes (x red, y green, z blue, 10 cm)."""
    L, W, H = size_m
    corners = np.array([[-L / 2, -W / 2], [L / 2, -W / 2], [L / 2, W / 2], [-L / 2, W / 2]])
    rim = np.c_[corners, np.full(4, H)]
    floor = np.c_[corners, np.zeros(4)]
    axes = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]], float)
    image = Image.fromarray(view.color).convert("RGB")
    pen = ImageDraw.Draw(image)
    width = max(2, image.width // 320)

    def line(a: np.ndarray, b: np.ndarray, color: tuple[int, int, int]) -> None:
        uv, front = project(view, transform_points(T_world_bin, np.stack([a, b])))
        if front.all():
            pen.line([tuple(uv[0]), tuple(uv[1])], fill=color, width=width)

    for i in range(4):
        line(rim[i], rim[(i + 1) % 4], RIM_COLOR)
        line(floor[i], floor[(i + 1) % 4], FLOOR_COLOR)
        line(floor[i], rim[i], FLOOR_COLOR)
    for k in range(3):
        line(axes[0], axes[k + 1], AXES_COLORS[k])
    return image
