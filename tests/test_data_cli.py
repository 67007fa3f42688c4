"""`graspd-data` end to end, as a user runs it: parallel generation, resume, stats, pictures."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

ROOT = Path(__file__).resolve().parent.parent


def run(*args, check=True):
    result = subprocess.run(
        [sys.executable, "-m", "training.cli.graspd_data", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
    )
    if check:
        assert result.returncode == 0, result.stderr
    return result


@pytest.mark.slow
def test_generate_resume_stats_and_show(tmp_path):
    out = tmp_path / "data"
    first = run("generate", "--out", str(out), "--scenes", "4", "--seed", "5", "--workers", "2")
    assert "4 scenes generated" in first.stdout
    assert "4/4 known scenes" in first.stderr  # the progress bar
    manifest = json.loads((out / "manifest.json").read_text())
    scenes = manifest["sets"]["known"]["scenes"]
    assert [s["id"] for s in scenes] == [f"known-0000{i}" for i in range(4)]
    assert sorted(s["split"] for s in scenes) == ["test1", "train", "train", "train"]
    assert manifest["generator"]["end_effectors"]["gripper"]["max_opening_m"] == 0.07
    assert manifest["code_version"]
    before = {p.name: p.read_bytes() for p in (out / "scenes" / "known-00002").iterdir()}

    # an interrupted run: one scene missing, one half written
    for p in (out / "scenes" / "known-00002").iterdir():
        p.unlink()
    (out / "scenes" / "known-00002").rmdir()
    (out / "scenes" / "known-00003" / "labels.json").unlink()
    again = run("generate", "--out", str(out), "--scenes", "4", "--seed", "5", "--workers", "1")
    assert "2 scenes generated" in again.stdout
    after = {p.name: p.read_bytes() for p in (out / "scenes" / "known-00002").iterdir()}
    assert after == before  # deterministic per seed, whatever the worker count

    clash = run("generate", "--out", str(out), "--scenes", "4", "--seed", "6", check=False)
    assert clash.returncode == 2 and "seed 5" in clash.stderr

    stats = json.loads(run("stats", str(out), "--json").stdout)
    assert stats["scenes"] == 4 and stats["splits"] == {"train": 3, "test1": 1}
    assert 3 <= stats["parts_per_scene"]["min"] <= stats["parts_per_scene"]["max"] <= 25
    assert 0 < stats["suction_pixels"]["good"] < stats["suction_pixels"]["neutral"]
    assert "scenes: 4" in run("stats", str(out)).stdout

    pictures = tmp_path / "pictures"
    shown = run("show", str(out / "scenes" / "known-00001"), "--out", str(pictures))
    names = sorted(Path(line).name for line in shown.stdout.split())
    assert names == ["gripper-2d.png", "gripper-3d.png", "suction-2d-view0.png", "suction-3d.png"]
    assert Image.open(pictures / "gripper-3d.png").size[0] > 500


def test_contact_sheet(tmp_path):
    sheet = tmp_path / "parts.png"
    run("parts", "--out", str(sheet))
    width, height = Image.open(sheet).size
    assert width == 8 * 200 and height > 7 * 150


def test_bad_arguments_are_reported_plainly(tmp_path):
    result = run("show", str(tmp_path), "--out", str(tmp_path / "o"), check=False)
    assert result.returncode == 2 and "labels.json" in result.stderr
    assert "Traceback" not in result.stderr
    result = run("generate", "--out", str(tmp_path), "--scenes", "0", check=False)
    assert result.returncode == 2


@pytest.mark.slow
def test_eval_writes_the_papers_figures_for_the_baseline(tmp_path, tiny_dataset):
    data = tiny_dataset
    out = tmp_path / "eval"
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "training.cli.graspd_eval",
            "precision",
            "--data",
            str(data),
            "--splits",
            "test1",
            "--runs",
            "2",
            "--out",
            str(out),
            "--workers",
            "1",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr
    figures = json.loads((out / "eval.json").read_text())
    for effector, rows in (("suction", 1), ("gripper", 16)):
        f = figures["results"][effector]["test1"]
        assert f["scenes"] == rows  # one test scene; the gripper counts each rotation
        assert len(f["top1"]["runs"]) == 2
        assert set(f["curve"]) == {"1", "2", "5", "10", "20", "30", "50"}
    assert "| suction | Test 1 (known parts) | 1 |" in (out / "eval.md").read_text()
    assert Image.open(out / "precision-gripper.png").size == (640, 420)
    assert list((data / "cache").glob("*.npz"))
    missing = subprocess.run(
        [sys.executable, "-m", "training.cli.graspd_eval", "precision", "--data", str(tmp_path)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
    )
    assert missing.returncode == 2 and "manifest.json" in missing.stderr


def test_eval_scores_a_shipped_model_card_against_either_labels(tmp_path, tiny_dataset):
    from training.cli.graspd_eval import main

    card = ROOT / "models" / "suction.json"
    figures = {}
    for labels in ("scene", "paper"):
        out = tmp_path / labels
        argv = ["precision", "--data", str(tiny_dataset), "--method", "model"]
        argv += ["--model", str(card), "--splits", "test1", "--runs", "1", "--points", "512"]
        assert main([*argv, "--labels", labels, "--out", str(out)]) == 0
        report = json.loads((out / "eval.json").read_text())
        assert report["labels"] == labels and report["model"] == str(card)
        figures[labels] = report["results"]["suction"]["test1"]
        assert f"labels: {labels}" in (out / "eval.md").read_text()
    scene, paper = figures["scene"], figures["paper"]
    # the same sample and scores: the container's points are bad in one, neutral in the other
    assert scene["top1_off_part_share"]["runs"] == paper["top1_off_part_share"]["runs"]
    assert scene["top1_neutral_share"]["mean"] <= paper["top1_neutral_share"]["mean"]
    assert scene["top1_percent"]["counted"] >= paper["top1_percent"]["counted"]
    assert main(["precision", "--data", str(tiny_dataset), "--method", "model"]) == 2


def test_eval_scores_the_hybrid_of_a_shipped_card_and_its_baseline(tmp_path, tiny_dataset):
    """`--method hybrid --model CARD`: the card's network through onnxruntime times its
    end effector's baseline, on the card's preprocessing (the service's hybrid scorer); a
    hybrid without a card is refused."""
    from service.core.config import PipelineConfig
    from training.cli.graspd_eval import main
    from training.data.cache import cached_scenes
    from training.data.dataset import dataset_end_effectors, folders_by_split
    from training.eval.evaluate import baseline_method, card_method, hybrid_method

    card = ROOT / "models" / "gripper.json"
    out = tmp_path / "hybrid"
    argv = ["precision", "--data", str(tiny_dataset), "--method", "hybrid", "--model", str(card)]
    argv += ["--splits", "test1", "--runs", "1", "--points", "512", "--out", str(out)]
    assert main(argv) == 0
    report = json.loads((out / "eval.json").read_text())
    assert report["method"] == "hybrid" and report["model"] == str(card)
    assert report["results"]["gripper"]["test1"]["scenes"] == 16

    effectors = dataset_end_effectors(tiny_dataset)
    network, hybrid = card_method(card), hybrid_method(card, effectors)
    baseline = baseline_method("gripper", effectors)
    folders = folders_by_split(tiny_dataset)["test1"]
    pipeline = PipelineConfig(preprocess=network.preprocess)
    scene = cached_scenes(folders, tiny_dataset / "cache", pipeline, 1, "scene")[0]
    sample = np.arange(0, len(scene.points_bin), max(len(scene.points_bin) // 512, 1))[:512]
    product = network.scorer(scene, sample) * baseline.scorer(scene, sample)
    np.testing.assert_array_equal(hybrid.scorer(scene, sample), product)
    assert product.max() > 0

    assert main(["precision", "--data", str(tiny_dataset), "--method", "hybrid"]) == 2
