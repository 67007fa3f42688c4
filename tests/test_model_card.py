"""Model cards: `graspd-export` turns a run into an ONNX file scored through onnxruntime and
a card that pins it; the cards shipped in models/ are valid, name trained networks and load."""

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from service.core.config import PreprocessConfig
from service.grasping.inference import CUDA_PROVIDER, AffordanceModel, check_device
from service.grasping.model_card import ModelCardError, find_cards, load_card

MODELS = Path(__file__).resolve().parent.parent / "models"


@pytest.fixture(scope="module")
def both_tests_dataset(tiny_dataset, tmp_path_factory):
    """The tiny dataset plus one novel-part scene, so that Test 1 and Test 2 both exist."""
    from training.data.generate import GeneratorConfig, generate

    out = tmp_path_factory.mktemp("both") / "data"
    shutil.copytree(tiny_dataset, out)
    generate(out, 1, "novel", 3, GeneratorConfig(), workers=1)
    return out


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::torch.jit.TracerWarning")
@pytest.mark.parametrize(
    ("effector", "head"), [("suction", "per-rotation"), ("gripper", "multi-angle")]
)
def test_export_writes_a_card_that_pins_its_onnx(tmp_path, both_tests_dataset, effector, head):
    from training.cli.graspd_export import main as export_main
    from training.gcn.train_gcn import TrainConfig, train

    run = tmp_path / "run"
    train(
        both_tests_dataset,
        run,
        TrainConfig(effector=effector, head=head, steps=2, batch=1, points=256),
    )
    models, report = tmp_path / "models", tmp_path / "report"
    args = [str(run), "--data", str(both_tests_dataset), "--out", str(models)]
    args += ["--runs", "2", "--report", str(report), "--workers", "1"]
    assert export_main(args) == 0
    card = load_card(models / f"{effector}.json")
    assert (card.effector, card.head, card.points, card.training.steps) == (effector, head, 256, 2)
    assert card.evaluation.test1.scenes * card.evaluation.test2.scenes > 0
    assert len(card.evaluation.test1.top1.runs) == 2
    assert "256 points per cloud instead of 8192 (CPU time)" in card.training.deviations_from_paper
    assert "torch threads" in card.training.hardware
    assert card.preprocessing == PreprocessConfig()  # the run's, which trained on the defaults
    assert set(card.training.data.scenes) == {"train", "test1", "test2"}
    assert (report / "eval.md").exists() and (report / f"precision-{effector}.png").exists()
    assert find_cards(models) == {effector: card}

    network = AffordanceModel.from_card(card, models)
    rng = np.random.default_rng(0)
    cloud = rng.uniform(-0.2, 0.2, (300, 3)), rng.uniform(0, 1, (300, 3)), rng.normal(size=(300, 3))
    scores = network.scores(*cloud)
    assert scores.shape == ((300,) if effector == "suction" else (16, 300))
    assert ((scores >= 0) & (scores <= 1)).all()

    assert card.graph is not None  # the fast variant's neighbour ranking, pinned too
    for name in (f"{effector}.onnx", card.graph.file):
        pinned = models / name
        kept = pinned.read_bytes()
        pinned.write_bytes(kept + b"\0")
        with pytest.raises(ModelCardError, match=f"{name} is not the file the card describes"):
            load_card(models / f"{effector}.json")
        pinned.unlink()
        with pytest.raises(ModelCardError, match=f"names {name}, which is not beside it"):
            load_card(models / f"{effector}.json")
        pinned.write_bytes(kept)


def test_a_broken_card_says_what_is_wrong(tmp_path):
    (tmp_path / "suction.json").write_text(json.dumps({"name": "suction", "points": -1}))
    with pytest.raises(ModelCardError, match=r"suction.json: .*points"):
        load_card(tmp_path / "suction.json")


def test_the_shipped_models_are_trained_cards_that_load():
    cards = find_cards(MODELS)
    assert set(cards) == {"suction", "gripper"}
    for card in cards.values():
        assert card.training.steps >= 100  # a trained network, not an initialisation
        assert card.evaluation.runs == 5
        assert card.evaluation.test1.top1.mean > 0.5
        assert (MODELS / card.onnx.file).stat().st_size < 8_000_000
        AffordanceModel.from_card(card, MODELS)


def _copy_models(tmp_path, **edits) -> Path:
    """The shipped models in a folder of their own, with `edits` (card name -> function of its
    JSON) applied to their cards (the sha256 pins the ONNX file, not the card)."""
    folder = tmp_path / "models"
    shutil.copytree(MODELS, folder)
    for name, edit in edits.items():
        path = folder / f"{name}.json"
        card = json.loads(path.read_text())
        edit(card)
        path.write_text(json.dumps(card))
    return folder


