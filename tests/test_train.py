"""`graspd-train` on a tiny generated dataset: steps, checkpoints, resume, and evaluation of
the trained network by `graspd-eval`."""

import csv
import itertools
import json
import shutil
from dataclasses import replace

import pytest
import torch

from training.cli.graspd_eval import main as eval_main
from training.data.dataset import MANIFEST_FILE, folders_by_split
from training.gcn.train_gcn import TrainConfig, load_model, make_schedule, train


@pytest.mark.slow
@pytest.mark.parametrize("effector", ["suction", "gripper"])
def test_train_checkpoints_resumes_and_evaluates(tmp_path, tiny_dataset, effector):
    run = tmp_path / "run"
    config = TrainConfig(
        effector=effector, variant="fast", steps=4, batch=2, points=512, checkpoint_every=2
    )
    first = train(tiny_dataset, run, config)
    assert first["step"] == 4 and first["loss"] is not None
    rows = list(csv.DictReader((run / "metrics.csv").open()))
    assert [int(r["step"]) for r in rows] == [1, 2, 3, 4]

    # continued for two more steps, it ends where a straight 6-step run ends
    train(tiny_dataset, run, config.model_copy(update={"steps": 6}))
    straight = tmp_path / "straight"
    train(tiny_dataset, straight, config.model_copy(update={"steps": 6, "checkpoint_every": 6}))
    rows = list(csv.DictReader((run / "metrics.csv").open()))
    assert [int(r["step"]) for r in rows] == [1, 2, 3, 4, 5, 6]
    a, _ = load_model(run)
    b, _ = load_model(straight)
    for (name, p), q in zip(a.state_dict().items(), b.state_dict().values(), strict=True):
        assert torch.equal(p, q), name
    with pytest.raises(ValueError, match="other settings"):
        train(tiny_dataset, run, config.model_copy(update={"steps": 8, "seed": 1}))
    model, loaded = load_model(run)
    assert loaded.steps == 6 and not model.training

    out = tmp_path / "eval"
    args = [
        "precision",
        "--data",
        str(tiny_dataset),
        "--method",
        "model",
        "--model",
        str(run),
        "--splits",
        "test1",
        "--runs",
        "1",
        "--points",
        "512",
        "--out",
        str(out),
        "--workers",
        "1",
    ]
    assert eval_main(args) == 0
    figures = json.loads((out / "eval.json").read_text())
    assert list(figures["results"]) == [effector]
    assert figures["results"][effector]["test1"]["scenes"] == (1 if effector == "suction" else 16)


def test_multi_angle_labels_follow_the_turned_cloud(tiny_dataset):
    """The multi-angle head's sample for rotation k is the per-rotation sample k (same cloud)
    with angle a labelled as the scene's angle (a + k) mod 16: angle 0 is what the per-rotation
    model is taught for k."""
    import numpy as np

    from service.core.config import PipelineConfig
    from training.data.cache import cached_scenes
    from training.data.dataset import scene_folders
    from training.gcn.train_gcn import training_batch

    folders = [f for f, split in scene_folders(tiny_dataset) if split == "train"]
    scenes = cached_scenes(folders, tiny_dataset / "cache", PipelineConfig())
    multi = TrainConfig(effector="gripper", head="multi-angle", batch=3, points=256)
    single = multi.model_copy(update={"head": "per-rotation"})
    xm, ym = training_batch(scenes, multi, np.random.default_rng(7))
    xs, ys = training_batch(scenes, single, np.random.default_rng(7))
    assert xm.shape == (3, 256, 6) and ym.shape == (3, 256, 16)
    torch.testing.assert_close(xm, xs, rtol=0, atol=0)
    assert torch.equal(ym[:, :, 0], ys)
    assert not torch.equal(ym[:, :, 0], ym[:, :, 4])  # other angles carry other labels


def test_suction_has_no_multi_angle_head():
    with pytest.raises(ValueError, match="gripper head"):
        TrainConfig(effector="suction", head="multi-angle")


