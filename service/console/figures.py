"""The console's charts as plotly figure objects (plain dicts, turned into JSON for plotly.js):
the bin-frame cloud with the bin and the grasps, success over time, failures by outcome."""

from __future__ import annotations

import math
from datetime import UTC, datetime

import numpy as np

from service.api.schemas import ATTEMPTED
from service.core.geometry import rotation_from_quaternion
from service.core.proportion import wilson
from service.records.summary import RecordedGrasp

APPROACH_DRAWN_M = 0.06
"""Length of the approach line drawn above each grasp's contact."""
EFFECTOR_COLORS = {"suction": "#1f77b4", "gripper": "#d62728"}
HOURLY_UNTIL_S = 3 * 86_400
"""Success over time is shown per hour over up to three days of reports, per day beyond."""
LAYOUT_3D = {
    "margin": {"l": 0, "r": 0, "t": 0, "b": 0},
    "scene": {
        "aspectmode": "data",
        "xaxis": {"title": {"text": "x (m)"}},
        "yaxis": {"title": {"text": "y (m)"}},
        "zaxis": {"title": {"text": "z (m)"}},
        "camera": {"eye": {"x": 0.0, "y": -1.4, "z": 1.2}},
    },
    "legend": {"x": 0, "y": 1},
}


def _hex(rgb: np.ndarray) -> list[str]:
    return [f"#{r:02x}{g:02x}{b:02x}" for r, g, b in np.asarray(rgb, dtype=np.uint8)]


def bin_edges(size_m: tuple[float, float, float]) -> np.ndarray:
    """(N, 3) polyline of the bin's inner box edges, bin frame (NaN rows break the line)."""
    L, W, H = size_m[0] / 2, size_m[1] / 2, size_m[2]
    ring = np.array([[-L, -W], [L, -W], [L, W], [-L, W], [-L, -W]])
    gap = np.full((1, 3), np.nan)
    parts = [np.c_[ring, np.zeros(5)], gap, np.c_[ring, np.full(5, H)], gap]
    for x, y in ring[:4]:
        parts += [np.array([[x, y, 0.0], [x, y, H]]), gap]
    return np.concatenate(parts)


def cloud_figure(
    cloud: dict[str, np.ndarray], grasps: list[RecordedGrasp], size_m: tuple[float, float, float]
) -> dict:
    """The scored points in their colours (and, one click away, by each end effector's
    score), the bin's box and each grasp's approach with its rank."""
    points = cloud["points_bin"].astype(float)
    x, y, z = (np.round(points[:, i], 4).tolist() for i in range(3))
    traces = [
        {
            "type": "scatter3d",
            "mode": "markers",
            "name": "points (colour)",
            "x": x,
            "y": y,
            "z": z,
            "marker": {"size": 2, "color": _hex(cloud["colors"])},
            "hoverinfo": "skip",
        }
    ]
    for name in sorted(k for k in cloud if k.startswith("scores_")):
        effector = name.removeprefix("scores_")
        traces.append(
            {
                "type": "scatter3d",
                "mode": "markers",
                "name": f"{effector} score",
                "visible": "legendonly",
                "x": x,
                "y": y,
                "z": z,
                "marker": {
                    "size": 2,
                    "color": np.round(cloud[name].astype(float), 3).tolist(),
                    "colorscale": "Viridis",
                    "cmin": 0,
                    "cmax": 1,
                },
                "hovertemplate": f"{effector} %{{marker.color:.2f}}<extra></extra>",
            }
        )
    edges = bin_edges(size_m)
    traces.append(
        {
            "type": "scatter3d",
            "mode": "lines",
            "name": "bin",
            "x": [None if math.isnan(v) else v for v in edges[:, 0]],
            "y": [None if math.isnan(v) else v for v in edges[:, 1]],
            "z": [None if math.isnan(v) else v for v in edges[:, 2]],
            "line": {"color": "#2ca02c", "width": 4},
            "hoverinfo": "skip",
        }
    )
    for effector in ("suction", "gripper"):
        chosen = [g for g in grasps if g.end_effector == effector]
        if not chosen:
            continue
        xs, ys, zs, tip, labels = [], [], [], [], []
        for g in chosen:
            p, q = g.pose_bin.position, g.pose_bin.orientation
            approach = rotation_from_quaternion([q.x, q.y, q.z, q.w])[:, 2]
            start = np.array([p.x, p.y, p.z]) - APPROACH_DRAWN_M * approach
            xs += [start[0], p.x, None]
            ys += [start[1], p.y, None]
            zs += [start[2], p.z, None]
            tip.append(start)
            labels.append(f"#{g.rank} {g.score:.2f}")
        color = EFFECTOR_COLORS[effector]
        traces.append(
            {
                "type": "scatter3d",
                "mode": "lines",
                "name": f"{effector} grasps",
                "legendgroup": effector,
                "x": xs,
                "y": ys,
                "z": zs,
                "line": {"color": color, "width": 6},
                "hoverinfo": "skip",
            }
        )
        tip = np.round(np.array(tip), 4)
        traces.append(
            {
                "type": "scatter3d",
                "mode": "markers+text",
                "name": f"{effector} ranks",
                "legendgroup": effector,
                "showlegend": False,
                "x": tip[:, 0].tolist(),
                "y": tip[:, 1].tolist(),
                "z": tip[:, 2].tolist(),
                "text": labels,
                "textfont": {"color": color},
                "marker": {"size": 4, "color": color},
            }
        )
    return {"data": traces, "layout": LAYOUT_3D}


