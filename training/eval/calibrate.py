"""`graspd-eval calibrate`: each served network's raw scores turned into measured pick rates. Reads
the judged grasps of a `graspd-eval picks` report (the validation split: Test 1 and Test 2 are
kept for the final figures), fits a monotone step map per end effector (pooled adjacent
violators, then blocks too small to give a rate merged into a neighbour), counts in each block
the grasps of other part sets scored in its range (the calibration split's parts of families
neither trained on nor tested: one part set's rates do not hold for another, so the service
serves the spread), and writes it into the model card of the network that scored them, under the
scorer that ran (`model` or `hybrid`). The service then ranks an answer's grasps of both end
effectors on one scale."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from service.api.schemas import END_EFFECTORS
from service.core.errors import GraspdError
from service.grasping.model_card import ModelCard, find_cards
from service.grasping.pick_calibration import PartSetCount, PickCalibration, ScoreBlock

MIN_BLOCK_GRASPS = 30
"""Judged grasps per score block at least: a rate near 0.85 then has a 95 % interval of about
0.68-0.94, and 270 grasps (54 scenes, 5 each) give up to nine blocks."""
CALIBRATION_SPLITS = ("val", "train", "calibration")
"""Splits a calibration may be fitted on, or read into its blocks as other part sets; Test 1 /
Test 2 are touched only for final figures."""
OTHER_PART_SETS = ("calibration",)
"""Read into the fitted blocks by default: the calibration split's parts of other families.
Their rates widen each grasp's served low-high; they do not move its rate, which ranks the two
end effectors (fitted on them, the cup's rates rose with those light parts and a two-tool cell
cleared 9-25 points fewer of the known and novel parts)."""
JUDGE = "the pick judge of training.eval.pick_judge, lift in MuJoCo"


def fit_blocks(scores: np.ndarray, picked: np.ndarray, min_grasps: int) -> list[ScoreBlock]:
    """Score blocks in rising score whose pick rates rise, each of at least `min_grasps` of
    the (N,) grasps (all in one block when N < min_grasps); `picked`: (N,) bool. Equal scores
    always share a block."""
    if len(scores) == 0:
        raise GraspdError("no judged grasps to calibrate on")
    order = np.argsort(scores, kind="stable")
    s, y = scores[order], picked[order].astype(float)
    blocks: list[list[int]] = []  # [first, last] indices into s, inclusive
    for value in np.unique(s):
        where = np.flatnonzero(s == value)
        blocks.append([int(where[0]), int(where[-1])])

    def size(b: list[int]) -> int:
        return b[1] - b[0] + 1

    def rate(b: list[int]) -> float:
        return float(y[b[0] : b[1] + 1].mean())

    def merge(i: int) -> None:
        blocks[i : i + 2] = [[blocks[i][0], blocks[i + 1][1]]]

    i = 0
    while i < len(blocks) - 1:  # pool adjacent violators, and equal rates into one block
        if rate(blocks[i]) >= rate(blocks[i + 1]):
            merge(i)
            i = max(i - 1, 0)
        else:
            i += 1
    while len(blocks) > 1 and min(size(b) for b in blocks) < min_grasps:
        i = min(range(len(blocks)), key=lambda k: size(blocks[k]))
        if i == 0 or (
            i < len(blocks) - 1
            and abs(rate(blocks[i + 1]) - rate(blocks[i]))
            <= abs(rate(blocks[i]) - rate(blocks[i - 1]))
        ):
            merge(i)
        else:
            merge(i - 1)
    return [
        ScoreBlock(
            score_min=float(s[b[0]]),
            score_max=float(s[b[1]]),
            grasps=size(b),
            picked=int(y[b[0] : b[1] + 1].sum()),
        )
        for b in blocks
    ]


def merged_reports(reports: list[tuple[str, dict]]) -> dict:
    """Several picks reports (file name, report) as one: their results side by side per end
    effector and split, so that a fit can read one dataset's split and another's other part
    sets. A split of an end effector in two reports, or reports of different top-k, is an
    error: which scenes a rate stands on must be plain."""
    merged: dict = {"results": {}}
    for name, report in reports:
        if not isinstance(report, dict) or not {"results", "top_k"} <= report.keys():
            raise GraspdError(f"{name}: not a picks report (no results or top_k)")
        if merged.setdefault("top_k", report["top_k"]) != report["top_k"]:
            raise GraspdError(
                f"{name}: top {report['top_k']} grasps, the others' {merged['top_k']}"
            )
        for effector, by_split in report["results"].items():
            have = merged["results"].setdefault(effector, {})
            clash = sorted(set(have) & set(by_split))
            if clash:
                raise GraspdError(f"{name}: {effector} {clash[0]} is in another report too")
            seeds = report.get("generator_seeds")
            have.update({split: {**e, "generator_seeds": seeds} for split, e in by_split.items()})
    versions = {r.get("code_version", "unknown") for _, r in reports}
    merged["code_version"] = "; ".join(sorted(versions))
    return merged


def refuse_learned_scenes(report: dict, split: str, models: Path) -> None:
    """GraspdError where `split` is train and an end effector's train scenes in the (merged)
    `report` come from a dataset generated with a seed its network in `models` learned from:
    rates fitted on the scenes a network was trained on overstate what it picks."""
    if split != "train":
        return
    cards = find_cards(models)
    for effector, by_split in report["results"].items():
        entry, card = by_split.get(split), cards.get(effector)
        if effector not in END_EFFECTORS or not entry or card is None:
            continue
        seeds = entry.get("generator_seeds")
        if seeds is None:
            raise GraspdError(
                f"{effector} train: the report does not say which dataset the scenes are from; "
                "judge them again with this version of graspd-eval picks"
            )
        learned = card.training.data.generator_seeds
        for part_set, seed in sorted(seeds.items()):
            if learned.get(part_set) == seed:
                raise GraspdError(
                    f"{effector} train: generated with {part_set} seed {seed}, which the "
                    f"network {card.name} learned from: fit on val, or on the train split of a "
                    "dataset of another seed (graspd-data generate --seed)"
                )


def calibrations_from_report(
    report: dict, split: str, others: list[str], min_grasps: int = MIN_BLOCK_GRASPS
) -> dict[str, tuple[str, str, PickCalibration]]:
    """Per end effector served by a network in the picks `report`: (scorer, ONNX version,
    its calibration on `split`, each block also counting the grasps of the `others` splits
    (other part sets) whose scores fall in it)."""
    for name in (split, *others):
        if name not in CALIBRATION_SPLITS:
            raise GraspdError(
                f"{name}: calibrate on {', '.join(CALIBRATION_SPLITS)}; Test 1 and Test 2 "
                "are kept for the final figures"
            )
    if split in others:
        raise GraspdError(f"--other-parts {split}: the split fitted on is not another part set")
    fitted = {}
    for effector, by_split in report["results"].items():
        scenes = by_split.get(split, {}).get("scenes")
        if effector not in END_EFFECTORS or not scenes:  # "both": two scorers in one answer
            continue
        served = {
            (r.get("scorer"), r.get("version"))
            for name in (split, *others)
            for r in by_split.get(name, {}).get("scenes", [])
            if "scorer" in r
        }
        if len(served) != 1:
            raise GraspdError(
                f"{effector} {' + '.join((split, *others))}: the scenes were answered by "
                f"{len(served)} scorers {sorted(map(str, served))}, expected one"
            )
        ((scorer, version),) = served
        if scorer not in ("model", "hybrid"):
            continue
        verdicts = [v for r in scenes for v in r.get("verdicts", [])]
        blocks = fit_blocks(
            np.array([v["score"] for v in verdicts]),
            np.array([v["success"] for v in verdicts]),
            min_grasps,
        )
        calibration = PickCalibration(
            split=split,
            scenes=len(scenes),
            top_k=report["top_k"],
            min_block_grasps=min_grasps,
            blocks=blocks,
            code_version=report.get("code_version", "unknown"),
            judge=JUDGE,
        )
        read = with_other_part_sets(blocks, held_out(report, effector, calibration, others))
        fitted[effector] = (scorer, version, calibration.model_copy(update={"blocks": read}))
    return fitted


def with_other_part_sets(
    blocks: list[ScoreBlock], counts: dict[str, list[tuple[int, int]]]
) -> list[ScoreBlock]:
    """The blocks with, per other part set of `counts` (held_out's), its grasps in each."""
    return [
        block.model_copy(
            update={
                "other_part_sets": {
                    name: PartSetCount(grasps=per_block[i][0], picked=per_block[i][1])
                    for name, per_block in counts.items()
                    if per_block[i][0]
                }
            }
        )
        for i, block in enumerate(blocks)
    ]


def write_calibrations(
    fitted: dict[str, tuple[str, str, PickCalibration]], models: Path
) -> list[ModelCard]:
    """Each calibration into the card in `models` of its end effector, which must be the
    network that scored the judged grasps (its ONNX sha256 starts with their version)."""
    cards = find_cards(models)
    written = []
    for effector, (scorer, version, calibration) in sorted(fitted.items()):
        card = cards.get(effector)
        if card is None or not card.onnx.sha256.startswith(version or "-"):
            have = "no card" if card is None else f"version {card.onnx.sha256[:12]}"
            raise GraspdError(
                f"{effector}: the grasps were scored by network version {version}, but "
                f"{models} has {have}: calibrate the network that answered"
            )
        calibrations = {**card.pick_calibration, scorer: calibration}
        updated = ModelCard.model_validate({**card.model_dump(), "pick_calibration": calibrations})
        path = models / f"{card.name}.json"
        path.write_text(updated.model_dump_json(indent=2) + "\n")
        written.append(updated)
    return written


def held_out(
    report: dict, effector: str, calibration: PickCalibration, splits: list[str]
) -> dict[str, list[tuple[int, int]]]:
    """Per split of `splits` in the picks `report`: (grasps, picked) of `effector`'s judged
    grasps in each block of `calibration`, to read the fitted rates against."""
    counts = {}
    for split in splits:
        scenes = report["results"].get(effector, {}).get(split, {}).get("scenes", [])
        verdicts = [v for r in scenes for v in r.get("verdicts", [])]
        if not verdicts:
            continue
        index = calibration.block_of(np.array([v["score"] for v in verdicts]))
        picked = np.array([v["success"] for v in verdicts])
        counts[split] = [
            (int((index == i).sum()), int(picked[index == i].sum()))
            for i in range(len(calibration.blocks))
        ]
    return counts


def _rate(grasps: int, picked: int) -> str:
    return f"{picked / grasps:.1%} of {grasps}" if grasps else "none"


def markdown(
    fitted: dict[str, tuple[str, str, PickCalibration]],
    held: dict[str, dict[str, list[tuple[int, int]]]] | None = None,
) -> str:
    """Each fitted calibration, block by block, with where it is served to lie, and the rates
    on other splits (`held`: per end effector, held_out's counts)."""
    lines = []
    for effector, (scorer, version, calibration) in sorted(fitted.items()):
        checks = (held or {}).get(effector, {})
        lines += [
            f"{effector} (network {version}, scorer {scorer}): {calibration.describe()}",
            "",
            "| score | grasps | picked | rate [95 %] | served: low to high |"
            + "".join(f" {s} |" for s in checks),
            "|---|---|---|---|---|" + "---|" * len(checks),
        ]
        for i, b in enumerate(calibration.blocks):
            (low, high), (least, most) = b.interval95, b.spread95
            lines.append(
                f"| {b.score_min:.3f} to {b.score_max:.3f} | {b.grasps} | {b.picked} | "
                f"{b.rate:.1%} [{low:.2f}, {high:.2f}] | {least:.2f} to {most:.2f} |"
                + "".join(f" {_rate(*counts[i])} |" for counts in checks.values())
            )
        lines.append("")
    return "\n".join(lines)
