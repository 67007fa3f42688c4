"""Pictures of datasets for people: annotation overlays like the paper's Figs. 4, 6 and 8, and a
contact sheet of the part catalogue. Arrays in, RGB uint8 arrays out (save with PIL)."""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from service.core.geometry import make_transform
from service.grasping.gripper_angles import GRIPPER_ANGLES, gripper_angle_rad, rotate_for_angle
from training.data.annotation_tools import BAD, GOOD, PixelLine
from training.sim.parts import Part
from training.sim.render import NO_NOISE, cast_pinhole, ground_mesh, look_at, part_mesh, sensor_view

GREEN, RED, BLUE, PINK = (40, 220, 60), (230, 40, 40), (40, 90, 240), (240, 150, 200)


def suction_overlay(color: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Good pixels green, bad red, neutral untouched (paper Fig. 4a)."""
    out = color.astype(np.float32)
    for label, tint in ((GOOD, GREEN), (BAD, RED)):
        here = mask == label
        out[here] = 0.45 * out[here] + 0.55 * np.array(tint, dtype=np.float32)
    return out.astype(np.uint8)


def gripper_overlay(image: np.ndarray, lines: list[PixelLine], scale: int = 3) -> np.ndarray:
    """Lines on the heightmap image, good green and bad blue, each with its angle index
    (paper Fig. 4b / 7). The image is enlarged `scale` times so short lines stay visible."""
    from service.grasping.gripper_angles import angle_index

    big = Image.fromarray(image).resize(
        (image.shape[1] * scale, image.shape[0] * scale), Image.NEAREST
    )
    draw = ImageDraw.Draw(big)
    font = ImageFont.load_default()
    for line in lines:
        color = GREEN if line.label == GOOD else BLUE
        p0 = ((line.u0 + 0.5) * scale, (line.v0 + 0.5) * scale)
        p1 = ((line.u1 + 0.5) * scale, (line.v1 + 0.5) * scale)
        # the line's length is the labelled radius; draw the closing direction across it
        du, dv = p1[0] - p0[0], p1[1] - p0[1]
        length = max(np.hypot(du, dv), 1e-9)
        c = ((p0[0] + p1[0]) / 2, (p0[1] + p1[1]) / 2)
        ext = 7.0 * scale / length
        draw.line(
            [(c[0] - du * ext, c[1] - dv * ext), (c[0] + du * ext, c[1] + dv * ext)],
            fill=color,
            width=2,
        )
        draw.ellipse([c[0] - 2, c[1] - 2, c[0] + 2, c[1] + 2], fill=color)
        k = int(angle_index(np.arctan2(-du, -dv))) % (GRIPPER_ANGLES // 2)
        draw.text((c[0] + 3, c[1] + 2), str(k), fill=color, font=font)
    return np.asarray(big)


def points_top_view(
    points_bin: np.ndarray,
    labels: np.ndarray,
    bin_size_m: tuple[float, float, float],
    pixel_m: float = 0.002,
) -> np.ndarray:
    """Top view of bin-frame points coloured by class: good green, bad blue, neutral pink
    (the paper's colours for 3D labels, Figs. 6 and 8); the highest point wins a pixel."""
    L, W = bin_size_m[0], bin_size_m[1]
    cols, rows = int(np.ceil(L / pixel_m)), int(np.ceil(W / pixel_m))
    image = np.full((rows, cols, 3), 255, dtype=np.uint8)
    u = np.clip(((points_bin[:, 0] + L / 2) / pixel_m).astype(int), 0, cols - 1)
    v = np.clip(((W / 2 - points_bin[:, 1]) / pixel_m).astype(int), 0, rows - 1)
    palette = np.array([PINK, GREEN, BLUE], dtype=np.uint8)
    shade = 0.55 + 0.45 * np.clip(points_bin[:, 2] / max(bin_size_m[2], 1e-6), 0, 1)
    colors = (palette[labels] * shade[:, None]).astype(np.uint8)
    order = np.argsort(points_bin[:, 2])
    for s in (0, 1):  # splat 2x2 so that sparse points read as surfaces
        image[np.clip(v[order] + s, 0, rows - 1), np.clip(u[order] + s, 0, cols - 1)] = colors[
            order
        ]
    return image


def gripper_rotations_sheet(
    points_bin: np.ndarray, labels: np.ndarray, bin_size_m: tuple[float, float, float]
) -> np.ndarray:
    """The 16 rotated clouds the gripper model sees, each with its labels, 4 x 4 (Fig. 8). In
    every tile the fingers close along the image's vertical (the rotated cloud's y)."""
    diagonal = float(np.hypot(bin_size_m[0], bin_size_m[1]))
    square = (diagonal, diagonal, bin_size_m[2])
    tiles = []
    font = ImageFont.load_default()
    for k in range(labels.shape[0]):
        tile = points_top_view(rotate_for_angle(points_bin, k), labels[k], square, 0.004)
        image = Image.fromarray(tile)
        draw = ImageDraw.Draw(image)
        degrees = np.degrees(float(gripper_angle_rad(k)))
        draw.text((4, 4), f"k={k}  {degrees:.1f} deg", fill=(0, 0, 0), font=font)
        x = image.width - 14
        draw.line([(x, 10), (x, 40)], fill=(0, 150, 0), width=3)
        draw.text((x - 8, 42), "y", fill=(0, 150, 0), font=font)
        tiles.append(np.asarray(image))
    rows = [np.concatenate(tiles[r * 4 : r * 4 + 4], axis=1) for r in range(len(tiles) // 4)]
    return np.concatenate(rows, axis=0)


def part_thumbnail(part: Part, size: tuple[int, int] = (200, 150)) -> np.ndarray:
    """One part lying on a grey table, seen obliquely, framed to its size."""
    lo = -np.array(part.extent_m) / 2
    T_world_part = make_transform(np.eye(3), np.array([0.0, 0.0, -lo[2]]))
    meshes = [ground_mesh(np.eye(4), 0.0, 1.0), part_mesh(part, T_world_part)]
    distance = 3.2 * part.radius_m + 0.05
    eye = np.array([0.55, -0.75, 1.0]) / np.linalg.norm([0.55, -0.75, 1.0]) * distance
    target = np.array([0.0, 0.0, part.extent_m[2] / 2])
    T_world_camera = look_at(eye + target, target, 0.0)
    w, h = size
    K = np.array([[1.1 * w, 0, (w - 1) / 2], [0, 1.1 * w, (h - 1) / 2], [0, 0, 1]])
    hits = cast_pinhole(meshes, K, T_world_camera, w, h)
    return sensor_view(hits, meshes, K, T_world_camera, NO_NOISE).color


def contact_sheet(sets: dict[str, tuple[Part, ...]], columns: int = 8) -> np.ndarray:
    """Every part of every set, titled with its name and mass, one block per set."""
    font = ImageFont.load_default()
    blocks = []
    for name, parts in sets.items():
        heading = Image.new("RGB", (columns * 200, 28), (255, 255, 255))
        ImageDraw.Draw(heading).text(
            (8, 8), f"{name} parts ({len(parts)})", fill=(0, 0, 0), font=font
        )
        tiles = []
        for part in parts:
            tile = Image.fromarray(part_thumbnail(part))
            draw = ImageDraw.Draw(tile)
            ext = " x ".join(f"{e * 1000:.0f}" for e in part.extent_m)
            draw.rectangle([0, 0, 200, 26], fill=(255, 255, 255))
            draw.text((4, 2), part.name, fill=(0, 0, 0), font=font)
            draw.text(
                (4, 14), f"{ext} mm, {part.mass_kg * 1000:.0f} g", fill=(60, 60, 60), font=font
            )
            tiles.append(np.asarray(tile))
        while len(tiles) % columns:
            tiles.append(np.full_like(tiles[0], 255))
        rows = [
            np.concatenate(tiles[i : i + columns], axis=1) for i in range(0, len(tiles), columns)
        ]
        blocks += [np.asarray(heading), *rows]
    return np.concatenate(blocks, axis=0)
