"""Pick calibration: the monotone fit on hand-made judged grasps, the card's refusal of a map
that falls, `graspd-eval calibrate` writing the map into the card of the network that answered,
and a real server ranking both end effectors by pick rate (or warning that it cannot)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from service.api.schemas import DetectOptions
from service.client import GraspdClient, load_request
from service.core.proportion import wilson
from service.grasping.model_card import ModelCardError, find_cards, load_card
from service.grasping.pick_calibration import PickCalibration, ScoreBlock
from training.cli.graspd_eval import main as graspd_eval
from training.eval.calibrate import fit_blocks

MODELS = Path(__file__).resolve().parent.parent / "models"


def calibration(*blocks: tuple[float, float, int, int]) -> PickCalibration:
    return PickCalibration(
        split="val",
        scenes=10,
        top_k=5,
        min_block_grasps=1,
        blocks=[ScoreBlock(score_min=a, score_max=b, grasps=n, picked=k) for a, b, n, k in blocks],
        code_version="test",
        judge="hand-made",
    )


def test_fit_pools_a_falling_rate_and_merges_small_blocks():
    scores = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    picked = np.array([0, 1, 0, 1, 1, 1], bool)
    blocks = fit_blocks(scores, picked, 1)
    assert [(b.score_min, b.score_max, b.grasps, b.picked) for b in blocks] == [
        (0.1, 0.1, 1, 0),
        (0.2, 0.3, 2, 1),
        (0.4, 0.6, 3, 3),
    ]
    merged = fit_blocks(scores, picked, 2)  # the lone 0.1 joins its only neighbour
    assert [(b.score_min, b.score_max, b.picked) for b in merged] == [(0.1, 0.3, 1), (0.4, 0.6, 3)]
    assert [b.grasps for b in fit_blocks(scores, picked, 7)] == [6]


def test_fit_keeps_equal_scores_in_one_block_and_pools_backwards():
    scores = np.array([0.2, 0.2, 0.5, 0.7, 0.9])
    picked = np.array([1, 0, 1, 0, 0], bool)
    blocks = fit_blocks(scores, picked, 1)
    # 0.2 (1 of 2) and 0.5 (1) pool to 2 of 3, then 0.7 and 0.9 (0) pull everything into one
    assert [(b.score_min, b.score_max, b.grasps, b.picked) for b in blocks] == [(0.2, 0.9, 5, 2)]
    with pytest.raises(Exception, match="no judged grasps"):
        fit_blocks(np.array([]), np.array([], bool), 1)


def test_a_block_serves_the_spread_of_the_other_part_sets_in_its_range():
    block = ScoreBlock(
        score_min=0.2,
        score_max=0.6,
        grasps=40,
        picked=36,
        other_part_sets={
            "calibration": {"grasps": 20, "picked": 10},
            "other": {"grasps": 50, "picked": 49},
        },
    )
    assert block.rate == 0.9  # the fitted part set's, which ranks the grasp
    low, high = block.interval95
    assert block.spread95 == (wilson(10, 20)[0], wilson(49, 50)[1])
    assert block.spread95[0] < low and high < block.spread95[1]
    with pytest.raises(ValidationError, match="picked 3 of 2"):
        ScoreBlock.model_validate(
            {**block.model_dump(), "other_part_sets": {"x": {"grasps": 2, "picked": 3}}}
        )


def test_a_score_takes_the_block_at_or_below_it():
    c = calibration((0.1, 0.3, 10, 2), (0.5, 0.8, 10, 9))
    np.testing.assert_array_equal(c.block_of(np.array([0.0, 0.1, 0.4, 0.5, 0.99])), [0, 0, 0, 1, 1])
    low, high = c.blocks[1].interval95
    assert low < 0.9 < high


def test_a_card_refuses_a_rate_that_falls_or_blocks_out_of_order():
    with pytest.raises(ValidationError, match="falls"):
        calibration((0.1, 0.3, 10, 5), (0.5, 0.8, 10, 4))
    with pytest.raises(ValidationError, match="order"):
        calibration((0.1, 0.6, 10, 5), (0.5, 0.8, 10, 6))
    with pytest.raises(ValidationError, match="picked 11 of 10"):
        calibration((0.1, 0.3, 10, 11))
    with pytest.raises(ValidationError, match="below score_min"):
        calibration((0.3, 0.1, 10, 5))


def test_a_card_with_a_broken_calibration_is_refused_at_loading(tmp_path):
    """A hand-edited card whose rates cannot be is refused with the file and the field named,
    before the server starts, never in the middle of a request."""
    models = copy_models(tmp_path / "models", keep_calibration=True)
    card = json.loads((models / "suction.json").read_text())
    card["pick_calibration"]["model"]["blocks"][0]["picked"] = 1000
    (models / "suction.json").write_text(json.dumps(card))
    with pytest.raises(ModelCardError, match=r"suction.json.*pick_calibration.*picked 1000"):
        load_card(models / "suction.json")


def copy_models(folder: Path, keep_calibration: bool = False) -> Path:
    """The shipped cards and networks, their pick calibrations taken off unless kept."""
    folder.mkdir()
    for card in find_cards(MODELS).values():
        for pinned in (card.onnx, card.graph):
            if pinned is not None:
                shutil.copy(MODELS / pinned.file, folder)
        if not keep_calibration:
            card = card.model_copy(update={"pick_calibration": {}})
        (folder / f"{card.name}.json").write_text(card.model_dump_json(indent=2))
    return folder


def picks_report(
    version: str, scorer: str = "model", splits: tuple = ("val",), seed: int = 0
) -> dict:
    """A picks.json as graspd-eval picks writes it: 80 judged suction grasps, those scored
    above 0.4 picked, on a dataset generated with `seed` (the shipped networks learned from
    seed 0)."""
    rng = np.random.default_rng(0)
    scenes = []
    for i in range(16):
        scores = np.sort(rng.random(5))[::-1]
        verdicts = [{"score": float(s), "success": bool(s > 0.4)} for s in scores]
        scenes.append(
            {"scene": f"s{i}", "scorer": scorer, "version": version, "verdicts": verdicts}
        )
    summary: dict = {}
    return {
        "top_k": 5,
        "code_version": "test",
        "generator_seeds": {"known": seed, "novel": seed},
        "results": {"suction": {split: {"summary": summary, "scenes": scenes} for split in splits}},
    }


def test_calibrate_writes_the_map_into_the_card_of_the_network_that_answered(tmp_path, capsys):
    models = copy_models(tmp_path / "models")
    version = load_card(models / "suction.json").onnx.sha256[:12]
    picks = tmp_path / "picks.json"
    picks.write_text(json.dumps(picks_report(version, splits=("val", "calibration", "test1"))))
    args = ["calibrate", "--picks", str(picks), "--models", str(models)]
    assert graspd_eval([*args, "--held-out", "test1"]) == 0
    card = load_card(models / "suction.json")
    fitted = card.pick_calibration["model"]
    assert fitted.grasps == 80 and fitted.scenes == 16 and fitted.split == "val"
    others = [b.other_part_sets["calibration"].model_dump() for b in fitted.blocks]
    assert others == [{"grasps": 31, "picked": 0}, {"grasps": 49, "picked": 49}]
    assert [b.rate for b in fitted.blocks] == [0.0, 1.0]  # each block of 30 grasps or more
    assert fitted.blocks[0].score_max <= 0.4 < fitted.blocks[1].score_min
    assert load_card(models / "gripper.json").pick_calibration == {}
    out = capsys.readouterr().out
    assert f"suction (network {version}, scorer model)" in out
    assert "| served: low to high | calibration | test1 |" in out, out
    assert "| 31 | 0 | 0.0% [0.00, 0.11] | 0.00 to 0.11 | 0.0% of 31 |" in out, out
    assert graspd_eval([*args, "--held-out", "calibration"]) == 2
    assert "a split read into the fit is not held out" in capsys.readouterr().err

    picks.write_text(json.dumps(picks_report("0123456789ab")))
    assert graspd_eval(["calibrate", "--picks", str(picks), "--models", str(models)]) == 2
    assert "scored by network version 0123456789ab" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # the test sets are not for fitting
        graspd_eval(
            ["calibrate", "--picks", str(picks), "--models", str(models), "--split", "test1"]
        )
    picks.write_text(json.dumps(picks_report(version, scorer="baseline")))
    assert graspd_eval(["calibrate", "--picks", str(picks), "--models", str(models)]) == 2
    assert "nothing to calibrate" in capsys.readouterr().err


@pytest.mark.slow
def test_a_server_ranks_both_end_effectors_by_pick_rate_and_warns_without_one(
    tmp_path, start_servers, sample_scene
):
    """Suction calibrated to pick 20 % below a score of 0.5 and 95 % above, the gripper hybrid
    to 98 %: every gripper grasp leads, though suction's scores are higher, and each tool keeps
    its own score order, over HTTP and gRPC.
    With only suction calibrated the answer is ranked by score and says why."""
    models = copy_models(tmp_path / "models")
    suction = calibration((0.0, 0.49, 30, 6), (0.5, 1.0, 40, 38))
    gripper = calibration((0.0, 1.0, 50, 49))
    for name, scorer, fitted in [("suction", "model", suction), ("gripper", "hybrid", gripper)]:
        card = load_card(models / f"{name}.json")
        card = card.model_copy(update={"pick_calibration": {scorer: fitted}})
        (models / f"{name}.json").write_text(card.model_dump_json(indent=2))
    servers = start_servers(models=models)
    request = load_request(sample_scene, DetectOptions(top_k=4, frames=["world"]))
    answer = GraspdClient(f"http://127.0.0.1:{servers.http_port}").detect(request)
    assert answer.scorers["suction"].calibration.startswith("pick rate measured on 70 judged")
    expected = {"gripper": lambda s: 0.98, "suction": lambda s: 0.95 if s >= 0.5 else 0.2}
    rates = [g.pick_rate.rate for g in answer.grasps]
    assert rates == [expected[g.end_effector](g.score) for g in answer.grasps]
    assert rates == sorted(rates, reverse=True)
    best = {e: max(g.score for g in answer.grasps if g.end_effector == e) for e in expected}
    assert best["suction"] > best["gripper"], "by score, suction would lead"
    tools = [g.end_effector for g in answer.grasps]
    assert tools == ["gripper"] * tools.count("gripper") + ["suction"] * 4
    assert tools.count("gripper") >= 2  # the sample has 3 gripper grasps
    for effector in ("suction", "gripper"):
        scores = [g.score for g in answer.grasps if g.end_effector == effector]
        assert scores == sorted(scores, reverse=True)
    assert not any("pick calibration" in w for w in answer.warnings)
    with GraspdClient(f"grpc://127.0.0.1:{servers.grpc_port}") as grpc_client:
        over_grpc = grpc_client.detect(request)
    strip = {"request_id", "timings_ms"}
    assert over_grpc.model_dump(exclude=strip) == answer.model_dump(exclude=strip)

    card = load_card(models / "gripper.json").model_copy(update={"pick_calibration": {}})
    (models / "gripper.json").write_text(card.model_dump_json(indent=2))
    servers = start_servers(models=models)
    mixed = GraspdClient(f"http://127.0.0.1:{servers.http_port}").detect(request)
    scores = [g.score for g in mixed.grasps]
    assert scores == sorted(scores, reverse=True)
    assert {g.end_effector for g in mixed.grasps if g.pick_rate is None} == {"gripper"}
    assert mixed.scorers["gripper"].calibration == ""
    assert any("the gripper scorer has no pick calibration" in w for w in mixed.warnings)
    alone = GraspdClient(f"http://127.0.0.1:{servers.http_port}").detect(
        sample_scene, DetectOptions(end_effectors=["gripper"], top_k=2)
    )
    assert not any("pick calibration" in w for w in alone.warnings)


def test_calibrate_reads_several_reports_as_one(tmp_path, capsys):
    """The fitted split from one report and the other part sets from another, as a fit on a
    dataset of another seed reads them; the same split of an end effector in two reports,
    reports of different top-k, and a file that is no report are refused by name. So is a
    train split the network learned from, or one whose dataset the report does not name."""
    models = copy_models(tmp_path / "models")
    version = load_card(models / "suction.json").onnx.sha256[:12]
    seed1, data = tmp_path / "seed1.json", tmp_path / "data.json"
    seed1.write_text(json.dumps(picks_report(version, splits=("train",), seed=1)))
    data.write_text(json.dumps(picks_report(version, splits=("calibration", "test1"))))
    args = ["calibrate", "--models", str(models), "--split", "train", "--held-out", "test1"]
    assert graspd_eval([*args, "--picks", str(seed1), str(data)]) == 0
    fitted = load_card(models / "suction.json").pick_calibration["model"]
    assert fitted.split == "train" and fitted.grasps == 80
    assert "of 16 train scenes of a dataset no network learned from" in fitted.describe()
    assert [b.other_part_sets["calibration"].grasps for b in fitted.blocks] == [31, 49]
    assert "| calibration | test1 |" in capsys.readouterr().out

    assert graspd_eval([*args, "--picks", str(seed1), str(seed1)]) == 2
    assert "suction train is in another report too" in capsys.readouterr().err
    other = picks_report(version, splits=("calibration",))
    other["top_k"] = 3
    data.write_text(json.dumps(other))
    assert graspd_eval([*args, "--picks", str(seed1), str(data)]) == 2
    assert "top 3 grasps, the others' 5" in capsys.readouterr().err
    data.write_text(json.dumps({"scenes": []}))
    assert graspd_eval([*args, "--picks", str(seed1), str(data)]) == 2
    assert "not a picks report" in capsys.readouterr().err

    learned = picks_report(version, splits=("train",), seed=0)
    seed1.write_text(json.dumps(learned))
    assert graspd_eval([*args, "--picks", str(seed1)]) == 2
    assert "generated with known seed 0, which the network suction" in capsys.readouterr().err
    del learned["generator_seeds"]
    seed1.write_text(json.dumps(learned))
    assert graspd_eval([*args, "--picks", str(seed1)]) == 2
    assert "does not say which dataset the scenes are from" in capsys.readouterr().err
