"""`graspd-eval clear`: bin-clearing runs through a running service. A generated bin is
rendered and sent to the server; its top-1 grasp is judged (training.eval.pick_judge) and, on
success, that part leaves the bin and the rest settle in MuJoCo; then the bin is rendered
afresh (new sensor noise) and asked again — until it is empty or five attempts in a row
fail. A failed attempt leaves the parts where they were; as a cell should, the loop sends the
positions of the grasps that failed since the last pick back as the request's avoid regions
(`ClearingConfig.avoid_failed`), so that the service does not propose the same spot again."""

from __future__ import annotations

import json
import tempfile
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from service.api.schemas import AvoidRegion, DetectOptions
from service.client import ClientError, GraspdClient, load_request
from service.core.scene import Scene, write_scene
from service.grasping.detector import pose_matrix
from training.data.generate import (
    SET_CODES,
    GeneratorConfig,
    draw_bin,
    part_status,
    render_settled,
)
from training.eval.pick_judge import CAUSES, JudgeRules, judge_grasp
from training.eval.pickable import ALONE_DROPS, pickable_alone
from training.eval.picks import effectors_of
from training.progress import Progress
from training.sim.parts import part_set
from training.sim.physics import PhysicsConfig, drop
from training.sim.truth import SceneTruth

MAX_FAILURES_IN_A_ROW = 5
"""A bin counts as given up after this many failed attempts in a row (the issue's rule)."""
CLEARING_SEED_CODE = 100
"""Keeps clearing bins' seeds apart from the dataset's scenes of the same base seed."""


@dataclass(frozen=True)
class ClearingConfig:
    """One clearing benchmark."""

    bins: int = 20
    parts_per_bin: tuple[int, int] = (5, 15)
    seed: int = 0
    avoid_failed: bool = True
    """Send the grasps that failed since the last pick as avoid regions (False: every request
    as if it were the first, as the loop was before)."""
    avoid_radius_m: float | None = None
    """Their radius; None: the service's default."""


def bin_seed(base_seed: int, parts: str, index: int) -> int:
    """The seed of clearing bin `index` of a part set: independent of order and of other
    bins, and apart from the dataset's scenes."""
    return int(
        np.random.SeedSequence(
            [base_seed, CLEARING_SEED_CODE + SET_CODES[parts], index]
        ).generate_state(1)[0]
    )


def _ask(client: GraspdClient, scene: Scene, tool: str, avoid: list[AvoidRegion], folder: Path):
    """The server's best grasp for `tool` (TOOLS) of the rendered scene outside `avoid`, or
    why there is none: a cause of the pick judge's and the server's error or warnings."""
    write_scene(folder, scene)
    wanted = effectors_of(tool)
    options = DetectOptions(end_effectors=wanted, top_k=1, frames=["world"], avoid=avoid)
    try:
        response = client.detect(load_request(folder, options))
    except ClientError as exc:
        return None, "refused", f"{exc.kind.value}: {exc.message}"
    grasps = [g for g in response.grasps if g.end_effector in wanted]  # ranked best first
    return (grasps[0], "", "") if grasps else (None, "no_grasp", "; ".join(response.warnings))


