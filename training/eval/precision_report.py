"""The report of a precision evaluation: eval.json (every figure), eval.md (the table) and the
precision curves per end effector (precision-EFFECTOR.png, like the paper's Figs. 11-18)."""

from __future__ import annotations

import json
from pathlib import Path

from PIL import Image

from training.data.dataset import SPLIT_NAMES
from training.eval.charts import line_chart
from training.eval.precision import TOP_PERCENT


def markdown(results: dict) -> str:
    """The figures as one Markdown table, a row per end effector and test set."""
    lines = [
        f"Method: {results['method']}; {results['runs']} runs of {results['points']} sampled "
        "points per scene; precision pooled over each test set, mean ± std over runs.",
        "",
        "| end effector | test set | scenes | top-1 | top-1 % | "
        + " | ".join(f"top {p} %" for p in TOP_PERCENT[1:])
        + " |",
        "|---|---|---|---|---|" + "---|" * (len(TOP_PERCENT) - 1),
    ]
    for effector, splits in results["results"].items():
        for split, f in splits.items():
            cells = [_pm(f["top1"]), _pm(f["top1_percent"])]
            cells += [_pm(f["curve"][str(p)]) for p in TOP_PERCENT[1:]]
            count = f["scenes"] if effector == "suction" else f"{f['scenes'] // 16} x 16"
            lines.append(
                f"| {effector} | {SPLIT_NAMES[split]} | {count} | " + " | ".join(cells) + " |"
            )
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
            SPLIT_NAMES[s]: (list(TOP_PERCENT), [f["curve"][str(p)]["mean"] for p in TOP_PERCENT])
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
    return f"{stat['mean']:.3f} ± {stat['std']:.3f}"
