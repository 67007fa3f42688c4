"""The report of a precision evaluation: eval.json (every figure), eval.md (the table) and the
precision curves per end effector (precision-EFFECTOR.png, like the paper's Figs. 11-18)."""

from __future__ import annotations

import json
from pathlib import Path

from PIL import Image

from training.data.dataset import EVAL_SPLITS
from training.data.labelled_scene import LABEL_MODES
from training.eval.charts import line_chart
from training.eval.precision import TOP_PERCENT


def markdown(results: dict) -> str:
    """The figures as Markdown tables, a row per end effector and split: the paper's precision
    with its denominators, then the precision curve."""
    labels = results.get("labels", "scene")
    lines = [
        f"Method: {results['method']}; labels: {labels} ({LABEL_MODES[labels]}); gripper "
        f"labels: {results.get('gripper_labels', 'lines')}; "
        f"{results['runs']} runs of {results['points']} sampled points per scene; precision "
        "pooled over each split, mean ± std over runs; [95 % Wilson interval].",
        "",
        "| end effector | split | events | top-1 (good / counted) | counted | top-1 of all "
        "events | best is neutral | best shows no part | top-1 % | top-1 % points counted |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for effector, splits in results["results"].items():
        for split, f in splits.items():
            events = f["scenes"] if effector == "suction" else f"{f['scenes'] // 16} x 16"
            cells = [
                _pm(f["top1"]) + _interval(f["top1"]),
                f"{f['top1']['counted']:.0f}",
                _pm(f["top1_of_all"]),
                _pm(f["top1_neutral_share"]),
                _pm(f["top1_off_part_share"]),
                _pm(f["top1_percent"]) + _interval(f["top1_percent"]),
                f"{f['top1_percent']['counted']:.0f}",
            ]
            lines.append(
                f"| {effector} | {EVAL_SPLITS[split]} | {events} | " + " | ".join(cells) + " |"
            )
    lines += [
        "",
        "| end effector | split | " + " | ".join(f"top {p} %" for p in TOP_PERCENT) + " |",
        "|---|---|" + "---|" * len(TOP_PERCENT),
    ]
    for effector, splits in results["results"].items():
        for split, f in splits.items():
            cells = [_pm(f["curve"][str(p)]) for p in TOP_PERCENT]
            lines.append(f"| {effector} | {EVAL_SPLITS[split]} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_report(results: dict, folder: Path) -> str:
    """eval.json, eval.md and the plots in `folder`; returns the Markdown table."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "eval.json").write_text(json.dumps(results, indent=2) + "\n")
    table = markdown(results)
    (folder / "eval.md").write_text(table)
    write_plots(results, folder)
    return table


def write_plots(results: dict, folder: Path) -> None:
    """precision-EFFECTOR.png: precision over the best p % of points, per test set (the
    paper's Figs. 11, 13, 16, 18)."""
    for effector, splits in results["results"].items():
        series = {
            EVAL_SPLITS[s]: (list(TOP_PERCENT), [f["curve"][str(p)]["mean"] for p in TOP_PERCENT])
            for s, f in splits.items()
        }
        chart = line_chart(
            series,
            f"{effector}: precision of the best p % of points ({results['method']})",
            "best p % of each scene's points",
            "precision",
        )
        Image.fromarray(chart).save(folder / f"precision-{effector}.png")


def _pm(stat: dict) -> str:
    """mean ± std, `n/a` where no run counted anything, and how many runs were empty."""
    if stat["mean"] is None:
        return "n/a (nothing counted)"
    empty = f" ({stat['empty_runs']} runs empty)" if stat.get("empty_runs") else ""
    return f"{stat['mean']:.3f} ± {stat['std']:.3f}{empty}"


def _interval(stat: dict) -> str:
    low_high = stat.get("interval95")
    return "" if low_high is None else f" [{low_high[0]:.2f}, {low_high[1]:.2f}]"