def _with_val_split(tiny_dataset, tmp_path):
    """A copy of the tiny dataset whose test scene is a validation scene."""
    data = tmp_path / "data"
    shutil.copytree(tiny_dataset, data)
    manifest = json.loads((data / MANIFEST_FILE).read_text())
    for parts in manifest["sets"].values():
        for scene in parts["scenes"]:
            scene["split"] = "val" if scene["split"] == "test1" else scene["split"]
    (data / MANIFEST_FILE).write_text(json.dumps(manifest))
    return data


@pytest.mark.slow
def test_validation_keeps_the_best_weights_and_leaves_training_unchanged(tmp_path, tiny_dataset):
    data = _with_val_split(tiny_dataset, tmp_path)
    config = TrainConfig(effector="suction", variant="fast", steps=4, batch=2, points=512)
    train(data, tmp_path / "plain", config)
    run = tmp_path / "validated"
    last = train(data, run, config.model_copy(update={"validate_every": 2}))
    rows = list(csv.DictReader((run / "validation.csv").open()))
    assert [int(r["step"]) for r in rows] == [2, 4]
    # a 4-step network's best point on the one val scene may be neutral (which, depends on the
    # CPU's arithmetic): nothing counted is logged empty and never the best
    counted = [(float(r["val_top1"]), int(r["step"])) for r in rows if r["val_top1"] != ""]

    plain = torch.load(tmp_path / "plain" / "checkpoint.pt", weights_only=False)["model"]
    validated = torch.load(run / "checkpoint.pt", weights_only=False)["model"]
    for name, p in plain.items():  # validating changed nothing of the training itself
        assert torch.equal(p, validated[name]), name
    model, _ = load_model(run)  # the best weights, not the last
    if not counted:
        assert last["best"] is None and not (run / "best.pt").exists()
        kept = validated
    else:
        top1, best_step = max(counted)  # equal scores: the later step
        assert last["best"] == {"step": best_step, "top1": pytest.approx(top1, abs=1e-4)}
        assert torch.load(run / "best.pt", weights_only=False)["step"] == best_step
        kept = torch.load(run / "best.pt", weights_only=False)["model"]
    for name, p in model.state_dict().items():
        assert torch.equal(p, kept[name]), name


def test_validation_needs_a_val_split(tmp_path, tiny_dataset):
    config = TrainConfig(effector="suction", steps=2, points=256, validate_every=1)
    with pytest.raises(ValueError, match="no val scenes"):
        train(tiny_dataset, tmp_path / "run", config)


@pytest.mark.slow
def test_a_budget_stops_the_run_with_a_checkpoint(tmp_path, tiny_dataset):
    run = tmp_path / "run"
    config = TrainConfig(effector="suction", steps=50, batch=1, points=256, budget_minutes=1e-6)
    last = train(tiny_dataset, run, config)
    assert last["stopped"] == "budget" and last["step"] == 1
    assert torch.load(run / "checkpoint.pt", weights_only=False)["step"] == 1
    last = train(tiny_dataset, run, config.model_copy(update={"budget_minutes": None, "steps": 3}))
    assert last["stopped"] == "steps" and last["step"] == 3


def test_the_cosine_schedule_warms_up_then_ends_at_zero():
    config = TrainConfig(effector="suction", schedule="cosine", warmup_steps=4, steps=20)
    optimiser = torch.optim.Adam([torch.nn.Parameter(torch.zeros(1))], lr=config.lr)
    schedule = make_schedule(optimiser, config)
    rates = []
    for _ in range(config.steps + 1):
        rates.append(schedule.get_last_lr()[0])
        optimiser.step()
        schedule.step()
    assert rates[:5] == pytest.approx([0.25e-3, 0.5e-3, 0.75e-3, 1e-3, 1e-3])
    assert all(a >= b for a, b in itertools.pairwise(rates[4:]))
    assert rates[-1] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.slow
