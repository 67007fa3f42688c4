"""`graspd-eval picks`: pick success through a running service. Each test scene goes to the
server over HTTP or gRPC exactly as a cell sends it (so localization, preprocessing, the
scorer, pose building, filtering and ranking are all under test); the pick judge
(training.eval.pick_judge) decides whether the top-1 and each of the top-5 grasps of each end
effector would pick a part. The scorer is whatever the server ran, as its answer says."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from service.api.schemas import END_EFFECTORS, DetectOptions
from service.client import ClientError, GraspdClient, load_request
from service.core.config import EndEffectorConfig
from service.core.geometry import invert
from service.core.proportion import wilson
from service.core.scene import load_scene
from service.core.version import code_version, source_digest
from service.grasping.detector import pose_matrix
from service.grasping.drawing import draw_grasps, project
from service.grasping.grasp_geometry import GraspPose
from training.data.dataset import (
    EVAL_SPLITS,
    dataset_end_effectors,
    folders_by_split,
    generator_seeds,
)
from training.data.labelled_scene import annotated_good
from training.eval.charts import bar_chart
from training.eval.pick_judge import CAUSES, JudgeRules, judge_grasp
from training.progress import Progress
from training.sim.truth import SceneTruth

TOP_K = 5
"""Grasps judged per end effector and scene."""
TOOLS = (*END_EFFECTORS, "both")
"""What a cell holds: one end effector, or both (it takes the answer's grasps over both in
their rank order, whichever end effector each is)."""

PICK_SPLITS = {
    **EVAL_SPLITS,
    "train": "train (only of a dataset of another seed, which no network learned from)",
}
"""Splits `graspd-eval picks` judges: the evaluation's, and the train split of a dataset
generated with another seed, scenes to choose the service's rules on."""


def effectors_of(tool: str) -> list[str]:
    """The end effectors a cell holding `tool` (TOOLS) asks for."""
    return list(END_EFFECTORS) if tool == "both" else [tool]


def judge_scene(
    client: GraspdClient,
    folder: Path,
    tool: str,
    end_effectors: EndEffectorConfig,
    rules: JudgeRules,
) -> dict:
    """One scene, one tool (TOOLS): the server's top-5 grasps for it judged (for both, the
    first five of the answer over both end effectors, each by its own), or why it refused."""
    wanted = effectors_of(tool)
    good = annotated_good(folder)
    annotated = {"annotated_good": any(good.get(e, False) for e in wanted)}
    options = DetectOptions(end_effectors=wanted, top_k=TOP_K, frames=["world"])
    try:
        response = client.detect(load_request(folder, options))
    except ClientError as exc:
        return {
            "scene": folder.name,
            "refused": exc.kind.value,
            "message": exc.message,
            **annotated,
        }
    truth = SceneTruth.from_folder(folder)
    verdicts = []
    for g in [g for g in response.grasps if g.end_effector in wanted][:TOP_K]:
        T_world_tool = pose_matrix(g.poses.world)
        verdict = judge_grasp(truth, g.end_effector, T_world_tool, g.width_m, end_effectors, rules)
        verdicts.append(
            {
                **verdict.__dict__,
                "score": g.score,
                "end_effector": g.end_effector,
                "pick_rate": None if g.pick_rate is None else g.pick_rate.rate,
                "T_world_tool": T_world_tool.round(6).tolist(),
                "width_m": g.width_m,
            }
        )
    scorers = [response.scorers[e] for e in wanted if e in response.scorers]
    return {
        "scene": folder.name,
        "scorer": " + ".join(s.scorer for s in scorers) or None,
        "version": " + ".join(s.version for s in scorers) or None,
        "warnings": response.warnings,
        "verdicts": verdicts,
        **annotated,
    }