def success_figure(hours: list[tuple[float, int, int]]) -> dict:
    """Success rate per hour (per day beyond HOURLY_UNTIL_S of reports) with its 95 % Wilson
    interval and the attempts in each; `hours` are (start in unix seconds, attempts, picked)."""
    if not hours:
        return {"data": [], "layout": {"title": {"text": "no pick reported yet"}}}
    period_s = 3600.0 if hours[-1][0] - hours[0][0] <= HOURLY_UNTIL_S else 86_400.0
    periods: dict[float, list[int]] = {}
    for start, attempts, picked in hours:
        total = periods.setdefault(start // period_s * period_s, [0, 0])
        total[0] += attempts
        total[1] += picked
    xs, rates, lows, highs, counts = [], [], [], [], []
    for start, (attempts, picked) in sorted(periods.items()):
        low, high = wilson(picked, attempts)
        rate = picked / attempts
        xs.append(datetime.fromtimestamp(start, UTC).isoformat(timespec="minutes"))
        rates.append(round(rate, 4))
        lows.append(round(rate - low, 4))
        highs.append(round(high - rate, 4))
        counts.append(attempts)
    return {
        "data": [
            {
                "type": "scatter",
                "mode": "lines+markers",
                "name": "success rate",
                "x": xs,
                "y": rates,
                "error_y": {"type": "data", "symmetric": False, "array": highs, "arrayminus": lows},
                "customdata": counts,
                "hovertemplate": "%{y:.0%} of %{customdata} attempts<extra></extra>",
            }
        ],
        "layout": {
            "margin": {"l": 50, "r": 10, "t": 30, "b": 40},
            "title": {
                "text": f"success per {'hour' if period_s == 3600 else 'day'} (95 % interval)"
            },
            "yaxis": {"range": [0, 1.05], "tickformat": ".0%"},
            "xaxis": {"type": "date"},
        },
    }


def failures_figure(outcomes: dict[str, int]) -> dict:
    """Reports by outcome, failures first."""
    names = [o for o in ATTEMPTED if o != "picked"] + ["picked", "not_attempted"]
    return {
        "data": [
            {
                "type": "bar",
                "x": names,
                "y": [outcomes.get(o, 0) for o in names],
                "marker": {"color": ["#d62728"] * (len(names) - 2) + ["#2ca02c", "#7f7f7f"]},
            }
        ],
        "layout": {
            "margin": {"l": 40, "r": 10, "t": 30, "b": 40},
            "title": {"text": "reports by outcome"},
        },
    }