def test_a_cosine_run_cannot_be_stretched(tmp_path, tiny_dataset):
    config = TrainConfig(effector="suction", schedule="cosine", steps=1, batch=1, points=256)
    train(tiny_dataset, tmp_path / "run", config)
    with pytest.raises(ValueError, match="other settings"):
        train(tiny_dataset, tmp_path / "run", config.model_copy(update={"steps": 2}))


def test_the_card_names_the_step_it_ships():
    from training.gcn.shipping import deviations, shipped_step

    assert shipped_step({"step": 10, "best": {"step": 6, "top1": 0.7}}) == 6
    assert shipped_step({"step": 10, "best": None}) == 10
    config = TrainConfig(effector="suction", schedule="cosine", steps=300, validate_every=100)
    words = " ".join(deviations(config, "fast"))
    assert "cosine to 0 at step 300" in words and "best on the val split" in words


def test_dense_gripper_labels_and_class_weights_are_checked_settings():
    with pytest.raises(ValueError, match="dense is for the gripper"):
        TrainConfig(effector="suction", gripper_labels="dense")
    with pytest.raises(ValueError, match="needs --labels scene"):
        TrainConfig(effector="gripper", gripper_labels="dense", labels="paper")
    from training.gcn.shipping import deviations

    config = TrainConfig(effector="gripper", gripper_labels="dense", class_weights="balanced")
    words = " ".join(deviations(config, "fast"))
    assert "dense gripper labels" in words and "class-balanced loss" in words


@pytest.mark.slow
def test_a_dense_balanced_gripper_run_trains_on_the_dense_labels(tmp_path, tiny_dataset):
    import numpy as np

    from service.core.config import PipelineConfig
    from training.data.cache import cached_scenes
    from training.data.dataset import scene_folders
    from training.eval.evaluate import evaluate, model_method
    from training.gcn.train_gcn import MODEL_BAD, MODEL_GOOD, class_weights, to_model_classes

    data = _with_val_split(tiny_dataset, tmp_path)
    config = TrainConfig(
        effector="gripper",
        head="multi-angle",
        gripper_labels="dense",
        class_weights="balanced",
        steps=2,
        batch=2,
        points=256,
        validate_every=2,
    )
    run = tmp_path / "run"
    last = train(data, run, config)
    assert last["step"] == 2 and last["loss"] is not None

    folders = {
        split: [f for f, s in scene_folders(data) if s == split] for split in ("train", "val")
    }
    scenes = cached_scenes(folders["train"], data / "cache", PipelineConfig())
    val = [
        replace(s, gripper=s.gripper_dense)
        for s in cached_scenes(folders["val"], data / "cache", PipelineConfig())
    ]
    model, _ = load_model(run)
    on_dense = evaluate(val, "gripper", model_method(model, config).scorer, 1, 256)["top1"]["mean"]
    assert last["best"]["top1"] == pytest.approx(on_dense)  # validated on the dense labels
    args = ["precision", "--data", str(data), "--method", "model", "--splits", "val"]
    args += ["--runs", "1", "--points", "256", "--out", str(tmp_path / "eval")]
    args += ["--model", str(run / "checkpoint.pt"), "--gripper-labels", "dense"]
    assert eval_main(args) == 0  # the last weights (step 2) on the same labels: the same figure
    figures = json.loads((tmp_path / "eval" / "eval.json").read_text())
    assert figures["gripper_labels"] == "dense"
    assert figures["results"]["gripper"]["val"]["top1"]["mean"] == pytest.approx(on_dense)
    assert eval_main([*args, "--labels", "paper"]) == 2
    counts = np.bincount(
        np.concatenate([to_model_classes(s.gripper_dense).ravel() for s in scenes]), minlength=3
    )
    weights = class_weights(scenes, config).numpy()
    assert last["class_weights"] == pytest.approx(weights.tolist(), abs=1e-4)
    good, bad = weights[MODEL_GOOD] * counts[MODEL_GOOD], weights[MODEL_BAD] * counts[MODEL_BAD]
    assert good == pytest.approx(bad) and weights[MODEL_GOOD] > 10 * weights[MODEL_BAD]
    lines = np.concatenate([to_model_classes(s.gripper).ravel() for s in scenes])
    assert counts[MODEL_GOOD] > 3 * (lines == MODEL_GOOD).sum()  # the dense labels were used