def summarize(results: list[dict]) -> dict:
    """Top-1 success over all scenes (a refusal or no grasp counts as a failed pick) with its
    95 % Wilson interval, over answered scenes, top-5 success, refusals, failure causes, and
    the ceiling: the share of scenes whose annotation marks some grasp of the tool good (the
    annotator's rules, without the judge's approach and lift)."""
    scenes = len(results)
    answered = [r for r in results if r.get("verdicts")]
    top1 = sum(r["verdicts"][0]["success"] for r in answered)
    judged = [v for r in answered for v in r["verdicts"]]
    any5 = sum(any(v["success"] for v in r["verdicts"]) for r in answered)
    causes = Counter(r["verdicts"][0]["cause"] for r in answered if not r["verdicts"][0]["success"])
    interval = wilson(top1, scenes)
    return {
        "scenes": scenes,
        "refused": sum("refused" in r for r in results),
        "no_grasp": sum("verdicts" in r and not r["verdicts"] for r in results),
        "top1_success": top1 / scenes if scenes else None,
        "top1_interval95": interval,
        "top1_success_answered": top1 / len(answered) if answered else None,
        "top5_grasps_success": sum(v["success"] for v in judged) / len(judged) if judged else None,
        "top5_any_success": any5 / len(answered) if answered else None,
        "top1_failures": dict(causes.most_common()),
        "scorers": sorted({str(r.get("scorer")) for r in answered}),
        "annotated_good": sum(r["annotated_good"] for r in results) / scenes if scenes else None,
    }


def run_picks(
    data: Path,
    url: str,
    splits: list[str],
    effectors: list[str],
    scenes_per_split: int | None,
    rules: JudgeRules | None = None,
) -> dict:
    """Every (or the first N) scene of each split through the server at `url`, judged."""
    rules = rules or JudgeRules()
    end_effectors = dataset_end_effectors(data)
    client = GraspdClient(url, timeout_s=60.0)
    by_split = folders_by_split(data)
    report: dict = {
        "url": url,
        "top_k": TOP_K,
        "code_version": f"{code_version()}, service source {source_digest('service')}",
        "generator_seeds": generator_seeds(data),
        "results": {},
    }
    for effector in effectors:
        for split in splits:
            folders = by_split.get(split, [])[:scenes_per_split]
            progress = Progress(len(folders), f"{effector} {split} scenes picked")
            results = []
            for folder in folders:
                results.append(judge_scene(client, folder, effector, end_effectors, rules))
                progress.step()
            progress.close()
            report["results"].setdefault(effector, {})[split] = {
                "summary": summarize(results),
                "scenes": results,
            }
    return report


