"""`graspd-train` on a tiny generated dataset: steps, checkpoints, resume, and evaluation of
the trained network by `graspd-eval`."""

import csv
import json

import pytest
import torch

from training.eval_cli import main as eval_main
from training.train import TrainConfig, load_model, train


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
