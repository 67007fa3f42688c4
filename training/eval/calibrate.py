"""`graspd-eval calibrate`: each served network's raw scores turned into measured pick rates. Reads
the judged grasps of a `graspd-eval picks` report (by default the val split's known parts and
the calibration split's parts of families neither trained on nor tested, together: one part
set's rates do not hold for another; Test 1 and Test 2 are kept for the final figures), fits a
monotone step map per end effector (pooled adjacent violators, then blocks too small to give a
rate merged into a neighbour), and writes it into the model card of the network that scored
them, under the scorer that ran (`model` or `hybrid`). The service then ranks an answer's grasps
of both end effectors on one scale."""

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
CALIBRATION_SPLITS = ("calibration", "val", "train")
"""Splits a calibration may be fitted on, alone or together; Test 1 / Test 2 are touched only
for final figures."""
DEFAULT_CALIBRATION_SPLITS = ("val", "calibration")
"""Known parts and parts of other families: one part set's rates do not hold for another (the
shipped networks' differ by up to 20 points between the two), so the fit sees both."""
JUDGE = "the pick judge of training.eval.pick_judge, lift in MuJoCo"


def fit_blocks(
    scores: np.ndarray, picked: np.ndarray, min_grasps: int, part_sets: np.ndarray | None = None
) -> list[ScoreBlock]:
    """Score blocks in rising score whose pick rates rise, each of at least `min_grasps` of
    the (N,) grasps (all in one block when N < min_grasps); `picked`: (N,) bool. Equal scores
    always share a block. With `part_sets` ((N,) the split of each grasp), each block also
    counts its grasps per part set."""
    if len(scores) == 0:
        raise GraspdError("no judged grasps to calibrate on")
    order = np.argsort(scores, kind="stable")
    s, y = scores[order], picked[order].astype(float)
    sets = None if part_sets is None else np.asarray(part_sets)[order]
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

    def by_set(b: list[int]) -> dict[str, PartSetCount]:
        if sets is None:
            return {}
        names, held = sets[b[0] : b[1] + 1], y[b[0] : b[1] + 1]
        return {
            str(n): PartSetCount(grasps=int((names == n).sum()), picked=int(held[names == n].sum()))
            for n in np.unique(names)
        }

    return [
        ScoreBlock(
            score_min=float(s[b[0]]),
            score_max=float(s[b[1]]),
            grasps=size(b),
            picked=int(y[b[0] : b[1] + 1].sum()),
            part_sets=by_set(b),
        )
        for b in blocks
    ]


def calibrations_from_report(
    report: dict, splits: list[str], min_grasps: int = MIN_BLOCK_GRASPS
) -> dict[str, tuple[str, str, PickCalibration]]:
    """Per end effector served by a network in the picks `report`: (scorer, ONNX version,
    its calibration on the scenes of `splits` together)."""
    for split in splits:
        if split not in CALIBRATION_SPLITS:
            raise GraspdError(
                f"--split {split}: calibrate on {', '.join(CALIBRATION_SPLITS)}; Test 1 and "
                "Test 2 are kept for the final figures"
            )
    fitted = {}
    for effector, by_split in report["results"].items():
        present = [s for s in splits if by_split.get(s, {}).get("scenes")]
        scenes = [(split, r) for split in present for r in by_split[split]["scenes"]]
        if effector not in END_EFFECTORS or not scenes:  # "both": two scorers in one answer
            continue
        served = {(r.get("scorer"), r.get("version")) for _, r in scenes if "scorer" in r}
        if len(served) != 1:
            raise GraspdError(
                f"{effector} {' + '.join(splits)}: the scenes were answered by "
                f"{len(served)} scorers {sorted(map(str, served))}, expected one"
            )
        ((scorer, version),) = served
        if scorer not in ("model", "hybrid"):
            continue
        verdicts = [(split, v) for split, r in scenes for v in r.get("verdicts", [])]
        blocks = fit_blocks(
            np.array([v["score"] for _, v in verdicts]),
            np.array([v["success"] for _, v in verdicts]),
            min_grasps,
            np.array([split for split, _ in verdicts]) if len(present) > 1 else None,
        )
        fitted[effector] = (
            scorer,
            version,
            PickCalibration(
                split=" + ".join(present),
                scenes=len(scenes),
                top_k=report["top_k"],
                min_block_grasps=min_grasps,
                blocks=blocks,
                code_version=report.get("code_version", "unknown"),
                judge=JUDGE,
            ),
        )
    return fitted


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
    """Each fitted calibration, block by block, and the rates on other splits (`held`: per
    end effector, held_out's counts: the fitted splits one by one, then held-out ones)."""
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