def clear_bin(
    client: GraspdClient,
    seed: int,
    parts: str,
    tool: str,
    config: ClearingConfig,
    generator: GeneratorConfig,
    rules: JudgeRules,
) -> dict:
    """Clear one bin with `tool` (TOOLS); every attempt's verdict in order."""
    rng = np.random.default_rng(seed)
    drawn = draw_bin(rng, parts, generator, config.parts_per_bin)
    remaining, settled = list(drawn.parts), drawn.settled
    attempts: list[dict] = []
    failures_in_a_row = 0
    failed_here: list[AvoidRegion] = []  # grasps that failed since the last pick
    with tempfile.TemporaryDirectory(prefix="graspd-clear-") as tmp:
        while remaining and failures_in_a_row < MAX_FAILURES_IN_A_ROW:
            view, *_ = render_settled(
                remaining, settled, drawn.T_world_bin, drawn.T_world_camera, generator, rng
            )
            scene = Scene(views=[view], bin_size_m=generator.bin_size_m)
            avoid = failed_here if config.avoid_failed else []
            grasp, why, detail = _ask(client, scene, tool, avoid, Path(tmp))
            if grasp is None:
                attempts.append(
                    {
                        "success": False,
                        "cause": why,
                        "detail": detail,
                        "left": len(remaining),
                        "avoided": len(avoid),
                    }
                )
                failures_in_a_row += 1
                continue
            status = part_status(remaining, settled)
            truth = SceneTruth(
                remaining,
                settled.T_bin_parts,
                status.pinned,
                drawn.T_world_bin,
                generator.bin_size_m,
            )
            verdict = judge_grasp(
                truth,
                grasp.end_effector,
                pose_matrix(grasp.poses.world),
                grasp.width_m,
                generator.end_effectors,
                rules,
            )
            attempts.append(
                {
                    "success": verdict.success,
                    "cause": verdict.cause,
                    "detail": verdict.detail,
                    "score": grasp.score,
                    "end_effector": grasp.end_effector,
                    "part": None if verdict.part is None else remaining[verdict.part].name,
                    "position_world": grasp.poses.world.position.model_dump(),
                    "left": len(remaining),
                    "avoided": len(avoid),
                }
            )
            if not verdict.success:
                failures_in_a_row += 1
                failed_here.append(
                    AvoidRegion(
                        position_world=grasp.poses.world.position,
                        radius_m=config.avoid_radius_m,
                        end_effectors=[grasp.end_effector],
                    )
                )
                continue
            failures_in_a_row = 0
            failed_here = []  # the bin has changed
            keep = [i for i in range(len(remaining)) if i != verdict.part]
            remaining = [remaining[i] for i in keep]
            if remaining:
                settled = drop(  # the rest, from where they were, until they rest
                    remaining, rng, generator.bin_size_m, PhysicsConfig(), settled.T_bin_parts[keep]
                )
    cleared = sum(a["success"] for a in attempts)
    effectors = generator.end_effectors
    payloads = [getattr(effectors, e).max_payload_kg for e in effectors_of(tool)]
    return {
        "seed": seed,
        "parts": len(drawn.parts),
        "drawn": [p.name for p in drawn.parts],
        "within_payload": int(sum(p.mass_kg <= max(payloads) for p in drawn.parts)),
        "cleared": cleared,
        "attempts": attempts,
        "left_in_bin": [p.name for p in remaining],
    }


def summarize(bins: list[dict], alone: dict[str, float]) -> dict:
    """Parts cleared (%), attempts per cleared part, failures by cause, bins emptied, picks by
    end effector, and two ceilings of parts cleared: the parts light enough for the tool, and
    the parts it could pick lying alone (`alone`: each part's pickable_alone share, by name;
    their sum over the bins' parts)."""
    parts = sum(b["parts"] for b in bins)
    cleared = sum(b["cleared"] for b in bins)
    attempts = sum(len(b["attempts"]) for b in bins)
    causes = Counter(a["cause"] for b in bins for a in b["attempts"] if not a["success"])
    picked_by = Counter(a["end_effector"] for b in bins for a in b["attempts"] if a["success"])
    left = Counter(name for b in bins for name in b["left_in_bin"])
    return {
        "bins": len(bins),
        "parts": parts,
        "within_payload": sum(b["within_payload"] for b in bins),
        "pickable_alone": sum(alone[name] for b in bins for name in b["drawn"]),
        "cleared": cleared,
        "cleared_share": cleared / parts if parts else None,
        "attempts": attempts,
        "attempts_per_part": attempts / cleared if cleared else None,
        "bins_emptied": sum(b["cleared"] == b["parts"] for b in bins),
        "failures": dict(causes.most_common()),
        "picked_by": dict(picked_by.most_common()),
        "left_in_bin": dict(left.most_common()),
    }