def test_dense_gripper_labels_need_the_simulators_truth(tmp_path, tiny_dataset):
    from training.sim.truth import TRUTH_FILE

    data = tmp_path / "data"
    shutil.copytree(tiny_dataset, data, ignore=shutil.ignore_patterns("cache"))
    for truth in data.rglob(TRUTH_FILE):
        truth.unlink()
    config = TrainConfig(effector="gripper", gripper_labels="dense", steps=1, points=256)
    with pytest.raises(ValueError, match="no dense gripper labels"):
        train(data, tmp_path / "run", config)


def test_graspd_train_names_a_broken_labels_file_instead_of_failing(tiny_dataset, tmp_path, capsys):
    from training.cli.graspd_train import main

    data = tmp_path / "data"
    shutil.copytree(tiny_dataset, data, ignore=shutil.ignore_patterns("cache"))
    broken = folders_by_split(data)["train"][1] / "labels.json"
    broken.write_text("{")
    argv = ["suction", "--data", str(data), "--out", str(tmp_path / "run"), "--steps", "1"]
    assert main([*argv, "--points", "256"]) == 2
    assert str(broken) in capsys.readouterr().err


def test_colour_jitter_alters_only_the_colours_alike_for_every_point(tiny_dataset):
    """With colour_augment=jitter a batch is the unjittered batch (same generator seed) with
    only its rgb columns changed, each sample's colours one channel order times one gain per
    channel (or greyed), clipped to [0, 1]; the labels are the same. The card names it."""
    import numpy as np

    from service.core.config import PipelineConfig
    from training.data.cache import cached_scenes
    from training.data.dataset import scene_folders
    from training.gcn.train_gcn import jitter_colours, training_batch

    folders = [f for f, split in scene_folders(tiny_dataset) if split == "train"]
    scenes = cached_scenes(folders, tiny_dataset / "cache", PipelineConfig())
    plain = TrainConfig(effector="suction", batch=4, points=256)
    jittered = plain.model_copy(update={"colour_augment": "jitter"})
    xp, yp = training_batch(scenes, plain, np.random.default_rng(3))
    xj, yj = training_batch(scenes, jittered, np.random.default_rng(3))
    assert torch.equal(yp, yj)
    rgb = slice(3, 6)
    torch.testing.assert_close(xj[..., :3], xp[..., :3], rtol=0, atol=0)
    torch.testing.assert_close(xj[..., 6:], xp[..., 6:], rtol=0, atol=0)
    assert not torch.equal(xj[..., rgb], xp[..., rgb])
    assert float(xj[..., rgb].min()) >= 0.0 and float(xj[..., rgb].max()) <= 1.0

    colours = np.random.default_rng(0).uniform(0.0, 1.0, size=(500, 3))
    outcomes = [jitter_colours(colours, np.random.default_rng(seed)) for seed in range(50)]
    greyed = [np.allclose(out, out[:, :1]) for out in outcomes]
    assert 0 < sum(greyed) < len(outcomes)
    for out in (out for out, grey in zip(outcomes, greyed, strict=True) if not grey):
        fits = []
        for order in itertools.permutations(range(3)):
            moved = colours[:, list(order)]
            gain = np.median(out / moved, axis=0)
            fits.append(np.abs(np.clip(moved * gain, 0.0, 1.0) - out).max())
        assert min(fits) < 1e-6

    from training.gcn.shipping import deviations

    assert "colour jitter" in " ".join(deviations(jittered, "fast"))
    assert "colour jitter" not in " ".join(deviations(plain, "fast"))