def test_a_card_without_its_preprocessing_is_refused(tmp_path):
    def v1(card):
        card["format"] = "graspd.model-card/v1"
        del card["preprocessing"]

    folder = _copy_models(tmp_path, suction=v1)
    with pytest.raises(ModelCardError, match="does not record the preprocessing"):
        load_card(folder / "suction.json")


def test_the_service_feeds_a_network_the_preprocessing_its_card_pins(tmp_path):
    from service.grasping.detector import Detector

    def coarser(card):
        card["preprocessing"]["voxel_m"] = 0.004
        card["points"] = 1024

    detector = Detector(
        _copy_models(tmp_path, suction=coarser), {"suction": "model", "gripper": "baseline"}
    )
    assert detector.pipeline.preprocess.voxel_m == 0.004
    assert detector.pipeline.num_points == 1024
    shipped = Detector(MODELS, {"suction": "model", "gripper": "model"}).pipeline
    assert shipped.preprocess == load_card(MODELS / "suction.json").preprocessing


def test_networks_trained_on_different_preprocessing_are_not_served_together(tmp_path):
    from service.grasping.detector import Detector

    def other(card):
        card["preprocessing"]["normal_radius_m"] = 0.03

    folder = _copy_models(tmp_path, gripper=other)
    with pytest.raises(ModelCardError, match="different preprocessing"):
        Detector(folder, {"suction": "auto", "gripper": "auto"})
    Detector(folder, {"suction": "auto", "gripper": "baseline"})  # one network: fine
    with pytest.raises(ModelCardError, match="leave --num-points unset"):
        Detector(MODELS, {"suction": "auto", "gripper": "baseline"}, num_points=4096)


@pytest.mark.slow
def test_the_papers_benchmark_runs_on_the_papers_labels_and_says_so(tmp_path, both_tests_dataset):
    from training.cli.graspd_eval import main

    out = tmp_path / "docs"
    argv = ["benchmark", "--data", str(both_tests_dataset), "--fcn", str(tmp_path / "fcn")]
    argv += ["--fcn-steps", "2", "2", "--gcn", str(MODELS / "suction.json")]
    argv += [str(MODELS / "gripper.json"), "--runs", "1"]
    assert main([*argv, "--points", "256", "--labels", "paper", "--out", str(out)]) == 0
    report = (out / "gcn-vs-fcn.md").read_text()
    assert "--labels paper" in report and "Labels: **paper**" in report
    for effector in ("suction", "gripper"):
        data, run = (os.path.relpath(p) for p in (both_tests_dataset, tmp_path / "fcn"))
        assert f"`graspd-train-fcn {effector} --data {data} --out {run}/{effector}-r18 " in report
    assert "--depth 18 --steps 2 --labels paper --scale 0.5`" in report
    assert "trained on paper labels (suction) and paper labels (gripper)" in report
    figures = json.loads((out / "gcn-vs-fcn.json").read_text())
    gcn = next(m for n, m in figures["methods"]["suction"].items() if n.startswith("GCN"))
    assert gcn["test1"]["labels"] == "paper" and "its ONNX file" in gcn["unit"]
    fcn = {n: m for n, m in figures["methods"]["suction"].items() if n.startswith("FCN")}
    assert sorted(fcn) == ["FCN ResNet-18, at the sampled points", "FCN ResNet-18, its pixels"]
    points = fcn["FCN ResNet-18, at the sampled points"]
    assert points["test1"]["labels"] == "paper" and points["unit"].startswith("points (256")
    served = "hybrid: GCN fast x baseline, as the service scores by default"
    assert served in figures["methods"]["gripper"] and served not in figures["methods"]["suction"]
    assert figures["methods"]["gripper"][served]["test1"]["labels"] == "paper"


def test_a_cuda_session_that_fell_back_to_the_cpu_is_refused_only_when_cuda_was_demanded():
    """onnxruntime-gpu without a usable GPU gives a CPU session, saying so only in its log."""
    asked = [CUDA_PROVIDER, "CPUExecutionProvider"]
    with pytest.raises(RuntimeError, match="could not start its CUDA provider"):
        check_device("cuda", asked, ["CPUExecutionProvider"])
    check_device("cuda", asked, asked)
    check_device("auto", asked, ["CPUExecutionProvider"])
    check_device("cpu", ["CPUExecutionProvider"], ["CPUExecutionProvider"])
