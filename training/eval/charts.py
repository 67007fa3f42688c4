"""Charts of evaluation figures for people, like the paper's precision plots: arrays in, an RGB
uint8 array out (save with PIL)."""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw, ImageFont

PALETTE = [(30, 110, 220), (220, 80, 30), (40, 160, 70), (150, 60, 190), (120, 120, 120)]
"""Series colours, in order, for every chart."""


def line_chart(
    series: dict[str, tuple[list[float], list[float]]],
    title: str,
    x_label: str,
    y_label: str,
    size: tuple[int, int] = (640, 420),
) -> np.ndarray:
    """A plain line chart (x, y per named series), y from 0 to 1, like the paper's precision
    plots; None and NaN points are left out. The legend sits at the top right, as wide as its
    longest name."""
    width, height = size
    left, right, top, bottom = 60, 20, 36, 56
    image = Image.new("RGB", size, (255, 255, 255))
    draw = ImageDraw.Draw(image)
    font = ImageFont.load_default()
    xs_all = [x for xs, _ in series.values() for x in xs]
    x0, x1 = min(xs_all), max(xs_all)

    def at(x: float, y: float) -> tuple[float, float]:
        fx = (x - x0) / (x1 - x0) if x1 > x0 else 0.5
        return left + fx * (width - left - right), top + (1 - y) * (height - top - bottom)

    for tick in np.linspace(0, 1, 6):
        _, py = at(x0, tick)
        draw.line([(left, py), (width - right, py)], fill=(225, 225, 225))
        draw.text((left - 30, py - 5), f"{tick:.1f}", fill=(0, 0, 0), font=font)
    for x in sorted(set(xs_all)):
        px, _ = at(x, 0)
        draw.line([(px, height - bottom), (px, height - bottom + 4)], fill=(0, 0, 0))
        draw.text((px - 6, height - bottom + 8), f"{x:g}", fill=(0, 0, 0), font=font)
    draw.rectangle([left, top, width - right, height - bottom], outline=(0, 0, 0))
    draw.text((left, 10), title, fill=(0, 0, 0), font=font)
    draw.text((width // 2 - 60, height - 24), x_label, fill=(0, 0, 0), font=font)
    draw.text((6, top - 16), y_label, fill=(0, 0, 0), font=font)
    for i, (xs, ys) in enumerate(series.values()):
        color = PALETTE[i % len(PALETTE)]
        points = [at(x, y) for x, y in zip(xs, ys, strict=True) if y is not None and np.isfinite(y)]
        if len(points) > 1:
            draw.line(points, fill=color, width=2)
        for px, py in points:
            draw.ellipse([px - 3, py - 3, px + 3, py + 3], fill=color)
    labels = [f"-- {name}" for name in series]
    widest = max((draw.textlength(label, font=font) for label in labels), default=0.0)
    legend_x = max(left + 8, width - right - 8 - widest)
    for i, label in enumerate(labels):
        draw.text((legend_x, top + 8 + 14 * i), label, fill=PALETTE[i % len(PALETTE)], font=font)
    return np.asarray(image)


def bar_chart(
    groups: dict[str, dict[str, float | None]],
    title: str,
    y_label: str,
    size: tuple[int, int] = (640, 360),
) -> np.ndarray:
    """Grouped bars from 0 to 1: a group per key of `groups`, in each a bar per key of its
    dict, the same names and colours in every group, each bar's value over it; None leaves a
    gap."""
    width, height = size
    left, right, top, bottom = 60, 20, 50, 40
    image = Image.new("RGB", size, (255, 255, 255))
    draw = ImageDraw.Draw(image)
    font = ImageFont.load_default()
    names = list(dict.fromkeys(name for bars in groups.values() for name in bars))
    plot_h = height - top - bottom
    headroom = 1.1  # the axis runs to 1.1, so a bar at 1 keeps its label inside the frame

    def y_at(value: float) -> float:
        return top + (1 - value / headroom) * plot_h

    for tick in np.linspace(0, 1, 6):
        py = y_at(tick)
        draw.line([(left, py), (width - right, py)], fill=(225, 225, 225))
        draw.text((left - 30, py - 5), f"{tick:.1f}", fill=(0, 0, 0), font=font)
    slot = (width - left - right) / max(len(groups), 1)
    bar = 0.8 * slot / max(len(names), 1)
    for g, (group, bars) in enumerate(groups.items()):
        x0 = left + g * slot + 0.1 * slot
        for i, name in enumerate(names):
            value = bars.get(name)
            if value is None or not np.isfinite(value):
                continue
            px = x0 + i * bar
            py = y_at(value)
            draw.rectangle([px, py, px + bar - 2, top + plot_h], fill=PALETTE[i % len(PALETTE)])
            draw.text((px, py - 12), f"{100 * value:.0f}", fill=(0, 0, 0), font=font)
        draw.text((x0, height - bottom + 8), group, fill=(0, 0, 0), font=font)
    draw.rectangle([left, top, width - right, top + plot_h], outline=(0, 0, 0))
    draw.text((left, 8), title, fill=(0, 0, 0), font=font)
    draw.text((6, top - 14), y_label, fill=(0, 0, 0), font=font)
    for i, name in enumerate(names):
        x = left + 160 * i
        draw.rectangle([x, 26, x + 10, 34], fill=PALETTE[i % len(PALETTE)])
        draw.text((x + 14, 24), name, fill=(0, 0, 0), font=font)
    return np.asarray(image)