def run_clearing(
    url: str,
    part_sets: list[str],
    tools: list[str],
    config: ClearingConfig,
    generator: GeneratorConfig | None = None,
    rules: JudgeRules | None = None,
) -> dict:
    """`config.bins` bins of each part set cleared with each tool (TOOLS)."""
    generator = generator or GeneratorConfig()
    rules = rules or JudgeRules()
    client = GraspdClient(url, timeout_s=60.0)
    report: dict = {
        "url": url,
        "config": config.__dict__,
        "bin_size_m": list(generator.bin_size_m),
        "results": {},
    }
    for tool in tools:
        for parts in part_sets:
            progress = Progress(config.bins, f"{tool} {parts} bins cleared")
            bins = []
            for i in range(config.bins):
                seed = bin_seed(config.seed, parts, i)
                bins.append(clear_bin(client, seed, parts, tool, config, generator, rules))
                progress.step()
            progress.close()
            drawn = sorted({name for b in bins for name in b["drawn"]})
            by_name = {p.name: p for p in part_set(parts)}
            progress = Progress(len(drawn), f"{tool} {parts} parts dropped alone (the ceiling)")
            alone = {}
            for name in drawn:
                alone[name] = pickable_alone(by_name[name], effectors_of(tool), generator)
                progress.step()
            progress.close()
            report["results"].setdefault(tool, {})[parts] = {
                "summary": summarize(bins, alone),
                "pickable_alone": alone,
                "bins": bins,
            }
    return report


def markdown(report: dict) -> str:
    c = report["config"]
    lines = [
        f"Server {report['url']}; {c['bins']} bins of {report['bin_size_m']} m per part set, "
        f"{c['parts_per_bin'][0]}-{c['parts_per_bin'][1]} parts each (seed {c['seed']}); top-1 "
        "grasp executed until "
        f"the bin is empty or {MAX_FAILURES_IN_A_ROW} attempts in a row fail; "
        + (
            "the grasps that failed since the last pick sent back as avoid regions (radius "
            + (
                "the service's default"
                if c["avoid_radius_m"] is None
                else f"{c['avoid_radius_m']} m"
            )
            + ")."
            if c["avoid_failed"]
            else "no avoid regions sent (each request as if it were the first)."
        ),
        "",
        "| tool | parts | bins | parts cleared | within the tool's payload | the tool could "
        "pick lying alone | attempts per cleared part | bins emptied | picks by end effector | "
        "failures by cause |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for tool, sets in report["results"].items():
        for parts, entry in sets.items():
            s = entry["summary"]
            share = "n/a" if s["cleared_share"] is None else f"{100 * s['cleared_share']:.1f} %"
            per = "n/a" if s["attempts_per_part"] is None else f"{s['attempts_per_part']:.2f}"
            failures = ", ".join(f"{k} {v}" for k, v in s["failures"].items()) or "-"
            by = ", ".join(f"{k} {v}" for k, v in s["picked_by"].items()) or "-"
            alone = s["pickable_alone"]
            lines.append(
                f"| {tool} | {parts} | {s['bins']} | {s['cleared']} / {s['parts']} ({share}) "
                f"| {s['within_payload']} | {alone:.1f} ({100 * alone / s['parts']:.1f} %) "
                f"| {per} | {s['bins_emptied']} | {by} | {failures} |"
            )
    lines.append("")
    for tool, sets in report["results"].items():
        for parts, entry in sets.items():
            left = entry["summary"]["left_in_bin"]
            named = ", ".join(f"{k} {v}" for k, v in left.items()) or "nothing"
            lines.append(f"- Left in the {tool} {parts} bins: {named}.")
    for tool, sets in report["results"].items():
        for parts, entry in sets.items():
            short = {k: v for k, v in entry["pickable_alone"].items() if v < 1}
            named = ", ".join(f"{k} {v:.2f}" for k, v in sorted(short.items())) or "none"
            lines.append(
                f"- Drawn in the {tool} {parts} bins, not pickable in every pose: {named}."
            )
    lines += [
        "",
        f'A part\'s share "lying alone" is of {ALONE_DROPS} drops of it alone into the empty '
        "bin in which the automatic annotator finds a grasp that holds with the tool; the "
        "column sums it over the bins' parts.",
        "",
        "Causes: " + "; ".join(f"`{k}`: {v}" for k, v in CAUSES.items()),
        "",
    ]
    return "\n".join(lines)


def write_clearing_report(report: dict, folder: Path) -> str:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "clearing.json").write_text(json.dumps(report, indent=1) + "\n")
    text = markdown(report)
    (folder / "clearing.md").write_text(text)
    return text