def markdown(report: dict) -> str:
    """The summary table and the failure causes."""
    lines = [
        f"Server {report['url']}; top-{report['top_k']} grasps per end effector judged by the "
        "pick judge (rules, then a 10 cm lift in MuJoCo). A refusal, or an answer without a "
        "grasp, counts as a failed pick.",
        "",
        "| end effector | split | scorer | scenes | top-1 success [95 % Wilson] | of answered "
        "| top-5 grasps | any of top 5 | a good grasp annotated | refused / no grasp "
        "| top-1 failures |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for effector, splits in report["results"].items():
        for split, entry in splits.items():
            s = entry["summary"]
            low_high = s["top1_interval95"]
            interval = "" if low_high is None else f" [{low_high[0]:.2f}, {low_high[1]:.2f}]"
            failures = ", ".join(f"{k} {v}" for k, v in s["top1_failures"].items()) or "-"
            lines.append(
                f"| {effector} | {PICK_SPLITS[split]} | {', '.join(s['scorers'])} | "
                f"{s['scenes']} | {_pc(s['top1_success'])}{interval} | "
                f"{_pc(s['top1_success_answered'])} | {_pc(s['top5_grasps_success'])} | "
                f"{_pc(s['top5_any_success'])} | {_pc(s['annotated_good'])} | "
                f"{s['refused']} / {s['no_grasp']} | {failures} |"
            )
    lines += [
        "",
        "A good grasp annotated: the scenes whose annotation (the generator's annotator: seal or "
        "grip, a free part, payload) marks some grasp of the tool good, the ceiling a perfect "
        "ranking would reach if the judge's approach and lift agreed with the annotator.",
        "",
        "Causes: " + "; ".join(f"`{k}`: {v}" for k, v in CAUSES.items()),
        "",
    ]
    return "\n".join(lines)


def _pc(value: float | None) -> str:
    return "n/a" if value is None else f"{100 * value:.1f} %"


WORST_CASES = 6
"""Failed top-1 grasps shown per end effector: the most confident ones."""
TILE = (320, 240)
"""Pixels of the camera image shown around each grasp."""


def worst_cases_sheet(report: dict, data: Path, effector: str) -> Image.Image | None:
    """The most confident failed top-1 grasps of an end effector, each on the part of its
    scene's camera image around the grasp (the true bin drawn, the grasp as the service draws
    it) with the judge's cause."""
    failed = [
        (scene, split)
        for split, entry in report["results"].get(effector, {}).items()
        for scene in entry["scenes"]
        if scene.get("verdicts") and not scene["verdicts"][0]["success"]
    ]
    failed.sort(key=lambda item: -item[0]["verdicts"][0]["score"])
    tiles = []
    for scene, split in failed[:WORST_CASES]:
        folder = data / "scenes" / scene["scene"]
        v = scene["verdicts"][0]
        truth = SceneTruth.from_folder(folder)
        T_bin_tool = invert(truth.T_world_bin) @ np.asarray(v["T_world_tool"])
        by = v.get("end_effector", effector)
        pose = GraspPose(by, v["score"], T_bin_tool, T_bin_tool[:3, 3], 0, v["width_m"])
        view = load_scene(folder).views[0]
        image = draw_grasps(view, truth.T_world_bin, truth.bin_size_m, [pose])
        uv, _ = project(view, np.asarray(v["T_world_tool"])[None, :3, 3])
        u, v_px = uv[0]
        w, h = TILE
        left = int(np.clip(u - w / 2, 0, image.width - w))
        top = int(np.clip(v_px - h / 2, 0, image.height - h))
        tile = image.crop((left, top, left + w, top + h))
        pen = ImageDraw.Draw(tile)
        caption = f"{scene['scene']} ({split}) score {v['score']:.2f}: {v['cause']}"
        pen.rectangle([0, h - 22, w, h], fill=(0, 0, 0))
        pen.text((6, h - 18), caption, fill=(255, 255, 255))
        tiles.append(tile)
    if not tiles:
        return None
    columns = 3
    w, h = tiles[0].size
    sheet = Image.new("RGB", (columns * w, -(-len(tiles) // columns) * h), (255, 255, 255))
    for i, tile in enumerate(tiles):
        sheet.paste(tile, ((i % columns) * w, (i // columns) * h))
    return sheet


def splits_chart(report: dict, effector: str) -> np.ndarray:
    """(H, W, 3) uint8: per split, the top-1 success, any of the top 5, and the ceiling (a good
    grasp annotated) of one end effector, as bars."""
    groups = {}
    for split, entry in report["results"][effector].items():
        s = entry["summary"]
        groups[split] = {
            "top-1": s["top1_success"],
            "any of top 5": s["top5_any_success"],
            "a good grasp annotated": s["annotated_good"],
        }
    return bar_chart(groups, f"{effector}: picked, of the scenes", "share")


def write_picks_report(report: dict, folder: Path, data: Path | None = None) -> str:
    """picks.json (every verdict), picks.md, splits-EFFECTOR.png (the splits' figures against
    their ceiling) and, given the dataset, worst-EFFECTOR.jpg (the most confident failures);
    returns the Markdown."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "picks.json").write_text(json.dumps(report, indent=1) + "\n")
    text = markdown(report)
    for effector in report["results"]:
        Image.fromarray(splits_chart(report, effector)).save(folder / f"splits-{effector}.png")
        text += f"\n![{effector}: top-1, top 5 and the ceiling per split](splits-{effector}.png)\n"
    if data is not None:
        for effector in report["results"]:
            sheet = worst_cases_sheet(report, data, effector)
            if sheet is not None:
                sheet.save(folder / f"worst-{effector}.jpg", quality=85)
                text += f"\n![most confident failures, {effector}](worst-{effector}.jpg)\n"
    (folder / "picks.md").write_text(text)
    return text
