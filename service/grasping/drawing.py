"""Pictures for people: the fitted bin and the detected grasps drawn over a camera's colour
image."""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from service.core.geometry import project as project_points
from service.core.geometry import transform_points
from service.core.scene import View
from service.grasping.grasp_geometry import GraspPose

RIM_COLOR = (40, 230, 60)
FLOOR_COLOR = (250, 200, 30)
AXES_COLORS = ((230, 40, 40), (40, 230, 60), (40, 120, 250))


def project(view: View, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (N, 2) of world points, and (N,) True where in front of the camera."""
    uv, z = project_points(view.K, view.T_world_camera, points_world)
    return uv, z > 1e-3


def draw_bin(
    view: View,
    T_world_bin: np.ndarray,
    size_m: tuple[float, float, float],
    wall_slope: float = 0.0,
    caption: str = "",
) -> Image.Image:
    """The colour image with the bin's opening (green), inner floor (yellow; smaller by the
    walls' lean), its corners' edges, the bin frame's axes (x red, y green, z blue, 10 cm) and
    a caption in the top left corner."""
    L, W, H = size_m
    corners = np.array([[-L / 2, -W / 2], [L / 2, -W / 2], [L / 2, W / 2], [-L / 2, W / 2]])
    rim = np.c_[corners, np.full(4, H)]
    floor = np.c_[corners - np.sign(corners) * wall_slope * H, np.zeros(4)]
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
    if caption:
        font = ImageFont.load_default(size=max(12, image.width // 45))
        pen.text((8, 6), caption, fill=(255, 255, 255), font=font, stroke_width=2, stroke_fill=0)
    return image


SUCTION_COLOR = (255, 60, 200)
GRIPPER_COLOR = (40, 200, 255)


def draw_grasps(
    view: View,
    T_world_bin: np.ndarray,
    size_m: tuple[float, float, float],
    grasps: list[GraspPose],
) -> Image.Image:
    """The fitted bin and the grasps, best first, on a camera's colour image: suction as the
    cup's circle with its approach, the gripper as its two fingers and closing line; each
    labelled with its rank."""
    image = draw_bin(view, T_world_bin, size_m)
    pen = ImageDraw.Draw(image)
    width = max(3, image.width // 200)
    font = ImageFont.load_default(size=max(14, image.width // 40))
    for rank, g in reversed(list(enumerate(grasps, start=1))):
        T_world_tool = T_world_bin @ g.T_bin_tool
        if g.end_effector == "suction":
            color = SUCTION_COLOR
            phi = np.linspace(0, 2 * np.pi, 25)
            tool = np.c_[0.01 * np.cos(phi), 0.01 * np.sin(phi), np.zeros_like(phi)]
            outline = [tool, np.array([[0, 0, 0], [0, 0, -0.05]], float)]
        else:
            color = GRIPPER_COLOR
            half = (g.width_m or 0.0) / 2
            outline = [
                np.array([[0, -half, 0], [0, half, 0]]),
                np.array([[-0.008, -half, 0], [0.008, -half, 0]]),
                np.array([[-0.008, half, 0], [0.008, half, 0]]),
            ]
        for line in outline:
            uv, front = project(view, transform_points(T_world_tool, line))
            if front.all():
                pen.line([tuple(p) for p in uv], fill=color, width=width)
        uv, front = project(view, transform_points(T_world_tool, np.zeros((1, 3))))
        if front.all():
            pen.text(
                (uv[0, 0] + 6, uv[0, 1] + 2),
                str(rank),
                fill=color,
                font=font,
                stroke_width=2,
                stroke_fill=(0, 0, 0),
            )
    return image
