"""`graspd-train` on a tiny generated dataset: steps, checkpoints, resume, and evaluation of
the trained network by `graspd-eval`."""

import csv
import json

import pytest
import torch

from training.cli.graspd_eval import main as eval_main
from training.gcn.train_gcn import TrainConfig, load_model, train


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
